"""Reward metrics at scale: Kendall's tau of 20,000 episodes (many ties), against scipy's in the same process.

Run: ``pytest benchmarks/test_metrics_speed.py --benchmark-enable``. The pair count is exact
(O(N log^2 N)); scipy's ``kendalltau`` is the baseline (it differs from the exact count by an
ulp on some inputs, which is why it is not used). The ratio of the two means is what to read.
"""

from __future__ import annotations

import numpy as np
import pytest

from mqme_bench.metrics import kendall_tau

N = 20_000


@pytest.fixture(scope="module")
def returns():
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 301, N) / 3.0
    return truth, truth + rng.normal(0, 5, N)


def test_kendall_tau_20000(benchmark, returns):
    benchmark.extra_info["n"] = N
    benchmark(kendall_tau, *returns)


def test_scipy_kendalltau_20000_baseline(benchmark, returns):
    stats = pytest.importorskip("scipy.stats")
    benchmark.extra_info["n"] = N
    benchmark(stats.kendalltau, *returns)
