"""Reward learning images/s per method, reward-artefact inference frames/s, and SAC steps/s with a learned reward.

Run: ``pytest benchmarks/test_protocol_speed.py --benchmark-enable``. The two SAC runs use the
``quick`` config's networks and batch on a short budget (updates included) in the same process,
so their ratio is a learned reward's extra cost over the ground truth (target: <= 30 %). Reward
learning runs each method's own ``learn_reward`` at its quick settings for a few iterations
(data loading, goal embedding and kappa included, so short runs understate the steady rate).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from mqme_bench import data, protocol  # noqa: E402
from mqme_bench.results import DatasetUsed, LabelsUsed  # noqa: E402
from mqme_bench.rewards import load_reward, save_reward  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_thread")
STEPS = 1200
METHODS = ("goal_classifier", "xirl", "xirl_buckets", "xprefs", "xrlhf", "xtriplets")
ITERATIONS = 30


@pytest.mark.parametrize("name", METHODS)
def test_reward_learning_images_per_second(benchmark, load_algorithm, name):
    algo = load_algorithm(name)
    args = replace(algo.Args(), iterations=ITERATIONS)
    args.run.progress = False
    learned = benchmark.pedantic(lambda: algo.learn_reward(args, "cpu"), rounds=1)
    benchmark.extra_info["images"] = learned.images
    benchmark.extra_info["images_per_s"] = learned.images / benchmark.stats.stats.mean


def _quick_artefact(xirl, tmp_path: Path, size: int) -> Path:
    """``xirl``'s quick encoder (random weights) as a distance-to-goal artefact at ``size`` pixels."""
    args = replace(xirl.Args(), frame_size=size)
    module = xirl.DistanceToGoalReward(xirl.make_encoder(args, 32).eval(), torch.zeros(32), 1.0)
    path = tmp_path / f"quick{size}.onnx"
    save_reward(module, path, frame_size=size, method="bench", kind="distance_to_goal")
    return path


@pytest.mark.parametrize("size", [64, 112])
def test_reward_artefact_inference(benchmark, load_algorithm, tmp_path, size):
    reward = load_reward(_quick_artefact(load_algorithm("xirl"), tmp_path, size))
    frames = np.random.default_rng(0).integers(0, 255, (256, size, size, 3), dtype=np.uint8)
    benchmark.extra_info["frames_per_round"] = len(frames)
    benchmark(reward, frames)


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


@pytest.mark.parametrize("reward", ["ground_truth", "quick_artefact_64px"])
def test_sac_steps(benchmark, load_algorithm, tmp_path, reward):
    learned = None if reward == "ground_truth" else load_reward(_quick_artefact(load_algorithm("xirl"), tmp_path, 64))
    provenance = {}
    if learned is not None:
        demos = data.test_demos("mediumstick", progress=False)[:2]  # scoring kept out of the timing's way
        provenance = {
            "datasets": [DatasetUsed(data.MQME_DATASET, "train")],
            "labels": [LabelsUsed("none", 0, {"note": "benchmark"})],
            "test_demos": demos,
        }
    benchmark.extra_info["env_steps_per_round"] = STEPS
    counter = iter(range(1000))
    benchmark.pedantic(
        lambda: protocol.run(
            "bench",
            learned,
            config=_config(),
            out_dir=tmp_path / str(next(counter)),
            seed=0,
            device="cpu",
            progress=False,
            **provenance,
        ),
        rounds=2,
    )
