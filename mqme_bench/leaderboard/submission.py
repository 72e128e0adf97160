"""Submission folders: the layout, and the validation every submission passes before it is counted.

A submission is one method on one protocol config and held-out embodiment, over ``SEEDS``
seeds, in a folder of plain files::

    <method>__<embodiment>__<config>/
        manifest.json          who made it and how (``mqme_bench.leaderboard.manifest``)
        seed0/result.json      the RL-stage results file of seed 0 (``mqme_bench.results``)
        seed0/reward.onnx      the reward artefact seed 0 trained on (learned rewards only)
        seed1/ ...

``validate(folder)`` treats the folder as untrusted: each file is read once, as bytes (a
regular file under a size limit, never through a link), JSON is parsed with depth limits and
artefacts are only opened through ``mqme_bench.rewards.load_reward`` (ONNX, checksummed);
nothing is unpickled or executed, and symbolic links, devices and unexpected files are
refused. The one file that is neither refused nor packed is the ``.lock`` a killed run leaves in its
seed folder (a run removes its lock when it ends; a killed one cannot): ``validate`` ignores it and
says so (``Submission.ignored``, and a line on stderr). It checks:

* every results file against the current schema (``results.SCHEMA_VERSION``; older files are
  refused, not upgraded), finished and of the RL stage, in the folder of its seed;
* the seeds: exactly ``0 .. SEEDS - 1`` (work in progress: fewer, but none outside them, none twice);
* one method, config, held-out embodiment, set of dataset versions and reward kind, and the
  folder named ``<method>__<embodiment>__<config>`` of them, so a board holds one submission per key;
* the config: a protocol config whose name is what ``protocol.named_config`` gives its fields;
* the reward kind the method has (``grid.method_spec``: ``gt_sac`` ground truth, ``random``
  none, every other method learned), and the reference rows ``gt_sac`` and ``random`` (the 0
  and 100 of every normalised score) made by the shipped method files, by sha256;
* a learned reward's labels: each kind consumed (count > 0) from the training embodiments only;
* each curve has every evaluation the config asks for and ``final`` is its last point;
* each artefact is the one its result names, and (``rescore=True``) its reward metrics
  recomputed on the held-out test demos agree with the stored ones: to ``METRIC_TOLERANCE``, or,
  where the artefact's float32 outputs leave an order of demos open, within the range the
  round-off of another CPU allows (``mqme_bench.metric_ranges``).

Every problem is reported, each with the file it is in. ``pack`` archives exactly the bytes
validated (each file's sha256 is kept and checked again as it is packed).
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import math
import os
import re
import sys
import tarfile
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

from mqme_bench import results
from mqme_bench.leaderboard.manifest import (
    DESCRIPTIONS,
    MAX_MANIFEST_BYTES,
    Manifest,
    manifest_for,
    manifest_from,
    manifest_json,
)
from mqme_bench.method_specs import method_spec
from mqme_bench.results import Result, ResultsError
from mqme_bench.run_key import RunKey

SUBMISSIONS_DIR: Final = Path("leaderboard") / "submissions"
MANIFEST_FILE: Final = "manifest.json"
RESULT_FILE: Final = "result.json"
ARTEFACT_FILE: Final = "reward.onnx"
SEEDS: Final = 5
"""Seeds a submission must hold, 0 to 4: the paper's protocol (5 seeds per method)."""
MAX_RESULT_BYTES: Final = 4 * 2**20
"""A 50k-step quick run's results file is about 10 KB; a paper run's with 50 evaluations about 20 KB."""
MAX_ARTEFACT_BYTES: Final = 128 * 2**20
"""A quick-config artefact is under 4 MB, the paper config's ResNet18 45 MB."""
METRIC_TOLERANCE: Final = 1e-4
"""Recomputed reward metrics agree with the stored ones to this; where they do not, the stored ones must be what
another CPU's float32 round-off can give (``mqme_bench.metric_ranges``), to this."""
SEED_DIR: Final = re.compile(r"^seed(0|[1-9][0-9]{0,2})$")
RUN_LOCK: Final = ".lock"
"""The lock a run holds on its folder (``protocol.checkpoints.LOCK_FILE``, not imported: it pulls in torch)."""
STALE_LOCK: Final = re.compile(rb"(process [0-9]{1,20})?")
"""What a run writes in its lock: nothing yet, or ``process <pid>``."""
REFERENCE_METHOD_FILES: Final = {"gt_sac": "algorithms/gt_sac.py", "random": "algorithms/random_policy.py"}
"""The reference rows and the shipped files (in the mqme-bench checkout) that alone may make them."""


class SubmissionError(ValueError):
    """A submission folder is not valid; ``problems`` lists each, with the file it is in."""

    def __init__(self, folder: Path, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        listed = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{folder} is not a valid submission ({len(self.problems)} problems):\n{listed}")


@dataclass(frozen=True)
class Submission:
    """A validated submission: its folder (resolved), manifest, results by seed, and the files validated.

    ``files`` maps each file's path in the folder (``seed0/result.json``) to the sha256 of the
    bytes that were validated: what ``pack`` archives. ``ignored`` says, one line each, what was
    left out of both (a killed run's ``.lock``).
    """

    folder: Path
    manifest: Manifest
    results: dict[int, Result]
    files: dict[str, str] = field(default_factory=dict)
    ignored: tuple[str, ...] = ()

    @property
    def method(self) -> str:
        return self.manifest.method

    @property
    def first(self) -> Result:
        return self.results[min(self.results)]


def seed_finished(root: str | os.PathLike, key: RunKey) -> bool:
    """Whether the submissions under ``root`` hold a finished RL result for this run (a sweep skips it)."""
    path = key.submission_dir(root) / RESULT_FILE
    try:
        result = results.read_result(path)
    except (OSError, ResultsError):
        return False
    return result.status == "finished" and result.stage == "rl"


def file_seed(
    root: str | os.PathLike,
    key: RunKey,
    files: Mapping[str, bytes],
    *,
    command: Sequence[str],
    repo: Path,
) -> list[Path]:
    """Write one finished run's files into its submission under ``root`` (and the manifest, if absent); the paths
    written.

    ``command`` is the method's command line with ``"{seed}"`` for the seed.
    """
    seed_dir = key.submission_dir(root)
    written = []
    manifest_path = seed_dir.parent / MANIFEST_FILE
    if not manifest_path.is_file():
        manifest = manifest_for(key.method, repo / command[1], " ".join(command), repo, DESCRIPTIONS.get(key.method))
        results.write_atomic(manifest_path, manifest_json(manifest))
        written.append(manifest_path)
    for name, data in files.items():
        path = seed_dir / name
        results.write_atomic(path, data)
        written.append(path)
    return written


# ---------------------------------------------------------------------------------------------
# Validation


class _Problems:
    """The problems found so far, each as ``<path in the folder>: <what>``, and the files read (by sha256)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.items: list[str] = []
        self.files: dict[str, str] = {}
        self.refused: set[Path] = set()
        self.ignored: list[str] = []

    def add(self, where: str | Path, what: str) -> None:
        where = Path(where)
        try:
            where = where.relative_to(self.folder)
        except ValueError:
            pass
        self.items.append(f"{where}: {what}")

    def read(self, path: Path, limit: int, missing: str = "missing") -> bytes | None:
        """The file's bytes, its sha256 kept in ``files``; None (the problem added) if it cannot be read."""
        if path in self.refused:
            return None
        try:
            raw = results.read_bytes(path, limit, follow=False)
        except FileNotFoundError:
            self.add(path, missing)
            return None
        except OSError as err:
            self.add(path, f"cannot be read ({err.strerror or err})")
            return None
        except ResultsError as err:
            self.add(path, _without(err, path))
            return None
        self.files[path.relative_to(self.folder).as_posix()] = hashlib.sha256(raw).hexdigest()
        return raw


def _without(err: Exception, path: Path) -> str:
    """An error's message without the path it starts with (the problem list names the file)."""
    return str(err).replace(str(path), "").strip(" :")


def _scan(folder: Path, problems: _Problems) -> dict[int, Path]:
    """The seed folders, after refusing anything that is not a plain file or folder of the layout."""
    seeds: dict[int, Path] = {}

    def refuse(path: Path, why: str) -> None:
        problems.add(path, why)
        problems.refused.add(path)

    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        path = Path(entry.path)
        if entry.is_symlink():
            refuse(path, "is a symbolic link: a submission holds plain files only")
        elif entry.is_dir(follow_symlinks=False):
            match = SEED_DIR.match(entry.name)
            if not match:
                problems.add(path, "unexpected folder: a submission holds seed<k>/ folders and manifest.json")
                continue
            seeds[int(match.group(1))] = path
            for inner in sorted(os.scandir(path), key=lambda e: e.name):
                ipath = Path(inner.path)
                if inner.is_symlink():
                    refuse(ipath, "is a symbolic link: a submission holds plain files only")
                elif not inner.is_file(follow_symlinks=False):
                    refuse(ipath, "not a regular file")
                elif inner.name == RUN_LOCK:
                    _check_run_lock(ipath, problems)
                elif inner.name not in (RESULT_FILE, ARTEFACT_FILE):
                    problems.add(ipath, f"unexpected file: a seed folder holds {RESULT_FILE} and {ARTEFACT_FILE}")
        elif not entry.is_file(follow_symlinks=False):
            refuse(path, "not a regular file")
        elif entry.name != MANIFEST_FILE:
            problems.add(path, "unexpected file: a submission holds seed<k>/ folders and manifest.json")
    return seeds


def _check_run_lock(path: Path, problems: _Problems) -> None:
    """A seed folder's ``.lock``: ignored if it is one a killed run left, else a problem saying what it is."""
    rel = path.relative_to(problems.folder)
    try:
        held = results.read_bytes(path, 64, follow=False)
    except (OSError, ResultsError):
        held = None  # too big to be a run's lock, or unreadable: refused below
    if held is not None and STALE_LOCK.fullmatch(held):
        problems.ignored.append(f"{rel}: ignored, not packed: the lock of a run that was killed (a run that ends "
                                f"removes its own); `rm {path}` removes it")  # fmt: skip
    else:
        problems.add(path, f"unexpected file: {RUN_LOCK} is a run's lock, holding 'process <pid>' or nothing, and "
                           f"this one holds something else; remove it (`rm {path}`)")  # fmt: skip


def _read_result(path: Path, problems: _Problems) -> Result | None:
    """The results file, parsed and checked against the current schema; None (the problem added) otherwise."""
    raw = problems.read(path, MAX_RESULT_BYTES)
    if raw is None:
        return None
    try:
        data = results.loads(raw, path)
        version = data.get("schema_version") if isinstance(data, dict) else None
        if type(version) is not int or version != results.SCHEMA_VERSION:
            problems.add(path, f"schema_version is {version!r}: a submission's results use the current schema, "
                               f"{results.SCHEMA_VERSION} (older files are read, but not counted)")  # fmt: skip
            return None
        return Result.from_dict(data, str(path))
    except ResultsError as err:
        problems.add(path, _without(err, path))
        return None


def _shipped_sha256(file: str) -> str | None:
    """The sha256 of a file of the mqme-bench checkout this package runs from; None without one."""
    root = results.package_checkout()
    try:
        return None if root is None else hashlib.sha256((root / file).read_bytes()).hexdigest()
    except OSError:
        return None


def _check_reference(manifest: Manifest, path: Path, problems: _Problems) -> None:
    """A reference row (``REFERENCE_METHOD_FILES``) comes from the shipped method file, by path and sha256."""
    file = REFERENCE_METHOD_FILES.get(manifest.method)
    if file is None:
        return
    shipped = _shipped_sha256(file)
    if manifest.method_file != {"path": file, "sha256": shipped}:
        where = f"sha256 {shipped[:12]}..." if shipped else "found only in a mqme-bench checkout"
        made = f"{manifest.method_file['path']} with sha256 {manifest.method_file['sha256'][:12]}..."
        problems.add(path, f"{manifest.method} is a reference row (the 0 or 100 of its group's normalised scores): "
                           f"it is made only by the shipped {file} ({where}), not by {made}")  # fmt: skip


def _check_config(result: Result, path: Path, problems: _Problems) -> None:
    """The config is a protocol config, and its name is what ``protocol.named_config`` gives its fields."""
    from mqme_bench.protocol import CONFIGS, ProtocolConfig, named_config

    name = str(result.config["name"])
    base = name.removesuffix("-custom")
    if base not in CONFIGS:
        problems.add(path, f"config.name {name!r} names no protocol config ({', '.join(CONFIGS)}, or <name>-custom)")
        return
    try:
        config = ProtocolConfig.from_dict(result.config)
    except (ValueError, TypeError) as err:
        problems.add(path, f"config is not a protocol config: {err}")
        return
    named = named_config(config, base, result.embodiment).name
    if named != name:
        problems.add(path, f"config.name is {name!r}, but its fields make it {named!r}: the name of a config "
                           "is what protocol.named_config gives its fields")  # fmt: skip


def _expected_steps(config: Mapping[str, Any], method: str) -> range:
    """The evaluation steps a config asks for (bounded: ``results`` refuses a config asking for too many)."""
    if method == "random" or config.get("total_steps") is None:
        return range(1)
    return range(0, int(config["total_steps"]) + 1, int(config["eval_every"]))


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
    _check_config(result, path, problems)
    kind = method_spec(result.method).reward
    if result.reward.kind != kind:
        problems.add(path, f"reward.kind is {result.reward.kind!r}, but a {result.method} reward is {kind!r} "
                           "(gt_sac alone trains on the ground truth, random alone has none)")  # fmt: skip
    steps = [p.step for p in result.curve]
    want = _expected_steps(result.config, result.method)
    if len(steps) != len(want) or any(a != b for a, b in zip(steps, want)):
        problems.add(path, f"curve has evaluations at steps {_span(steps)}; the config asks for {_span(want)}")
    final = result.final
    if final is not None and result.curve and final != result.curve[-1]:
        problems.add(path, "final does not equal the curve's last point")
    held_out = result.embodiment
    for i, labels in enumerate(result.labels):
        if result.reward.kind == "learned" and labels.count < 1:
            problems.add(path, f"labels[{i}] ({labels.type}) has count {labels.count}: a learned reward lists the "
                               "labels it consumed, each kind with count > 0")  # fmt: skip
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
        if os.path.lexists(path):
            problems.add(path, f"a {result.reward.kind} reward has no artefact")
        return
    raw = problems.read(path, MAX_ARTEFACT_BYTES, "missing: a learned reward's artefact is part of its submission")
    if raw is None:
        return
    try:
        reward = load_reward(path)
    except ArtefactError as err:
        problems.add(path, _without(err, path))
        return
    if reward.sha256 != hashlib.sha256(raw).hexdigest():
        problems.add(path, "changed while it was being validated: validate the folder again")
        return
    if reward.sha256 != result.reward.artefact_sha256:
        problems.add(path, f"sha256 {reward.sha256[:12]}... is not the artefact {RESULT_FILE} names "
                           f"({str(result.reward.artefact_sha256)[:12]}...)")  # fmt: skip
        return
    if rescore and result.reward_metrics is not None:
        from mqme_bench.data.splits import test_demos
        from mqme_bench.metric_ranges import metric_ranges
        from mqme_bench.metrics import predict_rewards, score_predictions

        test = [d for d in result.datasets if d.role == "test_demos"]
        dataset = test[0].id if test else None
        demos = test_demos(result.embodiment, dataset=dataset, progress=False) if dataset else None
        if demos is None:
            problems.add(folder / RESULT_FILE, "names no test_demos dataset to rescore the reward on")
            return
        predicted = predict_rewards(reward, demos)
        rescored = score_predictions(demos, predicted, reward.frame_size)
        differ = _metrics_differ(result.reward_metrics, rescored)
        if differ:  # an order the artefact's float32 outputs do not fix may come out otherwise on another CPU
            differ = metric_ranges(demos, predicted).unexplained(result.reward_metrics, rescored, METRIC_TOLERANCE)
        if differ:
            problems.add(folder / RESULT_FILE, "reward_metrics disagree with the artefact rescored on the "
                                               "held-out test demos: " + "; ".join(differ))  # fmt: skip


def validate(folder: str | os.PathLike, *, rescore: bool = True, seeds: int = SEEDS) -> Submission:
    """Check a submission folder (see the module docstring); the parsed ``Submission`` or ``SubmissionError``.

    ``rescore`` recomputes each artefact's reward metrics (seconds per seed); ``seeds`` is how
    many seeds must be there (``SEEDS``; fewer only for work in progress, never on the
    leaderboard, and then still among ``0 .. SEEDS - 1``).
    """
    given = Path(folder)
    if given.is_symlink() or not given.is_dir():
        raise SubmissionError(given, [f"{given}: not a folder (a submission is a folder, not a link or a file)"])
    folder = given.resolve()  # "." and "x/seed0/.." are named by the folder they are
    problems = _Problems(folder)
    seed_dirs = _scan(folder, problems)
    manifest = None
    manifest_path = folder / MANIFEST_FILE
    raw = problems.read(manifest_path, MAX_MANIFEST_BYTES, "missing: a submission names its method and code in it")
    if raw is not None:
        try:
            manifest = manifest_from(results.loads(raw, manifest_path), manifest_path)
        except ResultsError as err:
            problems.add(manifest_path, _without(err, manifest_path))
    if manifest is not None:
        _check_reference(manifest, manifest_path, problems)
    found: dict[int, Result] = {}
    where: dict[int, Path] = {}
    for seed, seed_dir in sorted(seed_dirs.items()):
        if seed >= SEEDS:
            problems.add(seed_dir, f"a submission holds the seeds 0-{SEEDS - 1} (picking seeds is not allowed)")
        path = seed_dir / RESULT_FILE
        result = _read_result(path, problems)
        if result is None:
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
    mixed = False
    for what, key in (("protocol configs", lambda r: json.dumps(r.config, sort_keys=True)),
                      ("held-out embodiments", lambda r: r.embodiment),
                      ("sets of dataset versions", lambda r: json.dumps(sorted((d.id, d.role) for d in r.datasets))),
                      ("reward kinds", lambda r: r.reward.kind),
                      ("methods", lambda r: r.method)):  # fmt: skip
        values = {key(r) for r in found.values()}
        if len(values) > 1:
            mixed = True
            by_seed = ", ".join(f"seed{s}: {_short(key(r))}" for s, r in sorted(found.items()))
            problems.add(folder, f"mixes {len(values)} {what} ({by_seed}); a submission holds one")
    if found and not mixed:
        first = found[min(found)]
        name = RunKey(first.method, first.embodiment, str(first.config["name"]), first.seed).submission_name
        if folder.name != name:
            problems.add(folder, f"the folder is named {folder.name!r} but holds {name}: a submission's folder is "
                                 "named <method>__<embodiment>__<config> of its results")  # fmt: skip
    if problems.items:
        raise SubmissionError(given, problems.items)
    assert manifest is not None
    for line in problems.ignored:
        print(f"{given}: {line}", file=sys.stderr)
    return Submission(folder, manifest, {r.seed: r for r in found.values()}, problems.files, tuple(problems.ignored))


def _short(value: str) -> str:
    return value if len(value) <= 60 else value[:57] + "..."


def _archive_temp(out: Path, folder: Path) -> Path:
    """A temporary file beside ``out`` (proof that it can be written), made before any validation starts."""
    if out.is_dir():
        raise ValueError(f"the archive {out} is a folder: name a file, e.g. {out / (folder.name + '.tar.gz')}")
    if out.resolve().is_relative_to(folder):
        raise ValueError(f"the archive {out} would be inside the submission {folder}: write it beside the folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    except OSError as err:
        raise ValueError(f"cannot write the archive {out}: {err.strerror or err}") from err
    os.close(fd)
    return Path(tmp)


def pack(folder: str | os.PathLike, out: str | os.PathLike | None = None, *, rescore: bool = True) -> Path:
    """Validate ``folder`` and pack exactly the bytes validated as ``<name>.tar.gz`` beside it (or at ``out``).

    The archive is deterministic (sorted, no owners, fixed times) and its members are named
    ``<folder name>/<path>`` by the folder's resolved name. ``out`` is checked first (a folder,
    a place that cannot be written, or a path inside the submission is a ``ValueError`` before
    any validation); a file that changes after it was validated is a ``ValueError`` too.
    """
    source = Path(folder).resolve()
    out = Path(out) if out is not None else source.parent / f"{source.name}.tar.gz"
    tmp = _archive_temp(out, source)
    try:
        submission = validate(folder, rescore=rescore)
        with open(tmp, "wb") as raw, gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as gz, \
                tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar:  # fmt: skip
            for rel, digest in sorted(submission.files.items()):
                data = results.read_bytes(submission.folder / rel, MAX_ARTEFACT_BYTES, follow=False)
                if hashlib.sha256(data).hexdigest() != digest:
                    raise ValueError(f"{submission.folder / rel} changed after it was validated: pack it again")
                info = tarfile.TarInfo(f"{submission.folder.name}/{rel}")
                info.size, info.mtime, info.mode = len(data), 0, 0o644
                tar.addfile(info, io.BytesIO(data))
        os.chmod(tmp, 0o666 & ~results.current_umask())
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def discover(root: str | os.PathLike = SUBMISSIONS_DIR) -> list[Path]:
    """The submission folders under ``root`` (every folder that is not a link), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink())
