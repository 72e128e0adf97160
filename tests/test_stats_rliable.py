"""The leaderboard's own IQM, stratified bootstrap and probability of improvement agree with rliable's.

rliable (Agarwal et al., 2021) is a check here, not a dependency: these tests run where it imports
(``pip install rliable "pandas<3"``), on the rows of the committed leaderboard.
"""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest

from mqme_bench.leaderboard import build, stats

rly = pytest.importorskip("rliable.library")
metrics = pytest.importorskip("rliable.metrics")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def groups() -> list[build.Group]:
    return build.group_rows(build.load_rows(ROOT / "leaderboard" / "submissions"))


def _rliable_ci(scores: np.ndarray) -> tuple[float, float]:
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    with warnings.catch_warnings():  # arch deprecates the RandomState rliable passes it
        warnings.simplefilter("ignore", FutureWarning)
        _, interval = rly.get_interval_estimates({"m": scores}, iqm, reps=stats.BOOTSTRAP_REPS,
                                                 random_state=np.random.RandomState(0))  # fmt: skip
    return float(interval["m"][0, 0]), float(interval["m"][1, 0])


def test_the_iqm_agrees_with_rliable_on_every_committed_row_and_its_interval_on_the_best(groups):
    rows = [row for group in groups for row in group.ranked]
    assert len(rows) >= 15
    for row in rows:
        finals = row.finals[:, None]  # (seeds, one task)
        assert stats.iqm(finals) == pytest.approx(metrics.aggregate_iqm(finals), abs=1e-12)
    best = groups[0].ranked[0].finals[:, None]  # rliable's bootstrap takes seconds a row: one row stands for all
    assert stats.bootstrap_ci(best) == pytest.approx(_rliable_ci(best), abs=1e-3)


def test_the_stratified_bootstrap_over_held_out_embodiments_agrees_with_rliable(groups):
    gt = np.stack([row.finals for group in groups for row in group.ranked if row.method == "gt_sac"], axis=1)
    assert gt.shape == (5, 4)  # seeds x held-out embodiments, resampled within each embodiment
    assert stats.iqm(gt) == pytest.approx(metrics.aggregate_iqm(gt), abs=1e-12)
    assert stats.bootstrap_ci(gt) == pytest.approx(_rliable_ci(gt), abs=1e-3)


def test_the_probability_of_improvement_agrees_with_rliable_for_every_pair_of_committed_rows(groups):
    for group in groups:
        for a, b in itertools.permutations(group.ranked, 2):
            ours = stats.probability_of_improvement(a.finals, b.finals)
            theirs = metrics.probability_of_improvement(a.finals[:, None], b.finals[:, None])
            assert ours == pytest.approx(theirs, abs=1e-12), (a.method, b.method)
