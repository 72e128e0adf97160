"""The published leaderboard: every valid submission aggregated over seeds into a README, a web page, a CSV and plots.

``build(submissions, out)`` validates every folder under ``submissions`` (a folder with fewer
than ``SEEDS`` seeds is work in progress: listed with its seeds so far, never ranked; any other
problem stops the build with the validation's message), groups the submissions by protocol
config and held-out embodiment, and writes into ``out``:

* ``README.md``: how to submit, then per group a table (final ``eval_score`` mean +- standard
  error over seeds, IQM with its 95 % stratified-bootstrap interval, the normalised score
  ``100 (R - R_random) / (R_gt - R_random)`` against the group's own random and ground-truth
  rows, Kendall's tau and pairwise accuracy of the reward on the held-out test demos, labels
  consumed, reward-learning and RL minutes, the command), the plots, and the seeds-so-far list;
* ``index.html``: the same tables, sortable by any column, the plots embedded (no network needed);
* ``scores.csv``: the raw matrix, one row per (method, config, embodiment, seed);
* ``plots/<config>__<embodiment>__{curves,final,improvement,tau}.png``: learning curves (mean
  +- standard error), final scores with intervals, probability of improvement between every
  pair of methods, and reward tau against final score.

Everything is sorted and seeded (``stats.BOOTSTRAP_SEED``) and no timestamp is written, so
building twice from the same submissions gives byte-identical files (the plots with the
matplotlib version ``constraints.txt`` pins).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from mqme_bench.leaderboard import stats
from mqme_bench.leaderboard.submission import (
    SEED_DIR,
    SEEDS,
    SUBMISSIONS_DIR,
    Submission,
    discover,
    validate,
)
from mqme_bench.metrics import normalized_score
from mqme_bench.results import Result, write_atomic
from mqme_bench.sweep import METHODS

OUT_DIR: Final = Path("leaderboard")
REFERENCE_METHODS: Final = ("gt_sac", "random")
FIRST_HELD_OUT: Final = "mediumstick"
"""The paper's held-out embodiment (the method files' default ``--embodiment``): its group leads each config."""
PLOT_KINDS: Final = ("curves", "final", "improvement", "tau")
TEXT_COLUMNS: Final = ("method", "held-out", "config", "labels", "datasets", "seeds", "command")


@dataclass(frozen=True)
class Row:
    """One submission aggregated over its seeds."""

    submission: Submission
    complete: bool

    @property
    def method(self) -> str:
        return self.submission.method

    @property
    def results(self) -> list[Result]:
        return [self.submission.results[s] for s in sorted(self.submission.results)]

    @property
    def seeds(self) -> list[int]:
        return sorted(self.submission.results)

    @property
    def config(self) -> str:
        return str(self.submission.first.config["name"])

    @property
    def embodiment(self) -> str:
        return self.submission.first.embodiment

    @property
    def finals(self) -> np.ndarray:
        return np.array([r.final.eval_score for r in self.results if r.final is not None])

    def metric(self, name: str) -> np.ndarray | None:
        values = [getattr(r.reward_metrics, name) for r in self.results if r.reward_metrics is not None]
        values = [v for v in values if v is not None]
        return np.array(values) if values else None

    @property
    def labels(self) -> str:
        first = self.submission.first
        kinds = [f"{lab.count:,} {lab.type.replace('_', ' ')}" for lab in first.labels if lab.count > 0]
        return " + ".join(kinds) if kinds else "none"

    @property
    def reward_minutes(self) -> float | None:
        values = [r.reward.learning_wall_time_s for r in self.results if r.reward.learning_wall_time_s is not None]
        return float(np.mean(values)) / 60 if values else None

    @property
    def rl_minutes(self) -> float:
        return float(np.mean([r.wall_time_s for r in self.results])) / 60


@dataclass(frozen=True)
class Group:
    """The rows of one protocol config and held-out embodiment, ranked, with their reference scores."""

    config: str
    embodiment: str
    rows: list[Row]
    random: float | None
    oracle: float | None

    @property
    def key(self) -> str:
        return f"{self.config}__{self.embodiment}"

    @property
    def ranked(self) -> list[Row]:
        return [r for r in self.rows if r.complete]

    @property
    def in_progress(self) -> list[Row]:
        return [r for r in self.rows if not r.complete]

    def normalized(self, row: Row) -> float | None:
        """The row's mean final score on the normalised scale; None without both (distinct) references."""
        if self.random is None or self.oracle is None or self.random == self.oracle:
            return None
        return normalized_score(float(np.mean(row.finals)), self.random, self.oracle)


def load_rows(root: str | os.PathLike = SUBMISSIONS_DIR, rescore: bool = False) -> list[Row]:
    """Every submission under ``root`` as a row; ``SubmissionError`` for any invalid one (incomplete ones pass)."""
    rows = []
    for folder in discover(root):
        n = sum(1 for p in folder.iterdir() if p.is_dir() and SEED_DIR.match(p.name))
        complete = not 0 < n < SEEDS  # 1 to 4 seed folders: work in progress, validated as far as it goes
        rows.append(Row(validate(folder, rescore=rescore, seeds=SEEDS if complete else n), complete=complete))
    return rows


def group_rows(rows: Sequence[Row]) -> list[Group]:
    """Rows by (config, held-out embodiment), each group ranked by mean final score (best first).

    Groups are in config order, ``FIRST_HELD_OUT`` first within a config, then by embodiment name.
    """
    keys = sorted({(r.config, r.embodiment) for r in rows}, key=lambda k: (k[0], k[1] != FIRST_HELD_OUT, k[1]))
    groups = []
    for config, emb in keys:
        members = [r for r in rows if (r.config, r.embodiment) == (config, emb)]
        members.sort(key=lambda r: (-float(np.mean(r.finals)), r.method))
        ref = {r.method: float(np.mean(r.finals)) for r in members if r.complete and r.method in REFERENCE_METHODS}
        groups.append(Group(config, emb, members, ref.get("random"), ref.get("gt_sac")))
    return groups


# ---------------------------------------------------------------------------------------------
# Plots


def _figure_bytes(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buffer.getvalue()


def method_colors(methods: Iterable[str]) -> dict[str, tuple[float, ...]]:
    """One RGBA colour per method, the same in every plot of the leaderboard and in every rebuild.

    The random policy is grey; the shipped methods take the palette in ``sweep.METHODS`` order
    (ground-truth SAC blue, XIRL orange, XIRL-Mixed green, ...), so their colours do not change as
    rows are added; methods of one's own follow in name order. The palette is tab10 without its
    grey, then tab20's light shades without theirs: 18 colours, then it repeats.
    """
    import matplotlib

    names = sorted(set(methods))
    tab10, tab20 = matplotlib.colormaps["tab10"], matplotlib.colormaps["tab20"]
    palette = [tab10(i) for i in range(10) if i != 7] + [tab20(i) for i in range(1, 20, 2) if i != 15]
    shipped = [m for m in METHODS if m != "random"]
    order = shipped + [m for m in names if m not in METHODS]
    colors = {m: palette[i % len(palette)] for i, m in enumerate(order)}
    colors["random"] = (0.5, 0.5, 0.5, 1.0)
    return {m: colors[m] for m in names}


def plot_group(group: Group, colors: dict[str, tuple[float, ...]]) -> dict[str, bytes]:
    """The group's four plots as PNG bytes, by kind (``PLOT_KINDS``); ranked rows only, coloured by ``colors``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = group.ranked
    title = f"held-out {group.embodiment}, {group.config} config, {SEEDS} seeds"
    out = {}

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for row in rows:
        curves = [r.curve for r in row.results]
        steps = [p.step for p in curves[0]]
        scores = np.array([[p.eval_score for p in c] for c in curves])
        mean = scores.mean(0)
        se = scores.std(0, ddof=1) / np.sqrt(len(scores)) if len(scores) > 1 else np.zeros_like(mean)
        if len(steps) == 1:  # the random policy: one evaluation, drawn as a level
            ax.axhline(mean[0], color=colors[row.method], ls="--", lw=1.2, label=row.method)
            continue
        ax.plot(steps, mean, color=colors[row.method], lw=1.8, label=row.method)
        ax.fill_between(steps, mean - se, mean + se, color=colors[row.method], alpha=0.2, lw=0)
    ax.set(xlabel="environment steps", ylabel="eval_score (fraction of blocks in the goal)", title=title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", ncol=2)
    fig.tight_layout()
    out["curves"] = _figure_bytes(fig)

    fig, ax = plt.subplots(figsize=(7, 0.45 * len(rows) + 1.4))
    order = sorted(rows, key=lambda r: stats.iqm(r.finals))
    for i, row in enumerate(order):
        lo, hi = stats.bootstrap_ci(row.finals)
        ax.plot([lo, hi], [i, i], color=colors[row.method], lw=6, alpha=0.5, solid_capstyle="butt")
        ax.plot(stats.iqm(row.finals), i, "|", color="black", ms=14, mew=2)
        ax.plot(row.finals, [i] * len(row.finals), "o", color=colors[row.method], ms=4, mfc="none")
    ax.set_yticks(range(len(order)), [r.method for r in order])
    ax.set(xlabel="final eval_score: IQM (bar), 95 % stratified-bootstrap CI (band), seeds (circles)", title=title)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    out["final"] = _figure_bytes(fig)

    n = len(rows)
    fig, ax = plt.subplots(figsize=(0.6 * n + 2.8, 0.5 * n + 2))
    matrix = np.array([[stats.probability_of_improvement(a.finals, b.finals) for b in rows] for a in rows])
    ax.imshow(matrix, cmap="RdBu", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            if i != j:
                dark = abs(matrix[i, j] - 0.5) > 0.3
                ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if dark else "black")  # fmt: skip
    names = [r.method for r in rows]
    ax.set_xticks(range(n), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    ax.set_title(f"P(row > column), final eval_score\n{title}", fontsize=9)
    fig.tight_layout()
    out["improvement"] = _figure_bytes(fig)

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for row in rows:
        tau = row.metric("kendall_tau")
        if tau is None:
            continue
        ax.plot(tau, row.finals, "o", color=colors[row.method], ms=4, alpha=0.5)
        ax.plot(tau.mean(), row.finals.mean(), "D", color=colors[row.method], ms=8, mec="black", label=row.method)
    ax.set(xlabel="Kendall's tau of the reward on the held-out test demos", ylabel="final eval_score", title=title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no learned reward ranked in this group yet", ha="center", va="center",
                transform=ax.transAxes, color="0.4")  # fmt: skip
    fig.tight_layout()
    out["tau"] = _figure_bytes(fig)
    return out


# ---------------------------------------------------------------------------------------------
# Tables


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _pm(values: np.ndarray | None, digits: int = 3) -> str:
    if values is None or len(values) == 0:
        return "–"
    m, se = stats.mean_se(values)
    return f"{m:.{digits}f} ± {se:.{digits}f}"


def so_far(row: Row) -> str:
    """An unranked row's line: its seeds, how many of the ``SEEDS`` it needs, and its mean final score.

    One seed has no standard error, and the line says so rather than print ``± 0.000``.
    """
    n = len(row.seeds)
    score = _pm(row.finals) if n > 1 else f"{float(row.finals[0]):.3f} (one seed: no standard error yet)"
    return f"seed{'s' * (n > 1)} {', '.join(map(str, row.seeds))} ({n} of {SEEDS}); final eval_score {score} so far"


def table_cells(group: Group, row: Row) -> dict[str, str]:
    """A ranked row's cells, by column header (the README and the page show the same)."""
    lo, hi = stats.bootstrap_ci(row.finals)
    acc = row.metric("pairwise_accuracy")
    first = row.submission.first
    learned_from = sorted({d.id for d in first.datasets if d.role != "test_demos"})
    return {
        "method": row.method,
        "held-out": row.embodiment,
        "config": row.config,
        "final eval_score (mean ± SE)": _pm(row.finals),
        "IQM [95 % CI]": f"{stats.iqm(row.finals):.3f} [{lo:.3f}, {hi:.3f}]",
        "normalised": _num(group.normalized(row), 1),
        "Kendall's tau": _pm(row.metric("kendall_tau")),
        "pairwise acc.": _num(None if acc is None else float(acc.mean())),
        "labels": row.labels,
        "datasets": ", ".join(learned_from) or "–",
        "reward min": _num(row.reward_minutes, 1),
        "RL min": _num(row.rl_minutes, 1),
        "seeds": ",".join(map(str, row.seeds)),
    }


def reference_cells(groups: Sequence[Group]) -> list[dict[str, str]]:
    """The 0 and 100 of each group's normalised score: its complete random and ``gt_sac`` rows' final scores.

    One row per group that has either, by column header; a missing reference is ``"–"``.
    """
    out = []
    for group in groups:
        refs = {r.method: r for r in group.ranked if r.method in REFERENCE_METHODS}
        if refs:
            out.append({
                "config": group.config,
                "held-out": group.embodiment,
                "random policy (mean ± SE)": _pm(refs["random"].finals) if "random" in refs else "–",
                "ground-truth SAC (mean ± SE)": _pm(refs["gt_sac"].finals) if "gt_sac" in refs else "–",
            })  # fmt: skip
    return out


REFERENCES: Final = (
    "The 0 and 100 of the normalised score, per protocol config and held-out embodiment: the final "
    f"`eval_score` of the random policy and of SAC on the ground-truth reward, over {SEEDS} seeds (their rows "
    "above give the commands). A final score R normalises as `100 (R - R_random) / (R_gt - R_random)` with "
    "these means, which `mqme_bench.references.reference_scores(embodiment, config).normalize(R)` holds to the "
    "last digit (a test keeps them equal); 100 is ground-truth SAC, not a ceiling."
)


SUBMITTING: Final = """\
## Submitting a result

1. **Run your method on the `quick` (or `paper`) protocol config over 5 seeds, 0-4**, holding out the embodiment
   of the row you compete on (MediumStick by default). A method is one file, `algorithms/<name>.py` (see
   `docs/adding-a-method.md`); the sweep runs a shipped method or a file of your own by its name and files each
   finished seed as a submission:

       mqme-bench sweep --methods <name> --seeds 0-4 --holdout mediumstick --config quick

   A method run some other way files its run folders' files into the layout below by hand.
2. **A submission is a folder** `leaderboard/submissions/<method>__<embodiment>__<config>/` holding
   `manifest.json` and, per seed, `seed<k>/result.json` (the results file the protocol writes, schema
   `mqme-bench leaderboard schema`) and `seed<k>/reward.onnx` (the reward artefact it trained on; learned rewards
   only). The manifest names the method, describes it in one paragraph, links the code (`code_url`), and
   identifies the file that produced every seed by its sha256 (`method_file`) and the command (`{seed}` for the
   seed). Each results file records the commit of the mqme-bench checkout it ran from and whether it was clean.
3. **Validate and pack it**: `mqme-bench leaderboard submit leaderboard/submissions/<folder>` checks everything
   `validate` checks (schema, 5 distinct seeds, one config, dataset version and held-out embodiment, no label
   from the held-out embodiment, complete curves, and each artefact's reward metrics recomputed from the file) and
   writes `<folder>.tar.gz`. Then run `mqme-bench leaderboard build` and open a pull request that adds the
   folder and the rebuilt `leaderboard/` files (or attach the archive to an issue); CI rebuilds this page from
   the submissions and fails if that changes any committed file.

Only results count: the rank is the final `eval_score` of SAC on the held-out embodiment, trained on your
reward. Rows with fewer than 5 seeds are listed under "seeds so far" and not ranked.
"""


def _markdown_table(cells: Sequence[dict[str, str]]) -> list[str]:
    """Rows of cells by column header as Markdown lines; ``TEXT_COLUMNS`` left-aligned, the rest right."""
    headers = list(cells[0])
    return [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---" if h in TEXT_COLUMNS else "---:" for h in headers) + "|",
        *("| " + " | ".join(c[h] for h in headers) + " |" for c in cells),
    ]


def _readme(groups: Sequence[Group]) -> str:
    lines = [
        "# mqme-bench leaderboard",
        "",
        "Generated by `mqme-bench leaderboard build` from the folders in `submissions/` (do not edit by hand;",
        "`scores.csv` holds every seed's numbers, `index.html` the same tables, sortable, with the plots).",
        "Score: final `eval_score` (the fraction of the 3 blocks in the goal at the end of an evaluation",
        "episode, mean over the config's evaluation episodes) of SAC trained on the held-out embodiment with",
        "the method's reward. IQM: interquartile mean over seeds with a 95 % stratified-bootstrap interval",
        f"({stats.BOOTSTRAP_REPS:,} resamples, seed {stats.BOOTSTRAP_SEED}). Normalised: `100 (R - R_random) /",
        "(R_gt - R_random)` against this group's random-policy and ground-truth SAC rows (means over seeds).",
        "Kendall's tau and pairwise accuracy: the reward's ranking of the held-out embodiment's 400 test",
        "demos (mean ± SE over seeds). Minutes are per seed, on the hardware each results file records.",
        "",
        SUBMITTING,
    ]
    for group in groups:
        lines += [f"## Held-out {group.embodiment}, `{group.config}` config", ""]
        first = group.rows[0].submission.first
        datasets = sorted({f"{d.id} ({d.role})" for r in group.rows for d in r.submission.first.datasets})
        lines.append(
            f"Protocol: {first.config.get('total_steps', '–')} SAC steps, evaluation every "
            f"{first.config.get('eval_every', '–')} steps on {first.config.get('eval_episodes', '–')} episodes; "
            f"datasets: {', '.join(datasets) or 'none'}."
        )
        lines.append("")
        if group.ranked:
            lines += [*_markdown_table([table_cells(group, r) for r in group.ranked]), ""]
            if group.random is None or group.oracle is None:
                lines += ["Normalised scores need complete `random` and `gt_sac` rows of this group.", ""]
            lines.append("Commands (one per seed, `{seed}` from the seeds column):")
            lines.append("")
            lines += [f"- `{r.method}`: `{r.submission.manifest.command}`" for r in group.ranked]
            lines.append("")
            for kind in PLOT_KINDS:
                lines += [f"![{kind}](plots/{group.key}__{kind}.png)", ""]
        if group.in_progress:
            lines += ["**Seeds so far** (not ranked until 5 seeds are in):", ""]
            lines += [f"- `{r.method}`: {so_far(r)}" for r in group.in_progress]
            lines.append("")
    references = reference_cells(groups)
    if references:
        lines += ["## Reference scores", "", REFERENCES, "", *_markdown_table(references), ""]
    if not groups:
        lines += ["No submissions yet.", ""]
    return "\n".join(lines)


_SORT_JS: Final = """\
document.querySelectorAll("table.board").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, col) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var dir = th.dataset.dir === "desc" ? 1 : -1;
      th.dataset.dir = dir === 1 ? "asc" : "desc";
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        if (!isNaN(nx) && !isNaN(ny)) return dir * (nx - ny);
        return dir * x.localeCompare(y);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _sort_value(text: str) -> str:
    head = text.split(" ")[0].replace(",", "")
    try:
        return str(float(head))
    except ValueError:
        return text


def _html(groups: Sequence[Group], plots: dict[str, bytes]) -> str:
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>mqme-bench leaderboard</title>',
        "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:1em 0}th,td{border:1px solid #ccc;padding:4px 6px}"
        "div.wide{overflow-x:auto}td code{overflow-wrap:anywhere}"
        "th{background:#eee}table.board th{cursor:pointer;user-select:none}td.num{text-align:right}"
        "img{max-width:100%;border:1px solid #ddd;margin:.5em 0}code{background:#f4f4f4}</style></head><body>",
        "<h1>mqme-bench leaderboard</h1>",
        "<p>Final <code>eval_score</code> of SAC trained on the held-out embodiment with each method's reward, "
        f"over {SEEDS} seeds. IQM with a 95&nbsp;% stratified-bootstrap interval; normalised: 0 is the random "
        "policy, 100 ground-truth SAC. Click a column header to sort. Generated by "
        "<code>mqme-bench leaderboard build</code>.</p>",
    ]
    for group in groups:
        parts.append(f"<h2>Held-out {esc(group.embodiment)}, <code>{esc(group.config)}</code> config</h2>")
        if group.ranked:
            cells = [table_cells(group, r) for r in group.ranked]
            headers = [*cells[0], "command"]
            parts.append(f'<div class="wide"><table class="board" id="{esc(group.key)}"><thead><tr>')
            parts += [f"<th>{esc(h)}</th>" for h in headers]
            parts.append("</tr></thead><tbody>")
            for row, c in zip(group.ranked, cells):
                c = {**c, "command": row.submission.manifest.command}
                tds = []
                for h in headers:
                    cls = "" if h in TEXT_COLUMNS else ' class="num"'
                    value = f"<code>{esc(c[h])}</code>" if h == "command" else esc(c[h])
                    tds.append(f'<td{cls} data-v="{esc(_sort_value(c[h]))}">{value}</td>')
                parts.append("<tr>" + "".join(tds) + "</tr>")
            parts.append("</tbody></table></div>")
            for kind in PLOT_KINDS:
                data = base64.b64encode(plots[f"{group.key}__{kind}"]).decode()
                parts.append(f'<img alt="{esc(kind)} plot" src="data:image/png;base64,{data}">')
        if group.in_progress:
            parts.append("<p><b>Seeds so far</b> (not ranked until 5 seeds are in):</p><ul>")
            parts += [f"<li><code>{esc(r.method)}</code>: {esc(so_far(r))}</li>" for r in group.in_progress]
            parts.append("</ul>")
    references = reference_cells(groups)
    if references:
        parts += ["<h2>Reference scores</h2>", f"<p>{esc(REFERENCES).replace('`', '')}</p>", '<table id="references">']
        parts.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in references[0]) + "</tr></thead><tbody>")
        for c in references:
            tds = [f"<td>{esc(v)}</td>" if h in TEXT_COLUMNS else f'<td class="num">{esc(v)}</td>'
                   for h, v in c.items()]  # fmt: skip
            parts.append("<tr>" + "".join(tds) + "</tr>")
        parts.append("</tbody></table>")
    if not groups:
        parts.append("<p>No submissions yet.</p>")
    parts += [f"<script>{_SORT_JS}</script>", "</body></html>", ""]
    return "\n".join(parts)


CSV_COLUMNS: Final = (
    "method", "config", "embodiment", "seed", "complete", "final_step", "final_eval_score", "final_eval_return",
    "kendall_tau", "pairwise_accuracy", "labels", "reward_learning_s", "rl_wall_time_s", "artefact_sha256",
    "git_commit",
)  # fmt: skip


def _csv(rows: Sequence[Row]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in sorted(rows, key=lambda r: (r.config, r.embodiment, r.method)):
        for r in row.results:
            m = r.reward_metrics
            writer.writerow([
                r.method, r.config["name"], r.embodiment, r.seed, int(row.complete), r.final.step,
                repr(r.final.eval_score), repr(r.final.eval_return),
                "" if m is None or m.kendall_tau is None else repr(m.kendall_tau),
                "" if m is None or m.pairwise_accuracy is None else repr(m.pairwise_accuracy),
                row.labels, "" if r.reward.learning_wall_time_s is None else f"{r.reward.learning_wall_time_s:.1f}",
                f"{r.wall_time_s:.1f}", r.reward.artefact_sha256 or "", r.git_commit or "",
            ])  # fmt: skip
    return buffer.getvalue()


def build(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[Path]:
    """Validate every submission and write the leaderboard files into ``out``; the paths written (sorted).

    ``rescore`` also recomputes each artefact's reward metrics (``validate``'s slow check).
    Plots of groups that no longer exist are removed, so ``out/plots`` holds exactly this build's.
    """
    out = Path(out)
    groups = group_rows(load_rows(submissions, rescore=rescore))
    colors = method_colors(row.method for group in groups for row in group.ranked)
    plots: dict[str, bytes] = {}
    for group in groups:
        if group.ranked:
            plots.update({f"{group.key}__{k}": v for k, v in plot_group(group, colors).items()})
    files = {
        out / "README.md": _readme(groups).encode(),
        out / "index.html": _html(groups, plots).encode(),
        out / "scores.csv": _csv([r for g in groups for r in g.rows]).encode(),
    }
    files.update({out / "plots" / f"{name}.png": data for name, data in plots.items()})
    plot_dir = out / "plots"
    if plot_dir.is_dir():
        for stale in plot_dir.glob("*.png"):
            if stale not in files:
                stale.unlink()
    for path, data in files.items():
        if not path.is_file() or path.read_bytes() != data:
            write_atomic(path, data)
    return sorted(files)


def summary(groups: Sequence[Group]) -> str:
    """One line per group: how many rows are ranked and in progress (what ``build`` prints)."""
    return "\n".join(
        f"{g.embodiment} ({g.config}): {len(g.ranked)} ranked, {len(g.in_progress)} in progress" for g in groups
    )


def differences(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[str]:
    """The files of ``out`` that ``build`` would write differently, add or remove (relative paths; [] if none)."""
    out = Path(out)
    with tempfile.TemporaryDirectory() as tmp:
        made = {p.relative_to(tmp): p.read_bytes() for p in build(submissions, tmp, rescore=rescore)}
    plots = {p.relative_to(out) for p in (out / "plots").glob("*.png")} if (out / "plots").is_dir() else set()
    differ = [str(rel) for rel, data in made.items() if not (out / rel).is_file() or (out / rel).read_bytes() != data]
    return sorted(differ + [f"{rel} (stale)" for rel in plots - set(made)])
