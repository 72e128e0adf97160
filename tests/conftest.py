"""Shared fixtures: the registered env ids, short seeded rollouts, method files run in this process, and a tiny
leaderboard filed as the sweep files it (a test that needs it is ``slow``: 15 method runs)."""

from __future__ import annotations

import importlib.util
import json
import runpy
import shutil
import sys
import types
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from filelock import FileLock

import mqme_bench
from mqme_bench import grid
from mqme_bench.data import Episode
from mqme_bench.leaderboard import submission
from mqme_bench.protocol import PAPER

DATA = Path(__file__).parent / "data"
TINY_ID = "mqme-tiny-v0"
ROOT = Path(__file__).resolve().parent.parent
ALGORITHMS = ROOT / "algorithms"
TINY_PROTOCOL = replace(
    PAPER,
    name="tiny",
    total_steps=100,
    learning_starts=50,
    buffer_size=1000,
    batch_size=16,
    hidden_sizes=(16, 16),
    learning_rate=1e-3,
    eval_every=100,
    eval_episodes=2,
    checkpoint_every=100,
)
"""A 100-step SAC run (two evaluations, one checkpoint) for tests of the run machinery, not of learning."""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that needs ``tiny_board`` is ``slow`` (the board is 15 method runs), and all such
    tests run on one xdist worker (``--dist loadgroup``), so no other worker waits on the board's lock."""
    for item in items:
        if "tiny_board" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
            item.add_marker(pytest.mark.xdist_group("tiny_board"))


@pytest.fixture(params=mqme_bench.ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return request.param


def rollout(env: gym.Env, actions: np.ndarray, seed: int) -> list[tuple]:
    """Reset with ``seed`` and play ``actions``; the (obs, reward, terminated, truncated, info) of every step."""
    obs, info = env.reset(seed=seed)
    steps = [(obs, None, False, False, info)]
    for a in actions:
        steps.append(env.step(a))
    return steps


def load_module(path: Path, name: str) -> types.ModuleType:
    """Import the file ``path`` (a method file or a script) as the module ``name``; its ``__main__`` block does not run.

    The module is put in ``sys.modules`` first: dataclasses and tyro resolve annotations through it.
    """
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def run_script(script: Path, *argv: str) -> None:
    """``python script *argv``, in this process: the file runs as ``__main__`` with ``sys.argv`` set.

    The same code path as the command line (each method file's own ``__main__`` block, its ``paper``
    and ``name`` included) without a fresh interpreter: torch, the ONNX exporter and the datasets stay
    loaded, so a tiny run costs seconds. An exit with status 0 (``--help``) returns; any other exit raises
    its ``SystemExit``. The thread count a run sets (``--torch-threads``) is put back afterwards.
    """
    threads, old_argv = torch.get_num_threads(), sys.argv
    sys.argv = [str(script), *argv]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exit_:
        if exit_.code not in (None, 0):
            raise
    finally:
        sys.argv = old_argv
        torch.set_num_threads(threads)


def play_up(embodiment: str, seed: int, episode_id: int, split: str = "train") -> Episode:
    """One episode of driving up with a little random steering (rewards vary with the seed)."""
    emb = mqme_bench.get_embodiment(embodiment)
    env = gym.make(emb.env_id)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    states, actions, rewards = [info["world_state"]], [], []
    done = False
    while not done:
        a = np.zeros(emb.action_dim, np.float32)
        a[0], a[1] = 1.0, rng.uniform(-0.2, 0.2)
        _, r, terminated, truncated, info = env.step(a)
        states.append(info["world_state"])
        actions.append(a)
        rewards.append(r)
        done = terminated or truncated
    env.close()
    return Episode(
        dataset_id=TINY_ID,
        embodiment=emb.name,
        split=split,
        episode_id=episode_id,
        states=np.array(states),
        actions=np.array(actions, np.float32),
        rewards=np.array(rewards, np.float64),
        final_blocks=int(info["blocks_in_goal"]),
        noise=0.1 * seed,
        seed=seed,
        policy="drive-up",
    )


TINY_SAC = (
    "--protocol.total-steps", "100", "--protocol.learning-starts", "50", "--protocol.batch-size", "16",
    "--protocol.hidden-sizes", "16", "16", "--protocol.eval-every", "50", "--protocol.eval-episodes", "2",
    "--protocol.checkpoint-every", "50",
)  # fmt: skip
TINY_REWARD = ("--iterations", "2", "--n-pairs", "20")
HELD_OUT = "longstick"


@pytest.fixture(scope="session")
def tiny_board(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Path:
    """Real submissions of random, gt_sac and xrlhf (5 seeds, a 100-step protocol), as the sweep files them.

    Each seed is its method file's command line, run in this process (``run_script``), then filed by the
    sweep's own ``submission.file_seed`` with the cell's command: the same folders, manifests and bytes
    a sweep makes, without a process per seed. The sweep's subprocesses are ``tests/test_grid.py``'s.
    """
    base = tmp_path_factory.getbasetemp()
    root = (base if worker_id == "master" else base.parent) / "tiny-board"  # one per session, shared by workers
    with FileLock(str(root) + ".lock"):
        if not (root / "done").exists():
            shutil.rmtree(root, ignore_errors=True)
            for methods, extra in ((["random", "gt_sac"], TINY_SAC), (["xrlhf"], TINY_SAC + TINY_REWARD)):
                for cell in grid.cells(methods, [HELD_OUT], range(5), "quick", extra):
                    out = root / "runs" / cell.name
                    script, *argv = cell.command()[1:]
                    run_script(ROOT / script, *argv, "--out-dir", str(out), "--no-progress", "--torch-threads", "1")
                    files = {name: (out / name).read_bytes() for name in cell.files()}
                    command = cell.command(seed="{seed}")
                    submission.file_seed(root / "submissions", cell.key, files, command=command, repo=ROOT)
            (root / "done").touch()
    return root / "submissions"


def edit(path: Path, change: Callable[[dict], object]) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data, indent=2))


def set_scores(sub: Path, scores: list[float]) -> None:
    for seed, score in enumerate(scores):

        def change(d: dict, score: float = score) -> None:
            d["curve"][-1]["eval_score"] = score
            d["final"] = d["curve"][-1]

        edit(sub / f"seed{seed}/result.json", change)
