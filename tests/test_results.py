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
from mqme_bench.results import EvalPoint, LabelsUsed, Result, ResultsError, read_result, validate, write_result


class _Labels:
    """Stands in for a labeler's output: ``len()`` and ``params``."""

    def __init__(self) -> None:
        self.params = {
            "labeler": "preference_pairs",
            "teacher": {"beta": math.inf},
            "embodiments": ("gripper", "longstick"),
        }

    def __len__(self) -> int:
        return 5000


def make_result(**changes) -> Result:
    base = Result(
        method="xrlhf",
        config={"name": "quick", "total_steps": 10_000, "hidden_sizes": [256, 256], "learning_rate": 3e-4},
        embodiment="mediumstick",
        seed=3,
        reward_kind="learned",
        frame_size=112,
        curve=(EvalPoint(0, 0.0, 0.0), EvalPoint(5000, 1 / 3, 12.5), EvalPoint(10_000, 2 / 3, 40.0)),
        wall_time_s=12.5,
        hardware=results.hardware_info("cpu"),
        dataset_id="mqme-sweep-v0",
        labels=(LabelsUsed.of("preferences", _Labels()),),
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
    assert data["dataset"] == {"id": "mqme-sweep-v0", "version": 0}
    assert data["labels"][0]["count"] == 5000
    assert data["labels"][0]["params"]["teacher"]["beta"] == "inf"  # strict JSON has no Infinity


def test_the_ground_truth_oracle_needs_no_dataset_labels_or_metrics(tmp_path):
    result = make_result(reward_kind="ground_truth", frame_size=None, dataset_id=None, labels=(), reward_metrics=None)
    assert read_result(write_result(result, tmp_path / "r.json")) == result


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
        (_set("seed", -1), "seed: must be an int >= 0"),
        (_set("seed", True), "seed: must be an int >= 0"),
        (_set("curve.1.eval_score", 1.5), r"curve\[1\]\.eval_score: must be a number in \[0, 1\]"),
        (_set("curve.2.step", 5000), r"curve\[2\]\.step: must be greater than the previous step 5000"),
        (_set("curve.0.eval_return", KeyError), r"curve\[0\]: missing key\(s\) \['eval_return'\]"),
        (_set("final.eval_score", 0.5), "final: must be the last curve point"),
        (_set("reward.kind", "pixels"), "reward.kind: must be one of"),
        (_set("dataset.version", 1), r"dataset\.version: must be 0 \(the id's version\)"),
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
    data["schema_version"] = 2
    with pytest.raises(ResultsError, match=r"schema_version is 2; this mqme-bench .* reads 1"):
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
    info = results.hardware_info("cpu")
    assert set(info) == set(results.HARDWARE_KEYS) and info["cpu_count"] >= 1


def test_from_dict_does_not_alias_the_input():
    data = _valid()
    kept = copy.deepcopy(data)
    Result.from_dict(data).to_dict()
    assert data == kept
