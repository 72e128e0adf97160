"""Statistics over seeds: mean and standard error, IQM with stratified-bootstrap CIs, probability of improvement.

The estimators of Agarwal et al. (2021, "Deep RL at the Edge of the Statistical Precipice";
the ``rliable`` library), written on NumPy so they run with the pinned stack:

* ``iqm``: the interquartile mean, a 25 %-trimmed mean over all runs pooled (``scipy.stats.trim_mean``);
* ``bootstrap_ci``: a percentile confidence interval from the *stratified* bootstrap, which
  resamples runs with replacement within each task (here a task is a held-out embodiment)
  and never resamples tasks, from a fixed seed, so a rebuild gives the same interval;
* ``probability_of_improvement``: P(X > Y), the Mann-Whitney U statistic over runs normalised
  to [0, 1] (a tie counts 1/2), averaged over tasks.

Scores are arrays of shape ``(runs, tasks)``; a 1-D array is one task.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

BOOTSTRAP_REPS: Final = 10_000
BOOTSTRAP_SEED: Final = 0
CONFIDENCE: Final = 0.95


def _matrix(scores: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(scores, np.float64)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"scores must be (runs,) or (runs, tasks) with at least one run, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("scores must be finite")
    return x


def mean_se(scores: ArrayLike) -> tuple[float, float]:
    """Mean over runs and its standard error (sample sd with ddof 1 over sqrt(n); 0 for one run)."""
    x = _matrix(scores).reshape(-1)
    se = float(np.std(x, ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0
    return float(np.mean(x)), se


def mean(scores: ArrayLike) -> float:
    """Mean of all scores pooled."""
    return float(np.mean(_matrix(scores)))


def iqm(scores: ArrayLike) -> float:
    """Interquartile mean: the mean of the middle 50 % of all scores pooled (25 % trimmed from each end)."""
    return float(stats.trim_mean(_matrix(scores), 0.25, axis=None))


def bootstrap_ci(
    scores: ArrayLike,
    statistic: Callable[[NDArray[np.float64]], float] = iqm,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap (runs resampled within each task)."""
    x = _matrix(scores)
    runs, tasks = x.shape
    rng = np.random.default_rng(seed)
    index = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(x[None], index, axis=1)  # (reps, runs, tasks)
    flat = resampled.reshape(reps, -1)
    if statistic is iqm:  # vectorised: the same numbers as calling iqm on each resample
        values = stats.trim_mean(flat, 0.25, axis=1)
    elif statistic is mean:
        values = flat.mean(axis=1)
    else:
        values = np.array([statistic(r) for r in resampled])
    lo, hi = np.quantile(values, [(1 - confidence) / 2, 1 - (1 - confidence) / 2])
    return float(lo), float(hi)


def probability_of_improvement(x: ArrayLike, y: ArrayLike) -> float:
    """P(X > Y): over tasks, the fraction of run pairs where X beats Y (a tie counts 1/2), averaged over tasks."""
    a, b = _matrix(x), _matrix(y)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y need the same tasks, got {a.shape[1]} and {b.shape[1]}")
    per_task = []
    for t in range(a.shape[1]):
        diff = a[:, t, None] - b[None, :, t]
        per_task.append(float(np.mean((diff > 0) + 0.5 * (diff == 0))))
    return float(np.mean(per_task))
