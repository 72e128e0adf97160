"""What every method file shares: run arguments, presets on the command line, and the reward and RL stages.

A method file (``algorithms/<method>.py``) holds only what is its own: an ``Args`` dataclass
with its hyperparameters, its model, its loss and a ``learn_reward(args) -> LearnedReward``.
Everything else comes from here::

    @dataclass
    class Args:
        run: method.Run = field(default_factory=method.RunArgs)   # --seed, --embodiment, --config, ...
        protocol: ProtocolConfig = protocol.QUICK                  # --protocol.total-steps, ... every SAC field
        stage: method.Stage = "all"                                # reward, rl or all
        lr: float = 1e-3
        \"\"\"Adam learning rate of the reward model\"\"\"

    if __name__ == "__main__":
        method.main(Args, learn_reward, paper={"lr": 1e-5}, file=__file__)

``parse_args`` reads ``--config`` and ``--embodiment`` first, then lets tyro parse everything
with that preset as the defaults (``--help`` shows them): ``--config paper`` selects the
protocol config of the same name and the method's ``paper`` overrides; ``--config smoke`` the
tiny ``protocol.SMOKE`` and ``SMOKE_METHOD_ARGS`` (a few iterations, a few labels) for the
method's fields of those names, then the method's own ``smoke`` overrides. Flags given on the
command line beat every preset. A protocol config that differs from its preset in any field is
recorded as ``<name>-custom``. A bad value of a shared
flag (``--seed 5000``, ``--exp-name ""``) gets tyro's error and exit status 2, as any bad flag.
Progress bars are drawn only when stderr is a terminal, unless asked (``--progress``, or the
environment variable ``MQME_PROGRESS=1``): ``parse_args`` settles ``run.progress`` before the
method file reads it.

Stages share one reward per seed. A reward belongs to the method's reward settings, not to
SAC's, so its folder is keyed on the ``--config`` preset whatever the ``--protocol.*`` flags
say, and the RL stage's on the protocol config's recorded name (``run_dir``, ``reward_dir``)::

    runs/<method>__<embodiment>__<preset>__seed<k>/         reward.onnx, reward.json (and an unchanged
                                                           preset's result.json, model.zip, tb/)
    runs/<method>__<embodiment>__<preset>-custom__seed<k>/  result.json, model.zip, tb/ of a run with
                                                           --protocol.* flags, trained on the reward above

``--out-dir DIR`` puts both stages in ``DIR``.

* ``reward``: seed, ``learn_reward``, save the reward artefact (``reward.onnx``), score the
  *saved* artefact on the held-out test demos, write the reward-only result ``reward.json``
  (its ``config`` is the preset's: SAC's settings play no part in learning a reward);
* ``rl``: SAC on the held-out embodiment with that artefact (``protocol.run``, ``result.json``).
  ``ValueError`` if the reward folder holds no learned reward (naming any folder that holds a
  matching one), or one learned for another run: its ``reward.json`` must record the same
  method, held-out embodiment, seed, preset (``quick`` and ``quick-custom`` are both ``quick``)
  and method arguments;
* ``all`` (default): ``reward`` unless the reward folder already holds a finished one, then ``rl``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Final, Literal, TypeVar

import numpy as np
import torch
import tyro

from mqme_bench import protocol, results
from mqme_bench.data.dataset import DatasetError
from mqme_bench.data.labels import LeakageError
from mqme_bench.data.splits import MQME_DATASET, test_demos
from mqme_bench.envs.embodiments import EMBODIMENTS, get_embodiment
from mqme_bench.metrics import ground_truth_metrics, reward_metrics
from mqme_bench.results import DatasetUsed, LabelsUsed, Result, RewardInfo
from mqme_bench.rewards import ArtefactError, LoadedReward, load_reward, save_reward
from mqme_bench.run_key import RUNS_DIR, RunKey

__all__ = [
    "ARTEFACT_FILE",
    "REWARD_RESULT_FILE",
    "SMOKE_METHOD_ARGS",
    "LearnedReward",
    "Run",
    "RunArgs",
    "Stage",
    "main",
    "parse_args",
    "reward_dir",
    "run_dir",
    "run_method",
]

ARTEFACT_FILE: Final = "reward.onnx"
REWARD_RESULT_FILE: Final = "reward.json"
Stage = Literal["all", "reward", "rl"]
SMOKE_METHOD_ARGS: Final = {"iterations": 3, "n_pairs": 50}
"""``--config smoke``'s reward learning: each of these fields a method's ``Args`` has takes this value
(gradient steps, preference labels), as the tests' tiny runs do; a method's ``smoke`` overrides add its own."""
EmbodimentName = Literal["gripper", "shortstick", "mediumstick", "longstick"]
A = TypeVar("A")


@dataclass
class RunArgs:
    """The arguments every method shares (their flags have no prefix: ``--seed``, ``--embodiment``)."""

    exp_name: str | None = None
    """the method's name in results and run folders: letters, digits and _ . + - (default: the method file's name)"""
    seed: int = 0
    """run seed in [0, 1000): reward learning, network init, exploration, replay sampling, training layouts"""
    config: Literal["quick", "paper", "smoke"] = "quick"
    """`quick`: CPU-sized (reward learning 2-4.5 min per seed, measured on a 2-core CPU; SAC 50k steps about 16 min); `paper`: ResNet18 at 112 px and the paper's SAC, a GPU job; `smoke`: does the method run end to end (3 iterations, 100 SAC steps, about a minute; scores mean nothing)"""  # noqa: E501
    embodiment: EmbodimentName = "mediumstick"
    """the held-out embodiment: rewards learn from the other three, the policy trains on this one"""
    device: str = "auto"
    """torch device: auto (CUDA when available), cpu, cuda, cuda:1, ..."""
    torch_threads: int = 1
    """CPU threads for torch and the renderer: 1 ran fastest with one run per core on a 2-core CPU"""
    out_dir: Path | None = None
    """folder of both stages (default `runs/<exp_name>__<embodiment>__<config>__seed<seed>`, the reward's keyed on --config, SAC's on its config's name, `<config>-custom` after --protocol.* flags): no timestamp, so a rerun resumes"""  # noqa: E501
    overwrite: bool = False
    """relearn the reward and replace finished results in `out_dir` (and discard its checkpoints)"""
    progress: bool = True
    """show progress bars (without --progress: only when stderr is a terminal or MQME_PROGRESS=1)"""
    capture_video: bool = False
    """write the first evaluation episode of every evaluation to `<out_dir>/videos/*.mp4`"""
    track: bool = False
    """mirror the RL stage's TensorBoard logs to Weights & Biases (pip install 'mqme-bench[track]')"""
    wandb_project_name: str = "mqme-bench"
    """the Weights & Biases project"""
    wandb_entity: str | None = None
    """the Weights & Biases entity (team); default your own"""

    def __post_init__(self) -> None:
        # Raised while tyro builds the arguments: reported like any bad flag (its box, exit status 2).
        if self.exp_name is not None and not results.NAME_PATTERN.match(self.exp_name):
            raise ValueError(
                f"--exp-name {self.exp_name!r} must be letters, digits and _ . + -, starting with a letter or digit "
                f"(it names files); leave it out for the method file's name"
            )
        if not isinstance(self.seed, int) or not 0 <= self.seed < protocol.MAX_SEED:
            raise ValueError(f"--seed must lie in [0, {protocol.MAX_SEED}), got {self.seed!r}")
        if self.torch_threads < 1:
            raise ValueError(f"--torch-threads must be >= 1, got {self.torch_threads}")


Run = Annotated[RunArgs, tyro.conf.OmitArgPrefixes]
"""``RunArgs`` as a field of a method's ``Args``, its flags unprefixed."""


@dataclass(frozen=True)
class LearnedReward:
    """What a method's ``learn_reward`` hands back: the reward and what it cost.

    Attributes:
        module: a ``torch.nn.Module`` whose ``forward(frames)`` maps uint8 frames ``(N, S, S, 3)``
            to rewards ``(N,)``: preprocessing, network, goal and scale included.
        frame_size: ``S`` in pixels.
        kind: ``"distance_to_goal"``, ``"scalar"``, ``"probability"`` or ``"reference"``.
        datasets: what it learned from (role ``"train"``) and its goal set (``"goal_set"``).
        labels: every kind of label consumed.
        images: images that went through the model while learning (the compute axis).
        params: constants worth recording with the artefact (``kappa``, ...), JSON data.
    """

    module: torch.nn.Module
    frame_size: int
    kind: str
    datasets: Sequence[DatasetUsed]
    labels: Sequence[LabelsUsed]
    images: int
    params: Mapping[str, Any] = field(default_factory=dict)


def _preset_flags(argv: Sequence[str]) -> tuple[str, str]:
    """The ``--config`` and ``--embodiment`` values in ``argv`` (tyro's defaults when absent)."""
    values = {"--config": "quick", "--embodiment": "mediumstick"}
    for i, token in enumerate(argv):
        name, eq, value = token.partition("=")
        if name in values:
            if eq:
                values[name] = value
            elif i + 1 < len(argv):
                values[name] = argv[i + 1]
    return values["--config"], values["--embodiment"]


def parse_args(
    args_type: type[A],
    *,
    paper: Mapping[str, Any] | None = None,
    smoke: Mapping[str, Any] | None = None,
    argv: Sequence[str] | None = None,
) -> A:
    """Parse a method's ``Args`` from the command line, defaults taken from the ``--config`` preset.

    ``args_type`` has fields ``run: Run`` and ``protocol: ProtocolConfig`` plus the method's own;
    ``paper`` overrides the method's own defaults under ``--config paper``; under ``--config smoke``
    ``SMOKE_METHOD_ARGS`` does for the fields it names that ``args_type`` has, then ``smoke``
    (``TypeError`` if either mapping names a field ``args_type`` lacks). The protocol config
    comes out named as ``protocol.named_config`` says. A value the config refuses
    (``--protocol.eval-every 300``) exits with tyro's "Error parsing protocol: <reason>", not a traceback,
    as one ``RunArgs`` refuses does ("Error parsing run: --seed must lie in [0, 1000)"). ``run.progress``
    comes out settled: ``--progress`` and ``--no-progress`` as given, else ``protocol.show_progress``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    config, embodiment = _preset_flags(argv)
    if config not in protocol.CONFIGS or embodiment not in EMBODIMENTS:
        config, embodiment = "quick", "mediumstick"  # tyro reports the bad choice itself
    own = _preset_method_args(args_type, config, paper or {}, smoke or {})
    default = args_type(  # type: ignore[call-arg]
        run=RunArgs(config=config, embodiment=embodiment),  # type: ignore[arg-type]
        protocol=protocol.config_for(config, embodiment),
        **own,
    )
    args = tyro.cli(args_type, default=default, args=argv)  # tyro reports a config's ValueError itself
    args.protocol = protocol.named_config(args.protocol, args.run.config, args.run.embodiment)  # type: ignore[attr-defined]
    asked = "--progress" in argv or not args.run.progress  # type: ignore[attr-defined]
    args.run.progress = protocol.show_progress(args.run.progress if asked else None)  # type: ignore[attr-defined]
    return args


def _preset_method_args(
    args_type: type, config: str, paper: Mapping[str, Any], smoke: Mapping[str, Any]
) -> dict[str, Any]:
    """The method's own defaults that preset ``config`` changes (see ``parse_args``)."""
    names = {f.name for f in dataclasses.fields(args_type)}
    for preset, overrides in (("paper", paper), ("smoke", smoke)):
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise TypeError(f"{preset} overrides name no field of {args_type.__name__}: {unknown}")
    if config == "paper":
        return dict(paper)
    if config == "smoke":
        return {**{k: v for k, v in SMOKE_METHOD_ARGS.items() if k in names}, **smoke}
    return {}


def method_args(args: Any) -> dict[str, Any]:
    """A method's own arguments: its ``Args`` without ``run``, ``protocol`` and ``stage``, as JSON data."""
    skip = {"run", "protocol", "stage"}
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(args) if f.name not in skip}


def run_dir(run: RunArgs, method: str, config: protocol.ProtocolConfig) -> Path:
    """The RL stage's folder: ``run.out_dir`` or ``runs/<method>__<embodiment>__<config name>__seed<seed>``."""
    return run.out_dir if run.out_dir is not None else _default_dir(run, method, config.name)


def reward_dir(run: RunArgs, method: str) -> Path:
    """The reward's folder: ``run.out_dir`` or ``runs/<method>__<embodiment>__<run.config>__seed<seed>``.

    Keyed on the preset, not on the protocol config's name: ``--protocol.*`` flags change SAC, not
    the reward, so every RL run of a preset trains on the one reward learned for it.
    """
    return run.out_dir if run.out_dir is not None else _default_dir(run, method, run.config)


def _default_dir(run: RunArgs, method: str, config: str) -> Path:
    return RunKey(method, get_embodiment(run.embodiment).name, config, run.seed).run_dir()


def _seed_everything(run: RunArgs) -> str:
    """Seed the generators SB3 and torch module init draw from; set thread counts; return the device.

    ``ValueError`` before anything is seeded if this machine lacks ``run.device`` (``protocol.resolve_device``).
    """
    device = protocol.resolve_device(run.device)
    random.seed(run.seed)
    np.random.seed(run.seed)  # noqa: NPY002 - SB3 samples replay minibatches from NumPy's global generator
    torch.manual_seed(run.seed)
    torch.set_num_threads(run.torch_threads)
    try:
        import numba

        # numba.config sets its settings at import through globals(): a type checker sees none of them.
        numba.set_num_threads(min(run.torch_threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    except (ImportError, ValueError):
        pass
    return device


def run_method(
    args: Any,
    learn_reward: Callable[[Any, str], LearnedReward] | None,
    *,
    file: str | os.PathLike,
    name: str | None = None,
    ground_truth: Literal["sparse", "dense"] = "sparse",
) -> Result:
    """Run a method's stages (``args.stage``, ``"rl"`` when the method has no reward to learn); the last result.

    ``learn_reward(args, device)`` learns the reward; ``None`` is the ground truth (``gt_sac``),
    the environment's sparse reward or, with ``ground_truth="dense"``, its dense shaping (``gt_dense_sac``).
    ``file`` is the method file, hashed into every result; the method's name is
    ``args.run.exp_name``, else ``name``, else the file's name (``ValueError`` unless it is a
    name like ``results.NAME_PATTERN``'s).
    """
    run: RunArgs = args.run
    config: protocol.ProtocolConfig = args.protocol
    name = run.exp_name if run.exp_name is not None else (name or Path(file).stem)
    if not results.NAME_PATTERN.match(name):
        raise ValueError(f"--exp-name {name!r} must be letters, digits and _ . + - (it names files)")
    stage = getattr(args, "stage", "rl")
    out, rewards = run_dir(run, name, config), reward_dir(run, name)
    device = _seed_everything(run)
    provenance = {"method_file": results.method_file_info(file), "method_args": method_args(args)}
    sac: dict[str, Any] = {
        "config": config,
        "out_dir": out,
        "embodiment": run.embodiment,
        "seed": run.seed,
        "device": device,
        "overwrite": run.overwrite,
        "progress": run.progress,
        "capture_video": run.capture_video,
        "tracking": protocol.Tracking(run.wandb_project_name, run.wandb_entity) if run.track else None,
        **provenance,
    }
    if learn_reward is None:
        return protocol.run(name, None, dense_reward=ground_truth == "dense", **sac)
    if ground_truth != "sparse":
        raise ValueError("ground_truth='dense' is a ground-truth run: it learns no reward")
    learned_before = _finished(rewards / REWARD_RESULT_FILE) and (rewards / ARTEFACT_FILE).is_file()
    if stage == "reward" or (stage == "all" and (run.overwrite or not learned_before)):
        record = _reward_stage(args, name, learn_reward, rewards, device, provenance)
        if stage == "reward":
            return record
    record, reward = _learned_reward(args, name, rewards)
    learned = [d for d in record.datasets if d.role != "test_demos"]
    # The reward stage scored this very artefact (sha256 checked) on the same test demos: not scored twice.
    scored = record.reward_metrics if record.dataset("test_demos") == MQME_DATASET else None
    return protocol.run(
        name, reward, reward_info=record.reward, datasets=learned, labels=record.labels, reward_metrics=scored, **sac
    )


def _finished(path: Path) -> bool:
    try:
        return results.read_result(path).status == "finished"
    except (OSError, results.ResultsError):
        return False


def _learned_reward(args: Any, name: str, folder: Path) -> tuple[Result, LoadedReward]:
    """The reward ``folder`` holds for this run and its record; ``ValueError`` if it holds none, or another run's."""
    record_path = folder / REWARD_RESULT_FILE
    if not (folder / ARTEFACT_FILE).is_file() or not record_path.is_file():
        raise ValueError(_no_reward(args, name, folder))
    record = results.read_result(record_path)
    differ = _differences(record, args, name)
    if differ:
        raise ValueError(
            f"{record_path} holds the reward of another run (learned with {'; '.join(differ)}): a reward serves "
            f"the runs of its method, held-out embodiment, seed, --config preset and method arguments (--protocol.* "
            f"flags may differ); relearn it (--stage reward --overwrite) or give --out-dir another folder"
        )
    reward = load_reward(folder / ARTEFACT_FILE, threads=args.run.torch_threads)
    if reward.sha256 != record.reward.artefact_sha256:
        raise ArtefactError(f"{folder / ARTEFACT_FILE} is not the artefact {REWARD_RESULT_FILE} describes (sha256)")
    return record, reward


def _differences(record: Result, args: Any, name: str) -> list[str]:
    """How a reward record differs from this run: ``"seed 1 (this run: 0)"``, ``"--iterations 3 (this run: 800)"``."""
    run: RunArgs = args.run
    want: dict[str, object] = {"stage": "reward", "method": name, "--embodiment": get_embodiment(run.embodiment).name}
    want |= {"--seed": run.seed, "--config": run.config}
    got = {"stage": record.stage, "method": record.method, "--embodiment": record.embodiment, "--seed": record.seed}
    got["--config"] = str(record.config.get("name", "")).removesuffix("-custom")
    out = [f"{k} {got[k]!r} (this run: {want[k]!r})" for k in want if got[k] != want[k]]
    mine = json.loads(json.dumps(results.jsonable(method_args(args)), default=str))
    for key in sorted(set(mine) | set(record.method_args)):
        if key not in mine or key not in record.method_args or mine[key] != record.method_args[key]:
            out.append(f"--{key.replace('_', '-')} {record.method_args.get(key)!r} (this run: {mine.get(key)!r})")
    return out


def _no_reward(args: Any, name: str, folder: Path) -> str:
    """Why the RL stage cannot start, and the folders that hold a reward it could train on."""
    run: RunArgs = args.run
    message = (
        f"{folder} holds no learned reward ({ARTEFACT_FILE}, {REWARD_RESULT_FILE}): learn it first with --stage "
        f"reward and the same --config, --embodiment, --seed, method flags and --out-dir (a reward's default folder "
        f"is keyed on --config, whatever the --protocol.* flags)"
    )
    held_out = get_embodiment(run.embodiment).name
    candidates = {reward_dir(dataclasses.replace(run, out_dir=None), name)}
    candidates |= set(RUNS_DIR.glob(RunKey(name, held_out, "*", run.seed).name))  # any config's folder
    matching = sorted(str(c) for c in candidates if c != folder and _holds_reward_for(c, args, name))
    if matching:
        message += f"; a reward learned for this run is in {', '.join(matching)}: use it with --out-dir {matching[0]}"
    return message


def _holds_reward_for(folder: Path, args: Any, name: str) -> bool:
    try:
        record = results.read_result(folder / REWARD_RESULT_FILE)
    except (OSError, results.ResultsError):
        return False
    return (folder / ARTEFACT_FILE).is_file() and not _differences(record, args, name)


def _reward_stage(
    args: Any,
    name: str,
    learn_reward: Callable[[Any, str], LearnedReward],
    out: Path,
    device: str,
    provenance: Mapping[str, Any],
) -> Result:
    with protocol.run_lock(out):  # one run per folder, as the RL stage
        return _learn_score_save(args, name, learn_reward, out, device, provenance)


def _learn_score_save(
    args: Any,
    name: str,
    learn_reward: Callable[[Any, str], LearnedReward],
    out: Path,
    device: str,
    provenance: Mapping[str, Any],
) -> Result:
    run: RunArgs = args.run
    record_path = out / REWARD_RESULT_FILE
    if not run.overwrite:
        protocol.check_writable(record_path)
    held_out = get_embodiment(run.embodiment).name
    demos = test_demos(held_out, progress=run.progress)  # built (and checked) before any learning
    started = time.perf_counter()
    learned = learn_reward(args, device)
    learning_s = time.perf_counter() - started
    params = {"method": name, **learned.params}
    sha = save_reward(
        learned.module.cpu(), out / ARTEFACT_FILE, frame_size=learned.frame_size, method=name, kind=learned.kind,
        params=params,
    )  # fmt: skip
    reward = load_reward(out / ARTEFACT_FILE, threads=run.torch_threads)
    metrics = reward_metrics(reward, demos)
    git_commit, git_dirty = results.git_state()
    record = Result(
        method=name,
        stage="reward",
        config=protocol.config_for(run.config, run.embodiment).to_dict(),
        embodiment=held_out,
        seed=run.seed,
        reward=RewardInfo("learned", learned.frame_size, sha, learning_s, int(learned.images)),
        curve=(),
        wall_time_s=time.perf_counter() - started,
        hardware=results.hardware_info(device),
        datasets=(*learned.datasets, DatasetUsed(demos[0].dataset_id, "test_demos")),
        labels=tuple(learned.labels),
        reward_metrics=metrics,
        git_commit=git_commit,
        git_dirty=git_dirty,
        **provenance,
    )
    results.write_result(record, record_path, overwrite=True)
    return record


def _summary(result: Result) -> str:
    head = f"{result.method} on held-out {result.embodiment} ({result.config['name']}, seed {result.seed})"
    parts = []
    m = result.reward_metrics
    if m is not None:
        tau = "n/a" if m.kendall_tau is None else f"{m.kendall_tau:.3f}"
        acc = "n/a" if m.pairwise_accuracy is None else f"{m.pairwise_accuracy:.3f}"
        parts.append(f"Kendall's tau {tau}, pairwise accuracy {acc} on {m.n_episodes} held-out test demos")
    if result.reward.learning_wall_time_s is not None:
        parts.append(
            f"reward learned in {result.reward.learning_wall_time_s / 60:.1f} min "
            f"({result.reward.learning_images:,} images)"
        )
    if result.final is not None:
        f = result.final
        parts.append(f"eval_score {f.eval_score:.3f}, eval_return {f.eval_return:.1f} after {f.step} steps")
    return head + ": " + "; ".join(parts)


def main(
    args_type: type[A],
    learn_reward: Callable[[A, str], LearnedReward] | None,
    *,
    file: str | os.PathLike,
    paper: Mapping[str, Any] | None = None,
    smoke: Mapping[str, Any] | None = None,
    name: Callable[[A], str] | None = None,
    argv: Sequence[str] | None = None,
    ground_truth: Literal["sparse", "dense"] = "sparse",
) -> Result:
    """A method file's ``__main__``: parse, run the stages, print a one-line summary and where the results are.

    ``paper`` and ``smoke`` override the method's own defaults under those presets (``parse_args``);
    ``name(args)`` names the method when one file runs several (``xirl`` / ``xirl_mixed``).
    Bad input (arguments, datasets, artefacts, labels that would leak the held-out embodiment,
    a folder holding another run, a device this machine lacks) and disk errors naming their file
    exit with a one-line error and status 1 instead of a traceback.
    """
    args = parse_args(args_type, paper=paper, smoke=smoke, argv=argv)
    default_name = name(args) if name is not None else None
    try:
        result = run_method(args, learn_reward, file=file, name=default_name, ground_truth=ground_truth)
    except (ValueError, OSError, DatasetError, LeakageError, RuntimeError) as err:
        sys.exit(f"error: {err}")
    print(_summary(result))
    if result.reward_metrics is not None:
        truth = ground_truth_metrics(test_demos(result.embodiment, progress=False))
        print(
            f"the ground-truth reward on the same demos: Kendall's tau {truth.kendall_tau:.3f}, "
            f"pairwise accuracy {truth.pairwise_accuracy:.3f}"
        )
    rewards = reward_dir(args.run, result.method)  # type: ignore[attr-defined]
    out = rewards if result.stage == "reward" else run_dir(args.run, result.method, args.protocol)  # type: ignore[attr-defined]
    learned_elsewhere = result.reward.kind == "learned" and rewards != out
    print(f"results in {out}" + (f" (the reward in {rewards})" if learned_elsewhere else ""))
    return result
