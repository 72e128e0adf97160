"""The paper's MediumStick conclusions, judged on each held-out embodiment from the leaderboard's own runs."""

from __future__ import annotations

import pytest

from mqme_bench.leaderboard import claims, overall, page, tables
from mqme_bench.leaderboard.aggregate import RunScore

SEEDS = (0, 1, 2, 3, 4)
# Normalised scores (random 0.0, ground truth 0.5 on every embodiment, so a final of 0.5 x / 100 is x):
# xirl 120 > xrlhf 110 > xprefs 100 > ... > xirl_mixed 5, with taus in the same order but xirl's.
PAPER_SCORES = {"xirl": 120, "xrlhf": 110, "xprefs": 100, "xtriplets": 90, "xirl_buckets": 60,
                "goal_classifier": 50, "xirl_mixed": 5}  # fmt: skip
TAUS = {"xirl": 0.80, "xrlhf": 0.91, "xprefs": 0.90, "xtriplets": 0.88, "xirl_buckets": 0.84,
        "goal_classifier": 0.75, "xirl_mixed": 0.60}  # fmt: skip


def runs(embodiment: str, scores: dict[str, float], taus: dict[str, float] | None = None,
         references: bool = True, seeds=SEEDS) -> list[RunScore]:  # fmt: skip
    """Every seed of each method at its normalised score (the same on every seed), plus the reference rows."""
    out = []
    if references:
        out += [RunScore("random", embodiment, s, 0.0, 0.0) for s in SEEDS]
        out += [RunScore("gt_sac", embodiment, s, 0.5, 0.25) for s in SEEDS]
    for method, score in scores.items():
        tau = None if taus is None else taus[method]
        out += [RunScore(method, embodiment, s, 0.5 * score / 100, 0.1, tau) for s in seeds]
    return out


def judged(all_runs: list[RunScore], embodiments=("mediumstick",)) -> dict[str, claims.Claim]:
    return {c.name: c for c in claims.check(all_runs, embodiments, SEEDS)}


def test_each_conclusion_is_judged_by_its_rule_with_the_numbers_it_rests_on():
    got = judged(runs("mediumstick", PAPER_SCORES, TAUS))
    best_tau = got["xrlhf_best_tau"].verdicts["mediumstick"]
    assert best_tau == claims.Verdict(True, "xrlhf 0.910 vs xprefs 0.900, P(xrlhf > xprefs) = 1.00, supported")
    best = got["xirl_best"].verdicts["mediumstick"]
    assert best.holds is True
    assert best.text == "xirl 120.0 vs xrlhf 110.0, P(xirl > xrlhf) = 1.00, supported"
    assert got["xirl_above_gt"].verdicts["mediumstick"].text.startswith("xirl 120.0 vs gt_sac 100.0")
    assert got["xirl_above_gt"].verdicts["mediumstick"].holds is True
    assert got["xrlhf_best_mqme"].verdicts["mediumstick"].holds is True
    collapse = got["xirl_mixed_collapses"].verdicts["mediumstick"]
    assert (collapse.holds, collapse.text) == (True, "xirl_mixed 5.0")
    # the taus order the rewards as their policies but for xirl, below four it beats: 17 of 21 pairs agree
    tau_rl = got["tau_not_rl"].verdicts["mediumstick"]
    assert tau_rl.holds is False and tau_rl.text.startswith(f"rank correlation {(17 - 4) / 21:.2f} (p = ")
    assert tau_rl.text.endswith("best tau xrlhf, best policy xirl")


def test_a_conclusion_that_fails_names_the_method_that_beats_it():
    scores = {**PAPER_SCORES, "xprefs": 115, "xirl_mixed": 40}
    got = judged(runs("gripper", scores, {**TAUS, "xirl": 0.95}), embodiments=("gripper",))
    assert got["xrlhf_best_tau"].verdicts["gripper"].text.startswith("xirl 0.950 vs xrlhf 0.910")
    mqme = got["xrlhf_best_mqme"].verdicts["gripper"]
    assert mqme.holds is False
    assert mqme.text == "xprefs 115.0 vs xrlhf 110.0, P(xprefs > xrlhf) = 1.00, supported"
    assert got["xirl_mixed_collapses"].verdicts["gripper"].holds is False


def test_an_order_the_seeds_do_not_support_says_so():
    scattered = [RunScore("xirl", "mediumstick", s, f, 0.1) for s, f in zip(SEEDS, (0.3, 0.7, 0.55, 0.45, 0.6))]
    got = judged(runs("mediumstick", {}) + scattered)
    above = got["xirl_above_gt"].verdicts["mediumstick"]
    # xirl's seeds: 60, 140, 110, 90, 120 (104 on average) against gt_sac's 100 on every seed: 3 of 5 above
    assert above.holds is True and above.text == "xirl 104.0 vs gt_sac 100.0, P(xirl > gt_sac) = 0.60, " \
        "not supported by the seeds"  # fmt: skip


def test_a_verdict_waits_for_every_row_it_compares_and_for_the_reference_rows():
    partial = {m: s for m, s in PAPER_SCORES.items() if m != "xtriplets"}
    four_seeds = runs("gripper", {"xtriplets": 90}, seeds=SEEDS[:4], references=False)
    got = judged(runs("gripper", partial, TAUS) + four_seeds + runs("longstick", PAPER_SCORES, references=False),
                 embodiments=("gripper", "longstick"))  # fmt: skip
    best = got["xirl_best"]
    assert best.verdicts["gripper"].holds is None
    assert best.verdicts["gripper"].text.startswith("rows complete: 6 of 7; ")
    assert best.verdicts["longstick"] == claims.Verdict(None, "no complete random and gt_sac rows")
    assert got["xirl_mixed_collapses"].verdicts["gripper"].holds is True  # its one row is in
    assert best.summary().startswith("not yet decided on gripper, longstick")


def test_an_undecided_verdict_says_what_the_seeds_in_so_far_give_once_every_row_has_one():
    two_seeds = runs("gripper", {"xprefs": 130}, seeds=SEEDS[:2], references=False)
    no_seed = runs("shortstick", {m: s for m, s in PAPER_SCORES.items() if m != "xprefs"}, TAUS)
    partial = {m: s for m, s in PAPER_SCORES.items() if m != "xprefs"}
    got = judged(runs("gripper", partial, TAUS) + two_seeds + no_seed + runs("mediumstick", PAPER_SCORES, TAUS),
                 embodiments=("gripper", "shortstick", "mediumstick"))  # fmt: skip
    best = got["xirl_best"]
    assert best.verdicts["gripper"] == claims.Verdict(
        None, "rows complete: 6 of 7; so far, on the seeds in: does not hold: "
        "xprefs 130.0 vs xirl 120.0, P(xprefs > xirl) = 1.00, supported", so_far=False)  # fmt: skip
    assert best.verdicts["gripper"].label == "not yet"
    assert best.verdicts["shortstick"] == claims.Verdict(None, "rows complete: 6 of 7")  # xprefs has no seed in
    assert best.summary() == "holds on mediumstick; not yet decided on gripper, shortstick " \
        "(so far, on the seeds in: does not hold on gripper)"  # fmt: skip
    # xrlhf beats the MQME rewards but xprefs on every embodiment: on the seeds in too, on gripper
    assert got["xrlhf_best_mqme"].verdicts["gripper"].so_far is False
    assert got["xirl_mixed_collapses"].verdicts["gripper"].so_far is None  # decided: its row is complete


def test_tau_against_rl_needs_every_reward_scored():
    got = judged(runs("mediumstick", PAPER_SCORES))  # no taus
    assert got["tau_not_rl"].verdicts["mediumstick"] == claims.Verdict(None, "a reward without Kendall's tau")


def test_the_summary_groups_the_embodiments_by_verdict():
    clear = runs("mediumstick", PAPER_SCORES, TAUS)
    beaten = runs("gripper", {**PAPER_SCORES, "xprefs": 130}, TAUS)
    got = judged(clear + beaten, embodiments=("gripper", "shortstick", "mediumstick"))
    assert got["xirl_best"].summary() == "holds on mediumstick; does not hold on gripper; not yet decided on shortstick"


@pytest.mark.parametrize("verdict,label", [(True, "holds"), (False, "does not hold"), (None, "not yet")])
def test_labels(verdict, label):
    assert claims.Verdict(verdict, "").label == label


def test_the_leaderboard_lists_every_claim_per_held_out_embodiment():
    all_runs = [r for e in overall.HELD_OUT for r in runs(e, PAPER_SCORES, TAUS)]
    got = claims.check(all_runs, overall.HELD_OUT, SEEDS)
    cells = tables.claim_cells(got)
    assert [c["the paper's conclusion"] for c in cells] == list(claims.STATEMENTS.values())
    assert list(cells[0])[1:] == [f"held-out {e}" for e in overall.HELD_OUT]
    assert all(c[f"held-out {e}"].startswith(("holds: ", "does not hold: ")) for c in cells for e in overall.HELD_OUT)


def test_the_readme_and_the_page_show_the_claims_below_the_aggregate():
    all_runs = [r for e in overall.HELD_OUT for r in runs(e, PAPER_SCORES, TAUS)]
    ov = overall.Overall("quick", [], {}, claims.check(all_runs, overall.HELD_OUT, SEEDS))
    readme = tables.readme([], [ov])
    section = readme.split("### The paper's conclusions on every held-out embodiment, `quick` config", 1)[1]
    assert "| the paper's conclusion | held-out gripper |" in section
    assert "- XIRL on the MQME demos collapses (normalised < 10): holds on gripper, shortstick, mediumstick, " \
           "longstick." in section  # fmt: skip
    html = page.index_html([], [ov], {})
    assert '<table id="quick__all__claims">' in html and "holds: xirl_mixed 5.0" in html
