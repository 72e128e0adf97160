"""THE evaluation protocol: SAC on the held-out embodiment with a method's reward, scored by the ground truth.

Every method is scored by the same run; only the reward differs. ``run`` trains
stable-baselines3 SAC on the held-out embodiment (MediumStick by default) from state
observations, the last ``frame_stack`` (3) state vectors stacked, as XIRL did. The reward is
either the environment's ground truth (``reward=None``) or a method's batched callable
``frames (N, H, W, 3) uint8 -> rewards (N,)`` applied to the rendered frame of each *post-step*
state ``r(s_{t+1})``: after every vector step the post-step world states of all sub-envs are
rendered and rewarded in one call. The policy is evaluated with
the ground-truth reward at step 0 and every ``eval_every`` steps on ``eval_episodes``
deterministic episodes (the mean action), whose layouts come from ``reset(seed=EVAL_SEED_BASE + j)``.

Seeds: training episode ``k`` of sub-env ``i`` resets with ``training_seed(seed, i, k, n_envs)``
``= seed * SEED_BLOCK + k * n_envs + i``, below ``EVAL_SEED_BASE`` for every allowed run seed
(``0 <= seed < MAX_SEED``), so training and evaluation layouts never share a seed. SB3 itself
draws replay minibatches from NumPy's global generator and policy noise from torch's; it seeds
them from the run seed (SB3's ``seed=``) and checkpoints save and restore their states.

Output, in ``out_dir``: ``result.json`` (``mqme_bench.results``; a running version is written at
each checkpoint), ``model.zip`` (the final policy), ``tb/`` (TensorBoard: ``charts/eval_score``,
``charts/eval_return``, ``charts/episodic_return`` (the reward being optimised),
``charts/episodic_length``, ``charts/episodic_final_blocks``, ``charts/SPS``,
``losses/actor_loss``, ``losses/critic_loss`` (also as CleanRL's ``losses/qf_loss``),
``losses/qf1_values``, ``losses/qf2_values``, ``losses/alpha``, ``losses/alpha_loss``, and the
run's hyperparameters as text; mirrored to Weights & Biases with ``tracking``) and, while
running, ``checkpoints/``. Checkpoints are taken after an evaluation at episode boundaries and
hold no pickles: ``state.json`` (run state, SB3 counters, generator states), ``tensors.pt``
(state dicts, read with ``weights_only=True``) and ``replay.npz`` (read with
``allow_pickle=False``); the identity in ``state.json`` is checked before any tensor is read, so
a run folder from elsewhere never executes code. Run the same call again after a crash and it
resumes from the newest checkpoint, reproducing the uninterrupted run exactly on the same CPU
machine (CUDA kernels need not repeat bit for bit). A checkpoint that cannot be parsed is set
aside as ``*.unreadable`` (never deleted) and the one before it is used, else the run restarts;
a disk or permission error stops the run with ``CheckpointError`` and changes nothing. A
finished result is never overwritten unless ``overwrite=True``. The reward callable must be
deterministic and stateless across calls.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import random
import shutil
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Annotated, Any, Final

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FrameStackObservation
from numpy.typing import NDArray
from tqdm import tqdm

try:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import KVWriter, Logger
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
    from tyro.conf import Suppress
except ImportError as err:  # pragma: no cover - depends on the install
    raise ImportError(
        "mqme_bench.protocol needs torch, stable-baselines3 and tyro: pip install 'mqme-bench[rl]'"
    ) from err

from mqme_bench import results
from mqme_bench.data.dataset import Episode
from mqme_bench.data.splits import test_demos as held_out_test_demos
from mqme_bench.envs.embodiments import Embodiment, get_embodiment
from mqme_bench.envs.geometry import NUM_DEBRIS
from mqme_bench.envs.render import get_renderer
from mqme_bench.envs.world import CONTROL_HZ
from mqme_bench.metrics import RewardFn, RewardMetrics, apply_reward, reward_frame_size, reward_metrics
from mqme_bench.results import DatasetUsed, EvalPoint, LabelsUsed, MethodFile, Result, RewardInfo

__all__ = [
    "CONFIGS",
    "EVAL_SEED_BASE",
    "MAX_SEED",
    "PAPER",
    "PAPER_STEPS",
    "QUICK",
    "CheckpointError",
    "ProtocolConfig",
    "Tracking",
    "config_for",
    "make_env",
    "make_training_env",
    "named_config",
    "random_policy_reference",
    "run",
    "run_random_policy",
    "training_seed",
]

EVAL_SEED_BASE: Final = 1_000_000_000
SEED_BLOCK: Final = 1_000_000
MAX_SEED: Final = EVAL_SEED_BASE // SEED_BLOCK
PAPER_STEPS: Final = {"gripper": 500_000, "shortstick": 500_000, "mediumstick": 250_000, "longstick": 75_000}
RESULT_FILE: Final = "result.json"
CHECKPOINTS: Final = "checkpoints"


@dataclass(frozen=True)
class ProtocolConfig:
    """SAC and evaluation settings of a named protocol configuration; recorded in every result.

    Steps are environment steps summed over the sub-envs (one step of 4 sub-envs is 4 steps).

    Attributes:
        name: the config's name (``paper``, ``quick``; ``<name>-custom`` once overridden).
        total_steps: training env steps.
        learning_starts: steps of uniform random actions that fill the replay buffer before the
            first update.
        buffer_size: replay capacity in transitions (allocated as ``min(buffer_size,
            total_steps)``, which behaves identically: the buffer never wraps).
        batch_size: transitions per SAC update.
        hidden_sizes: hidden layers of the actor MLP and of each of the twin critics (ReLU).
        learning_rate: Adam learning rate of the actor, the critics and the temperature.
        init_temperature: initial entropy coefficient alpha; learned, target entropy ``-|A|``.
        tau: Polyak coefficient of the target critics.
        target_update_interval: the target critics move every this many gradient steps.
        gamma: discount.
        frame_stack: observations stack the last this many state vectors (the reset state
            repeated at the start), shape ``(frame_stack, state_dim)``.
        n_envs: training sub-envs stepped together (one process); their post-step frames are
            rendered and rewarded in one batch.
        gradient_steps: SAC updates after each vector step; ``gradient_steps == n_envs`` keeps
            XIRL's one update per env step.
        eval_every: env steps between evaluations (plus one at step 0).
        eval_episodes: deterministic evaluation episodes (seeds ``EVAL_SEED_BASE + 0 .. E - 1``).
        checkpoint_every: env steps between checkpoints, a multiple of ``eval_every`` and of
            ``n_envs`` x the episode length.
    """

    name: Annotated[str, Suppress]  # a CLI never sets it: named_config derives it
    total_steps: int
    learning_starts: int
    buffer_size: int
    batch_size: int
    hidden_sizes: tuple[int, ...]
    learning_rate: float
    init_temperature: float
    tau: float
    target_update_interval: int
    gamma: float
    frame_stack: int
    n_envs: int
    gradient_steps: int
    eval_every: int
    eval_episodes: int
    checkpoint_every: int

    def __post_init__(self) -> None:
        if not results.NAME_PATTERN.match(self.name):
            raise ValueError(f"config name {self.name!r} must be letters, digits and _ . + -")
        positive = ("total_steps", "buffer_size", "batch_size", "target_update_interval", "frame_stack", "n_envs")
        positive += ("gradient_steps", "eval_every", "eval_episodes", "checkpoint_every")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(f"learning_starts must be an int >= 0, got {self.learning_starts!r}")
        if self.learning_starts >= self.total_steps:
            raise ValueError(
                f"learning_starts ({self.learning_starts}) must be below total_steps ({self.total_steps}): "
                "SAC would never make a gradient update"
            )
        if not self.hidden_sizes or any(not isinstance(h, int) or h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be a non-empty tuple of ints >= 1, got {self.hidden_sizes!r}")
        for name, lo, hi in (("learning_rate", 0, 1), ("tau", 0, 1), ("gamma", 0, 1), ("init_temperature", 0, 1e6)):
            value = getattr(self, name)
            if not lo < value <= hi:
                raise ValueError(f"{name} must lie in ({lo}, {hi}], got {value!r}")
        if self.eval_every % self.n_envs:
            raise ValueError(f"eval_every ({self.eval_every}) must be a multiple of n_envs ({self.n_envs})")
        if self.total_steps % self.eval_every:
            raise ValueError(f"total_steps ({self.total_steps}) must be a multiple of eval_every ({self.eval_every})")
        if self.checkpoint_every % self.eval_every:
            raise ValueError(
                f"checkpoint_every ({self.checkpoint_every}) must be a multiple of eval_every ({self.eval_every})"
            )
        if self.batch_size > min(self.buffer_size, self.total_steps):
            what = "total_steps" if self.total_steps < self.buffer_size else "buffer_size"
            raise ValueError(
                f"batch_size ({self.batch_size}) exceeds {what} ({min(self.buffer_size, self.total_steps)}): "
                "the replay buffer never holds that many transitions"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ProtocolConfig:
        """From ``to_dict()`` or a results file's ``config``; ``ValueError`` naming missing or unknown fields."""
        names = {f.name for f in fields(cls)}
        if set(data) != names:
            raise ValueError(
                f"config fields differ: missing {sorted(names - set(data))}, unknown {sorted(set(data) - names)}"
            )
        return cls(**{**data, "hidden_sizes": tuple(data["hidden_sizes"])})


PAPER: Final = ProtocolConfig(
    name="paper",
    total_steps=PAPER_STEPS["mediumstick"],
    learning_starts=5_000,
    buffer_size=1_000_000,
    batch_size=1024,
    hidden_sizes=(1024, 1024),
    learning_rate=1e-4,
    init_temperature=0.1,
    tau=0.005,
    target_update_interval=2,
    gamma=0.99,
    frame_stack=3,
    n_envs=1,
    gradient_steps=1,
    eval_every=5_000,
    eval_episodes=50,
    checkpoint_every=50_000,
)
"""XIRL's and the MQME paper's SAC (``xirl/base_configs/rl.py``); steps per embodiment from ``PAPER_STEPS``.

SB3's SAC differs from XIRL's in two details the protocol keeps: PyTorch's default layer init
(XIRL: orthogonal, zero bias) and log-std clipped to [-20, 2] (XIRL: tanh-squashed into [-5, 2]).
"""

QUICK: Final = ProtocolConfig(
    name="quick",
    total_steps=50_000,
    learning_starts=2_000,
    buffer_size=1_000_000,
    batch_size=256,
    hidden_sizes=(256, 256),
    learning_rate=3e-4,
    init_temperature=0.1,
    tau=0.005,
    target_update_interval=2,
    gamma=0.99,
    frame_stack=3,
    n_envs=1,
    gradient_steps=1,
    eval_every=5_000,
    eval_episodes=50,
    checkpoint_every=10_000,
)
"""CPU-sized: 256-unit MLPs, batch 256, lr 3e-4, 50k steps. One ground-truth seed on MediumStick took
16 min on a 2-core CPU with one torch thread, eval_score 0.0 -> 0.43 (the README has the curve)."""

CONFIGS: Final = {"paper": PAPER, "quick": QUICK}


def config_for(name: str, embodiment: str = "mediumstick", **overrides: Any) -> ProtocolConfig:
    """The named config for ``embodiment`` (``paper`` takes its step budget from ``PAPER_STEPS``).

    ``overrides`` replace fields (``None`` values are ignored, for CLIs); a config that differs
    from the named one is renamed ``<name>-custom``, so results never pass it off as the original.
    """
    if name not in CONFIGS:
        raise ValueError(f"unknown config {name!r}; choose one of {sorted(CONFIGS)}")
    base = CONFIGS[name]
    if name == "paper":
        base = replace(base, total_steps=PAPER_STEPS[get_embodiment(embodiment).name])
    known = {f.name for f in fields(ProtocolConfig)} - {"name"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown config field(s) {unknown}; valid: {sorted(known)}")
    changes = {k: v for k, v in overrides.items() if v is not None and v != getattr(base, k)}
    return replace(base, name=f"{name}-custom", **changes) if changes else base


def named_config(config: ProtocolConfig, name: str, embodiment: str = "mediumstick") -> ProtocolConfig:
    """``config`` named ``name`` if it equals ``config_for(name, embodiment)`` field for field, else ``<name>-custom``.

    Command lines start from a named config and may override any field; this keeps the
    recorded name honest whatever the fields say.
    """
    base = config_for(name, embodiment)
    return replace(config, name=name if replace(config, name=base.name) == base else f"{name}-custom")


@dataclass(frozen=True)
class Tracking:
    """Weights & Biases tracking of a run (CleanRL's ``--track``): it mirrors the TensorBoard scalars.

    ``WANDB_MODE=offline`` keeps everything on disk (``<out_dir>/wandb``) for a later ``wandb sync``.
    """

    project: str = "mqme-bench"
    entity: str | None = None


def training_seed(seed: int, env_index: int, episode: int, n_envs: int) -> int:
    """The ``reset`` seed of training episode ``episode`` of sub-env ``env_index`` in a run with ``seed``."""
    return seed * SEED_BLOCK + episode * n_envs + env_index


def make_env(embodiment: str = "mediumstick", frame_stack: int = 3) -> gym.Env:
    """The protocol's env: state observations of ``embodiment``, stacked to ``(frame_stack, state_dim)`` float32."""
    return FrameStackObservation(gym.make(get_embodiment(embodiment).env_id, obs_type="state"), frame_stack)


class _ScheduledSeeds(gym.Wrapper):
    """Resets episode ``k`` with seed ``first + stride * k``, ignoring the seed a caller passes."""

    def __init__(self, env: gym.Env, first: int, stride: int):
        super().__init__(env)
        self.first, self.stride, self.next_episode = first, stride, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = self.first + self.stride * self.next_episode
        self.next_episode += 1
        return self.env.reset(seed=seed, options=options)


class _FrameReward(VecEnvWrapper):
    """Replaces the env reward by ``reward_fn`` of the post-step frames of all sub-envs, in one call."""

    def __init__(self, venv: VecEnv, reward_fn: RewardFn, frame_size: int):
        super().__init__(venv)
        self.reward_fn, self.frame_size = reward_fn, frame_size
        self._styles: list[Any] = []

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        # The style of the episode the post-step state belongs to: read before a done resets it.
        self._styles = self.venv.get_attr("style")
        self.venv.step_async(actions)

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        # Frame by frame, not render_batch: for a handful of frames numba's parallel kernel costs more
        # than it saves, and its spinning OpenMP threads slowed torch several-fold on a 2-core CPU.
        frames = np.stack(
            [get_renderer(s, self.frame_size).render(info["world_state"]) for s, info in zip(self._styles, infos)]
        )
        return obs, apply_reward(self.reward_fn, frames).astype(np.float32), dones, infos


def make_training_env(
    embodiment: str, config: ProtocolConfig, seed: int, reward: RewardFn | None = None, frame_size: int | None = None
) -> VecEnv:
    """The training vector env (SB3 ``DummyVecEnv`` of ``config.n_envs``), with the seed schedule and the reward.

    With ``reward=None`` the reward is the ground truth (fraction of blocks in the goal);
    otherwise it is ``reward`` of the post-step frames at the reward's ``frame_size`` pixels
    (``reward_frame_size``).
    """
    n = config.n_envs

    def thunk(i: int) -> Callable[[], gym.Env]:
        return lambda: _ScheduledSeeds(make_env(embodiment, config.frame_stack), training_seed(seed, i, 0, n), n)

    venv: VecEnv = DummyVecEnv([thunk(i) for i in range(n)])
    return venv if reward is None else _FrameReward(venv, reward, reward_frame_size(reward, frame_size))


class _SAC(SAC):
    """SB3's SAC with XIRL's target schedule: the target critics move on every
    ``target_update_interval``-th gradient step of the run (SB3 counts within each ``train``
    call, which with one gradient step per call moves them on every step)."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        interval, tau = self.target_update_interval, self.tau
        self.target_update_interval = 1
        try:
            for _ in range(gradient_steps):
                self.tau = tau if self._n_updates % interval == 0 else 0.0  # tau 0 leaves the targets as they are
                with self._recording_q_values() as q:
                    super().train(1, batch_size)
                if q:
                    self.logger.record("train/qf1_values", q[0])
                    self.logger.record("train/qf2_values", q[1])
        finally:
            self.target_update_interval, self.tau = interval, tau

    @contextlib.contextmanager
    def _recording_q_values(self):
        """The twin critics' mean Q of the replayed (state, action) pairs of one update (their first call)."""
        forward, seen = self.critic.forward, []

        def record(*inputs):
            q = forward(*inputs)
            if not seen:
                seen.extend(float(v.detach().mean()) for v in q)
            return q

        self.critic.forward = record
        try:
            yield seen
        finally:
            del self.critic.forward


class _Evaluator:
    """``eval_episodes`` fixed-seed episodes played in lockstep with a batched policy."""

    def __init__(self, embodiment: str, episodes: int, frame_stack: int, video_dir: Path | None = None):
        self.envs = [make_env(embodiment, frame_stack) for _ in range(episodes)]
        self.video_dir = video_dir

    def __call__(self, act: Callable[[NDArray[np.float32]], NDArray[np.float32]], step: int) -> EvalPoint:
        obs = np.stack([env.reset(seed=EVAL_SEED_BASE + j)[0] for j, env in enumerate(self.envs)])
        frames = [self.envs[0].render()] if self.video_dir is not None else []
        returns = np.zeros(len(self.envs))
        while True:
            out = [env.step(a) for env, a in zip(self.envs, act(obs))]
            obs = np.stack([o[0] for o in out])
            returns += [o[1] for o in out]
            if self.video_dir is not None:
                frames.append(self.envs[0].render())
            ends = [o[2] or o[3] for o in out]
            if all(ends):
                break
            if any(ends):
                raise RuntimeError("evaluation episodes must all have the same length")
        if self.video_dir is not None:
            _write_video(self.video_dir / f"eval_step{step:08d}.mp4", frames)
        blocks = np.array([o[4]["blocks_in_goal"] for o in out])
        return EvalPoint(step=step, eval_score=float(blocks.mean() / NUM_DEBRIS), eval_return=float(returns.mean()))

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _save_model(model: SAC, path: Path) -> None:
    """SB3's ``model.zip``, written beside and renamed: never half a file, never through a link at ``path``."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.zip")
    model.save(tmp)
    os.chmod(tmp, 0o666 & ~results.current_umask())
    os.replace(tmp, path)


_STALE: Final = (".*.tmp", ".*.tmp.mp4", ".*.tmp.zip", "videos/.*.tmp.mp4", f"{CHECKPOINTS}/step-*.tmp")


def _remove_stale_temps(folder: Path) -> int:
    """Delete what writes killed mid-way left in ``folder`` (called holding its lock: no writer is alive)."""
    removed = 0
    for pattern in _STALE:
        for path in folder.glob(pattern):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed += 1
    return removed


def _write_video(path: Path, frames: list[NDArray[np.uint8]]) -> None:
    """The first evaluation episode as an mp4 (written beside, then renamed: never half a file)."""
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    iio.imwrite(tmp, np.stack(frames), fps=CONTROL_HZ, codec="libx264", macro_block_size=1)
    os.replace(tmp, path)


_SB3_SCALARS: Final = {
    "train/actor_loss": ("losses/actor_loss",),
    "train/critic_loss": ("losses/critic_loss", "losses/qf_loss"),  # CleanRL's name for the twin-critic loss
    "train/qf1_values": ("losses/qf1_values",),
    "train/qf2_values": ("losses/qf2_values",),
    "train/ent_coef": ("losses/alpha",),
    "train/ent_coef_loss": ("losses/alpha_loss",),
    "time/fps": ("charts/SPS",),
}


class _Scalars(KVWriter):
    """SB3's logger output into our TensorBoard writer, renamed to ``losses/`` and ``charts/``."""

    def __init__(self, writer: Any):
        self.writer = writer

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        for key, value in key_values.items():
            for name in _SB3_SCALARS.get(key, ()):
                self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        """The run closes the writer."""


def _summary_writer(folder: Path, purge_step: int | None) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        warnings.warn("tensorboard is not installed: no TensorBoard logs (pip install tensorboard)", stacklevel=3)
        return None
    return SummaryWriter(str(folder), purge_step=purge_step)


class _Progress(BaseCallback):
    """Advances the progress bar, logs training episodes, calls the user's ``on_step``."""

    def __init__(self, bar: tqdm, writer: Any, n_envs: int, on_step: Callable[[int], None] | None):
        super().__init__()
        self.bar, self.writer, self.user_on_step = bar, writer, on_step
        self.returns = np.zeros(n_envs)
        self.lengths = np.zeros(n_envs, np.int64)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        self.returns += self.locals["rewards"]
        self.lengths += 1
        for i in np.flatnonzero(self.locals["dones"]):
            if self.writer is not None:
                self.writer.add_scalar("charts/episodic_return", self.returns[i], self.num_timesteps)
                self.writer.add_scalar("charts/episodic_length", self.lengths[i], self.num_timesteps)
                blocks = self.locals["infos"][i]["blocks_in_goal"]
                self.writer.add_scalar("charts/episodic_final_blocks", blocks, self.num_timesteps)
            self.returns[i], self.lengths[i] = 0.0, 0
        if self.user_on_step is not None:
            self.user_on_step(self.num_timesteps)
        return True


def _new_model(config: ProtocolConfig, venv: VecEnv, seed: int, device: str) -> _SAC:
    return _SAC(
        "MlpPolicy",
        venv,
        learning_rate=config.learning_rate,
        buffer_size=min(config.buffer_size, config.total_steps),
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=1,
        gradient_steps=config.gradient_steps,
        ent_coef=f"auto_{config.init_temperature}",
        target_update_interval=config.target_update_interval,
        policy_kwargs={"net_arch": list(config.hidden_sizes)},
        seed=seed,
        device=device,
        verbose=0,
    )


_KEEP_CHECKPOINTS: Final = 2
"""Checkpoints kept: the newest and the one before it, the fallback if the newest cannot be read."""
_FATAL_ERRNOS: Final = frozenset({errno.EIO, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EROFS})
"""I/O errors that say nothing about the checkpoint itself: the run stops and touches nothing."""


class CheckpointError(RuntimeError):
    """A checkpoint cannot be read for a reason that is not its own (a disk or permission error)."""


def _save_checkpoint(folder: Path, model: _SAC, venv: VecEnv, state: dict[str, Any]) -> None:
    """Write a checkpoint folder that holds no pickles (renamed into place: atomic), then prune old ones.

    ``state.json``: the run state, SB3's counters and every generator's state (JSON);
    ``tensors.pt``: torch state dicts and RNG tensors (read back with ``weights_only=True``);
    ``replay.npz``: the replay buffer's arrays (read back with ``allow_pickle=False``).
    """
    name = f"step-{model.num_timesteps:010d}"
    tmp = folder / f"{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    numpy_state = np.random.get_state()  # noqa: NPY002 - SB3 samples replay minibatches from it
    python_state = random.getstate()
    doc = {
        "format": CHECKPOINT_FORMAT,
        "identity": state["identity"],
        "curve": [asdict(p) for p in state["curve"]],
        "wall_time_s": state["wall_time_s"],
        "resumed_at": list(state["resumed_at"]),
        "reward_metrics": None if state["reward_metrics"] is None else asdict(state["reward_metrics"]),
        # At an episode boundary every sub-env has just been reset: resume replays that reset.
        "next_episode": [k - 1 for k in venv.get_attr("next_episode")],
        "sb3": {
            "num_timesteps": model.num_timesteps,
            "n_updates": model._n_updates,
            "episode_num": model._episode_num,
            "ep_info_buffer": [dict(e) for e in (model.ep_info_buffer or ())],
        },
        "rng": {
            "python": [python_state[0], list(python_state[1]), python_state[2]],
            "numpy": [numpy_state[0], int(numpy_state[2]), int(numpy_state[3]), float(numpy_state[4])],
            "action_space": model.action_space.np_random.bit_generator.state,
        },
    }
    tensors = {
        "policy": model.policy.state_dict(),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "log_ent_coef": model.log_ent_coef.detach().cpu(),
        "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }
    torch.save(tensors, tmp / "tensors.pt")
    buffer = model.replay_buffer
    arrays = {k: getattr(buffer, k) for k in _REPLAY_ARRAYS}
    np.savez(tmp / "replay.npz", numpy_keys=numpy_state[1], pos=buffer.pos, full=buffer.full, **arrays)
    (tmp / "state.json").write_text(json.dumps(results.jsonable(doc), allow_nan=False))
    shutil.rmtree(folder / name, ignore_errors=True)
    os.replace(tmp, folder / name)
    kept = sorted(folder.glob("step-??????????"), reverse=True)[:_KEEP_CHECKPOINTS]
    for old in folder.glob("step-*"):
        if old not in kept and not old.name.endswith(_UNREADABLE):
            shutil.rmtree(old, ignore_errors=True)


CHECKPOINT_FORMAT: Final = "mqme-checkpoint/2"
_REPLAY_ARRAYS: Final = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_UNREADABLE: Final = ".unreadable"


def _read_json(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return doc


def _restore(
    path: Path, doc: dict[str, Any], config: ProtocolConfig, venv: VecEnv, seed: int, device: str
) -> tuple[_SAC, dict[str, Any]]:
    """A fresh model with the checkpoint's weights, optimisers, replay buffer, counters and generators."""
    tensors = torch.load(path / "tensors.pt", map_location=device, weights_only=True)
    with np.load(path / "replay.npz", allow_pickle=False) as replay:
        arrays = {k: replay[k] for k in (*_REPLAY_ARRAYS, "numpy_keys", "pos", "full")}
    model = _new_model(config, venv, seed, device)
    model.policy.load_state_dict(tensors["policy"])
    model.actor.optimizer.load_state_dict(tensors["actor_optimizer"])
    model.critic.optimizer.load_state_dict(tensors["critic_optimizer"])
    with torch.no_grad():
        model.log_ent_coef.copy_(tensors["log_ent_coef"])
    model.ent_coef_optimizer.load_state_dict(tensors["ent_coef_optimizer"])
    buffer = model.replay_buffer
    for k in _REPLAY_ARRAYS:
        if arrays[k].shape != getattr(buffer, k).shape:
            raise ValueError(f"replay buffer {k} has shape {arrays[k].shape}, want {getattr(buffer, k).shape}")
        getattr(buffer, k)[...] = arrays[k]
    buffer.pos, buffer.full = int(arrays["pos"]), bool(arrays["full"])
    sb3 = doc["sb3"]
    model.num_timesteps, model._n_updates, model._episode_num = (
        sb3["num_timesteps"],
        sb3["n_updates"],
        sb3["episode_num"],
    )
    model.ep_info_buffer = deque(sb3["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    for i, k in enumerate(doc["next_episode"]):
        venv.set_attr("next_episode", k, indices=i)
    rng = doc["rng"]
    version, keys, gauss = rng["python"]
    random.setstate((version, tuple(keys), gauss))
    name, pos, has_gauss, cached = rng["numpy"]
    np.random.set_state((name, arrays["numpy_keys"], pos, has_gauss, cached))  # noqa: NPY002
    torch.set_rng_state(tensors["torch_rng"].cpu())
    if tensors["cuda_rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([t.cpu() for t in tensors["cuda_rng"]])
    model.action_space.np_random.bit_generator.state = rng["action_space"]
    state = {
        "identity": doc["identity"],
        "curve": [EvalPoint(**p) for p in doc["curve"]],
        "wall_time_s": doc["wall_time_s"],
        "resumed_at": doc["resumed_at"],
        "reward_metrics": None if doc["reward_metrics"] is None else RewardMetrics(**doc["reward_metrics"]),
    }
    return model, state


def _load_checkpoint(
    folder: Path, identity: dict[str, Any], config: ProtocolConfig, venv: VecEnv, seed: int, device: str
) -> tuple[_SAC, dict[str, Any]] | None:
    """The model and run state of the newest readable checkpoint, or None if there is none.

    The identity in ``state.json`` is compared before any tensor is read (``ValueError`` for a
    checkpoint of another run). A checkpoint that cannot be parsed is renamed ``*.unreadable``,
    with a warning, and the one before it is tried; nothing is deleted. A disk or permission
    error (EIO, EACCES, ENOSPC, ...) raises ``CheckpointError`` and changes nothing.
    """
    if not folder.is_dir():
        return None
    for path in sorted(folder.glob("step-??????????"), reverse=True):
        try:
            doc = _read_json(path / "state.json")
            theirs = doc["identity"]
        except OSError as err:
            if err.errno in _FATAL_ERRNOS:
                raise CheckpointError(
                    f"cannot read the checkpoint {path}: {err.strerror}; nothing was changed"
                ) from err
            _set_aside(path, err)
            continue
        except (ValueError, KeyError, TypeError) as err:
            _set_aside(path, err)
            continue
        if theirs != results.jsonable(identity):
            raise ValueError(
                f"{folder} holds a checkpoint of a different run ({theirs}); use another out_dir, "
                f"or overwrite=True to discard it"
            )
        try:
            return _restore(path, doc, config, venv, seed, device)
        except OSError as err:
            if err.errno in _FATAL_ERRNOS:
                raise CheckpointError(
                    f"cannot read the checkpoint {path}: {err.strerror}; nothing was changed"
                ) from err
            _set_aside(path, err)
        except Exception as err:  # a damaged tensor or array file: torch and numpy raise many kinds
            _set_aside(path, err)
    return None


@contextlib.contextmanager
def run_lock(folder: Path):
    """Hold an exclusive lock on a run folder (``<folder>/.lock``) or fail at once naming the holder.

    Two runs in one folder would overwrite each other's checkpoints and logs; the lock is released
    when the run ends, also when it is killed (the operating system drops it with the process).
    Holding it, no other writer is alive, so temporary files of interrupted writes are removed.
    """
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".lock"
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise RuntimeError(f"{folder} is in use by {holder}; wait for it or use another out_dir") from None
        f.seek(0)
        f.truncate()
        f.write(f"process {os.getpid()}")
        f.flush()
        stale = _remove_stale_temps(folder)
        if stale:
            print(f"{folder}: removed {stale} temporary file(s) an interrupted write left behind", file=sys.stderr)
        try:
            yield
        finally:
            f.seek(0)
            f.truncate()


def _drop_checkpoints(folder: Path) -> None:
    """After a finished run: remove its checkpoints, keeping any set aside as unreadable (for inspection)."""
    for path in folder.glob("step-*"):
        if not path.name.endswith(_UNREADABLE):
            shutil.rmtree(path, ignore_errors=True)
    with contextlib.suppress(OSError):
        folder.rmdir()  # only if nothing was set aside


def _raise_if_fatal(path: Path, err: OSError) -> None:
    if err.errno in _FATAL_ERRNOS:
        raise CheckpointError(f"cannot read the checkpoint {path}: {err.strerror}; nothing was changed") from err


def _set_aside(path: Path, err: BaseException) -> None:
    aside = path.with_name(path.name + _UNREADABLE)
    warnings.warn(f"setting aside the unreadable checkpoint {path} as {aside.name} ({err!r})", stacklevel=4)
    shutil.rmtree(aside, ignore_errors=True)
    os.replace(path, aside)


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


def _import_wandb() -> Any:
    try:
        import wandb
    except ImportError as err:
        raise ImportError("tracking needs wandb: pip install 'mqme-bench[track]'") from err
    return wandb


def _device(device: str) -> str:
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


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
    method_file: MethodFile | None = None,
    method_args: Mapping[str, Any] | None = None,
    device: str = "auto",
    overwrite: bool = False,
    progress: bool = True,
    on_step: Callable[[int], None] | None = None,
    capture_video: bool = False,
    tracking: Tracking | None = None,
) -> Result:
    """Train SAC on ``embodiment`` with ``reward``, evaluate it with the ground truth, write ``out_dir/result.json``.

    A learned reward is first scored on the held-out embodiment's test demos (``reward_metrics``,
    recorded with the demos' dataset id), and must come with its provenance: the datasets it was
    learned from and the labels it consumed. The run holds ``out_dir``'s lock (``run_lock``): a
    second run in the same folder fails at once with ``RuntimeError`` naming the first.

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
        method_file: the file that produced the run (``results.method_file_info(__file__)``).
        method_args: the method's own arguments, recorded as they are.
        device: torch device, ``"auto"`` = CUDA if available.
        overwrite: replace a finished result and discard checkpoints in ``out_dir``.
        progress: show a progress bar with the latest evaluation.
        on_step: called with the env steps so far after every vector step (tests use it to
            simulate a crash).
        capture_video: write the first evaluation episode of every evaluation as
            ``out_dir/videos/eval_step<step>.mp4``.
        tracking: mirror the TensorBoard logs to Weights & Biases (``pip install wandb``).
    """
    emb = get_embodiment(embodiment)
    _check_run(config, emb, seed)
    wandb = _import_wandb() if tracking is not None else None
    datasets = list(datasets)
    if reward is None:
        if reward_info is not None or datasets or labels or test_demos is not None:
            raise ValueError("the ground-truth reward takes no reward_info, datasets, labels or test_demos")
        reward_info = RewardInfo(kind="ground_truth")
    else:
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
        datasets.append(DatasetUsed(test_demos[0].dataset_id, "test_demos"))
    out = Path(out_dir)
    with run_lock(out):  # one run per folder: a second fails at once, naming the first
        result_path, ckpt_dir = out / RESULT_FILE, out / CHECKPOINTS
        if overwrite:
            shutil.rmtree(ckpt_dir, ignore_errors=True)
            shutil.rmtree(out / "tb", ignore_errors=True)
        else:
            results.check_writable(result_path)
        started = time.perf_counter()
        device = _device(device)
        identity = {
            "method": method,
            "config": config.to_dict(),
            "embodiment": emb.name,
            "seed": seed,
            "reward": asdict(reward_info),
        }
        venv = make_training_env(emb.name, config, seed, reward, reward_info.frame_size)
        resumed = _load_checkpoint(ckpt_dir, identity, config, venv, seed, device)
        if resumed is None:
            model = _new_model(config, venv, seed, device)
            metrics = None
            if reward is not None:
                metrics = reward_metrics(reward, test_demos, size=reward_info.frame_size)  # type: ignore[arg-type]
            state: dict[str, Any] = {
                "identity": identity,
                "curve": [],
                "wall_time_s": 0.0,
                "resumed_at": [],
                "reward_metrics": metrics,
            }
        else:
            model, state = resumed
            state["resumed_at"].append(model.num_timesteps)
        video_dir = out / "videos" if capture_video else None
        evaluator = _Evaluator(emb.name, config.eval_episodes, config.frame_stack, video_dir)
        hyperparameters = {"method": method, "embodiment": emb.name, "seed": seed, **config.to_dict()}
        hyperparameters.update({f"reward.{k}": v for k, v in asdict(reward_info).items()})
        hyperparameters.update({f"method.{k}": v for k, v in (method_args or {}).items()})
        if wandb is not None:
            run_id = hashlib.sha256(repr(sorted(identity.items())).encode()).hexdigest()[:16]  # the same run resumes
            out.mkdir(parents=True, exist_ok=True)
            wandb.init(
                project=tracking.project,
                entity=tracking.entity,
                name=f"{method}__{emb.name}__{config.name}__seed{seed}",
                id=run_id,
                resume="allow",
                config=results.jsonable(hyperparameters),
                dir=str(out),
                sync_tensorboard=True,
            )
        # Events after the checkpoint belong to the lost segment: drop them (everything, when
        # starting over), so the logs hold each step once, as result.json does.
        writer = _summary_writer(out / "tb", purge_step=model.num_timesteps + 1 if resumed else 0)
        if writer is not None and resumed is None:
            table = "\n".join(f"|{k}|{v}|" for k, v in hyperparameters.items())
            writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
        model.set_logger(Logger(None, [_Scalars(writer)] if writer is not None else []))
        git_commit, git_dirty = results.git_state()
        hardware = results.hardware_info(device)
        wall_before = state["wall_time_s"]

        def result(status: str) -> Result:
            return Result(
                method=method,
                stage="rl",
                config=config.to_dict(),
                embodiment=emb.name,
                seed=seed,
                reward=reward_info,
                curve=tuple(state["curve"]),
                wall_time_s=wall_before + time.perf_counter() - started,
                hardware=hardware,
                status=status,
                datasets=tuple(datasets),
                labels=tuple(labels),
                method_file=method_file,
                method_args=dict(method_args or {}),
                reward_metrics=state["reward_metrics"],
                resumed_at=tuple(state["resumed_at"]),
                git_commit=git_commit,
                git_dirty=git_dirty,
            )

        def evaluate() -> None:
            point = evaluator(lambda obs: model.predict(obs, deterministic=True)[0], model.num_timesteps)
            state["curve"].append(point)
            bar.set_postfix(eval_score=f"{point.eval_score:.3f}", eval_return=f"{point.eval_return:.1f}")
            if writer is not None:
                writer.add_scalar("charts/eval_score", point.eval_score, point.step)
                writer.add_scalar("charts/eval_return", point.eval_return, point.step)

        desc = f"{method} {emb.name} seed {seed}"
        try:
            with tqdm(
                total=config.total_steps, initial=model.num_timesteps, desc=desc, unit="step", disable=not progress
            ) as bar:
                callback = _Progress(bar, writer, config.n_envs, on_step)
                if not state["curve"]:
                    evaluate()
                while model.num_timesteps < config.total_steps:
                    model.learn(config.eval_every, callback=callback, log_interval=1, reset_num_timesteps=False)
                    evaluate()
                    if model.num_timesteps % config.checkpoint_every == 0 and model.num_timesteps < config.total_steps:
                        state["wall_time_s"] = wall_before + time.perf_counter() - started
                        _save_checkpoint(ckpt_dir, model, venv, state)
                        results.write_result(result("running"), result_path, overwrite=overwrite)
        finally:
            if writer is not None:
                writer.close()
            if wandb is not None:
                wandb.finish()
            evaluator.close()
            venv.close()
        final = result("finished")
        _save_model(model, out / "model.zip")
        results.write_result(final, result_path, overwrite=overwrite)
        _drop_checkpoints(ckpt_dir)
        return final


def random_policy_reference(
    embodiment: str = "mediumstick", episodes: int = 50, seed: int = 0, frame_stack: int = 3
) -> EvalPoint:
    """The uniform-random policy on the protocol's evaluation episodes: ``R_random`` of normalised scores.

    Actions are uniform in ``[-1, 1]`` from ``numpy.random.default_rng(seed)``; ``step`` is 0.
    """
    emb = get_embodiment(embodiment)
    rng = np.random.default_rng(seed)
    evaluator = _Evaluator(emb.name, episodes, frame_stack)
    try:
        return evaluator(lambda obs: rng.uniform(-1.0, 1.0, (len(obs), emb.action_dim)).astype(np.float32), 0)
    finally:
        evaluator.close()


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
        results.check_writable(path)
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
    results.write_result(result, path, overwrite=overwrite)
    return result
