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

Schema, version 2 (all keys required, no others):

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

``eval_score`` is the mean over evaluation episodes of the final fraction of blocks in the goal
(X-MAGICAL's ``eval_score``, in [0, 1]); ``eval_return`` the mean ground-truth return.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import platform
import re
import stat
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final

import numpy as np

import mqme_bench
from mqme_bench.data.cards import ID_PATTERN
from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.metrics import RewardMetrics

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
HARDWARE_KEYS: Final = ("platform", "python", "cpu", "cpu_count", "device", "gpu", "torch", "torch_threads")
REWARD_KEYS: Final = ("kind", "frame_size", "artefact_sha256", "learning_wall_time_s", "learning_images")
TOP_KEYS: Final = (
    "schema_version",
    "status",
    "method",
    "stage",
    "config",
    "embodiment",
    "seed",
    "reward",
    "datasets",
    "labels",
    "method_file",
    "method_args",
    "package_version",
    "git_commit",
    "git_dirty",
    "curve",
    "final",
    "reward_metrics",
    "wall_time_s",
    "resumed_at",
    "hardware",
    "created",
)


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

        ``len()`` can be the wrong count (``quality_buckets``'s output holds a few buckets of hundreds of
        ratings), so it is read only from an output without ``n_labels``: one label per item.
        """
        count = labels.n_labels if hasattr(labels, "n_labels") else len(labels)
        return cls(type=type, count=count, params=labels.params)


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
class MethodFile:
    """The file that produced a result: ``path``, its ``sha256`` and whether git has it tracked and unmodified."""

    path: str
    sha256: str
    git_clean: bool | None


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


# ---- validation ------------------------------------------------------------------------------


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _is_json_data(v: Any) -> bool:
    if isinstance(v, Mapping):
        return all(isinstance(k, str) and _is_json_data(x) for k, x in v.items())
    if isinstance(v, list):
        return all(_is_json_data(x) for x in v)
    return v is None or isinstance(v, (str, bool)) or _is_num(v)


class _Checker:
    """Collects problems as ``path: message`` lines."""

    def __init__(self) -> None:
        self.problems: list[str] = []

    def fail(self, path: str, message: str) -> None:
        self.problems.append(f"{path}: {message}")

    def keys(self, obj: Any, path: str, required: Sequence[str]) -> bool:
        if not isinstance(obj, Mapping):
            self.fail(path, f"must be an object, got {type(obj).__name__}")
            return False
        missing = [k for k in required if k not in obj]
        unknown = sorted(k for k in obj if k not in required)
        if missing:
            self.fail(path, f"missing key(s) {missing}")
        if unknown:
            self.fail(path, f"unknown key(s) {unknown}")
        return not missing

    def check(self, ok: bool, path: str, want: str, value: Any) -> bool:
        if not ok:
            self.fail(path, f"must be {want}, got {value!r}")
        return ok


def _check_curve(c: _Checker, curve: Any) -> None:
    if not c.check(isinstance(curve, list), "curve", "a list", curve):
        return
    last = -1
    for k, point in enumerate(curve):
        path = f"curve[{k}]"
        if not c.keys(point, path, ("step", "eval_score", "eval_return")):
            continue
        step, score, ret = point["step"], point["eval_score"], point["eval_return"]
        if c.check(_is_int(step) and step >= 0, f"{path}.step", "an int >= 0", step):
            c.check(step > last, f"{path}.step", f"greater than the previous step {last}", step)
            last = step
        c.check(_is_num(score) and 0 <= score <= 1, f"{path}.eval_score", "a number in [0, 1]", score)
        c.check(_is_num(ret) and ret >= 0, f"{path}.eval_return", "a number >= 0", ret)


def _check_metrics(c: _Checker, metrics: Any) -> None:
    names = [f.name for f in fields(RewardMetrics)]
    if metrics is None or not c.keys(metrics, "reward_metrics", names):
        return
    bounds = {"kendall_tau": (-1, 1), "pairwise_accuracy": (0, 1), "progress_correlation": (-1, 1)}
    for name in names:
        v, path = metrics[name], f"reward_metrics.{name}"
        if name in bounds:
            lo, hi = bounds[name]
            c.check(v is None or (_is_num(v) and lo <= v <= hi), path, f"null or a number in [{lo}, {hi}]", v)
        else:
            c.check(_is_int(v) and v >= 0, path, "an int >= 0", v)


def _check_config_counts(c: _Checker, config: Mapping[str, Any]) -> None:
    """The config's counts (``CONFIG_COUNTS``) where present, and at most ``MAX_EVALUATIONS`` evaluations."""
    for key, lo in CONFIG_COUNTS.items():
        if key in config:
            v, want = config[key], f"an int in [{lo}, {MAX_CONFIG_COUNT:,}]"
            c.check(_is_int(v) and lo <= v <= MAX_CONFIG_COUNT, f"config.{key}", want, v)
    total, every = config.get("total_steps"), config.get("eval_every")
    if _is_int(total) and _is_int(every) and 1 <= every <= total and total // every > MAX_EVALUATIONS:
        c.fail("config.eval_every", f"{total:,} total_steps evaluated every {every:,} steps is {total // every + 1:,} "
                                    f"evaluations; a result holds at most {MAX_EVALUATIONS + 1:,}")  # fmt: skip


def _check_reward(c: _Checker, reward: Any) -> None:
    if not c.keys(reward, "reward", REWARD_KEYS):
        return
    c.check(reward["kind"] in REWARD_KINDS, "reward.kind", f"one of {list(REWARD_KINDS)}", reward["kind"])
    size = reward["frame_size"]
    c.check(size is None or (_is_int(size) and size >= 8), "reward.frame_size", "null or an int >= 8", size)
    sha = reward["artefact_sha256"]
    ok = sha is None or (isinstance(sha, str) and bool(SHA256_PATTERN.match(sha)))
    c.check(ok, "reward.artefact_sha256", "null or a sha256 hex digest", sha)
    wall, images = reward["learning_wall_time_s"], reward["learning_images"]
    c.check(wall is None or (_is_num(wall) and wall >= 0), "reward.learning_wall_time_s", "null or >= 0", wall)
    c.check(images is None or (_is_int(images) and images >= 0), "reward.learning_images", "null or >= 0", images)


def _check_datasets(c: _Checker, datasets: Any) -> list[str]:
    """The roles present; every entry checked."""
    roles: list[str] = []
    if not c.check(isinstance(datasets, list), "datasets", "a list", datasets):
        return roles
    for k, d in enumerate(datasets):
        path = f"datasets[{k}]"
        if not c.keys(d, path, ("id", "version", "role")):
            continue
        ds_id = d["id"]
        if c.check(isinstance(ds_id, str) and bool(ID_PATTERN.match(ds_id)), f"{path}.id", "an id like 'x-v0'", ds_id):
            want = _version(ds_id)
            c.check(d["version"] == want, f"{path}.version", f"{want} (the id's version)", d["version"])
        if c.check(d["role"] in DATASET_ROLES, f"{path}.role", f"one of {list(DATASET_ROLES)}", d["role"]):
            roles.append(d["role"])
    return roles


def _check_labels(c: _Checker, labels: Any) -> None:
    if not c.check(isinstance(labels, list), "labels", "a list", labels):
        return
    for k, lb in enumerate(labels):
        if c.keys(lb, f"labels[{k}]", ("type", "count", "params")):
            ok = isinstance(lb["type"], str) and bool(NAME_PATTERN.match(lb["type"]))
            c.check(ok, f"labels[{k}].type", "a name like 'preferences' (letters, digits, _ . + -)", lb["type"])
            c.check(_is_int(lb["count"]) and lb["count"] >= 0, f"labels[{k}].count", "an int >= 0", lb["count"])
            c.check(isinstance(lb["params"], Mapping), f"labels[{k}].params", "an object", lb["params"])
            c.check(_is_json_data(lb["params"]), f"labels[{k}].params", "strict JSON data", lb["params"])


def _check_method_file(c: _Checker, method_file: Any) -> None:
    if method_file is None or not c.keys(method_file, "method_file", ("path", "sha256", "git_clean")):
        return
    path, sha, clean = method_file["path"], method_file["sha256"], method_file["git_clean"]
    c.check(isinstance(path, str) and path != "", "method_file.path", "a path", path)
    c.check(isinstance(sha, str) and bool(SHA256_PATTERN.match(sha)), "method_file.sha256", "a sha256 digest", sha)
    c.check(clean in (None, True, False), "method_file.git_clean", "null or a bool", clean)


def _check_stage(c: _Checker, data: Mapping[str, Any], roles: list[str], provenance: bool) -> None:
    get = data.get
    stage, curve, reward = get("stage"), get("curve"), get("reward")
    kind = reward.get("kind") if isinstance(reward, Mapping) else None
    if not c.check(stage in STAGES, "stage", f"one of {list(STAGES)}", stage):
        return
    if stage == "reward":
        c.check(kind == "learned", "reward.kind", "'learned' in a reward-stage result", kind)
        c.check(curve == [], "curve", "empty in a reward-stage result (no policy is trained)", curve)
    elif get("status") == "finished" and not (isinstance(curve, list) and curve):
        c.fail("curve", "a finished result needs at least one evaluation")
    if kind == "learned" and provenance:
        if "train" not in roles:
            c.fail("datasets", "a learned reward must name the dataset it was learned from (role 'train')")
        if not get("labels"):
            c.fail("labels", "a learned reward must record the labels it consumed")
        if get("reward_metrics") is None or "test_demos" not in roles:
            c.fail("reward_metrics", "a learned reward must be scored on the held-out test demos (role 'test_demos')")
    elif kind != "learned" and get("reward_metrics") is not None:
        c.fail("reward_metrics", f"must be null for a {kind} reward (only a learned reward is scored)")


def validate(data: Any, source: str = "result") -> None:
    """Check ``data`` against schema version ``SCHEMA_VERSION``; ``ResultsError`` listing every problem.

    Version 1 documents are checked as ``upgrade`` turns them into version 2.
    """
    c = _Checker()
    if not isinstance(data, Mapping):
        raise ResultsError(f"{source}: a result must be a JSON object, got {type(data).__name__}")
    version = data.get("schema_version")
    if not _is_int(version) or version not in READABLE_VERSIONS:
        raise ResultsError(
            f"{source}: schema_version is {version!r}; this mqme-bench {mqme_bench.__version__} reads "
            f"{' and '.join(map(str, READABLE_VERSIONS))}"
        )
    provenance = version >= 2
    data = upgrade(data, source)
    complete = c.keys(data, "(top level)", TOP_KEYS)
    get = data.get
    c.check(get("status") in STATUSES, "status", f"one of {list(STATUSES)}", get("status"))
    method = get("method")
    c.check(isinstance(method, str) and bool(NAME_PATTERN.match(method)), "method", "a name like 'gt_sac'", method)
    config = get("config")
    if c.check(isinstance(config, Mapping), "config", "an object", config):
        name = config.get("name")
        c.check(isinstance(name, str) and bool(NAME_PATTERN.match(name)), "config.name", "a name like 'quick'", name)
        for k, v in config.items():
            c.check(_is_json_data(v) and not isinstance(v, Mapping), f"config.{k}", "a JSON scalar or list", v)
        _check_config_counts(c, config)
    emb = get("embodiment")
    c.check(isinstance(emb, str) and emb in EMBODIMENTS, "embodiment", f"one of {sorted(EMBODIMENTS)}", emb)
    seed = get("seed")
    c.check(_is_int(seed) and 0 <= seed <= MAX_SEED_VALUE, "seed", f"an int in [0, {MAX_SEED_VALUE}]", seed)
    _check_reward(c, get("reward"))
    roles = _check_datasets(c, get("datasets"))
    _check_labels(c, get("labels"))
    _check_method_file(c, get("method_file"))
    args = get("method_args")
    c.check(isinstance(args, Mapping) and _is_json_data(args), "method_args", "an object of JSON data", args)
    c.check(isinstance(get("package_version"), str), "package_version", "a string", get("package_version"))
    commit = get("git_commit")
    c.check(commit is None or bool(re.fullmatch(r"[0-9a-f]{40}", str(commit))), "git_commit", "null or a sha", commit)
    c.check(get("git_dirty") in (None, True, False), "git_dirty", "null or a bool", get("git_dirty"))
    _check_curve(c, get("curve"))
    curve, final = get("curve"), get("final")
    last = curve[-1] if isinstance(curve, list) and curve else None
    c.check(final == last, "final", f"the last curve point {last!r}", final)
    _check_metrics(c, get("reward_metrics"))
    _check_stage(c, data, roles, provenance)
    wall = get("wall_time_s")
    c.check(_is_num(wall) and wall >= 0, "wall_time_s", "a number >= 0", wall)
    resumed = get("resumed_at")
    ok = isinstance(resumed, list) and all(_is_int(s) and s >= 0 for s in resumed)
    c.check(ok, "resumed_at", "a list of ints >= 0", resumed)
    hardware = get("hardware")
    if c.keys(hardware, "hardware", HARDWARE_KEYS):
        c.check(_is_json_data(hardware), "hardware", "strict JSON data", hardware)
    created = get("created")
    try:
        datetime.fromisoformat(created)
    except (TypeError, ValueError):
        c.fail("created", f"must be an ISO 8601 time, got {created!r}")
    if c.problems or not complete:
        raise ResultsError(f"{source} is not a valid result (schema {SCHEMA_VERSION}):\n  " + "\n  ".join(c.problems))


# ---- reading and writing ---------------------------------------------------------------------


MAX_RESULT_BYTES: Final = 16 * 2**20
"""Largest results file read (a paper-config curve is a few kB)."""
MAX_DEPTH: Final = 32
"""Deepest nesting of JSON objects and lists accepted."""
MAX_SEED_VALUE: Final = 2**63 - 1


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


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, sync it, then rename it over ``path``.

    A reader never sees half a file; a link at ``path`` is replaced, never written through; the
    file gets the umask's permissions (``mkstemp`` alone makes 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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


# ---- provenance ------------------------------------------------------------------------------


def package_checkout() -> Path | None:
    """The root of the mqme-bench source checkout this package runs from, or None (an installed release).

    It is the folder above the ``mqme_bench`` package when that folder holds this project's
    ``pyproject.toml`` and a ``.git``: a virtual environment or a dependency inside someone
    else's repository never makes that repository's commit ours.
    """
    root = Path(__file__).resolve().parent.parent
    try:
        if (root / ".git").exists() and 'name = "mqme-bench"' in (root / "pyproject.toml").read_text():
            return root
    except OSError:
        pass
    return None


def _git(root: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=10)
    return done.stdout


def installed_commit() -> str | None:
    """The commit pip recorded for an install from a git URL (``direct_url.json``'s ``vcs_info``), or None."""
    from importlib import metadata

    try:
        text = metadata.distribution("mqme-bench").read_text("direct_url.json")
        commit = json.loads(text or "{}").get("vcs_info", {}).get("commit_id")
    except (metadata.PackageNotFoundError, ValueError, AttributeError):
        return None
    return commit if isinstance(commit, str) and re.fullmatch(r"[0-9a-f]{40}", commit) else None


def git_state(root: str | os.PathLike | None = None) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the mqme-bench source this package runs from; (None, None) if unknown.

    From a checkout (default: ``package_checkout()``): its HEAD, and dirty if it has uncommitted
    changes or untracked files that are not ignored (other than ``ATOMIC_TEMP``'s). From an install
    out of a git URL: the commit pip recorded (``installed_commit``), not dirty. A release install records None: its
    ``package_version`` names it.
    """
    folder = Path(root) if root is not None else package_checkout()
    if folder is None:
        commit = installed_commit() if root is None else None
        return (commit, False) if commit is not None else (None, None)
    try:
        commit = _git(folder, "rev-parse", "HEAD").strip()
        status = _git(folder, "status", "--porcelain", "--untracked-files=normal")
    except (OSError, subprocess.SubprocessError):
        return None, None
    changes = [line for line in status.splitlines() if line.strip() and not ATOMIC_TEMP.fullmatch(line)]
    return commit, bool(changes)


ATOMIC_TEMP: Final = re.compile(r'\?\? "?(?:.*/)?\.[^/]+\.[A-Za-z0-9_]{8}\.tmp"?')
"""``git status --porcelain`` of an untracked temporary file ``write_atomic`` left when killed mid-write.

Such a file is no part of the source (a leaderboard build removes those in its folders, a run those
in its run folder), so it does not make a checkout dirty.
"""


def method_file_info(path: str | os.PathLike) -> MethodFile:
    """The sha256 of ``path`` and whether it is tracked and unmodified in the package checkout (None outside it)."""
    path = Path(path).resolve()
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    root = package_checkout()
    if root is None or not path.is_relative_to(root):
        return MethodFile(path=path.name, sha256=sha, git_clean=None)
    rel = str(path.relative_to(root))
    try:
        tracked = _git(root, "ls-files", "--", rel).strip() == rel
        changed = _git(root, "status", "--porcelain", "--", rel).strip() != ""
    except (OSError, subprocess.SubprocessError):
        return MethodFile(path=rel, sha256=sha, git_clean=None)
    return MethodFile(path=rel, sha256=sha, git_clean=tracked and not changed)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware_info(device: str = "cpu") -> dict[str, Any]:
    """What ran a job: OS, Python, CPU model and usable cores, torch version and threads, device, GPU.

    torch is optional: without it ``torch`` and ``torch_threads`` are null.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 0
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu": _cpu_name(),
        "cpu_count": cores,
        "device": device,
        "gpu": None,
        "torch": None,
        "torch_threads": None,
    }
    try:
        import torch
    except ImportError:
        return info
    info["torch"], info["torch_threads"] = torch.__version__, torch.get_num_threads()
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info
