"""Results files: one versioned JSON document per (method, stage, config, held-out embodiment, seed) run.

Every write and every read validates the document against ``SCHEMA_VERSION`` and raises a
``ResultsError`` that lists each problem by its path (``curve[3].eval_score: ...``). Writes
are atomic (a temporary file beside the target, then ``os.replace``), so a reader never sees
half a file, and a finished result is never replaced unless ``overwrite=True``. The JSON is
strict: no NaN or Infinity (undefined metrics are ``null``). Version 1 files still read: they
are upgraded on reading (``stage`` "rl", their ``dataset`` becomes the one ``datasets`` entry
with role "train", the new reward fields null).

Two stages write results. ``stage: "reward"`` is a reward-learning run: no policy, an empty
curve, the learned reward's quality on the held-out test demos in ``reward_metrics``.
``stage: "rl"`` is the protocol's SAC run (ground truth, learned reward or the random policy).

Schema, version 2 (all keys required, no others). The one declaration of it is ``RESULT``
(``mqme_bench.jsonspec``): ``validate`` checks with it and ``mqme_bench.leaderboard.schema`` writes it
as JSON Schema, so the two agree; this table lists its keys in its order.

| key | type | content |
|---|---|---|
| ``schema_version`` | int | 2 |
| ``status`` | ``"running"`` / ``"finished"`` | a running file is rewritten at each checkpoint |
| ``method`` | str | e.g. ``"gt_sac"``, ``"xirl"``, ``"random"`` |
| ``stage`` | ``"reward"`` / ``"rl"`` | reward learning only, or SAC on the held-out embodiment |
| ``config`` | object | the protocol config: ``name`` plus every field (numbers, strings, bools, lists; below) |
| ``embodiment`` | str | the held-out embodiment |
| ``seed`` | int | the run's seed |
| ``reward`` | object | ``RewardInfo``: ``kind``, ``frame_size``, ``artefact_sha256``, learning cost (below) |
| ``datasets`` | list | per dataset used: ``id``, ``version``, ``role`` (one of ``DATASET_ROLES``, below) |
| ``labels`` | list | per kind of label consumed: ``type`` (a name), ``count``, ``params`` |
| ``method_file`` | object or null | the file that produced the result: ``path``, ``sha256``, ``git_clean`` (below) |
| ``method_args`` | object | the method's own arguments (its ``Args`` beyond the shared run and protocol fields) |
| ``package_version`` | str | ``mqme_bench.__version__`` |
| ``git_commit`` | str or null | commit of the mqme-bench checkout the package runs from (null if installed) |
| ``git_dirty`` | bool or null | whether that checkout had changes, untracked files included |
| ``curve`` | list | ``step`` (env steps, increasing), ``eval_score``, ``eval_return``; empty in a reward stage |
| ``final`` | object or null | the last curve point; required when an RL result is finished |
| ``reward_metrics`` | object or null | ``metrics.RewardMetrics`` fields; required for a learned reward |
| ``wall_time_s`` | number | seconds of the run, summed over resumed segments (work lost in a crash excluded) |
| ``resumed_at`` | list of int | steps at which the run was resumed from a checkpoint |
| ``hardware`` | object | ``HARDWARE_KEYS``: platform, python, cpu, cpu_count, device, gpu, torch, torch_threads |
| ``created`` | str | ISO 8601 time of writing, UTC |

``reward``: ``kind`` is ``"ground_truth"``, ``"learned"`` or ``"none"`` (the random policy);
``frame_size`` the pixels the reward reads (null unless learned); ``artefact_sha256`` the sha256
of the reward artefact file (``mqme_bench.rewards``); ``learning_wall_time_s`` and
``learning_images`` the seconds and images reward learning took. ``datasets[].role``:
``"train"`` (the reward was learned from it), ``"goal_set"`` (goal frames came from it),
``"test_demos"`` (the reward was scored on it). ``method_file.path`` is relative to the package
checkout when the file lies inside it; ``git_clean`` says it is tracked and unmodified there
(null outside a checkout).

A learned reward cannot go without provenance: its results name a ``"train"`` dataset, the
labels it consumed (at least one kind) and a ``"test_demos"`` dataset with ``reward_metrics``.

``config``'s counts (``CONFIG_COUNTS``: ``total_steps``, ``eval_every``, ``eval_episodes``, ...),
where present, are ints of at most ``MAX_CONFIG_COUNT``, and ``total_steps`` asks for at most
``MAX_EVALUATIONS`` evaluations after step 0. Every string is valid Unicode (no lone surrogate).

Atomic writes are ``mqme_bench.atomic``'s and the provenance fields (``git_commit``, ``method_file``,
``hardware``) ``mqme_bench.provenance``'s; both are offered here too (``results.write_atomic``,
``results.git_state``, ...).

``eval_score`` is the mean over evaluation episodes of the final fraction of blocks in the goal
(X-MAGICAL's ``eval_score``, in [0, 1]); ``eval_return`` the mean ground-truth return.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final

import numpy as np

import mqme_bench
from mqme_bench.atomic import current_umask as current_umask
from mqme_bench.atomic import write_atomic
from mqme_bench.data.cards import ID_PATTERN
from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.jsonspec import (
    Arr,
    Bool,
    Const,
    Enum,
    Int,
    Json,
    JsonObject,
    Leaf,
    Nullable,
    Num,
    Obj,
    Rule,
    Str,
    is_int,
    is_json_data,
)
from mqme_bench.metrics import RewardMetrics
from mqme_bench.provenance import HARDWARE_KEYS, MethodFile
from mqme_bench.provenance import git_state as git_state
from mqme_bench.provenance import hardware_info as hardware_info
from mqme_bench.provenance import installed_commit as installed_commit
from mqme_bench.provenance import method_file_info as method_file_info
from mqme_bench.provenance import package_checkout as package_checkout

SCHEMA_VERSION: Final = 2
CONFIG_COUNTS: Final = {
    "total_steps": 1, "learning_starts": 0, "buffer_size": 1, "batch_size": 1, "target_update_interval": 1,
    "frame_stack": 1, "n_envs": 1, "gradient_steps": 1, "eval_every": 1, "eval_episodes": 1, "checkpoint_every": 1,
}  # fmt: skip
"""The protocol config's integer fields and their least values: where a config has one, it is an int up to
``MAX_CONFIG_COUNT`` (a results file is data; ``range``, plots and tables are built from these)."""
MAX_CONFIG_COUNT: Final = 10**9
MAX_EVALUATIONS: Final = 10_000
"""Most evaluations after step 0 a config may ask for (``total_steps // eval_every``; the paper config has 100)."""
READABLE_VERSIONS: Final = (1, 2)
STATUSES: Final = ("running", "finished")
STAGES: Final = ("reward", "rl")
REWARD_KINDS: Final = ("ground_truth", "learned", "none")
DATASET_ROLES: Final = ("train", "goal_set", "test_demos")
NAME_PATTERN: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
SHA256_PATTERN: Final = re.compile(r"^[0-9a-f]{64}$")


class ResultsError(ValueError):
    """A results document does not match the schema; the message lists every problem."""


@dataclass(frozen=True)
class EvalPoint:
    """One evaluation: ``step`` env steps into training, ``eval_score`` in [0, 1], ``eval_return`` >= 0."""

    step: int
    eval_score: float
    eval_return: float


@dataclass(frozen=True)
class LabelsUsed:
    """One kind of label a method consumed: ``type`` (e.g. ``"preferences"``), how many, and the labeler's params."""

    type: str
    count: int
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", jsonable(self.params))  # non-finite floats become strings

    @classmethod
    def of(cls, type: str, labels: Any) -> LabelsUsed:
        """From a labeler's output: its ``n_labels`` (each output's docstring says what one label is) and ``params``.

        Never ``len()``: ``quality_buckets``'s output holds a few buckets of hundreds of ratings. A
        labeler's output of one's own without ``n_labels`` is a ``TypeError`` saying so.
        """
        if not hasattr(labels, "n_labels"):
            kind = labels.__class__.__name__
            raise TypeError(f"a labeler's output records its own label count: {kind} has no n_labels "
                            "(how many labels it holds; mqme_bench.data.labels' outputs show how)")  # fmt: skip
        return cls(type=type, count=int(labels.n_labels), params=labels.params)


def jsonable(value: Any) -> Any:
    """``value`` as strict JSON data: tuples -> lists, numpy scalars -> Python, inf/nan -> ``"inf"``/``"nan"``."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


@dataclass(frozen=True)
class RewardInfo:
    """The reward a run used: its kind, its frame size in pixels and, for a learned reward, how it was learned.

    ``artefact_sha256`` names the reward artefact file (``mqme_bench.rewards``); the learning
    cost is ``learning_wall_time_s`` seconds and ``learning_images`` images through the model.
    """

    kind: str
    frame_size: int | None = None
    artefact_sha256: str | None = None
    learning_wall_time_s: float | None = None
    learning_images: int | None = None


@dataclass(frozen=True)
class DatasetUsed:
    """A dataset a run used, by ``id`` (``name-vN``) and ``role`` (one of ``DATASET_ROLES``)."""

    id: str
    role: str

    @property
    def version(self) -> int:
        return _version(self.id)


@dataclass(frozen=True)
class Result:
    """A run's result; ``to_dict()`` is the JSON document of the module docstring, attribute for key."""

    method: str
    config: dict[str, Any]
    embodiment: str
    seed: int
    reward: RewardInfo
    curve: tuple[EvalPoint, ...]
    wall_time_s: float
    hardware: dict[str, Any]
    stage: str = "rl"
    status: str = "finished"
    datasets: tuple[DatasetUsed, ...] = ()
    labels: tuple[LabelsUsed, ...] = ()
    method_file: MethodFile | None = None
    method_args: dict[str, Any] = field(default_factory=dict)
    reward_metrics: RewardMetrics | None = None
    resumed_at: tuple[int, ...] = ()
    package_version: str = mqme_bench.__version__
    git_commit: str | None = None
    git_dirty: bool | None = None
    created: str = ""  # ISO 8601; empty = now

    def __post_init__(self) -> None:
        # Hold exactly what the JSON holds, so a result equals itself read back.
        object.__setattr__(self, "config", jsonable(self.config))
        object.__setattr__(self, "hardware", jsonable(self.hardware))
        object.__setattr__(self, "method_args", jsonable(self.method_args))
        if not self.created:
            object.__setattr__(self, "created", datetime.now(UTC).isoformat(timespec="seconds"))

    @property
    def final(self) -> EvalPoint | None:
        return self.curve[-1] if self.curve else None

    def dataset(self, role: str) -> str | None:
        """The id of the dataset used in ``role``, or None."""
        return next((d.id for d in self.datasets if d.role == role), None)

    def to_dict(self) -> dict[str, Any]:
        final = self.final
        return {
            "schema_version": SCHEMA_VERSION,
            "status": self.status,
            "method": self.method,
            "stage": self.stage,
            "config": self.config,
            "embodiment": self.embodiment,
            "seed": self.seed,
            "reward": asdict(self.reward),
            "datasets": [{"id": d.id, "version": d.version, "role": d.role} for d in self.datasets],
            "labels": [jsonable(asdict(lb)) for lb in self.labels],
            "method_file": None if self.method_file is None else asdict(self.method_file),
            "method_args": self.method_args,
            "package_version": self.package_version,
            "git_commit": self.git_commit,
            "git_dirty": self.git_dirty,
            "curve": [asdict(p) for p in self.curve],
            "final": None if final is None else asdict(final),
            "reward_metrics": None if self.reward_metrics is None else asdict(self.reward_metrics),
            "wall_time_s": self.wall_time_s,
            "resumed_at": list(self.resumed_at),
            "hardware": self.hardware,
            "created": self.created,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "result") -> Result:
        """Validate ``data`` (``ResultsError`` naming ``source``; version 1 is upgraded first) and build the result."""
        validate(data, source)
        data = upgrade(data, source)
        metrics, method_file = data["reward_metrics"], data["method_file"]
        return cls(
            method=data["method"],
            stage=data["stage"],
            config=dict(data["config"]),
            embodiment=data["embodiment"],
            seed=data["seed"],
            reward=RewardInfo(**data["reward"]),
            curve=tuple(EvalPoint(**p) for p in data["curve"]),
            wall_time_s=float(data["wall_time_s"]),
            hardware=dict(data["hardware"]),
            status=data["status"],
            datasets=tuple(DatasetUsed(d["id"], d["role"]) for d in data["datasets"]),
            labels=tuple(LabelsUsed(**lb) for lb in data["labels"]),
            method_file=None if method_file is None else MethodFile(**method_file),
            method_args=dict(data["method_args"]),
            reward_metrics=None if metrics is None else RewardMetrics(**metrics),
            resumed_at=tuple(data["resumed_at"]),
            package_version=data["package_version"],
            git_commit=data["git_commit"],
            git_dirty=data["git_dirty"],
            created=data["created"],
        )


def _version(dataset_id: str) -> int:
    return int(dataset_id.rsplit("-v", 1)[1])


def upgrade(data: Any, source: str = "result") -> Any:
    """A version 1 document as version 2 (a new dict); any other input is returned as it is.

    Version 1 results predate the provenance rules: ``validate`` does not require of them what
    version 1 could not record.
    """
    if not isinstance(data, Mapping) or data.get("schema_version") != 1:
        return data
    out = {k: v for k, v in data.items() if k != "dataset"}
    dataset = data.get("dataset")
    reward = data.get("reward")
    if isinstance(reward, Mapping):
        reward = {"artefact_sha256": None, "learning_wall_time_s": None, "learning_images": None, **reward}
    datasets = [{**dataset, "role": "train"}] if isinstance(dataset, Mapping) else []
    extra = {"stage": "rl", "reward": reward, "datasets": datasets, "method_file": None, "method_args": {}}
    return {**out, **extra, "schema_version": 2}


# ---- the schema: one declaration, checked here and written as JSON Schema (leaderboard.schema) ----


def _increasing_steps(curve: list[dict[str, Any]]) -> list[tuple[str, str]]:
    out, last = [], -1
    for k, point in enumerate(curve):
        if point["step"] <= last:
            out.append((f"[{k}].step", f"must be greater than the previous step {last}, got {point['step']}"))
        last = point["step"]
    return out


def _evaluations(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    total, every = config.get("total_steps"), config.get("eval_every")
    if total is None or every is None or not 1 <= every <= total or total // every <= MAX_EVALUATIONS:
        return []
    return [("eval_every", f"{total:,} total_steps evaluated every {every:,} steps is {total // every + 1:,} "
                           f"evaluations; a result holds at most {MAX_EVALUATIONS + 1:,}")]  # fmt: skip


def _version_of_id(dataset: Mapping[str, Any]) -> list[tuple[str, str]]:
    want = _version(dataset["id"])
    return (
        []
        if dataset["version"] == want
        else [("version", f"must be {want} (the id's version), got {dataset['version']!r}")]
    )


def _final_is_last(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    last = data["curve"][-1] if data["curve"] else None
    return [] if data["final"] == last else [("final", f"must be the last curve point {last!r}, got {data['final']!r}")]


def _real_time(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    try:
        datetime.fromisoformat(data["created"])
    except ValueError:
        return [("created", f"must be an ISO 8601 time, got {data['created']!r}")]
    return []


def _reward_stage(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    if data["stage"] != "reward":
        return []
    kind, curve = data["reward"]["kind"], data["curve"]
    out = [] if kind == "learned" else [("reward.kind", f"must be 'learned' in a reward-stage result, got {kind!r}")]
    if curve:
        out.append(("curve", f"must be empty in a reward-stage result (no policy is trained), got {curve!r}"))
    return out


def _finished_rl(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    if data["stage"] == "rl" and data["status"] == "finished" and not data["curve"]:
        return [("curve", "a finished result needs at least one evaluation")]
    return []


def _learned_provenance(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    if data["reward"]["kind"] != "learned":
        return []
    roles, out = {d["role"] for d in data["datasets"]}, []
    if "train" not in roles:
        out.append(("datasets", "a learned reward must name the dataset it was learned from (role 'train')"))
    if not data["labels"]:
        out.append(("labels", "a learned reward must record the labels it consumed"))
    if data["reward_metrics"] is None or "test_demos" not in roles:
        out.append(("reward_metrics", "a learned reward must be scored on the held-out test demos (role 'test_demos')"))
    return out


def _unscored(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    kind = data["reward"]["kind"]
    if kind == "learned" or data["reward_metrics"] is None:
        return []
    return [("reward_metrics", f"must be null for a {kind} reward (only a learned reward is scored)")]


def _when(conditions: Mapping[str, Any], then: Mapping[str, Any]) -> dict[str, Any]:
    """JSON Schema: ``then`` (properties' schemas) applies where every key of ``conditions`` has its schema."""
    return {"if": {"properties": dict(conditions), "required": list(conditions)}, "then": {"properties": dict(then)}}


def _role(role: str) -> dict[str, Any]:
    return {"contains": {"properties": {"role": {"const": role}}}}


MAX_SEED_VALUE: Final = 2**63 - 1
ISO_TIME: Final = r"^[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,6})?(Z|[+-][0-9]{2}:[0-9]{2})$"
"""``created``: a date and a time to the second (fraction optional), with its UTC offset."""
_BOUNDED_METRICS: Final = {"kendall_tau": (-1, 1), "pairwise_accuracy": (0, 1), "progress_correlation": (-1, 1)}
_POINT: Final = Obj({"step": Int(0), "eval_score": Num(0, 1), "eval_return": Num(0)})
_NAME: Final = NAME_PATTERN.pattern
_LEARNED: Final = {"properties": {"kind": {"const": "learned"}}}
_NOT_LEARNED: Final = {"properties": {"kind": {"not": {"const": "learned"}}}}
_CONFIG: Final = Obj(
    {"name": Str("a name like 'quick'", _NAME), **{k: Int(lo, MAX_CONFIG_COUNT) for k, lo in CONFIG_COUNTS.items()}},
    required=("name",),
    extra=Leaf(
        "a JSON scalar or list",
        lambda v: is_json_data(v) and not isinstance(v, Mapping),
        {"type": ["number", "string", "boolean", "array", "null"]},
    ),
    rules=(Rule(("total_steps", "eval_every"), f"at most {MAX_EVALUATIONS:,} evaluations after step 0", _evaluations),),
)
_REWARD: Final = Obj(
    {
        "kind": Enum(REWARD_KINDS),
        "frame_size": Nullable(Int(8)),
        "artefact_sha256": Nullable(Str("a sha256 hex digest", SHA256_PATTERN.pattern)),
        "learning_wall_time_s": Nullable(Num(0)),
        "learning_images": Nullable(Int(0)),
    }
)
_DATASET: Final = Obj(
    {"id": Str("an id like 'x-v0'", ID_PATTERN.pattern), "version": Int(0), "role": Enum(DATASET_ROLES)},
    rules=(Rule(("id", "version"), "version is the id's (x-v3: 3)", _version_of_id),),
)
_LABELS: Final = Obj(
    {
        "type": Str("a name like 'preferences' (letters, digits, _ . + -)", _NAME),
        "count": Int(0),
        "params": JsonObject("an object of strict JSON data"),
    }
)
_METHOD_FILE: Final = Obj(
    {
        "path": Str("a path", min_length=1),
        "sha256": Str("a sha256 digest", SHA256_PATTERN.pattern),
        "git_clean": Nullable(Bool()),
    }
)
_METRICS: Final = Obj(
    {
        f.name: Nullable(Num(*_BOUNDED_METRICS[f.name])) if f.name in _BOUNDED_METRICS else Int(0)
        for f in fields(RewardMetrics)
    }
)
LEARNED_PROVENANCE: Final = Rule(
    ("reward", "datasets", "labels", "reward_metrics"),
    "a learned reward names its 'train' dataset and its labels, and is scored on 'test_demos'",
    _learned_provenance,
    _when(
        {"reward": _LEARNED},
        {
            "datasets": {"allOf": [_role("train"), _role("test_demos")]},
            "labels": {"minItems": 1},
            "reward_metrics": {"type": "object"},
        },
    ),
)
RESULT: Final = Obj(
    {
        "schema_version": Const(SCHEMA_VERSION),
        "status": Enum(STATUSES),
        "method": Str("a name like 'gt_sac'", _NAME),
        "stage": Enum(STAGES),
        "config": _CONFIG,
        "embodiment": Enum(tuple(EMBODIMENTS), f"one of {sorted(EMBODIMENTS)}"),
        "seed": Int(0, MAX_SEED_VALUE),
        "reward": _REWARD,
        "datasets": Arr(_DATASET),
        "labels": Arr(_LABELS),
        "method_file": Nullable(_METHOD_FILE),
        "method_args": JsonObject(),
        "package_version": Str("a string"),
        "git_commit": Nullable(Str("a sha", r"^[0-9a-f]{40}$")),
        "git_dirty": Nullable(Bool()),
        "curve": Arr(_POINT, rules=(Rule((), "steps increase", _increasing_steps),)),
        "final": Nullable(_POINT),
        "reward_metrics": Nullable(_METRICS),
        "wall_time_s": Num(0),
        "resumed_at": Arr(Int(0)),
        "hardware": Obj({k: Json() for k in HARDWARE_KEYS}),
        "created": Str("an ISO 8601 time", ISO_TIME),
    },
    rules=(
        Rule(("curve", "final"), "final is the last curve point (null if the curve is empty)", _final_is_last),
        Rule(("created",), "created is a real time (no month 13)", _real_time),
        Rule(
            ("stage", "reward", "curve"),
            "a reward-stage result has a learned reward and no curve",
            _reward_stage,
            _when({"stage": {"const": "reward"}}, {"reward": _LEARNED, "curve": {"maxItems": 0}}),
        ),
        Rule(
            ("stage", "status", "curve"),
            "a finished RL result has an evaluation",
            _finished_rl,
            _when({"stage": {"const": "rl"}, "status": {"const": "finished"}}, {"curve": {"minItems": 1}}),
        ),
        LEARNED_PROVENANCE,
        Rule(
            ("reward", "reward_metrics"),
            "only a learned reward has reward_metrics",
            _unscored,
            _when({"reward": _NOT_LEARNED}, {"reward_metrics": {"type": "null"}}),
        ),
    ),
)
"""The results document of schema version ``SCHEMA_VERSION`` (the module docstring's table, key for key)."""
_RESULT_V1: Final = replace(RESULT, rules=tuple(r for r in RESULT.rules if r is not LEARNED_PROVENANCE))
"""A version 1 document, upgraded: what version 1 could not record (provenance) is not asked of it."""


def validate(data: Any, source: str = "result") -> None:
    """Check ``data`` against ``RESULT`` (schema version ``SCHEMA_VERSION``); ``ResultsError`` listing every problem.

    Version 1 documents are checked as ``upgrade`` turns them into version 2.
    """
    if not isinstance(data, Mapping):
        raise ResultsError(f"{source}: a result must be a JSON object, got {type(data).__name__}")
    version = data.get("schema_version")
    if not is_int(version) or version not in READABLE_VERSIONS:
        raise ResultsError(
            f"{source}: schema_version is {version!r}; this mqme-bench {mqme_bench.__version__} reads "
            f"{' and '.join(map(str, READABLE_VERSIONS))}"
        )
    problems: list[str] = []
    (RESULT if version >= 2 else _RESULT_V1).check(upgrade(data, source), "", problems)
    if problems:
        raise ResultsError(f"{source} is not a valid result (schema {SCHEMA_VERSION}):\n  " + "\n  ".join(problems))


# ---- reading and writing ---------------------------------------------------------------------


MAX_RESULT_BYTES: Final = 16 * 2**20
"""Largest results file read (a paper-config curve is a few kB)."""
MAX_DEPTH: Final = 32
"""Deepest nesting of JSON objects and lists accepted."""


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [k for k, _ in pairs]
    duplicated = sorted({k for k in keys if keys.count(k) > 1})
    if duplicated:
        raise ValueError(f"duplicate key(s) {duplicated}")
    return dict(pairs)


def _depth(text: str) -> int:
    """The deepest nesting of brackets outside strings (checked before parsing, so no recursion overflows)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def read_bytes(path: str | os.PathLike, max_bytes: int = MAX_RESULT_BYTES, *, follow: bool = True) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; ``ResultsError`` for anything else.

    The file is opened before it is checked (``fstat``), so what is checked is what is read; a
    FIFO or a device is refused without blocking; ``follow=False`` refuses a symbolic link too.
    An I/O error is raised as the ``OSError`` it is.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | (0 if follow else os.O_NOFOLLOW))
    except OSError as err:
        if err.errno == errno.ELOOP and not follow:
            raise ResultsError(f"{path}: is a symbolic link") from None
        raise
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ResultsError(f"{path}: not a regular file")
        if info.st_size > max_bytes:
            raise ResultsError(f"{path}: {info.st_size:,} bytes is more than such a file may hold ({max_bytes:,})")
        raw = f.read(max_bytes + 1)
    if len(raw) > max_bytes:
        raise ResultsError(f"{path}: more than {max_bytes:,} bytes")
    return raw


def loads(raw: bytes, source: str | os.PathLike) -> Any:
    """``raw`` as JSON data: UTF-8, strict JSON, no duplicate keys, bounded depth, every string valid Unicode.

    ``ResultsError`` naming ``source`` otherwise. A lone surrogate (``"\\ud800"``) is valid JSON
    but no text: refused here, so that no later write of the string can fail.
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ResultsError(f"{source}: cannot be read as UTF-8 text ({err})") from err
    if _depth(text) > MAX_DEPTH:
        raise ResultsError(f"{source}: nested deeper than {MAX_DEPTH} levels")
    try:
        data = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except ValueError as err:
        raise ResultsError(f"{source} is not valid JSON: {err}") from err
    try:
        json.dumps(data, ensure_ascii=False).encode("utf-8")
    except UnicodeEncodeError as err:
        bad = err.object[err.start : err.end]
        raise ResultsError(f"{source}: holds a string that is not valid Unicode ({bad!r}: {err.reason})") from None
    return data


def parse_json(path: Path, max_bytes: int = MAX_RESULT_BYTES) -> Any:
    """A JSON file as data: ``read_bytes`` then ``loads``; ``ResultsError`` naming the path (I/O errors too)."""
    try:
        raw = read_bytes(path, max_bytes)
    except OSError as err:
        raise ResultsError(f"{path}: cannot be read ({err.strerror or err})") from err
    return loads(raw, path)


def read_result(path: str | os.PathLike) -> Result:
    """Read and validate a results file; ``ResultsError`` (with the path) if it is not valid."""
    path = Path(path)
    return Result.from_dict(parse_json(path), str(path))


def write_result(result: Result, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Validate ``result`` and write it to ``path`` atomically; returns the path.

    ``FileExistsError`` if ``path`` holds a finished result (or anything that is not a valid
    result) and ``overwrite`` is false; a running result is replaced. One writer per path.
    """
    path = Path(path)
    data = result.to_dict()
    validate(data, f"result for {path}")
    if not overwrite:
        check_writable(path)
    write_atomic(path, (json.dumps(data, indent=2, allow_nan=False) + "\n").encode())
    return path


def check_writable(path: str | os.PathLike) -> None:
    """``FileExistsError`` unless ``path`` is absent or holds a running result (call before a long run)."""
    path = Path(path)
    if not path.exists():
        return
    try:
        status = Result.from_dict(loads(read_bytes(path), path), str(path)).status
    except OSError as err:  # EIO, EACCES: the disk's problem, not the file's; nothing is to be overwritten
        raise OSError(err.errno, f"cannot read {path} ({err.strerror or err}); nothing was changed") from err
    except ResultsError as err:
        raise FileExistsError(f"{path} exists and is not a valid result; remove it or pass overwrite=True") from err
    if status == "finished":
        raise FileExistsError(f"{path} holds a finished result; pass overwrite=True to replace it")
