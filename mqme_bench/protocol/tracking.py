"""The protocol's logs: TensorBoard scalars (SB3's renamed to CleanRL's), progress bars, W&B tracking.

SB3's logger output goes to ``losses/*`` and ``charts/SPS`` (``_Scalars``), training episodes to
``charts/episodic_*`` (``_Progress``, which also advances the progress bar); ``Tracking`` mirrors
the TensorBoard logs (and the evaluation videos) to Weights & Biases. ``show_progress`` decides
whether bars are drawn: a log file or a pipe gets none unless asked (``MQME_PROGRESS=1``).
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter
from tqdm import tqdm


@dataclass(frozen=True)
class Tracking:
    """Weights & Biases tracking of a run (CleanRL's ``--track``): it mirrors the TensorBoard scalars.

    ``WANDB_MODE=offline`` keeps everything on disk (``<out_dir>/wandb``) for a later ``wandb sync``.
    """

    project: str = "mqme-bench"
    entity: str | None = None


PROGRESS_ENV: Final = "MQME_PROGRESS"


def show_progress(progress: bool | None) -> bool:
    """Whether to draw progress bars: ``True``/``False`` as given; ``None`` (the default) decides from the output.

    ``None`` draws them only when stderr is a terminal, as tqdm's ``disable=None`` does: in a log
    file or a pipe a bar becomes a line per refresh. The environment variable ``MQME_PROGRESS``
    overrides that choice: ``1`` draws them anyway, ``0`` never.
    """
    if progress is not None:
        return progress
    forced = os.environ.get(PROGRESS_ENV)
    if forced in ("0", "1"):
        return forced == "1"
    return sys.stderr is not None and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()


def _import_wandb() -> Any:
    try:
        import wandb
    except ImportError as err:
        raise ImportError("tracking needs wandb: pip install 'mqme-bench[track]'") from err
    return wandb


_SB3_SCALARS: Final = {
    "train/actor_loss": ("losses/actor_loss",),
    "train/critic_loss": ("losses/qf_loss",),  # SB3's 0.5 x (qf1_loss + qf2_loss); CleanRL's is their sum
    "train/qf1_loss": ("losses/qf1_loss",),
    "train/qf2_loss": ("losses/qf2_loss",),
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
