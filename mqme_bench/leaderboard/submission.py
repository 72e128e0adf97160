"""Submission folders: the layout, the manifest, and the validation every submission passes before it is counted.

A submission is one method on one protocol config and held-out embodiment, over ``SEEDS``
seeds, in a folder of plain files::

    <method>__<embodiment>__<config>/
        manifest.json          who made it and how (``Manifest``)
        seed0/result.json      the RL-stage results file of seed 0 (``mqme_bench.results``)
        seed0/reward.onnx      the reward artefact seed 0 trained on (learned rewards only)
        seed1/ ...

``validate(folder)`` treats the folder as untrusted: files are only parsed as JSON with size
and depth limits and artefacts only opened through ``mqme_bench.rewards.load_reward`` (ONNX,
checksummed); nothing is unpickled or executed, and symbolic links, devices and unexpected
files are refused. It checks every results file against the schema, exactly ``SEEDS``
distinct seeds that match their folders, one method, config, held-out embodiment and set of
dataset versions, that no label came from the held-out embodiment, that each curve has every
evaluation the config asks for and ``final`` is its last point, that each artefact is the one
its result names, and (``rescore=True``) recomputes the reward metrics from each artefact on
the held-out test demos. Every problem is reported, each with the file it is in.

Manifest, version 1 (all keys required, no others):

| key | type | content |
|---|---|---|
| ``manifest_version`` | int | 1 |
| ``method`` | str | the method name every result carries |
| ``description`` | str | one paragraph: what the method learns from and how (at most 2,000 characters) |
| ``code_url`` | str | where the code lives: a URL, or a path in this repository |
| ``method_file`` | object | ``path`` and ``sha256`` of the file that produced every result |
| ``command`` | str | the command that produced each seed, ``{seed}`` standing for the seed |
"""

from __future__ import annotations

import ast
import hashlib
import json
import math
import os
import re
import tarfile
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

from mqme_bench import results
from mqme_bench.results import Result, ResultsError

SUBMISSIONS_DIR: Final = Path("leaderboard") / "submissions"
MANIFEST_FILE: Final = "manifest.json"
RESULT_FILE: Final = "result.json"
ARTEFACT_FILE: Final = "reward.onnx"
MANIFEST_VERSION: Final = 1
SEEDS: Final = 5
"""Seeds a submission must hold: the paper's protocol (5 seeds per method)."""
MAX_MANIFEST_BYTES: Final = 64 * 2**10
MAX_RESULT_BYTES: Final = 4 * 2**20
"""A 50k-step quick run's results file is about 10 KB; a paper run's with 50 evaluations about 20 KB."""
MAX_ARTEFACT_BYTES: Final = 128 * 2**20
"""A quick-config artefact is under 4 MB, the paper config's ResNet18 45 MB."""
MAX_DESCRIPTION: Final = 2000
METRIC_TOLERANCE: Final = 1e-4
"""Recomputed reward metrics must agree with the stored ones to this (ONNX round-off across CPUs)."""
SEED_DIR: Final = re.compile(r"^seed(0|[1-9][0-9]{0,2})$")
MANIFEST_KEYS: Final = ("manifest_version", "method", "description", "code_url", "method_file", "command")


class SubmissionError(ValueError):
    """A submission folder is not valid; ``problems`` lists each, with the file it is in."""

    def __init__(self, folder: Path, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        listed = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{folder} is not a valid submission ({len(self.problems)} problems):\n{listed}")


@dataclass(frozen=True)
class Manifest:
    """Who made a submission and how; see the module docstring for the fields."""

    method: str
    description: str
    code_url: str
    method_file: dict[str, str]
    command: str
    manifest_version: int = MANIFEST_VERSION

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        return {k: data[k] for k in MANIFEST_KEYS}


@dataclass(frozen=True)
class Submission:
    """A validated submission: its folder, manifest and results by seed (artefact paths beside them)."""

    folder: Path
    manifest: Manifest
    results: dict[int, Result]

    @property
    def method(self) -> str:
        return self.manifest.method

    @property
    def first(self) -> Result:
        return self.results[min(self.results)]


def folder_name(method: str, embodiment: str, config: str) -> str:
    """``<method>__<embodiment>__<config>``: where a submission lives under ``leaderboard/submissions/``."""
    return f"{method}__{embodiment}__{config}"


def seed_finished(root: str | os.PathLike, method: str, embodiment: str, config: str, seed: int) -> bool:
    """Whether ``root`` holds a finished RL result for this seed (a sweep skips it)."""
    path = Path(root) / folder_name(method, embodiment, config) / f"seed{seed}" / RESULT_FILE
    try:
        result = results.read_result(path)
    except (OSError, ResultsError):
        return False
    return result.status == "finished" and result.stage == "rl"


def describe(method_file: Path) -> str:
    """The first paragraph of a method file's docstring (read with ``ast``, never imported)."""
    doc = ast.get_docstring(ast.parse(method_file.read_text()))
    return " ".join((doc or method_file.stem).split("\n\n")[0].split())


def manifest_for(method: str, method_file: Path, command: str, repo: Path, description: str | None = None) -> Manifest:
    """The manifest of a benchmark method run from ``repo`` (its code is the file in this repository)."""
    rel = method_file.resolve().relative_to(repo.resolve()).as_posix()
    digest = hashlib.sha256(method_file.read_bytes()).hexdigest()
    return Manifest(method, description or describe(method_file), rel, {"path": rel, "sha256": digest}, command)


def manifest_json(manifest: Manifest) -> bytes:
    return (json.dumps(manifest.to_dict(), indent=2) + "\n").encode()


def file_seed(
    root: str | os.PathLike,
    method: str,
    embodiment: str,
    config: str,
    seed: int,
    files: Mapping[str, bytes],
    *,
    command: Sequence[str],
    repo: Path,
) -> list[Path]:
    """Write one finished seed's files into its submission folder (and the manifest, if absent); the paths written.

    ``command`` is the method's command line with ``"{seed}"`` for the seed.
    """
    folder = Path(root) / folder_name(method, embodiment, config)
    written = []
    manifest_path = folder / MANIFEST_FILE
    if not manifest_path.is_file():
        manifest = manifest_for(method, repo / command[1], " ".join(command), repo, DESCRIPTIONS.get(method))
        results.write_atomic(manifest_path, manifest_json(manifest))
        written.append(manifest_path)
    for name, data in files.items():
        path = folder / f"seed{seed}" / name
        results.write_atomic(path, data)
        written.append(path)
    return written


DESCRIPTIONS: Final = {
    "random": "The uniform-random policy on the protocol's evaluation episodes: the zero of normalised scores. "
    "No reward, no training.",
    "gt_sac": "SAC trained with the environment's own sparse reward (the fraction of blocks in the goal) on the "
    "held-out embodiment: the oracle every learned reward is measured against (100 on the normalised scale).",
    "xirl": "XIRL (Zakka et al., 2021): a ResNet-style encoder trained with temporal cycle-consistency (TCC) on "
    "near-optimal demo videos of the three training embodiments; the reward is the negative distance, scaled, "
    "from the embedding of the current frame to the mean embedding of the demos' final frames.",
    "xirl_mixed": "XIRL trained on the mixed-quality, mixed-embodiment demos (0 to 3 blocks pushed in) instead "
    "of near-optimal ones; goal embedding from the goal set of successful final frames.",
    "goal_classifier": "A frame classifier trained to tell goal-set frames (successful final frames) from frames "
    "of the mixed-quality demos; the reward is its probability of the goal.",
    "xrlhf": "X-RLHF: a scalar reward network trained end to end from pairwise preferences between "
    "mixed-quality demos of different training embodiments (Bradley-Terry loss, synthetic teacher).",
    "xprefs": "XPrefs: a representation trained from pairwise preferences through a distance-to-goal reward "
    "(the preferred demo ends closer to the goal embedding); reward = negative distance to the goal.",
    "xtriplets": "XTriplets: a representation trained with a triplet loss on ranked triplets of mixed-quality "
    "demos; reward = negative distance to the goal-set embedding.",
    "xirl_buckets": "XIRL-Buckets: TCC computed only among demos of one quality bucket (demos sorted by return "
    "into buckets), rewarded by distance to the goal-set embedding.",
}
"""One paragraph per benchmark method, for the manifests the sweep writes."""


# ---------------------------------------------------------------------------------------------
# Validation


class _Problems:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.items: list[str] = []

    def add(self, where: str | Path, what: str) -> None:
        where = Path(where)
        try:
            where = where.relative_to(self.folder)
        except ValueError:
            pass
        self.items.append(f"{where}: {what}")


def _scan(folder: Path, problems: _Problems) -> dict[int, Path]:
    """The seed folders, after refusing anything that is not a plain file or folder of the layout."""
    seeds: dict[int, Path] = {}
    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        path = Path(entry.path)
        if entry.is_symlink():
            problems.add(path, "is a symbolic link: a submission holds plain files only")
        elif entry.is_dir(follow_symlinks=False):
            match = SEED_DIR.match(entry.name)
            if not match:
                problems.add(path, "unexpected folder: a submission holds seed<k>/ folders and manifest.json")
                continue
            seeds[int(match.group(1))] = path
            for inner in sorted(os.scandir(path), key=lambda e: e.name):
                ipath = Path(inner.path)
                if inner.is_symlink():
                    problems.add(ipath, "is a symbolic link: a submission holds plain files only")
                elif not inner.is_file(follow_symlinks=False):
                    problems.add(ipath, "not a regular file")
                elif inner.name not in (RESULT_FILE, ARTEFACT_FILE):
                    problems.add(ipath, f"unexpected file: a seed folder holds {RESULT_FILE} and {ARTEFACT_FILE}")
        elif not entry.is_file(follow_symlinks=False):
            problems.add(path, "not a regular file")
        elif entry.name != MANIFEST_FILE:
            problems.add(path, "unexpected file: a submission holds seed<k>/ folders and manifest.json")
    return seeds


def _size_ok(path: Path, limit: int, problems: _Problems) -> bool:
    size = path.lstat().st_size
    if size > limit:
        problems.add(path, f"{size:,} bytes is more than such a file may hold ({limit:,})")
        return False
    return True


def read_manifest(path: Path) -> Manifest:
    """Parse and check a manifest; ``ResultsError`` listing what is wrong."""
    data = results.parse_json(path, MAX_MANIFEST_BYTES)
    wrong: list[str] = []
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: a manifest is a JSON object, got {type(data).__name__}")
    missing = [k for k in MANIFEST_KEYS if k not in data]
    extra = sorted(set(data) - set(MANIFEST_KEYS))
    if missing:
        wrong.append(f"missing keys {missing}")
    if extra:
        wrong.append(f"unknown keys {extra}")
    if not missing:
        if data["manifest_version"] != MANIFEST_VERSION or type(data["manifest_version"]) is not int:
            wrong.append(f"manifest_version must be {MANIFEST_VERSION}, got {data['manifest_version']!r}")
        if not isinstance(data["method"], str) or not results.NAME_PATTERN.match(data["method"]):
            wrong.append(f"method must be a name of letters, digits and _ . + -, got {data['method']!r}")
        for key, limit in (("description", MAX_DESCRIPTION), ("code_url", 500), ("command", 2000)):
            value = data[key]
            if not isinstance(value, str) or not value.strip() or len(value) > limit:
                wrong.append(f"{key} must be a non-empty string of at most {limit} characters")
        if isinstance(data["command"], str) and "{seed}" not in data["command"]:
            wrong.append("command must show where the seed goes, as {seed}")
        mf = data["method_file"]
        if not (isinstance(mf, dict) and set(mf) == {"path", "sha256"} and isinstance(mf["path"], str)
                and isinstance(mf["sha256"], str) and results.SHA256_PATTERN.match(mf["sha256"])):  # fmt: skip
            wrong.append("method_file must be {path: str, sha256: 64 lowercase hex digits}")
    if wrong:
        raise ResultsError(f"{path}: " + "; ".join(wrong))
    return Manifest(
        method=data["method"], description=data["description"], code_url=data["code_url"],
        method_file=dict(data["method_file"]), command=data["command"],
    )  # fmt: skip


def _expected_steps(config: Mapping[str, Any], method: str) -> list[int]:
    if method == "random" or config.get("total_steps") is None:
        return [0]
    every, total = int(config["eval_every"]), int(config["total_steps"])
    return list(range(0, total + 1, every))


def _check_result(result: Result, seed: int, path: Path, manifest: Manifest | None, problems: _Problems) -> None:
    if result.seed != seed:
        problems.add(path, f"seed is {result.seed} but the file is in seed{seed}/")
    if result.status != "finished" or result.stage != "rl":
        problems.add(path, f"a submission holds finished RL-stage results (status {result.status}, "
                           f"stage {result.stage})")  # fmt: skip
    if manifest is not None:
        if result.method != manifest.method:
            problems.add(path, f"method is {result.method!r}, the manifest says {manifest.method!r}")
        if result.method_file is not None and result.method_file.sha256 != manifest.method_file["sha256"]:
            problems.add(path, f"produced by a method file with sha256 {result.method_file.sha256[:12]}..., "
                               f"not the manifest's {manifest.method_file['sha256'][:12]}...")  # fmt: skip
    steps = [p.step for p in result.curve]
    want = _expected_steps(result.config, result.method)
    if steps != want:
        problems.add(path, f"curve has evaluations at steps {_span(steps)}; the config asks for {_span(want)}")
    final = result.final
    if final is not None and result.curve and final != result.curve[-1]:
        problems.add(path, "final does not equal the curve's last point")
    held_out = result.embodiment
    for i, labels in enumerate(result.labels):
        if labels.count == 0:
            continue
        used = labels.params.get("embodiments")
        if not isinstance(used, list):
            problems.add(path, f"labels[{i}] ({labels.type}) does not say which embodiments it came from "
                               "(params.embodiments)")  # fmt: skip
        elif held_out in used:
            problems.add(path, f"labels[{i}] ({labels.type}) used the held-out embodiment {held_out}: "
                               f"labels and demos must come from the training embodiments only")  # fmt: skip
        if labels.params.get("held_out", held_out) != held_out:
            problems.add(path, f"labels[{i}] ({labels.type}) were drawn holding out "
                               f"{labels.params.get('held_out')!r}, not {held_out}")  # fmt: skip


def _span(steps: Sequence[int]) -> str:
    if len(steps) <= 4:
        return str(list(steps))
    return f"[{steps[0]}, {steps[1]}, ..., {steps[-1]}] ({len(steps)} points)"


def _metrics_differ(stored: Any, recomputed: Any) -> list[str]:
    out = []
    for key, value in asdict(recomputed).items():
        old = getattr(stored, key)
        if value is None or old is None:
            if value != old:
                out.append(f"{key} {old} (recomputed {value})")
        elif isinstance(value, int) and not isinstance(value, bool):
            if value != old:
                out.append(f"{key} {old} (recomputed {value})")
        elif not math.isclose(float(value), float(old), rel_tol=0, abs_tol=METRIC_TOLERANCE):
            out.append(f"{key} {old:.6f} (recomputed {value:.6f})")
    return out


def _check_artefact(result: Result, folder: Path, rescore: bool, problems: _Problems) -> None:
    from mqme_bench.rewards import ArtefactError, load_reward

    path = folder / ARTEFACT_FILE
    if result.reward.kind != "learned":
        if path.exists():
            problems.add(path, f"a {result.reward.kind} reward has no artefact")
        return
    if not path.is_file():
        problems.add(path, "missing: a learned reward's artefact is part of its submission")
        return
    if not _size_ok(path, MAX_ARTEFACT_BYTES, problems):
        return
    try:
        reward = load_reward(path)
    except ArtefactError as err:
        problems.add(path, str(err).removeprefix(f"{path}: "))
        return
    if reward.sha256 != result.reward.artefact_sha256:
        problems.add(path, f"sha256 {reward.sha256[:12]}... is not the artefact {RESULT_FILE} names "
                           f"({str(result.reward.artefact_sha256)[:12]}...)")  # fmt: skip
        return
    if rescore and result.reward_metrics is not None:
        from mqme_bench.data.splits import test_demos
        from mqme_bench.metrics import reward_metrics

        test = [d for d in result.datasets if d.role == "test_demos"]
        dataset = test[0].id if test else None
        demos = test_demos(result.embodiment, dataset=dataset, progress=False) if dataset else None
        if demos is None:
            problems.add(folder / RESULT_FILE, "names no test_demos dataset to rescore the reward on")
            return
        differ = _metrics_differ(result.reward_metrics, reward_metrics(reward, demos))
        if differ:
            problems.add(folder / RESULT_FILE, "reward_metrics disagree with the artefact rescored on the "
                                               "held-out test demos: " + "; ".join(differ))  # fmt: skip


def validate(folder: str | os.PathLike, *, rescore: bool = True, seeds: int = SEEDS) -> Submission:
    """Check a submission folder (see the module docstring); the parsed ``Submission`` or ``SubmissionError``.

    ``rescore`` recomputes each artefact's reward metrics (seconds per seed); ``seeds`` is how
    many seeds must be there (``SEEDS``; fewer only for work in progress, never on the leaderboard).
    """
    folder = Path(folder)
    problems = _Problems(folder)
    if folder.is_symlink() or not folder.is_dir():
        raise SubmissionError(folder, [f"{folder}: not a folder (a submission is a folder, not a link or a file)"])
    seed_dirs = _scan(folder, problems)
    manifest = None
    manifest_path = folder / MANIFEST_FILE
    if not manifest_path.is_file() or manifest_path.is_symlink():
        problems.add(manifest_path, "missing: a submission names its method and code in manifest.json")
    else:
        try:
            manifest = read_manifest(manifest_path)
        except ResultsError as err:
            problems.add(manifest_path, str(err).removeprefix(f"{manifest_path}: "))
    found: dict[int, Result] = {}
    where: dict[int, Path] = {}
    for seed, seed_dir in sorted(seed_dirs.items()):
        path = seed_dir / RESULT_FILE
        if path.is_symlink() or not path.is_file():
            problems.add(path, "missing")
            continue
        if not _size_ok(path, MAX_RESULT_BYTES, problems):
            continue
        try:
            result = results.read_result(path)
        except ResultsError as err:
            problems.add(path, str(err).replace(str(path), "").strip(" :"))
            continue
        _check_result(result, seed, path, manifest, problems)
        if result.seed in where and result.seed != seed:
            problems.add(path, f"seed {result.seed} is already in {where[result.seed].relative_to(folder)}")
        where.setdefault(result.seed, seed_dir)
        _check_artefact(result, seed_dir, rescore, problems)
        found[seed] = result
    distinct = {r.seed for r in found.values()}
    if len(seed_dirs) != seeds or len(distinct) != len(seed_dirs):
        problems.add(folder, f"holds {len(distinct)} distinct seeds in {len(seed_dirs)} seed folders; "
                             f"a submission has {seeds} distinct seeds")  # fmt: skip
    for what, key in (("protocol configs", lambda r: json.dumps(r.config, sort_keys=True)),
                      ("held-out embodiments", lambda r: r.embodiment),
                      ("sets of dataset versions", lambda r: json.dumps(sorted((d.id, d.role) for d in r.datasets))),
                      ("methods", lambda r: r.method)):  # fmt: skip
        values = {key(r) for r in found.values()}
        if len(values) > 1:
            by_seed = ", ".join(f"seed{s}: {_short(key(r))}" for s, r in sorted(found.items()))
            problems.add(folder, f"mixes {len(values)} {what} ({by_seed}); a submission holds one")
    if problems.items:
        raise SubmissionError(folder, problems.items)
    assert manifest is not None
    return Submission(folder, manifest, {r.seed: r for r in found.values()})


def _short(value: str) -> str:
    return value if len(value) <= 60 else value[:57] + "..."


def pack(folder: str | os.PathLike, out: str | os.PathLike | None = None, *, rescore: bool = True) -> Path:
    """Validate ``folder`` and pack it as ``<name>.tar.gz`` (deterministic: sorted, no owners, fixed times)."""
    submission = validate(folder, rescore=rescore)
    folder = submission.folder
    out = Path(out) if out is not None else folder.parent / f"{folder.name}.tar.gz"
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        import gzip

        with open(tmp, "wb") as raw, gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as gz, \
                tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar:  # fmt: skip
            for path in files:
                info = tarfile.TarInfo(f"{folder.name}/{path.relative_to(folder).as_posix()}")
                info.size, info.mtime, info.mode = path.stat().st_size, 0, 0o644
                with open(path, "rb") as f:
                    tar.addfile(info, f)
        os.chmod(tmp, 0o666 & ~results.current_umask())
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def discover(root: str | os.PathLike = SUBMISSIONS_DIR) -> list[Path]:
    """The submission folders under ``root`` (every folder holding a manifest.json), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink())
