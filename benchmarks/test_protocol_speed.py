"""SAC env steps/s under the protocol with the ground-truth reward and with a small CNN reward,
and reward inference frames/s.

Run: ``pytest benchmarks/test_protocol_speed.py --benchmark-enable``. Both SAC runs use the
``quick`` config's networks and batch on a short budget (updates included), in the same
process, so their ratio is the learned reward's extra cost (target: <= 30 %).
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from mqme_bench import protocol  # noqa: E402

STEPS = 1200
SIZE = 112


class SmallCNN(torch.nn.Module):
    """A reward model of the size the methods use at 112 px: 3 strided convs and a linear head."""

    def __init__(self) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Conv2d(3, 16, 5, stride=2), torch.nn.ReLU(),
            torch.nn.Conv2d(16, 32, 5, stride=2), torch.nn.ReLU(),
            torch.nn.Conv2d(32, 32, 5, stride=2), torch.nn.ReLU(),
            torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(), torch.nn.Linear(32, 1),
        )  # fmt: skip

    @torch.no_grad()
    def __call__(self, frames: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255
        return self.net(x).squeeze(1).numpy().astype(np.float64)


def _config():
    return protocol.config_for(
        "quick",
        "mediumstick",
        total_steps=STEPS,
        learning_starts=200,
        eval_every=STEPS,
        eval_episodes=1,
        checkpoint_every=STEPS,
    )


@pytest.mark.parametrize("reward", ["ground_truth", "small_cnn"])
def test_sac_steps(benchmark, tmp_path, reward):
    fn = None if reward == "ground_truth" else SmallCNN()
    benchmark.extra_info["env_steps_per_round"] = STEPS
    counter = iter(range(1000))
    benchmark.pedantic(
        lambda: protocol.run(
            "bench",
            fn,
            config=_config(),
            out_dir=tmp_path / str(next(counter)),
            seed=0,
            frame_size=SIZE,
            device="cpu",
            progress=False,
        ),
        rounds=2,
    )


def test_reward_inference(benchmark):
    frames = np.random.default_rng(0).integers(0, 255, (256, SIZE, SIZE, 3), dtype=np.uint8)
    model = SmallCNN()
    benchmark.extra_info["frames_per_round"] = len(frames)
    benchmark(model, frames)
