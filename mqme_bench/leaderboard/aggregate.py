"""The aggregate over held-out embodiments: which reward transfers to *any* unseen embodiment.

A run is one (method, held-out embodiment, seed). Each run's score is normalised against *its
own* embodiment's reference rows, ``100 (x - x_random) / (x_gt - x_random)`` with the means over
seeds of the ``random`` and ``gt_sac`` rows of the same config and embodiment, on two scales:

* ``final``: the final ``eval_score`` (the leaderboard's score);
* ``efficiency``: the mean of the run's evaluation curve, its area under the curve over the
  evaluation points (sample efficiency), normalised against the reference rows' curve means.

A method's runs form a ``(seeds, embodiments)`` matrix; the estimators are those of
``stats`` (Agarwal et al., 2021; ``rliable``), with the stratified bootstrap resampling seeds
within each held-out embodiment (rliable's tasks) and never embodiments:

* IQM over all runs pooled, with its 95 % stratified-bootstrap interval;
* mean and median (rliable's: of the per-embodiment means), optimality gap to 100
  (``100 - mean(min(x, 100))``);
* probability of improvement between every two methods (averaged over embodiments);
* performance profiles: the fraction of runs above each normalised score, with stratified-bootstrap bands.

A method is ranked only with every (embodiment, seed) run in (``complete``); otherwise it is
listed as "so far". Everything is deterministic (``stats.BOOTSTRAP_SEED``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from mqme_bench.leaderboard import stats

REFERENCE_METHODS: Final = ("gt_sac", "random")
Scale = Literal["final", "efficiency"]
PROFILE_THRESHOLDS: Final = np.linspace(-25.0, 200.0, 91)
"""Normalised scores at which performance profiles are evaluated (steps of 2.5), unless the scores reach past them
(``profile_thresholds``)."""


@dataclass(frozen=True)
class RunScore:
    """One run's raw numbers: ``final`` and ``auc`` in eval_score units (blocks in goal / 3), ``tau`` or None."""

    method: str
    embodiment: str
    seed: int
    final: float
    auc: float
    tau: float | None = None


@dataclass(frozen=True)
class References:
    """An embodiment's 0 and 100: the random and ground-truth rows' mean final score and mean curve mean."""

    random_final: float
    oracle_final: float
    random_auc: float
    oracle_auc: float

    def normalise(self, value: float, scale: Scale) -> float:
        lo, hi = (self.random_final, self.oracle_final) if scale == "final" else (self.random_auc, self.oracle_auc)
        return 100.0 * (value - lo) / (hi - lo)


@dataclass(frozen=True)
class Summary:
    """The aggregate estimators of one method's normalised ``(seeds, embodiments)`` matrix."""

    iqm: float
    ci: tuple[float, float]
    mean: float
    median: float
    optimality_gap: float

    @classmethod
    def of(cls, matrix: NDArray[np.float64]) -> Summary:
        per_embodiment = matrix.mean(axis=0)
        return cls(
            iqm=stats.iqm(matrix),
            ci=stats.bootstrap_ci(matrix),
            mean=float(per_embodiment.mean()),
            median=float(np.median(per_embodiment)),
            optimality_gap=float(100.0 - np.minimum(matrix, 100.0).mean()),
        )


@dataclass(frozen=True)
class MethodAggregate:
    """One method over every held-out embodiment.

    Attributes:
        method: its name.
        runs: runs counted (of ``len(seeds) * len(embodiments)``): normalised, so on an embodiment with references.
        present: runs in the input (counted or not), and ``embodiments`` those they hold out.
        complete: every (embodiment, seed) run is in.
        final, efficiency: the estimators on each scale (over the runs there are; None if none).
        matrix_final, matrix_efficiency: the normalised ``(seeds, embodiments)`` matrices (NaN where missing).
        tau: mean over embodiments of the per-embodiment mean Kendall's tau (None without any).
    """

    method: str
    runs: int
    present: int
    embodiments: tuple[str, ...]
    complete: bool
    final: Summary | None
    efficiency: Summary | None
    matrix_final: NDArray[np.float64]
    matrix_efficiency: NDArray[np.float64]
    tau: float | None


def references(runs: Iterable[RunScore], embodiments: Sequence[str]) -> dict[str, References]:
    """The reference scores of every embodiment that has both a ``random`` and a ``gt_sac`` run (and distinct ones)."""
    runs = list(runs)
    out = {}
    for emb in embodiments:
        rand = [r for r in runs if r.method == "random" and r.embodiment == emb]
        gt = [r for r in runs if r.method == "gt_sac" and r.embodiment == emb]
        if not rand or not gt:
            continue
        ref = References(
            random_final=float(np.mean([r.final for r in rand])),
            oracle_final=float(np.mean([r.final for r in gt])),
            random_auc=float(np.mean([r.auc for r in rand])),
            oracle_auc=float(np.mean([r.auc for r in gt])),
        )
        if ref.random_final != ref.oracle_final and ref.random_auc != ref.oracle_auc:
            out[emb] = ref
    return out


def _matrix(runs: Sequence[RunScore], refs: dict[str, References], embodiments: Sequence[str],
            seeds: Sequence[int], scale: Scale) -> NDArray[np.float64]:  # fmt: skip
    m = np.full((len(seeds), len(embodiments)), np.nan)
    where = {(e, s): (i, j) for j, e in enumerate(embodiments) for i, s in enumerate(seeds)}
    for r in runs:
        if (r.embodiment, r.seed) in where and r.embodiment in refs:
            i, j = where[r.embodiment, r.seed]
            m[i, j] = refs[r.embodiment].normalise(r.final if scale == "final" else r.auc, scale)
    return m


def _summary(matrix: NDArray[np.float64]) -> Summary | None:
    """Estimators over the runs present: complete columns as they are, a partial matrix pooled as one task."""
    if np.isnan(matrix).all():
        return None
    if np.isnan(matrix).any():
        return Summary.of(matrix[~np.isnan(matrix)][:, None])
    return Summary.of(matrix)


def aggregate(
    runs: Iterable[RunScore],
    embodiments: Sequence[str],
    seeds: Sequence[int],
    reference_runs: Iterable[RunScore] | None = None,
) -> list[MethodAggregate]:
    """Every method of ``runs`` over ``embodiments`` x ``seeds``: complete ones by IQM (best first), then the rest.

    The references come from ``reference_runs`` (default: the ``random`` and ``gt_sac`` runs of ``runs``).
    """
    runs = list(runs)
    refs = references(runs if reference_runs is None else reference_runs, embodiments)
    out = []
    for method in sorted({r.method for r in runs}):
        mine = [r for r in runs if r.method == method]
        final = _matrix(mine, refs, embodiments, seeds, "final")
        efficiency = _matrix(mine, refs, embodiments, seeds, "efficiency")
        taus = []
        for emb in embodiments:
            values = [r.tau for r in mine if r.embodiment == emb and r.tau is not None]
            if values:
                taus.append(float(np.mean(values)))
        held = [(r.embodiment, r.seed) for r in mine if r.embodiment in embodiments and r.seed in seeds]
        out.append(
            MethodAggregate(
                method=method,
                runs=int((~np.isnan(final)).sum()),
                present=len(set(held)),
                embodiments=tuple(e for e in embodiments if any(h[0] == e for h in held)),
                complete=not np.isnan(final).any(),
                final=_summary(final),
                efficiency=_summary(efficiency),
                matrix_final=final,
                matrix_efficiency=efficiency,
                tau=float(np.mean(taus)) if taus else None,
            )
        )
    return sorted(out, key=lambda a: (not a.complete, -(a.final.iqm if a.final else -np.inf), a.method))


def improvement_matrix(methods: Sequence[MethodAggregate], scale: Scale = "final") -> NDArray[np.float64]:
    """``P[i, j]`` = P(method i > method j) over complete methods' runs (``stats.probability_of_improvement``)."""
    mats = [m.matrix_final if scale == "final" else m.matrix_efficiency for m in methods]
    if any(np.isnan(m).any() for m in mats):
        raise ValueError("probability of improvement needs every method complete")
    n = len(mats)
    out = np.full((n, n), np.nan)
    for i in range(n):
        for j in range(n):
            if i != j:
                out[i, j] = stats.probability_of_improvement(mats[i], mats[j])
    return out


def profile_thresholds(matrices: Iterable[NDArray[np.float64]]) -> NDArray[np.float64]:
    """``PROFILE_THRESHOLDS``, widened in steps of 25 to cover every finite score in ``matrices``, so that each
    profile falls to 0 inside the range: ``(T,)``, steps of 2.5."""
    finite = [x[np.isfinite(x)] for x in map(np.asarray, matrices)]
    scores = np.concatenate(finite) if finite else np.zeros(0)
    lo, hi = float(PROFILE_THRESHOLDS[0]), float(PROFILE_THRESHOLDS[-1])
    if scores.size:
        lo = min(lo, 25.0 * np.floor(scores.min() / 25.0))
        hi = max(hi, 25.0 * np.ceil(scores.max() / 25.0))
    return np.linspace(lo, hi, round((hi - lo) / 2.5) + 1)


def performance_profile(
    matrix: NDArray[np.float64],
    thresholds: NDArray[np.float64] = PROFILE_THRESHOLDS,
    *,
    reps: int = 2000,
    seed: int = stats.BOOTSTRAP_SEED,
    confidence: float = stats.CONFIDENCE,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Fraction of runs scoring above each threshold, and its stratified-bootstrap band: ``(T,)`` each.

    ``matrix`` is one complete method's ``(seeds, embodiments)`` normalised scores; the band
    resamples seeds within each embodiment (``reps`` times, from ``seed``).
    """
    x = np.asarray(matrix, np.float64)
    if x.ndim != 2 or np.isnan(x).any():
        raise ValueError("a performance profile needs a complete (seeds, embodiments) matrix")
    runs, tasks = x.shape
    profile = (x.reshape(-1, 1) > thresholds[None]).mean(axis=0)
    index = np.random.default_rng(seed).integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(x[None], index, axis=1).reshape(reps, -1)
    fractions = (resampled[:, :, None] > thresholds[None, None]).mean(axis=1)  # (reps, T)
    lo, hi = np.quantile(fractions, [(1 - confidence) / 2, 1 - (1 - confidence) / 2], axis=0)
    return profile, lo, hi
