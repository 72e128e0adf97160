"""What one seed of the ``paper`` config costs on this machine: reward learning, reward inference and SAC updates.

Run: ``pytest benchmarks/test_paper_cost.py --benchmark-enable -s`` (one torch thread). Each test
times the paper settings for a short budget and prints the rate, so a paper-config seed's
cost is the sum of

* reward learning: the method's paper iterations x images per iteration / training images per second;
* SAC: ``PAPER_STEPS`` x seconds per step after ``learning_starts`` (batch 1024, 1024 x 1024 MLPs);
* the learned reward: one 112 px frame per environment step through the ResNet18 artefact.

The SAC rate is the difference of two runs (``learning_starts`` + 100 and + 300 steps), so the
random warm-up, evaluation and set-up cancel.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from mqme_bench import protocol  # noqa: E402
from mqme_bench.rewards import load_reward, save_reward  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.mark.parametrize("name", ["xirl", "goal_classifier", "xrlhf", "xtriplets"])
def test_paper_reward_learning_images_per_second(benchmark, load_algorithm, name):
    """Training images per second: a 2-iteration run minus a 1-iteration run, so data loading, the
    goal embedding and the export cancel. XIRL-Buckets has XIRL's batch, XPrefs X-RLHF's."""
    algo = load_algorithm(name)

    def learn(iterations: int) -> tuple[float, int]:
        args = replace(algo.Args(), **{**algo.PAPER, "iterations": iterations})
        args.run.progress = False
        began = time.perf_counter()
        learned = algo.learn_reward(args, "cpu")
        return time.perf_counter() - began, learned.images

    (t1, n1), (t2, n2) = benchmark.pedantic(lambda: (learn(1), learn(2)), rounds=1)
    rate = (n2 - n1) / (t2 - t1)
    benchmark.extra_info.update(images_per_s=rate, images_per_iteration=n2 - n1)
    hours = algo.PAPER["iterations"] * (n2 - n1) / rate / 3600
    print(f"\n{name} paper reward learning: {rate:.1f} training images/s, {n2 - n1} images per iteration, "
          f"{algo.PAPER['iterations']} iterations -> {hours:.1f} h")  # fmt: skip


def test_paper_artefact_inference_frames_per_second(benchmark, load_algorithm, tmp_path):
    xirl = load_algorithm("xirl")
    args = replace(xirl.Args(), **xirl.PAPER)
    module = xirl.DistanceToGoalReward(xirl.make_encoder(args, 32).eval(), torch.zeros(32), 1.0)
    path = tmp_path / "paper.onnx"
    save_reward(module, path, frame_size=112, method="bench", kind="distance_to_goal")
    reward = load_reward(path)
    frames = np.random.default_rng(0).integers(0, 255, (64, 112, 112, 3), dtype=np.uint8)
    benchmark.pedantic(reward, (frames,), rounds=3)
    rate = len(frames) / benchmark.stats.stats.mean
    benchmark.extra_info["frames_per_s"] = rate
    steps = protocol.PAPER_STEPS["mediumstick"]
    print(f"\nResNet18 112 px artefact: {rate:.0f} frames/s -> {steps / rate / 3600:.2f} h for {steps:,} steps")


def test_paper_sac_seconds_per_step(benchmark, tmp_path):
    starts = 1100  # the paper's batch of 1024 needs that many transitions first

    def run(extra: int, out: Path) -> float:
        total = starts + extra
        config = protocol.config_for("paper", "mediumstick", total_steps=total, learning_starts=starts,
                                     eval_every=total, checkpoint_every=total, eval_episodes=1)  # fmt: skip
        began = time.perf_counter()
        protocol.run("bench", None, config=config, out_dir=out, seed=0, device="cpu", progress=False)
        return time.perf_counter() - began

    times = benchmark.pedantic(lambda: (run(100, tmp_path / "a"), run(300, tmp_path / "b")), rounds=1)
    per_step = (times[1] - times[0]) / 200
    benchmark.extra_info["seconds_per_step"] = per_step
    steps = protocol.PAPER_STEPS["mediumstick"]
    print(f"\npaper SAC: {1 / per_step:.1f} steps/s after learning starts -> {steps * per_step / 3600:.1f} h "
          f"for {steps:,} MediumStick steps")  # fmt: skip
