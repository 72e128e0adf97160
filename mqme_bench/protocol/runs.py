"""The protocol's runs: ``run`` (SAC with a reward, scored by the ground truth) and ``run_random_policy``.

``run`` reads as three steps: ``_prepare`` checks its arguments (the run's, then a learned reward's
provenance and test demos) into a frozen ``_PreparedRun``; under the folder's lock
``_train_and_evaluate`` resumes from the newest checkpoint or starts over, then trains, evaluates
and checkpoints in the CleanRL order; ``_finish`` writes ``model.zip`` and the finished
``result.json`` and drops the checkpoints. ``_PreparedRun.result`` assembles the ``Result`` that
every checkpoint and the end write.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Final

from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv
from tqdm import tqdm

from mqme_bench import results
from mqme_bench.data.dataset import Episode
from mqme_bench.data.splits import test_demos as held_out_test_demos
from mqme_bench.envs.embodiments import Embodiment, get_embodiment
from mqme_bench.metrics import RewardFn, RewardMetrics, reward_frame_size
from mqme_bench.metrics import reward_metrics as score_reward
from mqme_bench.protocol.checkpoints import (
    CHECKPOINTS,
    _drop_checkpoints,
    _load_checkpoint,
    _save_checkpoint,
    _save_model,
    check_writable,
    run_lock,
    write_result,
)
from mqme_bench.protocol.config import MAX_SEED, SEED_BLOCK, ProtocolConfig
from mqme_bench.protocol.envs import make_training_env
from mqme_bench.protocol.evaluation import _Evaluator, random_policy_reference
from mqme_bench.protocol.sac import _SAC, _new_model, resolve_device
from mqme_bench.protocol.tracking import Tracking, _import_wandb, _Progress, _Scalars, _summary_writer, show_progress
from mqme_bench.results import DatasetUsed, EvalPoint, LabelsUsed, MethodFile, Result, RewardInfo
from mqme_bench.run_key import RunKey

RESULT_FILE: Final = "result.json"


@dataclass(frozen=True)
class _PreparedRun:
    """A run whose arguments passed every check: what it trains on and what its result records.

    ``reward`` is ``None`` for the ground truth (``reward_info.kind == "ground_truth"``, sparse or,
    with ``dense_reward``, the environment's shaping); a learned reward comes with its frame size
    settled in ``reward_info``, the held-out test demos it is scored on (their dataset recorded
    last in ``datasets`` with role ``"test_demos"``) and any ``reward_metrics`` already computed.
    """

    method: str
    config: ProtocolConfig
    embodiment: str
    seed: int
    device: str
    reward: RewardFn | None
    reward_info: RewardInfo
    datasets: tuple[DatasetUsed, ...]
    labels: tuple[LabelsUsed, ...]
    test_demos: Sequence[Episode] | None
    reward_metrics: RewardMetrics | None
    method_file: MethodFile | None
    method_args: Mapping[str, Any]
    dense_reward: bool

    def identity(self) -> dict[str, Any]:
        """What a checkpoint must record to be resumed by this run (checked before any tensor is read)."""
        identity = {
            "method": self.method,
            "config": self.config.to_dict(),
            "embodiment": self.embodiment,
            "seed": self.seed,
            "reward": asdict(self.reward_info),
        }
        if self.dense_reward:  # only then: the identity of every other run's checkpoints stays as it was
            identity["dense_reward"] = True
        return identity

    def hyperparameters(self) -> dict[str, Any]:
        """The run's settings, flat: the TensorBoard text table and the W&B config."""
        hyperparameters = {"method": self.method, "embodiment": self.embodiment, "seed": self.seed}
        hyperparameters.update(self.config.to_dict())
        hyperparameters.update({f"reward.{k}": v for k, v in asdict(self.reward_info).items()})
        hyperparameters.update({f"method.{k}": v for k, v in self.method_args.items()})
        return hyperparameters

    def result(self, state: Mapping[str, Any], status: str, wall_time_s: float, hardware: Any, git: Any) -> Result:
        """The ``Result`` of this run in ``state`` (curve, resumptions, reward metrics), ``git`` = ``git_state()``."""
        git_commit, git_dirty = git
        return Result(
            method=self.method,
            stage="rl",
            config=self.config.to_dict(),
            embodiment=self.embodiment,
            seed=self.seed,
            reward=self.reward_info,
            curve=tuple(state["curve"]),
            wall_time_s=wall_time_s,
            hardware=hardware,
            status=status,
            datasets=self.datasets,
            labels=self.labels,
            method_file=self.method_file,
            method_args=dict(self.method_args),
            reward_metrics=state["reward_metrics"],
            resumed_at=tuple(state["resumed_at"]),
            git_commit=git_commit,
            git_dirty=git_dirty,
        )


def _check_run(config: ProtocolConfig, emb: Embodiment, seed: int) -> None:
    if not isinstance(seed, int) or not 0 <= seed < MAX_SEED:
        raise ValueError(f"seed must be an int in [0, {MAX_SEED}), got {seed!r}")
    block = config.n_envs * emb.max_episode_steps
    if config.checkpoint_every % block:
        raise ValueError(
            f"checkpoint_every ({config.checkpoint_every}) must be a multiple of n_envs x the {emb.name} episode "
            f"length ({block}): checkpoints are taken at episode boundaries"
        )
    if config.total_steps // emb.max_episode_steps + config.n_envs > SEED_BLOCK:
        raise ValueError(f"more than {SEED_BLOCK} training episodes would overlap the next seed's layouts")


def _check_provenance(reward_info: RewardInfo, datasets: Sequence[DatasetUsed], labels: Sequence[LabelsUsed]) -> None:
    """A learned reward cannot run without saying what it was learned from."""
    if not any(d.role == "train" for d in datasets):
        raise ValueError("a learned reward needs datasets=[DatasetUsed(<id>, 'train'), ...]: what it was learned from")
    if not labels:
        raise ValueError("a learned reward needs labels=[LabelsUsed(...), ...]: the labels it consumed")
    if reward_info.kind != "learned":
        raise ValueError(f"reward_info.kind must be 'learned' for a reward callable, got {reward_info.kind!r}")


def _check_learned_reward(
    reward: RewardFn,
    emb: Embodiment,
    reward_info: RewardInfo | None,
    datasets: Sequence[DatasetUsed],
    labels: Sequence[LabelsUsed],
    test_demos: Sequence[Episode] | None,
    reward_metrics: RewardMetrics | None,
) -> tuple[RewardInfo, Sequence[Episode]]:
    """A learned reward's record (frame size settled) and test demos, its provenance and metrics checked."""
    if reward_info is None:
        reward_info = RewardInfo(
            kind="learned", frame_size=reward_frame_size(reward), artefact_sha256=getattr(reward, "sha256", None)
        )
    reward_info = replace(reward_info, frame_size=reward_frame_size(reward, reward_info.frame_size))
    _check_provenance(reward_info, datasets, labels)
    if test_demos is None:
        test_demos = held_out_test_demos(emb.name)
    if len(test_demos) < 2:
        raise ValueError(f"test_demos must hold at least 2 episodes, got {len(test_demos)}")
    if any(e.embodiment != emb.name for e in test_demos):
        raise ValueError(f"test_demos must all be of the held-out embodiment {emb.name!r}")
    scored = None if reward_metrics is None else (reward_metrics.n_episodes, reward_metrics.frame_size)
    if scored is not None and scored != (len(test_demos), reward_info.frame_size):
        raise ValueError(
            f"reward_metrics scored {scored[0]} episodes at {scored[1]} px, not these {len(test_demos)} "
            f"test demos at the reward's {reward_info.frame_size} px"
        )
    return reward_info, test_demos


def _prepare(
    method: str,
    reward: RewardFn | None,
    *,
    config: ProtocolConfig,
    embodiment: str,
    seed: int,
    reward_info: RewardInfo | None,
    datasets: Sequence[DatasetUsed],
    labels: Sequence[LabelsUsed],
    test_demos: Sequence[Episode] | None,
    reward_metrics: RewardMetrics | None,
    method_file: MethodFile | None,
    method_args: Mapping[str, Any] | None,
    device: str,
    tracking: Tracking | None,
    dense_reward: bool,
) -> _PreparedRun:
    """``run``'s arguments checked: ``ValueError`` names the first bad one; tracking without wandb: ``ImportError``."""
    emb = get_embodiment(embodiment)
    _check_run(config, emb, seed)
    device = resolve_device(device)
    if tracking is not None:
        _import_wandb()  # fails before anything runs
    datasets = list(datasets)
    if reward is None:
        if reward_info is not None or datasets or labels or test_demos is not None or reward_metrics is not None:
            raise ValueError("the ground-truth reward takes no reward_info, datasets, labels, test_demos or metrics")
        reward_info = RewardInfo(kind="ground_truth")
    elif dense_reward:
        raise ValueError("dense_reward is the environment's own shaping: it takes no learned reward")
    else:
        reward_info, test_demos = _check_learned_reward(
            reward, emb, reward_info, datasets, labels, test_demos, reward_metrics
        )
        datasets.append(DatasetUsed(test_demos[0].dataset_id, "test_demos"))
    return _PreparedRun(
        method=method,
        config=config,
        embodiment=emb.name,
        seed=seed,
        device=device,
        reward=reward,
        reward_info=reward_info,
        datasets=tuple(datasets),
        labels=tuple(labels),
        test_demos=test_demos,
        reward_metrics=reward_metrics,
        method_file=method_file,
        method_args=dict(method_args or {}),
        dense_reward=dense_reward,
    )


def _start_or_resume(prepared: _PreparedRun, ckpt_dir: Path, venv: VecEnv) -> tuple[_SAC, dict[str, Any], bool]:
    """The model and run state of the newest checkpoint, else a new model (the reward scored unless it was given).

    The state is what a checkpoint saves: ``identity``, ``curve``, ``wall_time_s``, ``resumed_at``
    and ``reward_metrics``; the flag says whether the run resumed.
    """
    identity = prepared.identity()
    config, seed, device = prepared.config, prepared.seed, prepared.device
    resumed = _load_checkpoint(ckpt_dir, identity, config, venv, seed, device)
    if resumed is not None:
        model, state = resumed
        state["resumed_at"].append(model.num_timesteps)
        return model, state, True
    model = _new_model(config, venv, seed, device)
    metrics = prepared.reward_metrics
    if prepared.reward is not None and metrics is None:
        metrics = score_reward(prepared.reward, prepared.test_demos, size=prepared.reward_info.frame_size)  # type: ignore[arg-type]
    state = {"identity": identity, "curve": [], "wall_time_s": 0.0, "resumed_at": [], "reward_metrics": metrics}
    return model, state, False


@dataclass
class _Logs:
    """Where a run's evaluations go besides its curve: the progress bar, TensorBoard, W&B (and the videos)."""

    evaluator: _Evaluator
    writer: Any
    wandb: Any

    def evaluate(self, model: SAC, curve: list[EvalPoint], bar: tqdm) -> None:
        """Score the deterministic policy with the ground truth; append the point to ``curve`` and log it."""
        point = self.evaluator(lambda obs: model.predict(obs, deterministic=True)[0], model.num_timesteps)
        curve.append(point)
        bar.set_postfix(eval_score=f"{point.eval_score:.3f}", eval_return=f"{point.eval_return:.1f}")
        if self.writer is not None:
            self.writer.add_scalar("charts/eval_score", point.eval_score, point.step)
            self.writer.add_scalar("charts/eval_return", point.eval_return, point.step)
        if self.wandb is not None and self.evaluator.video_dir is not None:
            video = self.wandb.Video(str(self.evaluator.video_path(point.step)), format="mp4")
            self.wandb.log({"videos/eval": video, "global_step": point.step})

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.wandb is not None:
            self.wandb.finish()
        self.evaluator.close()


def _open_logs(
    prepared: _PreparedRun, out: Path, model: SAC, resumed: bool, capture_video: bool, tracking: Tracking | None
) -> _Logs:
    """The evaluator, W&B (with ``tracking``) and the TensorBoard writer, set as ``model``'s SB3 logger."""
    config = prepared.config
    video_dir = out / "videos" if capture_video else None
    evaluator = _Evaluator(prepared.embodiment, config.eval_episodes, config.frame_stack, video_dir)
    hyperparameters = prepared.hyperparameters()
    wandb = None
    if tracking is not None:
        wandb = _import_wandb()
        identity = prepared.identity()
        run_id = hashlib.sha256(repr(sorted(identity.items())).encode()).hexdigest()[:16]  # the same run resumes
        out.mkdir(parents=True, exist_ok=True)
        wandb.init(
            project=tracking.project,
            entity=tracking.entity,
            name=RunKey(prepared.method, prepared.embodiment, config.name, prepared.seed).name,
            id=run_id,
            resume="allow",
            config=results.jsonable(hyperparameters),
            dir=str(out),
            sync_tensorboard=True,
            save_code=True,
        )
    # Events after the checkpoint belong to the lost segment: drop them (everything, when
    # starting over), so the logs hold each step once, as result.json does.
    writer = _summary_writer(out / "tb", purge_step=model.num_timesteps + 1 if resumed else 0)
    if writer is not None and not resumed:
        table = "\n".join(f"|{k}|{v}|" for k, v in hyperparameters.items())
        writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
    model.set_logger(Logger(None, [_Scalars(writer)] if writer is not None else []))
    return _Logs(evaluator, writer, wandb)


def _train_and_evaluate(
    prepared: _PreparedRun,
    model: SAC,
    state: dict[str, Any],
    logs: _Logs,
    checkpoint: Callable[[], None],
    progress: bool | None,
    on_step: Callable[[int], None] | None,
) -> None:
    """Evaluate at step 0, then learn ``eval_every`` steps and evaluate until ``total_steps``, checkpointing between.

    A checkpoint (``checkpoint()``) follows every evaluation at a multiple of ``checkpoint_every``
    before the last; a resumed run continues from its checkpoint's step and curve.
    """
    config = prepared.config
    desc = f"{prepared.method} {prepared.embodiment} seed {prepared.seed}"
    with tqdm(
        total=config.total_steps,
        initial=model.num_timesteps,
        desc=desc,
        unit="step",
        disable=not show_progress(progress),
    ) as bar:
        callback = _Progress(bar, logs.writer, config.n_envs, on_step)
        if not state["curve"]:
            logs.evaluate(model, state["curve"], bar)
        while model.num_timesteps < config.total_steps:
            model.learn(config.eval_every, callback=callback, log_interval=1, reset_num_timesteps=False)
            logs.evaluate(model, state["curve"], bar)
            if model.num_timesteps % config.checkpoint_every == 0 and model.num_timesteps < config.total_steps:
                checkpoint()


def _finish(model: SAC, final: Result, out: Path, overwrite: bool) -> Result:
    """Write the final policy (``model.zip``) and ``final`` as ``result.json``; drop the checkpoints."""
    _save_model(model, out / "model.zip")
    write_result(final, out / RESULT_FILE, overwrite)
    _drop_checkpoints(out / CHECKPOINTS)
    return final


def run(
    method: str,
    reward: RewardFn | None = None,
    *,
    config: ProtocolConfig,
    out_dir: str | os.PathLike,
    embodiment: str = "mediumstick",
    seed: int = 0,
    reward_info: RewardInfo | None = None,
    datasets: Sequence[DatasetUsed] = (),
    labels: Sequence[LabelsUsed] = (),
    test_demos: Sequence[Episode] | None = None,
    reward_metrics: RewardMetrics | None = None,
    method_file: MethodFile | None = None,
    method_args: Mapping[str, Any] | None = None,
    device: str = "auto",
    overwrite: bool = False,
    progress: bool | None = None,
    on_step: Callable[[int], None] | None = None,
    capture_video: bool = False,
    tracking: Tracking | None = None,
    dense_reward: bool = False,
) -> Result:
    """Train SAC on ``embodiment`` with ``reward``, evaluate it with the ground truth, write ``out_dir/result.json``.

    A learned reward is first scored on the held-out embodiment's test demos (``reward_metrics``,
    recorded with the demos' dataset id; metrics given are recorded as they are), and must come with
    its provenance: the datasets it was learned from and the labels it consumed. The run holds
    ``out_dir``'s lock (``run_lock``): a second run in the same folder fails at once with
    ``RuntimeError`` naming the first.

    Args:
        method: the method's name, recorded in the result (e.g. ``"gt_sac"``, ``"xirl"``).
        reward: ``None`` for the ground truth, else frames ``(N, S, S, 3)`` uint8 -> rewards
            ``(N,)`` applied to post-step frames; ``S`` is ``reward.frame_size`` (a
            ``mqme_bench.rewards.LoadedReward`` has it) or ``reward_info.frame_size``.
        config: the protocol config (``config_for("quick")``, ``config_for("paper", embodiment)``).
        out_dir: the run's folder; rerunning with the same folder resumes a killed run.
        embodiment: the held-out embodiment the policy is trained on.
        seed: run seed in ``[0, MAX_SEED)``.
        reward_info: the learned reward's record (kind ``"learned"``, frame size, artefact
            sha256, learning cost); default from ``reward``'s ``frame_size`` and ``sha256``.
        datasets: datasets the reward was learned from (role ``"train"``, required for a
            learned reward) and its goal set (``"goal_set"``).
        labels: the labels the method consumed (at least one kind for a learned reward).
        test_demos: the episodes the reward is scored on (default: the held-out embodiment's
            test demos, ``mqme_bench.data.test_demos``).
        reward_metrics: the reward's metrics on ``test_demos`` already computed (the reward stage's,
            for the same artefact), so the reward is not scored a second time; ``ValueError`` unless
            they count ``len(test_demos)`` episodes at the reward's frame size.
        method_file: the file that produced the run (``results.method_file_info(__file__)``).
        method_args: the method's own arguments, recorded as they are.
        device: torch device, ``"auto"`` = CUDA if available; ``ValueError`` for one this machine
            lacks (``protocol.resolve_device``).
        overwrite: replace a finished result and discard checkpoints in ``out_dir``.
        progress: show a progress bar with the latest evaluation; ``None``: only when stderr is a
            terminal, unless the environment variable ``MQME_PROGRESS`` is ``1`` (or ``0``: never).
        on_step: called with the env steps so far after every vector step (tests use it to
            simulate a crash).
        capture_video: write the first evaluation episode of every evaluation as
            ``out_dir/videos/eval_step<step>.mp4`` (uploaded as ``videos/eval`` with ``tracking``).
        tracking: mirror the TensorBoard logs to Weights & Biases (``pip install wandb``), saving
            the code of the running script.
        dense_reward: with ``reward=None``, train on the environment's dense shaping
            (``SweepEnv(dense_reward=True)``, the original's unused shaping) instead of the sparse
            ground truth; evaluation scores the sparse ground truth as always.
    """
    prepared = _prepare(
        method, reward, config=config, embodiment=embodiment, seed=seed, reward_info=reward_info, datasets=datasets,
        labels=labels, test_demos=test_demos, reward_metrics=reward_metrics, method_file=method_file,
        method_args=method_args, device=device, tracking=tracking, dense_reward=dense_reward,
    )  # fmt: skip
    out = Path(out_dir)
    with run_lock(out):  # one run per folder: a second fails at once, naming the first
        result_path, ckpt_dir = out / RESULT_FILE, out / CHECKPOINTS
        if overwrite:
            shutil.rmtree(ckpt_dir, ignore_errors=True)
            shutil.rmtree(out / "tb", ignore_errors=True)
        else:
            check_writable(result_path)
        started = time.perf_counter()
        venv = make_training_env(
            prepared.embodiment, config, seed, reward, prepared.reward_info.frame_size, dense_reward
        )
        model, state, resumed = _start_or_resume(prepared, ckpt_dir, venv)
        logs = _open_logs(prepared, out, model, resumed, capture_video, tracking)
        git, hardware = results.git_state(), results.hardware_info(prepared.device)
        wall_before = state["wall_time_s"]

        def result(status: str) -> Result:
            return prepared.result(state, status, wall_before + time.perf_counter() - started, hardware, git)

        def checkpoint() -> None:
            state["wall_time_s"] = wall_before + time.perf_counter() - started
            _save_checkpoint(ckpt_dir, model, venv, state)
            write_result(result("running"), result_path, overwrite)

        try:
            _train_and_evaluate(prepared, model, state, logs, checkpoint, progress, on_step)
        finally:
            logs.close()
            venv.close()
        return _finish(model, result("finished"), out, overwrite)


def run_random_policy(
    config: ProtocolConfig,
    out_dir: str | os.PathLike,
    embodiment: str = "mediumstick",
    seed: int = 0,
    overwrite: bool = False,
) -> Result:
    """Evaluate the random policy on ``config``'s evaluation episodes; write ``out_dir/result.json`` (``random``)."""
    path = Path(out_dir) / RESULT_FILE
    if not overwrite:
        check_writable(path)
    started = time.perf_counter()
    point = random_policy_reference(embodiment, config.eval_episodes, seed, config.frame_stack)
    git_commit, git_dirty = results.git_state()
    result = Result(
        method="random",
        config=config.to_dict(),
        embodiment=get_embodiment(embodiment).name,
        seed=seed,
        reward=RewardInfo(kind="none"),
        curve=(point,),
        wall_time_s=time.perf_counter() - started,
        hardware=results.hardware_info("cpu"),
        git_commit=git_commit,
        git_dirty=git_dirty,
    )
    write_result(result, path, overwrite)
    return result
