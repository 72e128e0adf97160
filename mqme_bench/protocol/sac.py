"""The protocol's SAC: stable-baselines3's SAC with XIRL's target schedule, built from a ``ProtocolConfig``.

Besides SB3's own logs, each update records the twin critics' mean Q values and their separate
losses (CleanRL's ``qf1_loss``, ``qf2_loss``), read off the computation SB3 does anyway: nothing
is recomputed and no random number is drawn for them. ``resolve_device`` refuses a device this
machine lacks instead of letting SB3 fall back to the CPU under the device's name.
"""

from __future__ import annotations

import contextlib
from typing import Any

import stable_baselines3.sac.sac as sb3_sac
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecEnv

from mqme_bench.protocol.config import ProtocolConfig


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
                with self._recording_q_values() as q, _recording_critic_losses() as losses:
                    super().train(1, batch_size)
                if q:
                    self.logger.record("train/qf1_values", q[0])
                    self.logger.record("train/qf2_values", q[1])
                if losses:
                    self.logger.record("train/qf1_loss", losses[0])
                    self.logger.record("train/qf2_loss", losses[1])
        finally:
            self.target_update_interval, self.tau = interval, tau

    @contextlib.contextmanager
    def _recording_q_values(self):
        """The twin critics' mean Q of the replayed (state, action) pairs of one update (their first call)."""
        forward = self.critic.forward
        seen: list[float] = []

        def record(*inputs):
            q = forward(*inputs)
            if not seen:
                seen.extend(float(v.detach().mean()) for v in q)
            return q

        critic: Any = self.critic  # forward is replaced on this one instance, and deleted again below
        critic.forward = record
        try:
            yield seen
        finally:
            del self.critic.forward


class _RecordingFunctional:
    """``torch.nn.functional`` as SB3's SAC module sees it, keeping the value of each ``mse_loss`` it computes.

    SB3's critic loss is ``0.5 * sum(F.mse_loss(current_q, target) for current_q in (q1, q2))``,
    its only ``mse_loss``: the values kept are the two critics' losses, in order.
    """

    def __init__(self, losses: list[float]):
        self.losses = losses

    def __getattr__(self, name: str) -> Any:
        return getattr(torch.nn.functional, name)

    def mse_loss(self, *args: Any, **kwargs: Any) -> torch.Tensor:
        loss = torch.nn.functional.mse_loss(*args, **kwargs)
        self.losses.append(float(loss.detach()))
        return loss


@contextlib.contextmanager
def _recording_critic_losses():
    """Each twin critic's loss of one update, as SB3 computes it (SB3 logs only their mean)."""
    losses: list[float] = []
    sb3_sac.F = _RecordingFunctional(losses)  # type: ignore[assignment]
    try:
        yield losses
    finally:
        sb3_sac.F = torch.nn.functional


def resolve_device(device: str) -> str:
    """The torch device a run uses: ``"auto"`` is CUDA when available, else the CPU; any other must exist here.

    ``ValueError`` naming the device if this machine lacks it (``cuda:7`` with fewer GPUs,
    ``cuda`` or ``mps`` without one) or it is not ``cpu``, ``cuda[:<k>]`` or ``mps``: SB3 would run
    on the CPU while the result recorded the device asked for.
    """
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device {device!r} is not a torch device: auto, cpu, cuda, cuda:1, ... or mps") from None
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (parsed.index or 0) >= count:
            raise ValueError(f"device {device!r} is not available: this machine has {count} CUDA device(s); "
                             f"use auto or cpu")  # fmt: skip
    elif parsed.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device {device!r} is not available on this machine; use auto or cpu")
    elif parsed.type != "cpu":
        raise ValueError(f"device {device!r}: the protocol runs on cpu, cuda[:<k>] or mps")
    return device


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
