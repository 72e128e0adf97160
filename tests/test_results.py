"""Results files: schema round trip, rejection of malformed files, atomic writes, no accidental overwrite."""

from __future__ import annotations

import copy
import json
import math
import os
from dataclasses import replace

import pytest

from mqme_bench import results
from mqme_bench.metrics import RewardMetrics
from mqme_bench.results import (
    DatasetUsed,
    EvalPoint,
    LabelsUsed,
    MethodFile,
    Result,
    ResultsError,
    RewardInfo,
    read_result,
    validate,
    write_result,
)


class _Labels:
    """Stands in for a labeler's output: ``n_labels`` and ``params``."""

    n_labels = 5000

    def __init__(self) -> None:
        self.params = {
            "labeler": "preference_pairs",
            "teacher": {"beta": math.inf},
            "embodiments": ("gripper", "longstick"),
        }


def make_result(**changes) -> Result:
    base = Result(
        method="xrlhf",
        config={"name": "quick", "total_steps": 10_000, "hidden_sizes": [256, 256], "learning_rate": 3e-4},
        embodiment="mediumstick",
        seed=3,
        reward=RewardInfo("learned", 112, "a" * 64, 250.0, 400_000),
        curve=(EvalPoint(0, 0.0, 0.0), EvalPoint(5000, 1 / 3, 12.5), EvalPoint(10_000, 2 / 3, 40.0)),
        wall_time_s=12.5,
        hardware=results.hardware_info("cpu"),
        datasets=(DatasetUsed("mqme-sweep-v0", "train"), DatasetUsed("mqme-sweep-v0", "test_demos")),
        labels=(LabelsUsed.of("preferences", _Labels()),),
        method_file=MethodFile("algorithms/xrlhf.py", "b" * 64, True),
        method_args={"lr": 1e-3, "encoder": "cnn"},
        reward_metrics=RewardMetrics(400, 0.8, 0.85, 79_000, 0.4, 250, 112),
        resumed_at=(5000,),
        git_commit="0" * 40,
        git_dirty=False,
        created="2026-01-02T03:04:05+00:00",
    )
    return replace(base, **changes)


def test_a_result_survives_a_round_trip(tmp_path):
    result = make_result()
    path = write_result(result, tmp_path / "r.json")
    assert read_result(path) == result
    data = json.loads(path.read_text())
    assert data["schema_version"] == results.SCHEMA_VERSION
    assert data["final"] == {"step": 10_000, "eval_score": 2 / 3, "eval_return": 40.0}
    assert data["datasets"][0] == {"id": "mqme-sweep-v0", "version": 0, "role": "train"}
    assert data["stage"] == "rl" and data["reward"]["artefact_sha256"] == "a" * 64
    assert data["labels"][0]["count"] == 5000
    assert data["labels"][0]["params"]["teacher"]["beta"] == "inf"  # strict JSON has no Infinity


def test_the_ground_truth_oracle_needs_no_dataset_labels_or_metrics(tmp_path):
    result = make_result(reward=RewardInfo("ground_truth"), datasets=(), labels=(), reward_metrics=None)
    assert read_result(write_result(result, tmp_path / "r.json")) == result


def test_a_reward_stage_result_has_metrics_and_no_curve(tmp_path):
    result = make_result(stage="reward", curve=())
    assert read_result(write_result(result, tmp_path / "r.json")) == result
    with pytest.raises(ResultsError, match="curve: must be empty in a reward-stage result"):
        validate(make_result(stage="reward").to_dict())
    with pytest.raises(ResultsError, match=r"reward\.kind: must be 'learned' in a reward-stage result"):
        validate(
            make_result(stage="reward", curve=(), reward=RewardInfo("ground_truth"), reward_metrics=None).to_dict()
        )


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"datasets": (DatasetUsed("mqme-sweep-v0", "test_demos"),)}, "must name the dataset it was learned from"),
        ({"labels": ()}, "must record the labels it consumed"),
        ({"reward_metrics": None}, "must be scored on the held-out test demos"),
        ({"datasets": (DatasetUsed("mqme-sweep-v0", "train"),)}, "must be scored on the held-out test demos"),
    ],
)
def test_a_learned_reward_without_provenance_is_not_a_valid_result(changes, message):
    with pytest.raises(ResultsError, match=message):
        validate(make_result(**changes).to_dict())


def test_a_ground_truth_result_carries_no_reward_metrics():
    with pytest.raises(ResultsError, match="reward_metrics: must be null for a ground_truth reward"):
        validate(make_result(reward=RewardInfo("ground_truth"), datasets=(), labels=()).to_dict())


def _version_1(data: dict) -> dict:
    """The same result as schema version 1 wrote it."""
    old = {k: v for k, v in data.items() if k not in ("stage", "datasets", "method_file", "method_args")}
    old["schema_version"] = 1
    old["reward"] = {"kind": data["reward"]["kind"], "frame_size": data["reward"]["frame_size"]}
    train = [d for d in data["datasets"] if d["role"] == "train"]
    old["dataset"] = {"id": train[0]["id"], "version": train[0]["version"]} if train else None
    return old


def test_version_1_results_still_read(tmp_path):
    old = _version_1(make_result().to_dict())
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(old))
    result = read_result(path)
    assert result.stage == "rl" and result.datasets == (DatasetUsed("mqme-sweep-v0", "train"),)
    assert result.reward == RewardInfo("learned", 112) and result.method_file is None
    bare = _version_1(make_result(datasets=(), labels=(), reward_metrics=None).to_dict())
    validate(bare)  # version 1 could not record provenance; it is not required of it


def _valid() -> dict:
    return make_result().to_dict()


def _set(path: str, value):
    def mutate(data: dict) -> None:
        *parents, last = path.split(".")
        target = data
        for p in parents:
            target = target[int(p)] if p.isdigit() else target[p]
        if value is KeyError:
            del target[last]
        else:
            target[int(last) if last.isdigit() else last] = value

    return mutate


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set("method", KeyError), r"missing key\(s\) \['method'\]"),
        (_set("colour", "red"), r"unknown key\(s\) \['colour'\]"),
        (_set("status", "done"), r"status: must be one of \['running', 'finished'\]"),
        (_set("embodiment", "MediumStick"), "embodiment: must be one of"),
        (_set("seed", -1), r"seed: must be an int in \[0, "),
        (_set("seed", True), r"seed: must be an int in \[0, "),
        (_set("seed", 10**100), r"seed: must be an int in \[0, "),
        (_set("curve.1.eval_score", 1.5), r"curve\[1\]\.eval_score: must be a number in \[0, 1\]"),
        (_set("curve.2.step", 5000), r"curve\[2\]\.step: must be greater than the previous step 5000"),
        (_set("curve.0.eval_return", KeyError), r"curve\[0\]: missing key\(s\) \['eval_return'\]"),
        (_set("final.eval_score", 0.5), "final: must be the last curve point"),
        (_set("reward.kind", "pixels"), "reward.kind: must be one of"),
        (_set("reward.artefact_sha256", "abc"), "reward.artefact_sha256: must be null or a sha256"),
        (_set("stage", "pretrain"), r"stage: must be one of \['reward', 'rl'\]"),
        (_set("datasets.0.version", 1), r"datasets\[0\]\.version: must be 0 \(the id's version\)"),
        (_set("datasets.0.role", "eval"), r"datasets\[0\]\.role: must be one of"),
        (_set("method_file.sha256", "x"), "method_file.sha256: must be a sha256 digest"),
        (_set("embodiment", ["x"]), "embodiment: must be one of"),
        (_set("labels.0.count", -5), r"labels\[0\]\.count: must be an int >= 0"),
        (
            _set("reward_metrics.kendall_tau", 1.2),
            r"reward_metrics\.kendall_tau: must be null or a number in \[-1, 1\]",
        ),
        (_set("reward_metrics.n_pairs", KeyError), r"reward_metrics: missing key\(s\) \['n_pairs'\]"),
        (_set("config.name", 3), "config.name: must be a name like 'quick'"),
        (_set("config.optimizer", {"kind": "adam"}), "config.optimizer: must be a JSON scalar or list"),
        (_set("git_commit", "main"), "git_commit: must be null or a sha"),
        (_set("hardware.gpu", KeyError), r"hardware: missing key\(s\) \['gpu'\]"),
        (_set("created", "yesterday"), "created: must be an ISO 8601 time"),
        (_set("wall_time_s", -1.0), "wall_time_s: must be a number >= 0"),
    ],
)
def test_malformed_results_are_rejected_with_the_offending_path(tmp_path, mutate, message):
    data = _valid()
    mutate(data)
    with pytest.raises(ResultsError, match=message):
        validate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ResultsError, match=str(path)):
        read_result(path)


def test_every_problem_is_listed_at_once():
    data = _valid()
    data["seed"] = "three"
    data["curve"][0]["eval_score"] = -1
    with pytest.raises(ResultsError) as err:
        validate(data)
    assert "seed:" in str(err.value) and "curve[0].eval_score:" in str(err.value)


def test_a_newer_schema_version_is_refused_by_name():
    data = _valid()
    data["schema_version"] = 3
    with pytest.raises(ResultsError, match=r"schema_version is 3; this mqme-bench .* reads 1 and 2"):
        validate(data)


def test_a_finished_result_needs_an_evaluation():
    with pytest.raises(ResultsError, match="a finished result needs at least one evaluation"):
        validate(make_result(curve=()).to_dict())
    validate(make_result(curve=(), status="running").to_dict())


def test_nan_and_infinity_are_not_json(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(_valid()).replace('"wall_time_s": 12.5', '"wall_time_s": NaN'))
    with pytest.raises(ResultsError, match="not valid JSON: NaN"):
        read_result(path)


def test_an_invalid_result_is_never_written(tmp_path):
    bad = make_result(curve=(EvalPoint(0, 2.0, 0.0),))
    with pytest.raises(ResultsError):
        write_result(bad, tmp_path / "r.json")
    assert list(tmp_path.iterdir()) == []


def test_a_finished_result_is_not_overwritten_by_accident(tmp_path):
    path = write_result(make_result(), tmp_path / "r.json")
    with pytest.raises(FileExistsError, match="pass overwrite=True"):
        write_result(make_result(seed=4), path)
    assert read_result(path).seed == 3
    write_result(make_result(seed=4), path, overwrite=True)
    assert read_result(path).seed == 4


def test_a_running_result_is_replaced(tmp_path):
    path = write_result(make_result(status="running"), tmp_path / "r.json")
    write_result(make_result(), path)
    assert read_result(path).status == "finished"


def test_a_file_that_is_not_a_result_is_not_overwritten(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("my notes")
    with pytest.raises(FileExistsError, match="not a valid result"):
        write_result(make_result(), path)


def test_an_interrupted_write_leaves_the_old_file_and_no_debris(tmp_path, monkeypatch):
    path = write_result(make_result(status="running"), tmp_path / "r.json")
    before = path.read_text()

    def crash(src, dst):
        raise OSError("disk unplugged")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk unplugged"):
        write_result(make_result(), path)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_labels_used_records_a_labelers_output_as_strict_json():
    used = LabelsUsed.of("preferences", _Labels())
    assert used.count == 5000
    assert used.params == {
        "labeler": "preference_pairs",
        "teacher": {"beta": "inf"},
        "embodiments": ["gripper", "longstick"],
    }
    json.dumps(used.params, allow_nan=False)


def test_provenance_outside_a_git_checkout_is_null(tmp_path):
    assert results.git_state(tmp_path) == (None, None)
    commit, dirty = results.git_state()
    assert (commit is None and dirty is None) or (len(commit) == 40 and dirty in (True, False))


def test_a_method_file_is_hashed_and_an_untracked_one_is_not_clean(tmp_path):
    script = tmp_path / "my_method.py"
    script.write_text("print('hi')\n")
    info = results.method_file_info(script)
    assert info.sha256 == __import__("hashlib").sha256(b"print('hi')\n").hexdigest()
    assert info.git_clean is None  # outside the package checkout
    root = results.package_checkout()
    if root is not None:
        new = root / "algorithms" / "_untracked_probe.py"
        new.write_text("x = 1\n")
        try:
            assert results.method_file_info(new).git_clean is False
        finally:
            new.unlink()
    info = results.hardware_info("cpu")
    assert set(info) == set(results.HARDWARE_KEYS) and info["cpu_count"] >= 1


def test_from_dict_does_not_alias_the_input():
    data = _valid()
    kept = copy.deepcopy(data)
    Result.from_dict(data).to_dict()
    assert data == kept


@pytest.mark.parametrize("version", [1.0, True, "2", None])
def test_a_schema_version_that_is_not_an_int_is_refused(version):
    data = _valid()
    data["schema_version"] = version
    with pytest.raises(ResultsError, match="schema_version is"):
        validate(data)


def test_reading_refuses_duplicate_keys_deep_nesting_and_huge_files(tmp_path):
    text = json.dumps(_valid())
    dup = tmp_path / "dup.json"
    dup.write_text(text[:-1] + ', "seed": 4}')
    with pytest.raises(ResultsError, match=r"duplicate key\(s\) \['seed'\]"):
        read_result(dup)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ResultsError, match="nested deeper than"):
        read_result(deep)
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(results.MAX_RESULT_BYTES + 1)
    with pytest.raises(ResultsError, match="bytes is more than such a file may hold"):
        read_result(big)


def test_reading_never_blocks_on_a_fifo_or_reads_a_device(tmp_path):
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(ResultsError, match="not a regular file"):
        read_result(fifo)
    link = tmp_path / "zero.json"
    link.symlink_to("/dev/zero")
    with pytest.raises(ResultsError, match="not a regular file"):
        read_result(link)


def test_results_are_written_readable_by_colleagues(tmp_path):
    old = os.umask(0o022)
    try:
        path = write_result(make_result(), tmp_path / "r.json")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def test_a_lone_surrogate_is_refused_when_parsing_not_when_writing_later(tmp_path):
    path = write_result(make_result(), tmp_path / "r.json")
    path.write_text(path.read_text().replace('"method": "xrlhf"', '"method": "xrlhf", "x": "\\ud800"'))
    with pytest.raises(ResultsError, match=r"r\.json: holds a string that is not valid Unicode \('\\ud800'"):
        read_result(path)


@pytest.mark.parametrize(
    ("config", "field"),
    [
        ({"eval_every": 0}, "config.eval_every"),
        ({"eval_every": 0.5}, "config.eval_every"),
        ({"eval_every": [5000]}, "config.eval_every"),
        ({"eval_every": None}, "config.eval_every"),
        ({"total_steps": 1e300}, "config.total_steps"),
        ({"eval_episodes": True}, "config.eval_episodes"),
        ({"learning_starts": -1}, "config.learning_starts"),
    ],
)
def test_config_counts_are_bounded_ints_and_a_bad_one_is_named(tmp_path, config, field):
    path = write_result(make_result(), tmp_path / "r.json")
    data = json.loads(path.read_text())
    data["config"].update(config)
    path.write_text(json.dumps(data))
    with pytest.raises(ResultsError, match=rf"r\.json is not a valid result(.|\n)*{field}: must be an int in \["):
        read_result(path)


def test_a_config_asking_for_more_evaluations_than_a_file_can_hold_is_refused():
    data = make_result().to_dict()
    data["config"].update(total_steps=10**9, eval_every=1)  # a 4 KB file that would ask for 10^9 evaluations
    with pytest.raises(ResultsError, match=r"config\.eval_every: 1,000,000,000 total_steps evaluated every 1 steps"):
        validate(data, "r.json")
    data["config"].update(total_steps=500_000, eval_every=50)  # 10,000 evaluations: the most allowed
    validate(data, "r.json")


@pytest.mark.skipif(not os.path.isfile("/proc/self/mem"), reason="reading /proc/self/mem at 0 is an EIO on Linux")
def test_an_io_error_on_an_existing_result_is_reported_as_one_naming_the_file(tmp_path):
    import errno

    path = tmp_path / "result.json"
    path.symlink_to("/proc/self/mem")  # a regular file whose read fails with EIO
    with pytest.raises(OSError) as raised:
        results.check_writable(path)
    assert raised.value.errno == errno.EIO and not isinstance(raised.value, FileExistsError)
    assert str(path) in str(raised.value) and "overwrite" not in str(raised.value)
    with pytest.raises(ResultsError, match=r"result\.json: cannot be read \(Input/output error\)"):
        read_result(path)  # readers get a ResultsError saying so


def test_temporary_files_of_interrupted_writes_do_not_make_a_checkout_dirty(tmp_path):
    import subprocess

    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "leaderboard" / "plots").mkdir(parents=True)
    (tmp_path / "leaderboard" / "index.html").write_text("page")
    (tmp_path / "leaderboard" / "plots" / "a.png").write_text("plot")
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "page"], check=True)
    (tmp_path / "leaderboard" / ".index.html.k1ll3d_x.tmp").write_text("half a page")  # a build killed mid-write
    (tmp_path / "leaderboard" / "plots" / ".a.png.abcd1234.tmp").write_text("half a plot")
    assert results.git_state(tmp_path)[1] is False
    (tmp_path / "leaderboard" / "notes.txt").write_text("an untracked file of one's own")
    assert results.git_state(tmp_path)[1] is True
