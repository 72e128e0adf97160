"""One results schema: ``results.RESULT`` checks every file, is the published JSON Schema, and the two agree.

Each edit below is one a submitter could make; ``results.validate`` and the JSON Schema it writes must
say the same of it. The few rules JSON Schema cannot say are listed in the schema's description, and
only those may part the two.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Callable
from pathlib import Path

import jsonschema
import pytest

from mqme_bench import results
from mqme_bench.leaderboard.schema import result_schema
from mqme_bench.results import RESULT, ResultsError, read_result, validate, write_result

ROOT = Path(__file__).resolve().parent.parent
BOARD = ROOT / "leaderboard"
COMMITTED = sorted([*(BOARD / "results").rglob("reward.json"), *(BOARD / "submissions").rglob("result.json")])
LEARNED_RL = BOARD / "submissions" / "xrlhf__mediumstick__quick" / "seed0" / "result.json"
GROUND_TRUTH = BOARD / "submissions" / "gt_sac__mediumstick__quick" / "seed0" / "result.json"


@pytest.mark.parametrize("path", COMMITTED, ids=[str(p.relative_to(BOARD)) for p in COMMITTED])
def test_every_committed_result_reads_and_writes_back_the_same_bytes(path, tmp_path):
    written = write_result(read_result(path), tmp_path / path.name)
    assert written.read_bytes() == path.read_bytes()


def test_committed_results_are_the_ones_the_schema_is_about():
    assert len(COMMITTED) >= 100
    assert {json.loads(p.read_text())["stage"] for p in COMMITTED} == {"reward", "rl"}


def _python_accepts(data: dict) -> bool:
    try:
        validate(data)
    except ResultsError:
        return False
    return True


def _schema_accepts(data: dict) -> bool:
    return jsonschema.Draft202012Validator(result_schema()).is_valid(data)


def _learned() -> dict:
    return json.loads(LEARNED_RL.read_text())


def _ground_truth() -> dict:
    return json.loads(GROUND_TRUTH.read_text())


def _edit(base: Callable[[], dict], change: Callable[[dict], object]) -> Callable[[], dict]:
    def make() -> dict:
        data = copy.deepcopy(base())
        change(data)
        return data

    return make


def _reward_stage(d: dict) -> None:
    d.update(stage="reward", curve=[], final=None)


WRONG: dict[str, Callable[[], dict]] = {
    "missing field": _edit(_learned, lambda d: d.pop("method")),
    "unknown field": _edit(_learned, lambda d: d.update(colour="red")),
    "seed as a string": _edit(_learned, lambda d: d.update(seed="3")),
    "negative seed": _edit(_learned, lambda d: d.update(seed=-1)),
    "seed past 2**63 - 1": _edit(_learned, lambda d: d.update(seed=2**63)),
    "seed true": _edit(_learned, lambda d: d.update(seed=True)),
    "status 'done'": _edit(_learned, lambda d: d.update(status="done")),
    "embodiment by its class name": _edit(_learned, lambda d: d.update(embodiment="MediumStick")),
    "a ground-truth reward scored as if learned": _edit(_learned, lambda d: d["reward"].update(kind="ground_truth")),
    "a learned reward scored by nobody": _edit(_learned, lambda d: d.update(reward_metrics=None)),
    "a ground-truth reward with reward metrics": _edit(
        _ground_truth, lambda d: d.update(reward_metrics=_learned()["reward_metrics"])
    ),
    "a reward stage of a ground-truth reward": _edit(
        _ground_truth, lambda d: (_reward_stage(d), d["reward"].update(kind="ground_truth"))
    ),
    "a reward stage with a curve": _edit(_learned, lambda d: d.update(stage="reward")),
    "a finished RL run without a curve": _edit(_learned, lambda d: d.update(curve=[], final=None)),
    "a learned reward with no labels": _edit(_learned, lambda d: d.update(labels=[])),
    "a learned reward with no train dataset": _edit(
        _learned, lambda d: d.update(datasets=[x for x in d["datasets"] if x["role"] != "train"])
    ),
    "a learned reward not scored on the test demos": _edit(
        _learned, lambda d: d.update(datasets=[x for x in d["datasets"] if x["role"] != "test_demos"])
    ),
    "a negative label count": _edit(_learned, lambda d: d["labels"][0].update(count=-1)),
    "a label count of 2.5": _edit(_learned, lambda d: d["labels"][0].update(count=2.5)),
    "a label type with a space": _edit(_learned, lambda d: d["labels"][0].update(type="my prefs")),
    "label params as a list": _edit(_learned, lambda d: d["labels"][0].update(params=[])),
    "an artefact sha256 of 3 characters": _edit(_learned, lambda d: d["reward"].update(artefact_sha256="abc")),
    "an upper-case method file sha256": _edit(_learned, lambda d: d["method_file"].update(sha256="A" * 64)),
    "a git commit named by branch": _edit(_learned, lambda d: d.update(git_commit="main")),
    "git_dirty as 1": _edit(_learned, lambda d: d.update(git_dirty=1)),
    "a dataset role 'eval'": _edit(_learned, lambda d: d["datasets"][0].update(role="eval")),
    "a dataset id without a version": _edit(_learned, lambda d: d["datasets"][0].update(id="mqme-sweep")),
    "a dataset version of a non-ASCII digit": _edit(
        _learned, lambda d: d["datasets"][0].update(id="mqme-sweep-v\u0663")
    ),
    "a method name ending in a newline": _edit(_learned, lambda d: d.update(method="xrlhf\n")),
    "an eval score of 1.5": _edit(_learned, lambda d: d["curve"][0].update(eval_score=1.5)),
    "an evaluation without a return": _edit(_learned, lambda d: d["curve"][0].pop("eval_return")),
    "a frame size of 4": _edit(_learned, lambda d: d["reward"].update(frame_size=4)),
    "kendall tau of 1.2": _edit(_learned, lambda d: d["reward_metrics"].update(kendall_tau=1.2)),
    "a config without a name": _edit(_learned, lambda d: d["config"].pop("name")),
    "a config value that is an object": _edit(_learned, lambda d: d["config"].update(optimizer={"kind": "adam"})),
    "a config count of true": _edit(_learned, lambda d: d["config"].update(eval_episodes=True)),
    "a config count past 10**9": _edit(_learned, lambda d: d["config"].update(total_steps=10**9 + 1)),
    "hardware with an extra key": _edit(_learned, lambda d: d["hardware"].update(ram="64G")),
    "hardware without gpu": _edit(_learned, lambda d: d["hardware"].pop("gpu")),
    "a negative wall time": _edit(_learned, lambda d: d.update(wall_time_s=-1.0)),
    "a resume at a negative step": _edit(_learned, lambda d: d.update(resumed_at=[-5])),
    "created yesterday": _edit(_learned, lambda d: d.update(created="yesterday")),
    "created as a date only": _edit(_learned, lambda d: d.update(created="2026-01-02")),
    "created without its offset": _edit(_learned, lambda d: d.update(created="2026-01-02T03:04:05")),
    "schema version 3": _edit(_learned, lambda d: d.update(schema_version=3)),
}

RIGHT: dict[str, Callable[[], dict]] = {
    "a committed learned result": _learned,
    "a committed ground-truth result": _ground_truth,
    "a label count of 0 (a random network consumes none)": _edit(_learned, lambda d: d["labels"][0].update(count=0)),
    "a running result without a curve yet": _edit(_learned, lambda d: d.update(status="running", curve=[], final=None)),
    "a reward stage": _edit(_learned, _reward_stage),
    "a config value that is a list": _edit(_learned, lambda d: d["config"].update(hidden_sizes=[16, 16])),
    "created at UTC as Z with microseconds": _edit(_learned, lambda d: d.update(created="2026-01-02T03:04:05.123456Z")),
}

PYTHON_ONLY: dict[str, tuple[str, Callable[[], dict]]] = {
    "final off the curve": (
        "final is the last curve point",
        _edit(_learned, lambda d: d["final"].update(eval_score=0.99)),
    ),
    "steps that go back": ("steps increase", _edit(_learned, lambda d: d["curve"][1].update(step=0))),
    "a dataset version that is not its id's": (
        "version is the id's",
        _edit(_learned, lambda d: d["datasets"][0].update(version=7)),
    ),
    "more evaluations than a file holds": (
        "at most 10,000 evaluations",
        _edit(_learned, lambda d: d["config"].update(total_steps=10**9, eval_every=1)),
    ),
    "created in month 13": (
        "created is a real time",
        _edit(_learned, lambda d: d.update(created="2026-13-02T03:04:05Z")),
    ),
}


@pytest.mark.parametrize("name", list(WRONG))
def test_both_refuse_what_a_submitter_could_get_wrong(name):
    data = WRONG[name]()
    assert (_python_accepts(data), _schema_accepts(data)) == (False, False)


@pytest.mark.parametrize("name", list(RIGHT))
def test_both_accept_what_is_right(name):
    data = RIGHT[name]()
    assert (_python_accepts(data), _schema_accepts(data)) == (True, True)


@pytest.mark.parametrize("name", list(PYTHON_ONLY))
def test_the_rules_json_schema_cannot_say_are_pythons_and_listed_in_the_schema(name):
    doc, make = PYTHON_ONLY[name]
    data = make()
    assert (_python_accepts(data), _schema_accepts(data)) == (False, True)
    assert doc in result_schema()["description"]


def test_json_schemas_integer_admits_3_0_and_the_python_check_does_not():
    data = _edit(_learned, lambda d: d.update(seed=3.0))()
    assert (_python_accepts(data), _schema_accepts(data)) == (False, True)


def test_every_message_names_the_field():
    data = WRONG["an eval score of 1.5"]()
    with pytest.raises(ResultsError, match=r"curve\[0\]\.eval_score: must be a number in \[0, 1\], got 1\.5"):
        validate(data)


def test_the_docstring_table_lists_the_schemas_keys_in_order():
    table = re.findall(r"^\| ``(\w+)`` \|", results.__doc__, flags=re.MULTILINE)
    assert tuple(table) == RESULT.keys
    assert tuple(RESULT.keys) == tuple(results.Result.from_dict(_learned()).to_dict())
