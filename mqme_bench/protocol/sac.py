"""The protocol's SAC: stable-baselines3's SAC with XIRL's target schedule, built from a ``ProtocolConfig``."""

from __future__ import annotations

import contextlib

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
