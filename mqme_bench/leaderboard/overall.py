"""The leaderboard's first section: every method over all held-out embodiments, ranked by the aggregate.

``overall(rows, config)`` turns the submissions of one protocol config into the aggregate of
``mqme_bench.leaderboard.aggregate`` (each run normalised against its own embodiment's random
and ground-truth rows, IQM with a stratified bootstrap over embodiments, on the final score and
on sample efficiency), and this module renders it: the table's cells (``cells``), the ranked
methods on each held-out embodiment (``by_embodiment``), the methods still missing runs
(``so_far``), those run on one held-out embodiment alone (``one_embodiment``: the reference and
ablation rows of that embodiment's table), a reading in plain words of which orderings the
intervals support (``reading``), and the paper's conclusions judged on each held-out embodiment
(``mqme_bench.leaderboard.claims``). Its two plots are ``plots.plot_overall``'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.leaderboard import aggregate as agg
from mqme_bench.leaderboard import claims as paper_claims
from mqme_bench.leaderboard.submission import SEEDS

if TYPE_CHECKING:
    from mqme_bench.leaderboard.rows import Row

HELD_OUT: Final = tuple(EMBODIMENTS)
SEED_RANGE: Final = tuple(range(SEEDS))
PLOTS: Final = ("improvement", "profile")
SO_FAR_NOTE: Final = (
    "not ranked until all 20 are in: the mean normalised final score on each held-out embodiment "
    "over the seeds in so far, their count in brackets"
)
"""What the README and the page say after "Runs so far" (above ``so_far``'s table)."""
BY_EMBODIMENT_NOTE: Final = (
    "the mean ± standard deviation over the 5 seeds of the normalised final score on each held-out embodiment; "
    "the rank above pools all 20 runs"
)
"""What the README and the page say after "On each held-out embodiment" (above ``by_embodiment``'s table)."""
ONE_EMBODIMENT_NOTE: Final = (
    "not in the aggregate, which needs every held-out embodiment; each is ranked in its embodiment's table below: "
    "the mean normalised scores over its seeds"
)
"""What the README and the page say after "On one held-out embodiment only" (above ``one_embodiment``'s table)."""


@dataclass(frozen=True)
class Overall:
    """The aggregate of one config: every method's ``MethodAggregate`` (complete ones first, by IQM), labels, and
    the paper's conclusions judged on each held-out embodiment (``claims``)."""

    config: str
    methods: list[agg.MethodAggregate]
    labels: dict[str, str]
    claims: list[paper_claims.Claim]

    @property
    def ranked(self) -> list[agg.MethodAggregate]:
        return [m for m in self.methods if m.complete]

    @property
    def unranked(self) -> list[agg.MethodAggregate]:
        return [m for m in self.methods if not m.complete]

    @property
    def filling(self) -> list[agg.MethodAggregate]:
        """The unranked methods with runs on more than one held-out embodiment (``so_far``)."""
        return [m for m in self.unranked if len(m.embodiments) > 1]

    @property
    def single(self) -> list[agg.MethodAggregate]:
        """The unranked methods whose runs all hold out one embodiment (``one_embodiment``)."""
        return [m for m in self.unranked if len(m.embodiments) == 1]

    @property
    def key(self) -> str:
        return f"{self.config}__all"


def run_scores(rows: Sequence[Row]) -> list[agg.RunScore]:
    """Each seed of each row as a ``RunScore``: final eval_score, mean of its evaluation curve, Kendall's tau."""
    out = []
    for row in rows:
        for r in row.results:
            final = r.final
            assert final is not None  # a submitted run holds every evaluation of its config
            tau = None if r.reward_metrics is None else r.reward_metrics.kendall_tau
            auc = float(np.mean([p.eval_score for p in r.curve]))
            out.append(agg.RunScore(row.method, row.embodiment, r.seed, final.eval_score, auc, tau))
    return out


def overall(rows: Sequence[Row], config: str) -> Overall | None:
    """The aggregate of the rows of ``config`` over ``HELD_OUT`` x ``SEED_RANGE``; None without any row."""
    mine = [r for r in rows if r.config == config]
    if not mine:
        return None
    labels: dict[str, str] = {}
    for row in sorted(mine, key=lambda r: r.embodiment):
        labels.setdefault(row.method, row.labels)
    references = run_scores([r for r in mine if r.complete and r.method in agg.REFERENCE_METHODS])
    runs = run_scores(mine)
    return Overall(config, agg.aggregate(runs, HELD_OUT, SEED_RANGE, references), labels,
                   paper_claims.check(runs, HELD_OUT, SEED_RANGE, references))  # fmt: skip


def _interval(summary: agg.Summary | None) -> str:
    if summary is None:
        return "–"
    return f"{summary.iqm:.1f} [{summary.ci[0]:.1f}, {summary.ci[1]:.1f}]"


def cells(ov: Overall) -> list[dict[str, str]]:
    """The ranked methods' cells by column header (the README and the page show the same)."""
    out = []
    for m in ov.ranked:
        f = m.final
        assert f is not None  # a ranked method is complete: it has every run
        out.append({
            "method": m.method,
            "runs": str(m.runs),
            "IQM [95 % CI]": _interval(f),
            "mean": f"{f.mean:.1f}",
            "median": f"{f.median:.1f}",
            "optimality gap": f"{f.optimality_gap:.1f}",
            "sample efficiency IQM [95 % CI]": _interval(m.efficiency),
            "Kendall's tau (mean over embodiments)": "–" if m.tau is None else f"{m.tau:.3f}",
            "labels": ov.labels.get(m.method, "–"),
        })  # fmt: skip
    return out


def by_embodiment(ov: Overall) -> list[dict[str, str]]:
    """The ranked methods' cells, by column header, one column per held-out embodiment: the mean ± standard deviation
    over seeds of the normalised final score there (the aggregate pools them; this says where a rank comes from)."""
    out = []
    for m in ov.ranked:
        line = {"method": m.method}
        for j, emb in enumerate(HELD_OUT):
            column = m.matrix_final[:, j]
            line[f"held-out {emb}"] = f"{column.mean():.1f} ± {column.std(ddof=1):.1f}"
        out.append(line)
    return out


def so_far(ov: Overall) -> list[dict[str, str]]:
    """The cells, by column header, of every method missing runs on more than one held-out embodiment: its runs in,
    its mean normalised final score on each held-out embodiment over the seeds in there (their count in brackets),
    and the IQM over all its runs.

    The per-embodiment means are what compare across methods while the grid fills: the pooled IQM weighs each
    embodiment by the seeds it has so far. Runs on an embodiment without complete reference rows are counted
    in ``runs`` and shown as ``"not normalised"``.
    """
    total = len(HELD_OUT) * len(SEED_RANGE)
    out = []
    for m in ov.filling:
        line = {"method": m.method, "runs": f"{m.present} of {total}"}
        seeds_in = (~np.isnan(m.matrix_final)).sum(axis=0)
        for j, emb in enumerate(HELD_OUT):
            if seeds_in[j]:
                line[f"held-out {emb}"] = f"{np.nanmean(m.matrix_final[:, j]):.1f} ({seeds_in[j]})"
            else:
                line[f"held-out {emb}"] = "not normalised" if emb in m.embodiments else "–"
        line["IQM so far"] = "–" if m.final is None else f"{m.final.iqm:.1f}"
        out.append(line)
    return out


def one_embodiment(ov: Overall) -> list[dict[str, str]]:
    """The cells, by column header, of every method run on one held-out embodiment alone: that embodiment, its
    seeds in, and its mean normalised final score and sample efficiency over them (``"not normalised"`` where the
    embodiment has no complete reference rows)."""
    out = []
    for m in ov.single:
        [emb] = m.embodiments
        j = HELD_OUT.index(emb)
        final, efficiency = m.matrix_final[:, j], m.matrix_efficiency[:, j]
        counted = ~np.isnan(final)
        line = {"method": m.method, "held-out": emb, "runs": str(m.present)}
        for header, column in (("final score (mean)", final), ("sample efficiency (mean)", efficiency)):
            line[header] = f"{np.mean(column[counted]):.1f}" if counted.any() else "not normalised"
        out.append(line)
    return out


def _first_against_the_rest(methods: Sequence[agg.MethodAggregate], scale: agg.Scale) -> str:
    """The best of ``methods`` by IQM on ``scale`` against every other: whose intervals overlap its, whose lie below."""

    def summary(m: agg.MethodAggregate) -> agg.Summary:
        s = m.final if scale == "final" else m.efficiency
        assert s is not None  # ranked methods are complete
        return s

    top, *rest = sorted(methods, key=lambda m: -summary(m).iqm)
    lo = summary(top).ci[0]
    level = [m.method for m in rest if summary(m).ci[1] >= lo]
    below = [m.method for m in rest if summary(m).ci[1] < lo]
    parts = [f"`{top.method}` ranks first (IQM {_interval(summary(top))})"]
    if level:
        parts.append(f"its interval overlaps those of {_names(level)}, so the intervals do not order them")
    if below:
        parts.append(f"it lies above those of {_names(below)}")
    return "; ".join(parts) + "."


def _names(methods: Sequence[str]) -> str:
    return ", ".join(f"`{m}`" for m in methods)


def reading(ov: Overall) -> list[str]:
    """Which orderings the intervals support, in plain words: the first method against every other (with three or
    more ranked), each ranked method against the next one down, then the first on sample efficiency against every
    other."""
    ranked = ov.ranked
    if len(ranked) < 2:
        return []
    p = agg.improvement_matrix(ranked)
    out = [_first_against_the_rest(ranked, "final")] if len(ranked) > 2 else []
    for i in range(len(ranked) - 1):
        a, b = ranked[i], ranked[i + 1]
        assert a.final is not None and b.final is not None  # ranked methods are complete
        (a_lo, a_hi), (b_lo, b_hi) = a.final.ci, b.final.ci
        if a_lo > b_hi:
            verdict = "the intervals do not overlap: the order is supported"
        else:
            verdict = "the intervals overlap: the order is not established"
        out.append(
            f"`{a.method}` above `{b.method}`: IQM {a.final.iqm:.1f} [{a_lo:.1f}, {a_hi:.1f}] vs "
            f"{b.final.iqm:.1f} [{b_lo:.1f}, {b_hi:.1f}], P({a.method} > {b.method}) = {p[i, i + 1]:.2f}; {verdict}."
        )
    if len(ranked) > 2:
        efficiency = _first_against_the_rest(ranked, "efficiency")
        out.append(f"On sample efficiency (each run's normalised curve mean): {efficiency}")
    return out
