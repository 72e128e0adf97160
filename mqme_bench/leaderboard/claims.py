"""The paper's conclusions, drawn from held-out MediumStick alone, checked on every held-out embodiment.

The MQME paper holds out one embodiment (MediumStick) and concludes six things from it. Each
``Claim`` here is one of them, put as a rule on the leaderboard's own numbers (each run's final
``eval_score`` normalised against its embodiment's random and ground-truth rows, 0 and 100, the
mean over seeds; the reward's Kendall's tau on the held-out test demos, the mean over seeds),
and judged on each held-out embodiment separately (``Verdict``):

* ``xrlhf_best_tau``: X-RLHF's reward has the best Kendall's tau of the paper's seven, above even
  XIRL's on the expert demos;
* ``xirl_best``: XIRL on the expert demos trains the best policy of the paper's seven rewards;
* ``xirl_above_gt``: ... and a better one than SAC on the ground-truth reward (normalised > 100);
* ``xrlhf_best_mqme``: X-RLHF trains the best policy of the six rewards learned from the MQME demos;
* ``xirl_mixed_collapses``: XIRL on the MQME demos collapses: its policy stays within ``COLLAPSE``
  of the random policy;
* ``tau_not_rl``: a reward's tau does not predict its policy's score: over the seven rewards, the
  rank correlation (Kendall's tau-b) between their taus and their normalised scores is below
  ``PREDICTS``.

A verdict needs every row it compares complete (all seeds in) and the embodiment's reference
rows; until then it is undecided (``holds`` None) and says what is missing, and, once every row
it compares has a seed in, what the same rule says so far on the seeds in (``so_far``: a grid's
early read, not a verdict). Beside each
verdict: the numbers it rests on, and for an ordering the probability of improvement over the
seeds (``stats.probability_of_improvement``): the seeds support ``a > b`` when P(a > b) is at
least ``SUPPORTED``; for the rank correlation, its p-value over the seven rewards.

    check(runs, embodiments, seeds, reference_runs)   # the Claims, from the runs of one config (``overall``)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy import stats as scipy_stats

from mqme_bench.leaderboard import aggregate as agg
from mqme_bench.leaderboard import stats

PAPER_METHODS: Final = ("xirl", "xirl_mixed", "goal_classifier", "xrlhf", "xprefs", "xtriplets", "xirl_buckets")
"""The paper's seven rewards, by the names their results carry."""
MQME_METHODS: Final = tuple(m for m in PAPER_METHODS if m != "xirl")
"""The paper's rewards learned from the mixed-quality demos (XIRL alone learns from the expert demos)."""
COLLAPSE: Final = 10.0
"""A policy within this many normalised points of the random policy (0) has collapsed."""
PREDICTS: Final = 0.5
"""A rank correlation between the rewards' taus and their policies' scores at or above this: tau predicts RL."""
SUPPORTED: Final = 0.75
"""An ordering ``a > b`` the seeds support: P(a > b) at least this (a 5 x 5 seed comparison moves in steps of 0.04)."""


@dataclass(frozen=True)
class Verdict:
    """One claim on one held-out embodiment: ``holds`` (None: not decided yet) and the numbers, in words.

    ``so_far``: for an undecided claim, what its rule gives on the seeds in so far (None: a row it
    compares has none yet); ``text`` then ends with those numbers.
    """

    holds: bool | None
    text: str
    so_far: bool | None = None

    @property
    def label(self) -> str:
        return {True: "holds", False: "does not hold", None: "not yet"}[self.holds]


@dataclass(frozen=True)
class Claim:
    """One of the paper's conclusions and its verdict on each held-out embodiment (``HELD_OUT`` order)."""

    name: str
    statement: str
    verdicts: dict[str, Verdict]

    def summary(self) -> str:
        """Where it holds, where not, and where it is undecided (and what the seeds in say there), in one line."""
        parts = []
        for label, words in (("holds", "holds on"), ("does not hold", "does not hold on"),
                             ("not yet", "not yet decided on")):  # fmt: skip
            where = [e for e, v in self.verdicts.items() if v.label == label]
            if where:
                parts.append(f"{words} {', '.join(where)}")
        early = []
        for words, value in (("holds on", True), ("does not hold on", False)):
            where = [e for e, v in self.verdicts.items() if v.holds is None and v.so_far is value]
            if where:
                early.append(f"{words} {', '.join(where)}")
        if early:
            parts[-1] += f" (so far, on the seeds in: {'; '.join(early)})"
        return "; ".join(parts)


STATEMENTS: Final = {
    "xrlhf_best_tau": "X-RLHF's reward has the best Kendall's tau of the paper's seven, above XIRL's on expert demos",
    "xirl_best": "XIRL on the expert demos trains the best policy of the paper's seven rewards",
    "xirl_above_gt": "XIRL's policy beats SAC on the ground-truth reward (normalised > 100)",
    "xrlhf_best_mqme": "X-RLHF trains the best policy of the six rewards learned from the MQME demos",
    "xirl_mixed_collapses": f"XIRL on the MQME demos collapses (normalised < {COLLAPSE:g})",
    "tau_not_rl": f"A reward's Kendall's tau does not predict its policy's score (rank correlation < {PREDICTS:g})",
}
"""Each claim's statement, by name, in the order the leaderboard lists them."""


@dataclass(frozen=True)
class _Embodiment:
    """One held-out embodiment's complete rows, by method: normalised final scores and taus, per seed."""

    finals: dict[str, np.ndarray]
    taus: dict[str, np.ndarray]
    has_references: bool

    def missing(self, methods: Iterable[str]) -> list[str]:
        return [m for m in methods if m not in self.finals]

    def mean(self, method: str) -> float:
        return float(self.finals[method].mean())

    def tau(self, method: str) -> float:
        return float(self.taus[method].mean())

    def order(self, a: str, b: str, by_tau: bool = False) -> str:
        """``a``'s and ``b``'s scores (or taus), P(a > b) over the seeds and whether they support it, in words."""
        x, y = (self.taus[a], self.taus[b]) if by_tau else (self.finals[a], self.finals[b])
        p = stats.probability_of_improvement(x, y)
        support = "supported" if p >= SUPPORTED else "not supported by the seeds"
        numbers = f"{x.mean():.3f} vs {b} {y.mean():.3f}" if by_tau else f"{x.mean():.1f} vs {b} {y.mean():.1f}"
        return f"{a} {numbers}, P({a} > {b}) = {p:.2f}, {support}"


def _undecided(emb: _Embodiment, methods: Sequence[str]) -> Verdict | None:
    if not emb.has_references:
        return Verdict(None, "no complete random and gt_sac rows")
    missing = emb.missing(methods)
    if missing:
        return Verdict(None, f"rows complete: {len(methods) - len(missing)} of {len(methods)}")
    return None


def _best(emb: _Embodiment, method: str, among: Sequence[str], by_tau: bool = False) -> Verdict:
    """Whether ``method`` beats every other of ``among`` on its mean normalised score (or mean tau)."""
    undecided = _undecided(emb, among) or (_untaued(emb) if by_tau else None)
    if undecided is not None:
        return undecided
    score = emb.tau if by_tau else emb.mean
    rival = sorted((m for m in among if m != method), key=lambda m: (-score(m), m))[0]
    holds = score(method) > score(rival)
    return Verdict(holds, emb.order(method, rival, by_tau) if holds else emb.order(rival, method, by_tau))


def _untaued(emb: _Embodiment) -> Verdict | None:
    if any(m not in emb.taus for m in PAPER_METHODS):
        return Verdict(None, "a reward without Kendall's tau")
    return None


def _above_gt(emb: _Embodiment) -> Verdict:
    undecided = _undecided(emb, ("xirl", "gt_sac"))
    if undecided is not None:
        return undecided
    return Verdict(emb.mean("xirl") > 100.0, emb.order("xirl", "gt_sac"))


def _collapses(emb: _Embodiment) -> Verdict:
    undecided = _undecided(emb, ("xirl_mixed",))
    if undecided is not None:
        return undecided
    score = emb.mean("xirl_mixed")
    return Verdict(score < COLLAPSE, f"xirl_mixed {score:.1f}")


def _tau_not_rl(emb: _Embodiment) -> Verdict:
    undecided = _undecided(emb, PAPER_METHODS) or _untaued(emb)
    if undecided is not None:
        return undecided
    taus = [emb.tau(m) for m in PAPER_METHODS]
    scores = [emb.mean(m) for m in PAPER_METHODS]
    result = scipy_stats.kendalltau(taus, scores)
    r, p = float(result.statistic), float(result.pvalue)
    top_tau = max(PAPER_METHODS, key=lambda m: (emb.tau(m), m))
    top_rl = max(PAPER_METHODS, key=lambda m: (emb.mean(m), m))
    return Verdict(r < PREDICTS, f"rank correlation {r:.2f} (p = {p:.2f}); best tau {top_tau}, best policy {top_rl}")


def check(
    runs: Iterable[agg.RunScore],
    embodiments: Sequence[str],
    seeds: Sequence[int],
    reference_runs: Iterable[agg.RunScore] | None = None,
) -> list[Claim]:
    """Every claim of ``STATEMENTS`` judged on each of ``embodiments`` from ``runs`` (``aggregate.RunScore``).

    A (method, embodiment) counts once it has a run for every one of ``seeds``; the references
    (0 and 100) come from ``reference_runs`` (default: the ``random`` and ``gt_sac`` runs of ``runs``).
    """
    runs = list(runs)
    refs = agg.references(runs if reference_runs is None else reference_runs, embodiments)

    def rows(emb: str, complete: bool) -> _Embodiment:
        """``emb``'s rows with every seed in (``complete``), or with the seeds in so far (at least one)."""
        finals, taus = {}, {}
        for method in sorted({r.method for r in runs if r.embodiment == emb}):
            mine = {r.seed: r for r in runs if r.method == method and r.embodiment == emb}
            have = [s for s in seeds if s in mine]
            if emb not in refs or not have or (complete and len(have) < len(seeds)):
                continue
            finals[method] = np.array([refs[emb].normalise(mine[s].final, "final") for s in have])
            values = [tau for s in have if (tau := mine[s].tau) is not None]
            if len(values) == len(have):
                taus[method] = np.array(values)
        return _Embodiment(finals, taus, emb in refs)

    complete = {e: rows(e, complete=True) for e in embodiments}
    so_far = {e: rows(e, complete=False) for e in embodiments}

    def judged(judge: Callable[[_Embodiment], Verdict], emb: str) -> Verdict:
        verdict = judge(complete[emb])
        if verdict.holds is not None:
            return verdict
        early = judge(so_far[emb])
        if early.holds is None:
            return verdict
        return Verdict(None, f"{verdict.text}; so far, on the seeds in: {early.label}: {early.text}", early.holds)

    judges: dict[str, Callable[[_Embodiment], Verdict]] = {
        "xrlhf_best_tau": lambda e: _best(e, "xrlhf", PAPER_METHODS, by_tau=True),
        "xirl_best": lambda e: _best(e, "xirl", PAPER_METHODS),
        "xirl_above_gt": _above_gt,
        "xrlhf_best_mqme": lambda e: _best(e, "xrlhf", MQME_METHODS),
        "xirl_mixed_collapses": _collapses,
        "tau_not_rl": _tau_not_rl,
    }
    return [Claim(name, STATEMENTS[name], {e: judged(judge, e) for e in embodiments}) for name, judge in judges.items()]
