"""The aggregate over held-out embodiments, checked by hand on small synthetic sets of runs."""

from __future__ import annotations

import numpy as np
import pytest

from mqme_bench.leaderboard.aggregate import (
    PROFILE_THRESHOLDS,
    RunScore,
    aggregate,
    improvement_matrix,
    performance_profile,
    profile_thresholds,
    references,
)

EMBS = ("gripper", "shortstick")
SEEDS = (0, 1, 2, 3, 4)


def reference_runs(emb: str, random: float, oracle: float) -> list[RunScore]:
    return [RunScore("random", emb, s, random, random / 2) for s in SEEDS] + [
        RunScore("gt_sac", emb, s, oracle, oracle / 2) for s in SEEDS
    ]


def runs_of(method: str, finals: dict[str, list[float]], tau: float | None = None) -> list[RunScore]:
    return [RunScore(method, e, s, f, f / 4, tau) for e, values in finals.items() for s, f in zip(SEEDS, values)]


REFS = reference_runs("gripper", 0.0, 0.2) + reference_runs("shortstick", 0.1, 0.5)


def test_each_run_is_normalised_against_its_own_embodiments_references():
    refs = references(REFS, EMBS)
    assert refs["gripper"].normalise(0.1, "final") == pytest.approx(50.0)
    assert refs["shortstick"].normalise(0.3, "final") == pytest.approx(50.0)
    assert refs["shortstick"].normalise(0.25 / 2, "efficiency") == pytest.approx(100 * (0.125 - 0.05) / 0.2)
    [agg] = [a for a in aggregate(REFS + runs_of("m", {"gripper": [0.1] * 5, "shortstick": [0.3] * 5}), EMBS, SEEDS)
             if a.method == "m"]  # fmt: skip
    np.testing.assert_allclose(agg.matrix_final, 50.0)


def test_iqm_and_interval_by_hand():
    # gripper normalised 0, 25, 50, 75, 100 and shortstick 100 x 5, pooled: 0 25 50 75 100 100 100 100 100 100;
    # the IQM trims int(0.25 * 10) = 2 runs from each end: mean(50, 75, 100, 100, 100, 100) = 87.5
    finals = {"gripper": [0.0, 0.05, 0.1, 0.15, 0.2], "shortstick": [0.5] * 5}
    [agg] = [a for a in aggregate(REFS + runs_of("m", finals), EMBS, SEEDS) if a.method == "m"]
    assert agg.complete and agg.runs == 10
    assert agg.final.iqm == pytest.approx(87.5)
    assert agg.final.mean == pytest.approx((50 + 100) / 2) and agg.final.median == pytest.approx(75.0)
    assert agg.final.optimality_gap == pytest.approx(100 - 75.0)
    lo, hi = agg.final.ci
    assert lo <= 87.5 <= hi and hi <= 100.0


def test_the_bootstrap_is_stratified_constant_columns_give_a_point_interval():
    finals = {"gripper": [0.1] * 5, "shortstick": [0.5] * 5}  # 50 and 100 in every seed
    [agg] = [a for a in aggregate(REFS + runs_of("m", finals), EMBS, SEEDS) if a.method == "m"]
    # resampling seeds within an embodiment never changes the matrix: a bootstrap over all runs would not do that
    assert agg.final.ci == pytest.approx((agg.final.iqm, agg.final.iqm))


def test_two_runs_of_one_task_give_the_hand_computed_interval():
    from mqme_bench.leaderboard import stats

    # resamples of (0, 100): IQM 0 (p 1/4), 50 (p 1/2), 100 (p 1/4) -> 2.5 % and 97.5 % quantiles 0 and 100
    assert stats.bootstrap_ci(np.array([[0.0], [100.0]])) == (0.0, 100.0)


def test_a_method_missing_a_run_is_listed_after_the_ranked_ones_and_not_complete():
    full = runs_of("a", {"gripper": [0.1] * 5, "shortstick": [0.3] * 5}, tau=0.5)
    better_but_partial = runs_of("b", {"gripper": [0.2] * 5, "shortstick": [0.5] * 4}, tau=0.9)
    ranked = aggregate(REFS + full + better_but_partial, EMBS, SEEDS)
    order = [a.method for a in ranked]
    assert order.index("a") < order.index("b") and order[-1] == "b"
    b = ranked[-1]
    assert not b.complete and b.runs == 9 and b.tau == pytest.approx(0.9)
    assert ranked[order.index("a")].tau == pytest.approx(0.5)


def test_probability_of_improvement_and_profiles():
    a = [a for a in aggregate(REFS + runs_of("a", {"gripper": [0.2] * 5, "shortstick": [0.5] * 5}), EMBS, SEEDS)
         if a.method in ("a", "random")]  # fmt: skip
    p = improvement_matrix(a)
    assert p[0, 1] == 1.0 and p[1, 0] == 0.0 and np.isnan(p[0, 0])
    profile, lo, hi = performance_profile(a[0].matrix_final)
    assert profile[PROFILE_THRESHOLDS < 100].min() == 1.0 and profile[PROFILE_THRESHOLDS >= 100].max() == 0.0
    np.testing.assert_array_equal(lo, profile)  # constant columns: the band is the profile itself
    np.testing.assert_array_equal(hi, profile)


def test_profile_thresholds_widen_in_steps_of_25_to_cover_every_score():
    np.testing.assert_array_equal(profile_thresholds([np.array([[0.0, 100.0]])]), PROFILE_THRESHOLDS)
    wide = profile_thresholds([np.array([[np.nan, 210.0]]), np.array([[-30.0, 50.0]])])
    assert (wide[0], wide[-1]) == (-50.0, 225.0)
    np.testing.assert_allclose(np.diff(wide), 2.5)
    profile, _, _ = performance_profile(np.array([[210.0], [-30.0]]), wide)
    assert profile[0] == 1.0 and profile[-1] == 0.0  # every profile falls to 0 inside the range


@pytest.mark.slow
def test_the_estimators_agree_with_rliable_where_it_imports():
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(3)
    finals = {"gripper": list(rng.uniform(0, 0.3, 5)), "shortstick": list(rng.uniform(0.1, 0.6, 5))}
    [agg] = [a for a in aggregate(REFS + runs_of("m", finals), EMBS, SEEDS) if a.method == "m"]
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    point, interval = rly.get_interval_estimates({"m": agg.matrix_final}, iqm, reps=10_000)
    assert point["m"][0] == pytest.approx(agg.final.iqm)
    assert interval["m"][:, 0] == pytest.approx(agg.final.ci, abs=2.0)  # another bootstrap draw: a few points
    assert metrics.aggregate_median(agg.matrix_final) == pytest.approx(agg.final.median)
    assert metrics.aggregate_optimality_gap(agg.matrix_final / 100) * 100 == pytest.approx(agg.final.optimality_gap)
