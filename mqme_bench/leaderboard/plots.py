"""The leaderboard's plots: one style per method, and each group's learning curves, final scores, P(improvement), tau.

``plot_board`` draws every plot of a build, by file stem (``<group key>__<kind>``): each
config's aggregate over held-out embodiments (``plot_overall``) and each ranked group's
``plot_kinds``.

Every method keeps one ``Style`` (colour, line style, marker) in every plot and every rebuild,
so a reader tells methods apart by the line as well as the colour: the colours are Okabe and
Ito's colour-blind-safe palette (2008) without its black, seven colours against four line
styles and eight markers, so no two of the first 28 methods look alike (``method_styles``).
A group whose ranked rows have no learned reward gets no tau plot (``plot_kinds``).
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

from mqme_bench.leaderboard import aggregate as agg
from mqme_bench.leaderboard import overall, stats
from mqme_bench.method_specs import METHODS

if TYPE_CHECKING:
    from mqme_bench.leaderboard.rows import Group

PLOT_KINDS: Final = ("curves", "final", "improvement", "tau")
OKABE_ITO: Final = (
    (0.0, 0.447, 0.698),  # blue
    (0.902, 0.624, 0.0),  # orange
    (0.0, 0.620, 0.451),  # bluish green
    (0.835, 0.369, 0.0),  # vermillion
    (0.800, 0.475, 0.655),  # reddish purple
    (0.337, 0.706, 0.914),  # sky blue
    (0.941, 0.894, 0.259),  # yellow
)
"""Okabe and Ito's palette, black left out (the IQM marks are black); ground-truth SAC takes the blue."""
LINE_STYLES: Final = ("-", "--", ":", "-.")
MARKERS: Final = ("o", "s", "^", "D", "v", "P", "X", "*")
RANDOM_GREY: Final = (0.5, 0.5, 0.5)


@dataclass(frozen=True)
class Style:
    """How a method is drawn: an RGB ``color`` (floats in [0, 1]), a matplotlib ``linestyle`` and ``marker``."""

    color: tuple[float, float, float]
    linestyle: str
    marker: str


def method_styles(methods: Iterable[str]) -> dict[str, Style]:
    """One ``Style`` per method, the same in every plot of the leaderboard and in every rebuild.

    The random policy is grey and dashed; the shipped methods take the styles in ``method_specs.METHODS``
    order (ground-truth SAC blue and solid, XIRL orange and dashed, XIRL-Mixed green and dotted,
    ...), so their styles do not change as rows are added; methods of one's own follow in name
    order. Method ``i`` has colour ``i mod 7``, line style ``i mod 4`` and marker ``i mod 8``.
    """
    names = sorted(set(methods))
    shipped = [m for m in METHODS if m != "random"]
    order = shipped + [m for m in names if m not in METHODS]
    styles = {
        m: Style(OKABE_ITO[i % len(OKABE_ITO)], LINE_STYLES[i % len(LINE_STYLES)], MARKERS[i % len(MARKERS)])
        for i, m in enumerate(order)
    }
    styles["random"] = Style(RANDOM_GREY, "--", "x")
    return {m: styles[m] for m in names}


def plot_board(groups: Sequence[Group], overalls: Sequence[overall.Overall], seeds: int) -> dict[str, bytes]:
    """Every plot of the leaderboard as PNG bytes, by file stem ``<key>__<kind>``: the aggregates', then the groups'.

    Methods keep one style across all of them (``method_styles`` over every ranked method);
    ``seeds`` is the seeds per ranked row, named in the groups' titles.
    """
    styles = method_styles(
        [row.method for group in groups for row in group.ranked] + [m.method for ov in overalls for m in ov.ranked]
    )
    plots: dict[str, bytes] = {}
    for ov in overalls:
        plots.update({f"{ov.key}__{k}": v for k, v in plot_overall(ov, styles).items()})
    for group in groups:
        if group.ranked:
            plots.update({f"{group.key}__{k}": v for k, v in plot_group(group, styles, seeds).items()})
    return plots


def plot_overall(ov: overall.Overall, styles: dict[str, Style]) -> dict[str, bytes]:
    """The aggregate's plots as PNG bytes (none with fewer than two ranked methods): ``improvement``, the probability
    of improvement between every two ranked methods, and ``profile``, their performance profiles (the fraction of runs
    above each normalised score, with stratified-bootstrap bands), final score and sample efficiency."""
    ranked = ov.ranked
    if len(ranked) < 2:
        return {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    total = len(overall.HELD_OUT) * len(overall.SEED_RANGE)
    title = f"all held-out embodiments, {ov.config} config, {total} runs per method"
    names = [m.method for m in ranked]
    out = {"improvement": improvement_figure(plt, names, agg.improvement_matrix(ranked), "normalised final score",
                                             title)}  # fmt: skip
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), sharey=True)
    for ax, scale in zip(axes, ("final", "efficiency")):
        matrices = [m.matrix_final if scale == "final" else m.matrix_efficiency for m in ranked]
        thresholds = agg.profile_thresholds(matrices)
        for m, matrix in zip(ranked, matrices):
            profile, lo, hi = agg.performance_profile(matrix, thresholds)
            style = styles[m.method]
            ax.plot(thresholds, profile, linestyle=style.linestyle, color=style.color, label=m.method)
            ax.fill_between(thresholds, lo, hi, color=style.color, alpha=0.15, linewidth=0)
        ax.axvline(100, color="black", lw=0.6, alpha=0.5)
        label = "normalised final score" if scale == "final" else "normalised sample efficiency (curve mean)"
        ax.set(xlabel=label, title=f"{'final score' if scale == 'final' else 'sample efficiency'}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of runs above")
    handles, names = axes[0].get_legend_handles_labels()  # below both panels, clear of the curves
    rows = -(-len(names) // 6)  # at most 6 to a legend row, the rows as even as they go
    fig.legend(handles, names, fontsize=8, loc="lower center", ncol=-(-len(names) // rows), frameon=False)
    fig.suptitle(f"Performance profiles ({title}; bands: 95 % stratified bootstrap)", fontsize=9)
    fig.tight_layout(rect=(0, 0.045 * rows + 0.01, 1, 1))
    out["profile"] = figure_bytes(fig)
    return out


def plot_kinds(group: Group) -> tuple[str, ...]:
    """The group's plots: all of ``PLOT_KINDS``, less ``tau`` when no ranked row has a reward scored by tau."""
    scored = any(row.metric("kendall_tau") is not None for row in group.ranked)
    return tuple(k for k in PLOT_KINDS if k != "tau" or scored)


def figure_bytes(fig) -> bytes:
    """A matplotlib figure as PNG bytes with no timestamp or software tag (the same bytes on every build); closes it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def plot_group(group: Group, styles: dict[str, Style], seeds: int) -> dict[str, bytes]:
    """The group's plots (``plot_kinds``) as PNG bytes, by kind; ranked rows only, drawn in ``styles``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = group.ranked
    title = f"held-out {group.embodiment}, {group.config} config, {seeds} seeds"
    out = {"curves": _curves(plt, rows, styles, title), "final": _finals(plt, rows, styles, title)}
    out["improvement"] = _improvement(plt, rows, title)
    if "tau" in plot_kinds(group):
        out["tau"] = _tau(plt, rows, styles, title)
    return out


def _curves(plt, rows: Sequence, styles: dict[str, Style], title: str) -> bytes:
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for row in rows:
        style = styles[row.method]
        curves = [r.curve for r in row.results]
        steps = [p.step for p in curves[0]]
        scores = np.array([[p.eval_score for p in c] for c in curves])
        mean = scores.mean(0)
        se = scores.std(0, ddof=1) / np.sqrt(len(scores)) if len(scores) > 1 else np.zeros_like(mean)
        if len(steps) == 1:  # the random policy: one evaluation, drawn as a level
            ax.axhline(mean[0], color=style.color, ls=style.linestyle, lw=1.4, label=row.method)
            continue
        ax.plot(steps, mean, color=style.color, ls=style.linestyle, lw=2, label=row.method)
        ax.fill_between(steps, mean - se, mean + se, color=style.color, alpha=0.15, lw=0)
    ax.set(xlabel="environment steps", ylabel="eval_score (fraction of blocks in the goal)", title=title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1), handlelength=3, frameon=False)  # off the curves
    fig.tight_layout()
    return figure_bytes(fig)


def _finals(plt, rows: Sequence, styles: dict[str, Style], title: str) -> bytes:
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(rows) + 1.4))
    order = sorted(rows, key=lambda r: stats.iqm(r.finals))
    for i, row in enumerate(order):
        style = styles[row.method]
        lo, hi = stats.bootstrap_ci(row.finals)
        ax.plot([lo, hi], [i, i], color=style.color, lw=6, alpha=0.5, solid_capstyle="butt")
        ax.plot(stats.iqm(row.finals), i, "|", color="black", ms=14, mew=2)
        ax.plot(row.finals, [i] * len(row.finals), style.marker, color=style.color, ms=5, mfc="none")
    ax.set_yticks(range(len(order)), [r.method for r in order])
    ax.set(xlabel="final eval_score\nIQM (bar), 95 % stratified-bootstrap CI (band), seeds (markers)", title=title)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return figure_bytes(fig)


def _improvement(plt, rows: Sequence, title: str) -> bytes:
    matrix = np.array([[stats.probability_of_improvement(a.finals, b.finals) for b in rows] for a in rows])
    return improvement_figure(plt, [r.method for r in rows], matrix, "final eval_score", title)


def improvement_figure(plt, names: Sequence[str], matrix: np.ndarray, what: str, title: str) -> bytes:
    """``matrix[i, j]`` = P(``names[i]`` > ``names[j]``) on ``what`` as a labelled heat map (PNG bytes)."""
    n = len(names)
    fig, ax = plt.subplots(figsize=(max(0.6 * n + 2.8, 5.5), 0.5 * n + 2))  # wide enough for the title
    ax.imshow(matrix, cmap="RdBu", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            if i != j:
                dark = abs(matrix[i, j] - 0.5) > 0.3
                ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if dark else "black")  # fmt: skip
    ax.set_xticks(range(n), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    ax.set_title(f"P(row > column), {what}\n{title}", fontsize=9)
    fig.tight_layout()
    return figure_bytes(fig)


def _tau(plt, rows: Sequence, styles: dict[str, Style], title: str) -> bytes:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for row in rows:
        tau = row.metric("kendall_tau")
        if tau is None:
            continue
        style = styles[row.method]
        ax.plot(tau, row.finals, style.marker, color=style.color, ms=4, alpha=0.5)
        ax.plot(tau.mean(), row.finals.mean(), style.marker, color=style.color, ms=9, mec="black", label=row.method)
    ax.set(xlabel="Kendall's tau of the reward on the held-out test demos", ylabel="final eval_score", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return figure_bytes(fig)
