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


def test_a_method_missing_runs_is_listed_so_far_with_its_mean_on_each_embodiment_not_ranked():
    rows = [r for r in board(partial=True) if not (r.method == "half" and r.embodiment == "shortstick")]
    rows.append(row("half", "shortstick", [0.1, 0.12]))  # two seeds in: 50 and 60 against gt 0.2
    ov = overall.overall(rows, "quick")
    assert "half" not in [c["method"] for c in overall.cells(ov)]
    [cells] = overall.so_far(ov)
    # half's seeds score 0.1 + 0.001 s against gt 0.2 (gripper) and 0.2 + 0.001 s against gt 0.4 (mediumstick)
    assert cells == {"method": "half", "runs": "12 of 20", "held-out gripper": "51.0 (5)",
                     "held-out shortstick": "55.0 (2)", "held-out mediumstick": "50.5 (5)", "held-out longstick": "–",
                     "IQM so far": cells["IQM so far"]}  # fmt: skip
    pooled = [50.0 + 0.5 * s for s in range(5)] + [50.0, 60.0] + [50.0 + 0.25 * s for s in range(5)]
    assert cells["IQM so far"] == f"{np.mean(sorted(pooled)[3:9]):.1f}"  # the middle half of the 12 runs


def test_runs_without_their_embodiments_reference_rows_are_counted_but_not_normalised():
    rows = [r for r in board() if not (r.embodiment == "longstick" and r.method == "gt_sac")]
    good = next(c for c in overall.so_far(overall.overall(rows, "quick")) if c["method"] == "good")
    assert good["runs"] == "20 of 20" and good["held-out gripper"] == "120.0 (5)"
    assert good["held-out longstick"] == "not normalised" and good["IQM so far"] == "120.0"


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
