"""The protocol's evaluation: fixed-seed deterministic episodes scored by the ground truth, videos, the random policy.

Evaluation episode ``j`` resets with ``EVAL_SEED_BASE + j``; the score is the mean fraction of
blocks in the goal at the end, the return the mean ground-truth return.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.geometry import NUM_DEBRIS
from mqme_bench.envs.world import CONTROL_HZ
from mqme_bench.protocol.config import EVAL_SEED_BASE
from mqme_bench.protocol.envs import make_env
from mqme_bench.results import EvalPoint


class _Evaluator:
    """``eval_episodes`` fixed-seed episodes played in lockstep with a batched policy."""

    def __init__(self, embodiment: str, episodes: int, frame_stack: int, video_dir: Path | None = None):
        self.envs = [make_env(embodiment, frame_stack) for _ in range(episodes)]
        self.video_dir = video_dir

    def __call__(self, act: Callable[[NDArray[np.float32]], NDArray[np.float32]], step: int) -> EvalPoint:
        obs = np.stack([env.reset(seed=EVAL_SEED_BASE + j)[0] for j, env in enumerate(self.envs)])
        frames = [self._frame()] if self.video_dir is not None else []
        returns = np.zeros(len(self.envs))
        while True:
            out = [env.step(a) for env, a in zip(self.envs, act(obs))]
            obs = np.stack([o[0] for o in out])
            returns += [float(o[1]) for o in out]
            if self.video_dir is not None:
                frames.append(self._frame())
            ends = [o[2] or o[3] for o in out]
            if all(ends):
                break
            if any(ends):
                raise RuntimeError("evaluation episodes must all have the same length")
        if self.video_dir is not None:
            _write_video(self.video_path(step), frames)
        blocks = np.array([o[4]["blocks_in_goal"] for o in out])
        return EvalPoint(step=step, eval_score=float(blocks.mean() / NUM_DEBRIS), eval_return=float(returns.mean()))

    def _frame(self) -> NDArray[np.uint8]:
        """The first episode's current frame (a SweepEnv renders ``(H, W, 3)`` uint8 rgb_array frames)."""
        return cast(NDArray[np.uint8], self.envs[0].render())

    def video_path(self, step: int) -> Path:
        """Where the evaluation at ``step`` writes its video (with a ``video_dir``)."""
        return self.video_dir / f"eval_step{step:08d}.mp4"  # type: ignore[operator]

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _write_video(path: Path, frames: list[NDArray[np.uint8]]) -> None:
    """The first evaluation episode as an mp4 (written beside, then renamed: never half a file)."""
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    iio.imwrite(tmp, np.stack(frames), fps=CONTROL_HZ, codec="libx264", macro_block_size=1)
    os.replace(tmp, path)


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
