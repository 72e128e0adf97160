"""The leaderboard: validation refuses every malformed or inconsistent submission, statistics, a deterministic build."""

from __future__ import annotations

import base64
import itertools
import json
import os
import pickle
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import edit, set_scores

from mqme_bench import grid
from mqme_bench.leaderboard import build, plots, stats
from mqme_bench.leaderboard.schema import schema_files
from mqme_bench.leaderboard.submission import SubmissionError, discover, pack, validate
from mqme_bench.metrics import normalized_score

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT = "longstick"  # the tiny_board fixture's (conftest.py)


def folder(board: Path, method: str) -> Path:
    return board / f"{method}__{HELD_OUT}__quick-custom"


def copy(board: Path, method: str, tmp_path: Path) -> Path:
    out = tmp_path / folder(board, method).name
    shutil.copytree(folder(board, method), out)
    return out


# ---- validation --------------------------------------------------------------------------------


def test_every_sweep_made_submission_is_valid_and_its_metrics_rescore(tiny_board):
    for method in ("random", "gt_sac", "xrlhf"):
        sub = validate(folder(tiny_board, method), rescore=True)
        assert sub.method == method and sorted(sub.results) == [0, 1, 2, 3, 4]
    assert sub.first.reward.kind == "learned" and sub.manifest.method_file["path"] == "algorithms/xrlhf.py"


def _final_off_the_curve(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d["final"].update(eval_score=0.99))


def _metrics_that_the_artefact_does_not_give(sub: Path) -> None:
    edit(sub / "seed1/result.json", lambda d: d["reward_metrics"].update(kendall_tau=0.5))


def _duplicate_seed(sub: Path) -> None:
    shutil.copyfile(sub / "seed0/result.json", sub / "seed1/result.json")


def _four_seeds(sub: Path) -> None:
    shutil.rmtree(sub / "seed4")


def _mixed_configs(sub: Path) -> None:
    edit(sub / "seed2/result.json", lambda d: d["config"].update(eval_episodes=3))


def _mixed_dataset_versions(sub: Path) -> None:
    edit(sub / "seed3/result.json", lambda d: d["datasets"][0].update(id="mqme-sweep-v1", version=1))


def _held_out_label(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d["labels"][0]["params"]["embodiments"].append(HELD_OUT))


def _fifty_megabytes(sub: Path) -> None:
    text = (sub / "seed0/result.json").read_text()
    (sub / "seed0/result.json").write_text(text + " " * 50 * 2**20)


def _pickle_renamed_json(sub: Path) -> None:
    (sub / "seed0/result.json").write_bytes(pickle.dumps({"schema_version": 2}))


def _symlink_out_of_the_folder(sub: Path) -> None:
    outside = sub.parent / "elsewhere.onnx"
    shutil.copyfile(sub / "seed0/reward.onnx", outside)
    (sub / "seed0/reward.onnx").unlink()
    (sub / "seed0/reward.onnx").symlink_to(outside)


def _another_seeds_artefact(sub: Path) -> None:
    shutil.copyfile(sub / "seed1/reward.onnx", sub / "seed0/reward.onnx")


def _truncated_curve(sub: Path) -> None:
    def drop(d: dict) -> None:
        d["curve"] = d["curve"][:-1]
        d["final"] = d["curve"][-1]

    edit(sub / "seed0/result.json", drop)


def _manifest_of_another_file(sub: Path) -> None:
    edit(sub / "manifest.json", lambda d: d["method_file"].update(sha256="0" * 64))


def _no_manifest(sub: Path) -> None:
    (sub / "manifest.json").unlink()


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (_final_off_the_curve, "final: must be the last curve point"),
        (_metrics_that_the_artefact_does_not_give, "seed1/result.json: reward_metrics disagree with the artefact"),
        (_duplicate_seed, "seed 0 is already in seed0"),
        (_four_seeds, "holds 4 distinct seeds in 4 seed folders; a submission has 5"),
        (_mixed_configs, "mixes 2 protocol configs"),
        (_mixed_dataset_versions, "mixes 2 sets of dataset versions"),
        (_held_out_label, f"used the held-out embodiment {HELD_OUT}"),
        (_fifty_megabytes, "seed0/result.json: 52,"),
        (_pickle_renamed_json, "seed0/result.json: "),
        (_symlink_out_of_the_folder, "seed0/reward.onnx: is a symbolic link"),
        (_another_seeds_artefact, "seed0/reward.onnx: sha256"),
        (_truncated_curve, "the config asks for [0, 50, 100]"),
        (_manifest_of_another_file, "not the manifest's 000000000000"),
        (_no_manifest, "manifest.json: missing"),
    ],
)
def test_a_tampered_submission_is_refused_naming_the_file_and_the_problem(tiny_board, tmp_path, tamper, message):
    sub = copy(tiny_board, "xrlhf", tmp_path)
    tamper(sub)
    with pytest.raises(SubmissionError) as info:  # rescoring (seconds per seed) only where it is what finds it
        validate(sub, rescore=tamper is _metrics_that_the_artefact_does_not_give)
    assert message in str(info.value), str(info.value)


def test_a_pickle_in_a_submission_is_never_unpickled(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    marker = tmp_path / "executed"

    class Boom:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    (sub / "seed0/result.json").write_bytes(pickle.dumps(Boom()))
    with pytest.raises(SubmissionError, match=r"seed0/result\.json"):
        validate(sub)
    assert not marker.exists()


def test_submit_packs_a_valid_folder_deterministically_and_refuses_an_invalid_one(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    first = pack(sub, tmp_path / "a.tar.gz").read_bytes()
    assert pack(sub, tmp_path / "b.tar.gz").read_bytes() == first
    _four_seeds(sub)
    with pytest.raises(SubmissionError):
        pack(sub, tmp_path / "c.tar.gz")
    assert not (tmp_path / "c.tar.gz").exists()


def test_the_cli_prints_one_line_per_problem(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    _four_seeds(sub)
    done = subprocess.run(["mqme-bench", "leaderboard", "validate", str(sub)], capture_output=True, text=True)
    assert done.returncode == 2 and "holds 4 distinct seeds" in done.stderr and "Traceback" not in done.stderr


# ---- statistics --------------------------------------------------------------------------------


def test_the_statistics_match_a_hand_computed_example():
    x = [0.1, 0.2, 0.3, 0.4, 1.0]
    mean, se = stats.mean_se(x)
    assert mean == pytest.approx(0.4) and se == pytest.approx(np.sqrt(0.5 / 4) / np.sqrt(5))  # squares sum to 0.5
    assert stats.iqm(x) == pytest.approx(0.3)  # 25 % of 5 runs trimmed from each end: (0.2 + 0.3 + 0.4) / 3
    assert stats.probability_of_improvement([1, 2, 3], [2, 2, 2]) == pytest.approx(0.5)  # 0 + 1/2 + 1, over 3
    assert stats.probability_of_improvement([3, 4], [1, 2]) == 1.0
    assert normalized_score(0.3, random_score=0.1, oracle_score=0.5) == pytest.approx(50.0)
    assert stats.bootstrap_ci([0.7] * 5) == pytest.approx((0.7, 0.7))


def test_the_bootstrap_resamples_runs_within_each_task_from_a_fixed_seed():
    scores = np.array([[0.1, 0.5], [0.2, 0.6], [0.3, 0.7], [0.4, 0.8], [0.9, 0.2]])  # 5 runs x 2 tasks
    rng = np.random.default_rng(stats.BOOTSTRAP_SEED)
    index = rng.integers(0, 5, size=(200, 5, 2))
    by_hand = [stats.iqm(np.stack([scores[index[r, :, t], t] for t in range(2)], axis=1)) for r in range(200)]
    want = tuple(np.quantile(by_hand, [0.025, 0.975]))
    assert stats.bootstrap_ci(scores, reps=200) == pytest.approx(want)
    assert stats.bootstrap_ci(scores, stats.iqm) == stats.bootstrap_ci(scores, lambda s: stats.iqm(s))


# ---- the build ---------------------------------------------------------------------------------


def test_the_build_is_deterministic_and_normalises_against_its_own_reference_rows(tiny_board, tmp_path):
    a = build.build(tiny_board, tmp_path / "a")
    b = build.build(tiny_board, tmp_path / "b")
    assert [p.relative_to(tmp_path / "a") for p in a] == [p.relative_to(tmp_path / "b") for p in b]
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b))
    rows = _table(tmp_path / "a" / "README.md")
    assert rows["xrlhf"]["labels"] == "20 preferences" and rows["gt_sac"]["labels"] == "none"
    assert rows["xrlhf"]["held-out"] == HELD_OUT and rows["xrlhf"]["config"] == "quick-custom"
    assert rows["xrlhf"]["datasets"] == "mqme-sweep-v0" and rows["random"]["datasets"] == "–"
    csv_rows = (tmp_path / "a" / "scores.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 15
    assert {p.name for p in (tmp_path / "a" / "plots").iterdir()} == {
        f"quick-custom__{HELD_OUT}__{k}.png" for k in plots.PLOT_KINDS
    }


def _table(readme: Path) -> dict[str, dict[str, str]]:
    """The first held-out embodiment's table of methods in a built README: method -> column header -> cell.

    (The aggregate's tables come before it: on a board holding out one embodiment, its runs-so-far table.)
    """
    text = readme.read_text().splitlines()
    group = next(i for i, line in enumerate(text) if line.startswith("## Held-out "))
    start = next(i for i, line in enumerate(text) if i > group and line.startswith("| method |"))
    lines = [line for line in itertools.takewhile(lambda x: x.startswith("|"), text[start:]) if line.startswith("| ")]
    headers = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[1:]]
    return {r[0]: dict(zip(headers, r)) for r in rows}


def test_scores_are_normalised_against_the_groups_random_and_ground_truth_rows(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    set_scores(board / f"random__{HELD_OUT}__quick-custom", [0.0, 0.0, 0.1, 0.0, 0.0])  # mean 0.02
    set_scores(board / f"gt_sac__{HELD_OUT}__quick-custom", [0.4, 0.5, 0.6, 0.5, 0.5])  # mean 0.5
    set_scores(board / f"xrlhf__{HELD_OUT}__quick-custom", [0.1, 0.2, 0.3, 0.4, 1.0])  # mean 0.4, IQM 0.3
    build.build(board, tmp_path / "out")
    rows = _table(tmp_path / "out" / "README.md")
    assert list(rows) == ["gt_sac", "xrlhf", "random"]  # ranked by mean final score
    assert rows["gt_sac"]["normalised"] == "100.0" and rows["random"]["normalised"] == "0.0"
    assert rows["xrlhf"]["normalised"] == f"{100 * (0.4 - 0.02) / (0.5 - 0.02):.1f}"
    assert rows["xrlhf"]["final eval_score (mean ± SE)"] == "0.400 ± 0.158"
    assert rows["xrlhf"]["IQM [95 % CI]"].startswith("0.300 [")
    # the reference scores: SE = sd (ddof 1) / sqrt(5) = 0.0447 / 2.236 and 0.0707 / 2.236
    readme = (tmp_path / "out" / "README.md").read_text()
    # the last column: a perfect policy (eval_score 1) on the same scale, 100 (1 - 0.02) / (0.5 - 0.02)
    references = readme.split("## Reference scores")[1]
    assert f"| quick-custom | {HELD_OUT} | 0.020 ± 0.020 | 0.500 ± 0.032 | 204.2 |" in references


def test_an_incomplete_submission_is_listed_with_its_seeds_so_far_not_ranked(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    _four_seeds(board / f"xrlhf__{HELD_OUT}__quick-custom")
    build.build(board, tmp_path / "out")
    group = (tmp_path / "out" / "README.md").read_text().split(f"## Held-out {HELD_OUT}")[1]  # not the aggregate's
    assert "**Seeds so far**" in group and "- `xrlhf`: seeds 0, 1, 2, 3 (4 of 5); final eval_score" in group
    assert not any(line.startswith("| xrlhf ") for line in group.splitlines())


def test_a_single_seed_so_far_is_shown_without_a_standard_error(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    for k in (1, 2, 3, 4):
        shutil.rmtree(board / f"xrlhf__{HELD_OUT}__quick-custom" / f"seed{k}")
    build.build(board, tmp_path / "out")
    group = (tmp_path / "out" / "README.md").read_text().split(f"## Held-out {HELD_OUT}")[1]  # not the aggregate's
    line = next(x for x in group.splitlines() if x.startswith("- `xrlhf`"))
    assert line.startswith("- `xrlhf`: seed 0 (1 of 5); final eval_score ") and "±" not in line
    assert "one seed: no standard error yet" in (tmp_path / "out" / "index.html").read_text()


def test_a_method_keeps_its_style_in_every_group_as_rows_and_methods_are_added():
    references = plots.method_styles(["gt_sac", "random"])  # a held-out embodiment with only its reference rows
    full = plots.method_styles(["gt_sac", "random", "xirl", "my_method", "goal_classifier", "zzz_method"])
    assert references["gt_sac"] == full["gt_sac"] and full["random"].color == plots.RANDOM_GREY
    assert plots.method_styles(["xirl", "goal_classifier"]).items() <= full.items()
    assert len({(s.color, s.linestyle) for s in full.values()}) == len(full)  # distinct within a plot


def test_every_shipped_method_has_a_colour_blind_safe_colour_and_its_own_line_and_marker():
    styles = plots.method_styles(grid.METHODS)
    drawn = [styles[m] for m in grid.METHODS if m != "random"]
    assert {s.color for s in drawn} <= set(plots.OKABE_ITO)
    assert len({(s.color, s.linestyle) for s in drawn}) == len(drawn)
    first = drawn[: len(plots.MARKERS)]  # the learned rewards the paper compares
    assert len({s.marker for s in first}) == len(first) and len({s.color for s in first[:7]}) == 7
    for a, b in (("xirl", "xprefs"), ("xrlhf", "xtriplets")):  # hard to tell apart where their bands overlap
        assert styles[a].color != styles[b].color and styles[a].marker != styles[b].marker


def test_the_papers_held_out_embodiment_leads_the_committed_table():
    groups = build.group_rows(build.load_rows(ROOT / "leaderboard" / "submissions"))
    quick = [g.embodiment for g in groups if g.config == "quick"]
    assert quick[0] == build.FIRST_HELD_OUT == "mediumstick" and quick[1:] == ["gripper", "shortstick", "longstick"]


def test_the_committed_leaderboard_is_what_build_makes_from_the_committed_submissions():
    assert build.differences(ROOT / "leaderboard" / "submissions", ROOT / "leaderboard") == []


COMMITTED = discover(ROOT / "leaderboard" / "submissions")


def test_the_leaderboard_has_committed_submissions():
    assert COMMITTED, "no committed submissions"


@pytest.mark.slow
@pytest.mark.rescore
@pytest.mark.parametrize("sub", COMMITTED, ids=[p.name for p in COMMITTED])  # one test each: spread over workers
def test_every_committed_submission_validates(sub: Path):
    n = sum(1 for p in sub.iterdir() if p.is_dir())
    validate(sub, rescore=True, seeds=min(n, 5))  # in full: each artefact rescored (about 3 s per seed)


def test_the_committed_json_schemas_are_current_and_accept_committed_files():
    import jsonschema

    committed = ROOT / "leaderboard" / "schemas"
    files = schema_files()
    assert {p.name: p.read_text() for p in committed.iterdir()} == files
    result_schema = json.loads(files["result-v2.schema.json"])
    manifest_schema = json.loads(files["manifest-v1.schema.json"])
    jsonschema.Draft202012Validator.check_schema(result_schema)
    for sub in discover(ROOT / "leaderboard" / "submissions"):
        jsonschema.validate(json.loads((sub / "manifest.json").read_text()), manifest_schema)
        for result in sub.glob("seed*/result.json"):
            jsonschema.validate(json.loads(result.read_text()), result_schema)
    bad = json.loads(next((ROOT / "leaderboard" / "submissions").glob("*/seed0/result.json")).read_text())
    bad["seed"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, result_schema)


# ---- submissions from strangers: what they cannot claim ----------------------------------------


def _each_seed(sub: Path, change) -> None:
    for seed in range(5):
        edit(sub / f"seed{seed}/result.json", change)


def test_a_folder_named_for_another_key_is_refused_so_no_second_reference_row_forms(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    forged = board / f"my_oracle__{HELD_OUT}__quick-custom"
    shutil.copytree(folder(board, "gt_sac"), forged)
    set_scores(forged, [0.01] * 5)  # a low "oracle" would inflate every normalised score
    with pytest.raises(SubmissionError, match=rf"named 'my_oracle__{HELD_OUT}__quick-custom' but holds gt_sac__"):
        validate(forged, rescore=False)
    with pytest.raises(SubmissionError, match="my_oracle"):
        build.build(board, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_reference_row_comes_only_from_the_shipped_method_file(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    edit(sub / "manifest.json", lambda d: d["method_file"].update(sha256="1" * 64))
    _each_seed(sub, lambda d: d["method_file"].update(sha256="1" * 64))  # consistent with the manifest
    with pytest.raises(SubmissionError, match=r"gt_sac is a reference row .* only by the shipped algorithms/gt_sac"):
        validate(sub, rescore=False)


def _named_quick_with_custom_fields(sub: Path) -> None:
    _each_seed(sub, lambda d: d["config"].update(name="quick"))


def _seed_picked(sub: Path) -> None:
    (sub / "seed4").rename(sub / "seed40")
    edit(sub / "seed40/result.json", lambda d: d.update(seed=40))


def _schema_version_1(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d.update(schema_version=1))


def _labels_counted_zero(sub: Path) -> None:
    edit(sub / "seed2/result.json", lambda d: d["labels"][0].update(count=0))


def _ground_truth_seed_renamed(sub: Path) -> None:
    gt = sub.parent / "gt_sac_seed0.json"  # the test puts it there
    edit(gt, lambda d: d.update(method="xrlhf"))
    shutil.copyfile(gt, sub / "seed0/result.json")


def _command_breaking_the_code_span(sub: Path) -> None:
    edit(sub / "manifest.json", lambda d: d.update(command="python x.py --seed {seed}` ![x](https://evil/x.png)"))


def _command_with_a_heading(sub: Path) -> None:
    edit(sub / "manifest.json", lambda d: d.update(command="python x.py --seed {seed}\n# Owned"))


def _description_with_a_bidi_override(sub: Path) -> None:
    edit(sub / "manifest.json", lambda d: d.update(description="harmless \u202eexe.txt"))


def _label_type_with_a_pipe(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d["labels"][0].update(type="x | <img src=x onerror=alert(1)>"))


def _lone_surrogate(sub: Path) -> None:
    text = (sub / "manifest.json").read_text()
    (sub / "manifest.json").write_text(text.replace('"description": "', '"description": "\\ud800', 1))


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (_named_quick_with_custom_fields, "config.name is 'quick', but its fields make it 'quick-custom'"),
        (_seed_picked, "seed40: a submission holds the seeds 0-4"),
        (_schema_version_1, "seed0/result.json: schema_version is 1: a submission's results use the current schema"),
        (_labels_counted_zero, "seed2/result.json: labels[0] (preferences) has count 0"),
        (_ground_truth_seed_renamed, "mixes 2 reward kinds"),
        (_ground_truth_seed_renamed, "seed0/result.json: reward.kind is 'ground_truth', but a xrlhf reward"),
        (_command_breaking_the_code_span, "manifest.json: command holds '`'"),
        (_command_with_a_heading, r"manifest.json: command holds the control character '\n'"),
        (_description_with_a_bidi_override, r"description holds the control character '\u202e'"),
        (_label_type_with_a_pipe, "labels[0].type: must be a name like 'preferences'"),
        (_lone_surrogate, r"manifest.json: holds a string that is not valid Unicode ('\ud800'"),
    ],
)
def test_a_submission_claiming_what_it_is_not_is_refused(tiny_board, tmp_path, tamper, message):
    shutil.copyfile(folder(tiny_board, "gt_sac") / "seed0/result.json", tmp_path / "gt_sac_seed0.json")
    sub = copy(tiny_board, "xrlhf", tmp_path)
    tamper(sub)
    with pytest.raises(SubmissionError) as info:
        validate(sub, rescore=False)
    assert message in str(info.value), str(info.value)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"eval_every": 0}, "config.eval_every: must be an int in [1, 1,000,000,000], got 0"),
        ({"eval_every": 0.5}, "config.eval_every: must be an int in [1, 1,000,000,000], got 0.5"),
        ({"eval_every": [50]}, "config.eval_every: must be an int in [1, 1,000,000,000], got [50]"),
        ({"eval_every": None}, "config.eval_every: must be an int in [1, 1,000,000,000], got None"),
        ({"total_steps": 1e300}, "config.total_steps: must be an int in [1, 1,000,000,000], got 1e+300"),
        ({"total_steps": 10**9, "eval_every": 1}, "config.eval_every: 1,000,000,000 total_steps evaluated every 1"),
    ],
)
def test_malformed_config_values_are_refused_naming_the_file_and_the_field(tiny_board, tmp_path, config, message):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    edit(folder(board, "gt_sac") / "seed3/result.json", lambda d: d["config"].update(config))
    with pytest.raises(SubmissionError) as info:
        validate(folder(board, "gt_sac"), rescore=False)
    assert "seed3/result.json" in str(info.value) and message in str(info.value), str(info.value)
    with pytest.raises(SubmissionError, match=re.escape(message)):
        build.build(board, tmp_path / "out")


def test_an_incomplete_submission_holds_seeds_of_0_to_4_only_and_each_once(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    shutil.rmtree(sub / "seed4")
    assert sorted(validate(sub, rescore=False, seeds=4).results) == [0, 1, 2, 3]  # work in progress, so far
    (sub / "seed3").rename(sub / "seed7")
    edit(sub / "seed7/result.json", lambda d: d.update(seed=7))
    with pytest.raises(SubmissionError, match="seed7: a submission holds the seeds 0-4"):
        validate(sub, rescore=False, seeds=4)


def test_what_the_readme_shows_of_a_submission_is_escaped():
    hostile = "a|b `c` <img src=x onerror=alert(1)> [x](y)\n# heading"
    assert build.markdown_text(hostile) == r"a\|b \`c\` \<img src=x onerror=alert(1)\> \[x\](y) # heading"
    assert build.markdown_code("python x.py `--seed` {seed}\n## h") == "``python x.py `--seed` {seed} ## h``"
    assert build.markdown_code("`x`") == "`` `x` ``"
    assert build.markdown_text("gt_sac") == "gt_sac" and build.markdown_code("quick") == "`quick`"


# ---- packing and building: only what was validated, only where asked ---------------------------


def test_submit_packs_the_validated_files_under_the_folders_resolved_name(tiny_board, tmp_path, monkeypatch):
    import tarfile

    from mqme_bench.leaderboard import submission

    sub = copy(tiny_board, "gt_sac", tmp_path)
    monkeypatch.chdir(sub)
    archive = pack(".", tmp_path / "a.tar.gz", rescore=False)
    names = tarfile.open(archive).getnames()
    assert names[0] == f"{sub.name}/manifest.json" and all(n.startswith(f"{sub.name}/seed") for n in names[1:])
    again = pack(sub / "seed0" / "..", rescore=False)  # named by the folder it is, beside it, not inside
    assert again == tmp_path / f"{sub.name}.tar.gz" and tarfile.open(again).getnames() == names

    validated = submission.validate

    def then_add_a_file(*args, **kwargs):
        made = validated(*args, **kwargs)
        (sub / "seed0" / "notes.txt").write_text("not validated")
        return made

    monkeypatch.setattr(submission, "validate", then_add_a_file)
    assert tarfile.open(pack(sub, tmp_path / "b.tar.gz", rescore=False)).getnames() == names
    (sub / "seed0" / "notes.txt").unlink()

    def then_swap_a_file(*args, **kwargs):
        made = validated(*args, **kwargs)
        (sub / "seed1" / "result.json").unlink()
        (sub / "seed1" / "result.json").symlink_to(sub / "seed2" / "result.json")
        return made

    monkeypatch.setattr(submission, "validate", then_swap_a_file)
    with pytest.raises(ValueError, match=r"seed1/result\.json: is a symbolic link"):
        pack(sub, tmp_path / "c.tar.gz", rescore=False)
    assert not (tmp_path / "c.tar.gz").exists()


def test_submit_checks_where_the_archive_goes_before_validating(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    _four_seeds(sub)  # invalid: a check of --out that came after validation would report this instead
    (tmp_path / "a-folder").mkdir()
    bad = {tmp_path / "a-folder": "is a folder", tmp_path / "no" / "x.tar.gz": "cannot write",
           sub / "inside.tar.gz": "inside the submission"}  # fmt: skip
    for out, message in bad.items():
        with pytest.raises(ValueError, match=message) as info:
            pack(sub, out, rescore=False)
        assert not isinstance(info.value, SubmissionError)
    done = subprocess.run(["mqme-bench", "leaderboard", "submit", str(sub), "--out", str(tmp_path / "a-folder")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "is a folder" in done.stderr and "Traceback" not in done.stderr


def test_a_symlinked_output_folder_is_refused_and_nothing_behind_it_deleted(tiny_board, tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "holiday.png").write_bytes(b"precious")
    out = tmp_path / "out"
    out.mkdir()
    (out / "plots").symlink_to(victim)
    with pytest.raises(ValueError, match="plots is a symbolic link"):
        build.build(tiny_board, out)
    (out / "plots").unlink()
    (tmp_path / "linked").symlink_to(out)
    with pytest.raises(ValueError, match="linked is a symbolic link"):
        build.build(tiny_board, tmp_path / "linked")
    assert (victim / "holiday.png").read_bytes() == b"precious" and list(out.iterdir()) == []
    done = subprocess.run(["mqme-bench", "leaderboard", "build", "--submissions", str(tiny_board), "--out",
                           str(tmp_path / "linked")], capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "is a symbolic link" in done.stderr and "Traceback" not in done.stderr


def test_a_killed_builds_temporary_files_are_reported_by_check_and_removed_by_the_next_build(tiny_board, tmp_path):
    out = tmp_path / "out"
    build.build(tiny_board, out)
    assert build.differences(tiny_board, out) == []
    left = [out / ".index.html.k1ll3d_x.tmp", out / "plots" / f".quick-custom__{HELD_OUT}__tau.png.abcd1234.tmp"]
    for path in left:  # what a SIGKILL between mkstemp and os.replace leaves
        path.write_bytes(b"half a file")
    (out / "notes.tmp").write_text("not the build's")
    assert build.differences(tiny_board, out) == sorted(f"{p.relative_to(out)} (temporary file of a killed build)"
                                                        for p in left)  # fmt: skip
    build.build(tiny_board, out)
    assert not any(p.exists() for p in left) and (out / "notes.tmp").exists()
    assert build.differences(tiny_board, out) == []


def test_a_group_without_a_learned_reward_shows_no_tau_plot(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    for method in ("random", "gt_sac"):
        shutil.copytree(folder(tiny_board, method), folder(board, method))
    written = build.build(board, tmp_path / "out")
    assert {p.name for p in written if p.suffix == ".png"} == {
        f"quick-custom__{HELD_OUT}__{k}.png" for k in ("curves", "final", "improvement")
    }
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "__curves.png)" in readme and "__tau.png" not in readme
    assert "tau plot" not in (tmp_path / "out" / "index.html").read_text()


def test_the_label_studies_figures_beside_the_submissions_are_shown_and_not_written(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    for method in ("random", "gt_sac"):
        shutil.copytree(folder(tiny_board, method), folder(board, method))
    build.build(board, tmp_path / "none")
    assert "Label budget" not in (tmp_path / "none" / "README.md").read_text()  # no study beside: no section
    (tmp_path / "label-study").mkdir()
    budget = tmp_path / "label-study" / "budget.png"
    budget.write_bytes(b"\x89PNG the budget figure")
    (tmp_path / "label-study" / "teacher.png").symlink_to(budget)  # a link is not a figure of the study
    written = build.build(board, tmp_path / "out")
    assert not any("label-study" in p.parts for p in written)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "## Label budget and teacher noise" in readme and "](label-study/budget.png)" in readme
    assert "teacher.png" not in readme
    page = (tmp_path / "out" / "index.html").read_text()
    assert base64.b64encode(budget.read_bytes()).decode() in page


def test_schemas_are_written_atomically_and_never_through_a_link(tmp_path):
    from mqme_bench.leaderboard.schema import write_schemas

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "schemas"
    out.mkdir()
    (out / "result-v2.schema.json").symlink_to(victim)
    written = write_schemas(out)
    assert victim.read_text() == "keep me" and not (out / "result-v2.schema.json").is_symlink()
    assert {p.name: p.read_text() for p in written} == schema_files()
    (tmp_path / "linked").symlink_to(out)
    done = subprocess.run(["mqme-bench", "leaderboard", "schema", "--out", str(tmp_path / "linked")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "is a symbolic link" in done.stderr
