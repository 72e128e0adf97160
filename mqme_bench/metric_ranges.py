"""The values a reward's metrics can take at the float32 resolution of its outputs.

Rescoring a reward artefact on another CPU gives slightly different rewards: onnxruntime's float32
kernels sum in an order that depends on the CPU's SIMD width and on the graph optimisations, so the
same artefact's outputs move by a few units in the last place of its O(1) activations (up to
4.5e-7 measured on a goal classifier's outputs, between two of onnxruntime's optimisation levels on
one CPU). That is harmless where the predicted returns of two episodes lie far apart. Where they lie
within that noise of each other (a saturated classifier scores most failed demos 0 or 1e-8 a step),
their order, and so Kendall's tau, the pairwise accuracy and the per-episode Spearman of progress
in ``mqme_bench.metrics``, is not fixed by the artefact: two CPUs can rank them differently.

``metric_ranges(episodes, predicted)`` bounds each metric over every perturbation of the per-step
rewards by at most ``resolution`` (``RESOLUTION`` times the larger of 1 and the largest reward): a
stored metric outside its range cannot have come from the artefact on any CPU. The bounds are
worst cases (every step's error in the same direction, every pair the noise can reorder counted
in whichever direction widens the range): on rewards whose returns lie apart they collapse to the
metric itself, on a saturated classifier they span tenths of tau, far more than CPUs differ by.
So ``MetricRanges.unexplained(stored, rescored)``, the check ``mqme_bench.leaderboard.submission``
makes where a rescoring disagrees, asks for both: a stored metric inside its range, and within
``CROSS_CPU_CHANGE`` of the rescored one (its count of progress episodes within
``CROSS_CPU_EPISODES`` of the episodes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data.dataset import Episode
from mqme_bench.metrics import RewardMetrics, spearman

RESOLUTION: Final = 1e-5
"""Per-step reward noise allowed across CPUs, relative to ``max(1, largest |reward|)``: 20 times the 4.5e-7 measured."""
CROSS_CPU_CHANGE: Final = 0.02
"""The most a metric may move between CPUs where its range allows: 4 times the 4.7e-3 measured (goal_classifier's
progress correlation; its tau moved by up to 2.9e-3)."""
CROSS_CPU_EPISODES: Final = 0.01
"""The most ``n_progress_episodes`` may move between CPUs, as a fraction of the episodes: 4 of 400 (2 measured)."""
_FIXED: Final = ("n_episodes", "n_pairs", "frame_size")
"""Fields of ``RewardMetrics`` the episodes and the artefact fix alone: equal on every CPU."""
_ROWS: Final = 256
"""Episodes compared against all others at once (memory ``O(_ROWS N)``)."""


@dataclass(frozen=True)
class Range:
    """The values a metric can take: ``[lo, hi]``, and ``None`` where ``undefined`` (no pair or episode to score)."""

    lo: float
    hi: float
    undefined: bool = False

    def admits(self, value: float | None, tolerance: float = 0.0) -> bool:
        """Whether ``value`` lies in the range (widened by ``tolerance`` each side), or is ``None`` where allowed."""
        if value is None:
            return self.undefined
        return self.lo - tolerance <= value <= self.hi + tolerance

    def __str__(self) -> str:
        span = f"{self.lo:.6f} to {self.hi:.6f}" if self.lo <= self.hi else "none"
        return span + (" or undefined" if self.undefined else "")


@dataclass(frozen=True)
class MetricRanges:
    """The ranges of the float-valued fields of ``RewardMetrics``, and of the count of episodes scored for progress.

    Attributes:
        resolution: the per-step noise bounded over (reward units).
        kendall_tau, pairwise_accuracy, progress_correlation: the ranges of those metrics.
        n_progress_episodes: the fewest and most episodes that can vary in both rewards.
    """

    resolution: float
    kendall_tau: Range
    pairwise_accuracy: Range
    progress_correlation: Range
    n_progress_episodes: tuple[int, int]

    def unexplained(self, stored: RewardMetrics, rescored: RewardMetrics, tolerance: float = 0.0) -> list[str]:
        """The fields in which ``stored`` disagrees with ``rescored`` beyond what another CPU's round-off explains, each
        with both values and the range (empty: every difference is explained).

        A count the episodes and the artefact fix must be equal; a metric must lie in its range (widened by
        ``tolerance``) and within ``CROSS_CPU_CHANGE`` of the rescored value; ``n_progress_episodes`` in its range and
        within ``CROSS_CPU_EPISODES`` of the episodes of the rescored count.
        """
        out = [f"{key} {getattr(stored, key)} (recomputed {getattr(rescored, key)})"
               for key in _FIXED if getattr(stored, key) != getattr(rescored, key)]  # fmt: skip
        for key in ("kendall_tau", "pairwise_accuracy", "progress_correlation"):
            value, again, allowed = getattr(stored, key), getattr(rescored, key), getattr(self, key)
            near = value is None or again is None or abs(value - again) <= CROSS_CPU_CHANGE
            if not (allowed.admits(value, tolerance) and near):
                out.append(f"{key} {value} (recomputed {again}; possible at float32 resolution: {allowed})")
        lo, hi = self.n_progress_episodes
        value, again = stored.n_progress_episodes, rescored.n_progress_episodes
        if not (lo <= value <= hi and abs(value - again) <= CROSS_CPU_EPISODES * rescored.n_episodes):
            out.append(f"n_progress_episodes {value} (recomputed {again}; possible: {lo} to {hi})")
        return out


def resolution_of(predicted: Sequence[NDArray[np.float64]]) -> float:
    """``RESOLUTION * max(1, largest |reward|)`` over every step of ``predicted`` (reward units)."""
    largest = max((float(np.abs(p).max()) for p in predicted if len(p)), default=0.0)
    return RESOLUTION * max(1.0, largest)


def metric_ranges(
    episodes: Sequence[Episode], predicted: Sequence[NDArray[np.float64]], resolution: float | None = None
) -> MetricRanges:
    """The ranges of the metrics of ``predicted`` (``(T_i,)`` per-step rewards of episode ``i``) on ``episodes``
    over every perturbation of each step's reward by at most ``resolution`` (default ``resolution_of(predicted)``).
    """
    if len(episodes) < 2 or len(predicted) != len(episodes):
        raise ValueError(f"need at least 2 episodes and one prediction each, got {len(episodes)}, {len(predicted)}")
    delta = resolution_of(predicted) if resolution is None else float(resolution)
    if delta < 0:
        raise ValueError(f"resolution must be >= 0, got {delta}")
    truth = np.array([e.ground_truth_return for e in episodes], dtype=np.float64)
    returns = np.array([p.sum() for p in predicted], dtype=np.float64)
    slack = delta * np.array([len(p) for p in predicted], dtype=np.float64)  # how far each return can move
    tau, accuracy = _pair_ranges(truth, returns, slack)
    progress, counted = _progress_range(episodes, predicted, delta)
    return MetricRanges(delta, tau, accuracy, progress, counted)


def _pair_ranges(
    truth: NDArray[np.float64], returns: NDArray[np.float64], slack: NDArray[np.float64]
) -> tuple[Range, Range]:
    """Kendall's tau-b and pairwise accuracy ranges: a pair whose returns lie within their slack can go either way."""
    n = len(truth)
    settled = 0  # concordant minus discordant, over the pairs the noise cannot reorder
    agreeing = 0  # concordant, over the same pairs
    open_distinct = open_tied = truth_tied = 0
    for lo in range(0, n, _ROWS):
        i = np.arange(lo, min(lo + _ROWS, n))[:, None]
        j = np.arange(n)[None, :]
        upper = j > i
        order = np.sign(truth[i] - truth[j])
        gap = returns[i] - returns[j]
        unsettled = np.abs(gap) <= slack[i] + slack[j]
        distinct = upper & (order != 0)
        product = (order * np.sign(gap))[distinct & ~unsettled]
        settled += int(product.sum())
        agreeing += int((product > 0).sum())
        open_distinct += int((distinct & unsettled).sum())
        open_tied += int((upper & (order == 0) & unsettled).sum())
        truth_tied += int((upper & (order == 0)).sum())
    pairs = n * (n - 1) // 2
    untied_truth = pairs - truth_tied
    if untied_truth == 0:
        return Range(0.0, -1.0, undefined=True), Range(0.0, -1.0, undefined=True)
    accuracy = Range(agreeing / untied_truth, (agreeing + open_distinct) / untied_truth)
    # tau-b = (C - D) / sqrt(untied_truth * untied_pred): the numerator moves by one per open pair, and every open
    # pair can be tied in the prediction, so untied_pred lies in [pairs - open, pairs].
    fewest = pairs - open_distinct - open_tied
    denominators = [np.sqrt(untied_truth * u) for u in {max(fewest, 1), pairs}]
    highs = [(settled + open_distinct) / d for d in denominators]
    lows = [(settled - open_distinct) / d for d in denominators]
    tau = Range(max(-1.0, min(lows)), min(1.0, max(highs)), undefined=fewest == 0)
    return tau, accuracy


def _progress_range(
    episodes: Sequence[Episode], predicted: Sequence[NDArray[np.float64]], delta: float
) -> tuple[Range, tuple[int, int]]:
    """The mean per-episode Spearman of progress and how many episodes it averages, at per-step noise ``delta``.

    An episode counts where both its ground-truth and its predicted rewards vary: it must where its predictions
    spread over more than ``2 delta``, it may where they spread less (the noise can make them vary or not). Its
    Spearman is fixed where every two of its steps' predictions lie more than ``2 delta`` apart, else anywhere in
    ``[-1, 1]``.
    """
    fixed: list[float] = []
    free = optional = 0
    for e, p in zip(episodes, predicted):
        y = np.asarray(e.rewards, dtype=np.float64)
        if len(p) < 2 or np.all(y == y[0]):
            continue
        spread = float(p.max() - p.min())
        if spread <= 2 * delta:  # constant without noise (delta = 0); with noise, constant or not
            optional += delta > 0
            continue
        if delta == 0 or np.diff(np.sort(p)).min() > 2 * delta:
            fixed.append(_rho(p, y))
        else:
            free += 1
    required = len(fixed) + free
    counted = (required, required + optional)
    if counted[1] == 0:
        return Range(0.0, -1.0, undefined=True), counted
    total = float(np.sum(fixed))
    # Every free or optional episode at +1 (or -1) pulls the mean furthest up (down); an optional one never lowers
    # the highest mean by joining, since no episode's Spearman exceeds 1.
    hi = (total + free + optional) / (required + optional)
    lo = (total - free - optional) / (required + optional)
    return Range(lo, hi, undefined=required == 0), counted


def _rho(p: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    rho = spearman(p, y)
    assert rho is not None  # both vary
    return rho
