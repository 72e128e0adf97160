"""The leaderboard's first section: the aggregate over held-out embodiments as table cells, words and plots."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from mqme_bench.leaderboard import overall, plots
from mqme_bench.leaderboard.plots import method_styles


def row(method: str, embodiment: str, finals: list[float], tau: float | None = None, config: str = "quick"):
    results = [
        SimpleNamespace(seed=s, final=SimpleNamespace(eval_score=f),
                        curve=[SimpleNamespace(eval_score=0.0), SimpleNamespace(eval_score=f)],
                        reward_metrics=None if tau is None else SimpleNamespace(kendall_tau=tau))
        for s, f in enumerate(finals)
    ]  # fmt: skip
    return SimpleNamespace(method=method, embodiment=embodiment, config=config, results=results, complete=True,
                           labels="none" if tau is None else "5,000 preferences")  # fmt: skip


def board(partial: bool = False):
    rows = []
    for emb, (lo, hi) in zip(overall.HELD_OUT, [(0.0, 0.2), (0.0, 0.2), (0.0, 0.4), (0.0, 0.9)]):
        rows += [row("random", emb, [lo] * 5), row("gt_sac", emb, [hi - 0.01, hi, hi, hi, hi + 0.01])]
        rows.append(row("good", emb, [hi * 1.2] * 5, tau=0.9))
        if not (partial and emb == "longstick"):
            rows.append(row("half", emb, [hi * 0.5 + 0.001 * s for s in range(5)], tau=0.7))
    return rows


def test_the_table_ranks_complete_methods_by_iqm_with_their_labels_and_tau():
    ov = overall.overall(board(), "quick")
    cells = overall.cells(ov)
    assert [c["method"] for c in cells] == ["good", "gt_sac", "half", "random"]
    good = cells[0]
    assert good["runs"] == "20" and good["IQM [95 % CI]"].startswith("120.0") and good["median"] == "120.0"
    assert good["optimality gap"] == "0.0" and good["Kendall's tau (mean over embodiments)"] == "0.900"
    assert good["labels"] == "5,000 preferences" and cells[-1]["labels"] == "none"
    assert overall.overall(board(), "paper") is None


def test_a_method_missing_an_embodiment_is_listed_so_far_not_ranked():
    ov = overall.overall(board(partial=True), "quick")
    assert "half" not in [c["method"] for c in overall.cells(ov)]
    [(method, line)] = overall.so_far(ov)
    assert method == "half" and line.startswith("15 of 20 runs (held-out gripper, shortstick, mediumstick)")


def test_the_reading_says_which_orderings_the_intervals_support():
    words = overall.reading(overall.overall(board(), "quick"))
    assert len(words) == 3
    assert words[0].startswith("`good` above `gt_sac`") and "do not overlap: the order is supported" in words[0]
    assert all("P(" in w for w in words)


def test_the_plots_are_the_same_bytes_on_every_build():
    ov = overall.overall(board(), "quick")
    styles = method_styles(m.method for m in ov.ranked)
    first, second = plots.plot_overall(ov, styles), plots.plot_overall(ov, styles)
    assert set(first) == set(overall.PLOTS) and first == second
    assert all(png.startswith(b"\x89PNG") for png in first.values())
    assert plots.plot_overall(overall.overall([r for r in board() if r.method == "random"], "quick"), styles) == {}


def test_sample_efficiency_is_normalised_against_the_reference_curves():
    ov = overall.overall(board(), "quick")
    good = next(m for m in ov.methods if m.method == "good")
    np.testing.assert_allclose(good.matrix_efficiency, 120.0)  # curve means scale like the finals here
