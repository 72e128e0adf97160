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


def test_each_ranked_method_is_shown_on_each_held_out_embodiment_with_its_spread_over_seeds():
    lines = overall.by_embodiment(overall.overall(board(), "quick"))
    assert [c["method"] for c in lines] == ["good", "gt_sac", "half", "random"]
    # half: 0.5 hi + 0.001 s on each embodiment, so 50 + 0.1 s / hi normalised: mean at s = 2, sd over s = 0..4
    sd = np.std([0.1 * s / 0.2 for s in range(5)], ddof=1)  # held-out gripper: hi = 0.2
    assert lines[2]["held-out gripper"] == f"{50.0 + 0.1 * 2 / 0.2:.1f} ± {sd:.1f}"
    assert lines[0] == {"method": "good", **{f"held-out {e}": "120.0 ± 0.0" for e in overall.HELD_OUT}}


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


def test_a_method_run_on_one_held_out_embodiment_is_listed_apart_with_its_means_there():
    rows = board() + [row("mediumstick_only", "mediumstick", [0.2, 0.3, 0.4, 0.5, 0.6])]  # gt_sac 0.4 there
    ov = overall.overall(rows, "quick")
    assert "mediumstick_only" not in [c["method"] for c in overall.cells(ov) + overall.so_far(ov)]
    [cells] = overall.one_embodiment(ov)
    # curves [0, f]: sample efficiency f / 2 against gt_sac's 0.2, so the same normalised numbers as the final score
    assert cells == {"method": "mediumstick_only", "held-out": "mediumstick", "runs": "5",
                     "final score (mean)": "100.0", "sample efficiency (mean)": "100.0"}  # fmt: skip
    assert overall.one_embodiment(overall.overall(board(partial=True), "quick")) == []  # half: three embodiments


def test_runs_without_their_embodiments_reference_rows_are_counted_but_not_normalised():
    rows = [r for r in board() if not (r.embodiment == "longstick" and r.method == "gt_sac")]
    good = next(c for c in overall.so_far(overall.overall(rows, "quick")) if c["method"] == "good")
    assert good["runs"] == "20 of 20" and good["held-out gripper"] == "120.0 (5)"
    assert good["held-out longstick"] == "not normalised" and good["IQM so far"] == "120.0"


def test_the_reading_says_which_orderings_the_intervals_support():
    words = overall.reading(overall.overall(board(), "quick"))
    assert len(words) == 5  # the first against the rest, each of the 4 ranked against the next, sample efficiency
    top = "`good` ranks first (IQM 120.0 [120.0, 120.0]); it lies above those of `gt_sac`, `half`, `random`."
    assert words[0] == top
    assert words[1].startswith("`good` above `gt_sac`") and "do not overlap: the order is supported" in words[1]
    assert all("P(" in w for w in words[1:4])
    level = [r for r in board() if r.method != "half"] + [
        row("close", emb, [hi * 1.2 * f for f in (0.98, 0.99, 0.999, 1.005, 1.01)], tau=0.9)  # IQM just below
        for emb, hi in zip(overall.HELD_OUT, (0.2, 0.2, 0.4, 0.9))
    ]
    first = overall.reading(overall.overall(level, "quick"))[0]
    assert first == ("`good` ranks first (IQM 120.0 [120.0, 120.0]); its interval overlaps those of `close`, so the "
                     "intervals do not order them; it lies above those of `gt_sac`, `random`.")  # fmt: skip


def test_the_reading_names_the_first_on_sample_efficiency_which_may_differ_from_the_first_on_the_final_score():
    fast = []
    for emb, hi in zip(overall.HELD_OUT, (0.2, 0.2, 0.4, 0.9)):
        r = row("fast", emb, [hi] * 5, tau=0.8)  # the ground truth's final score, reached from the first evaluation
        for result in r.results:
            result.curve = [SimpleNamespace(eval_score=hi), SimpleNamespace(eval_score=hi)]
        fast.append(r)
    words = overall.reading(overall.overall(board() + fast, "quick"))
    assert words[0].startswith("`good` ranks first (IQM 120.0")  # final: good 120, fast 100
    # efficiency (curve means against gt_sac's hi / 2): fast 200, good 120
    assert words[-1] == ("On sample efficiency (each run's normalised curve mean): `fast` ranks first (IQM 200.0 "
                         "[200.0, 200.0]); it lies above those of `good`, `gt_sac`, `half`, `random`.")  # fmt: skip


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
