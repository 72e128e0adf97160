"""Speed of this port against the ORIGINAL X-MAGICAL 0.0.4 SweepToTop, in one run.

Run with the project venv from the repository root::

    .venv/bin/python benchmarks/compare_original.py                  # full run (~1-2 min)
    .venv/bin/python benchmarks/compare_original.py --quick          # smoke run (seconds)
    .venv/bin/python benchmarks/compare_original.py --json out.json  # also write the results

The original runs in its own Python 3.8 venv at ``.cache/xmagical-venv`` (gym 0.23.1,
pymunk 5.6), driven through ``benchmarks/original_driver.py``; the venv is created on
first use from ``PYENV_VERSION=3.8.18 pyenv which python3.8``.

For each embodiment it measures env steps per second under the same loop (seeded uniform
random actions, reset when an episode ends, warm-up steps first) for:

* the original State variant at its registered resolution 384 x 384 (the original renders
  a frame on every step even in State mode);
* the original Pixels variant at 112 x 112 (``res_hw=(112, 112)``);
* this port with ``obs_type="state"`` and with ``obs_type="pixels", render_size=112``;

and the port's batched renderer throughput (frames per second of
``mqme_bench.render_states`` on N world states collected from a random rollout, after one
warm-up call that triggers numba's JIT).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium
import numba
import numpy as np
from numpy.typing import NDArray

import mqme_bench
from mqme_bench.envs.render import get_renderer

REPO = Path(__file__).resolve().parents[1]
DRIVER = REPO / "benchmarks" / "original_driver.py"
ORIGINAL_VENV = REPO / ".cache" / "xmagical-venv"
ORIGINAL_PYTHON = ORIGINAL_VENV / "bin" / "python"
ORIGINAL_PINS = ("x-magical==0.0.4", "gym==0.23.1", "pyglet==1.5.27")

# (port env name, original env name)
EMBODIMENTS: tuple[tuple[str, str], ...] = (
    ("Gripper", "Gripper"),
    ("ShortStick", "Shortstick"),
    ("MediumStick", "Mediumstick"),
    ("LongStick", "Longstick"),
)


def ensure_original_venv() -> Path:
    """Return the original venv's python, creating the venv first when it is missing."""
    if ORIGINAL_PYTHON.exists():
        return ORIGINAL_PYTHON
    print(f"Creating the original X-MAGICAL venv at {ORIGINAL_VENV} (one-off) ...", flush=True)
    env = {**os.environ, "PYENV_VERSION": "3.8.18"}
    base = subprocess.run(
        ["pyenv", "which", "python3.8"], env=env, check=True, capture_output=True, text=True
    ).stdout.strip()
    print(f"  base interpreter: {base}", flush=True)
    subprocess.run([base, "-m", "venv", str(ORIGINAL_VENV)], check=True)
    subprocess.run([str(ORIGINAL_PYTHON), "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
    subprocess.run([str(ORIGINAL_PYTHON), "-m", "pip", "install", "-q", *ORIGINAL_PINS], check=True)
    print("  done.", flush=True)
    return ORIGINAL_PYTHON


def run_original(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job of ``original_driver.py`` in the original venv and return its JSON answer."""
    python = ensure_original_venv()
    proc = subprocess.run([str(python), str(DRIVER), "-"], input=json.dumps(job), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"original driver failed on {job.get('mode')} job:\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def random_actions(seed: int, n: int, dim: int) -> NDArray[np.float32]:
    """The shared random policy: uniform in the [-1, 1] action box (same as the driver)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, dim)).astype(np.float32)


def port_speed(emb: str, obs_type: str, steps: int, warmup: int, seed: int) -> float:
    """Env steps per second of this port, resetting whenever an episode ends."""
    kwargs: dict[str, Any] = {"obs_type": obs_type}
    if obs_type == "pixels":
        kwargs["render_size"] = 112
    env = gymnasium.make(f"MQME-Sweep-{emb}-v0", **kwargs)
    actions = random_actions(seed, warmup + steps, env.action_space.shape[0])
    env.reset(seed=seed)
    for a in actions[:warmup]:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    env.reset()
    t0 = time.perf_counter()
    for a in actions[warmup:]:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    seconds = time.perf_counter() - t0
    env.close()
    return steps / seconds


def collect_world_states(emb: str, n: int, seed: int) -> NDArray[np.float64]:
    """``(n, STATE_DIM)`` world states from a random-action rollout of this port."""
    env = gymnasium.make(f"MQME-Sweep-{emb}-v0", obs_type="state")
    actions = random_actions(seed, n, env.action_space.shape[0])
    _, info = env.reset(seed=seed)
    states = [np.array(info["world_state"], dtype=np.float64)]
    for a in actions[: n - 1]:
        _, _, term, trunc, info = env.step(a)
        states.append(np.array(info["world_state"], dtype=np.float64))
        if term or trunc:
            _, info = env.reset()
    env.close()
    return np.stack(states)


def batched_render_fps(emb: str, n: int, repeats: int, seed: int) -> tuple[float, float]:
    """Frames/s of batched rendering at 112 x 112 on n rollout states: fresh output, reused buffer."""
    states = collect_world_states(emb, n, seed)
    frames = mqme_bench.render_states(states, embodiment=emb.lower(), size=112)  # warm-up / JIT
    if frames.shape != (n, 112, 112, 3) or frames.dtype != np.uint8:
        raise RuntimeError(f"render_states returned {frames.shape} {frames.dtype}")
    t0 = time.perf_counter()
    for _ in range(repeats):
        mqme_bench.render_states(states, embodiment=emb.lower(), size=112)
    fresh = n * repeats / (time.perf_counter() - t0)
    renderer = get_renderer(mqme_bench.SceneStyle(embodiment=emb.lower()), 112)
    t0 = time.perf_counter()
    for _ in range(repeats):
        renderer.render_batch(states, out=frames)
    return fresh, n * repeats / (time.perf_counter() - t0)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| embodiment | original State@384 | original Pixels@112 | port state | port pixels@112 "
        "| port/orig state | port/orig pixels | batched render@112, frames/s (new array / reused buffer) |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|\n"
    )
    body = "".join(
        f"| {r['embodiment']} | {r['original_state_384']:,.0f} | {r['original_pixels_112']:,.0f} "
        f"| {r['port_state']:,.0f} | {r['port_pixels_112']:,.0f} | {r['ratio_state']:.1f}x "
        f"| {r['ratio_pixels']:.1f}x | {r['batched_render_fps']:,.0f} / {r['batched_render_fps_reused']:,.0f} |\n"
        for r in rows
    )
    return head + body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="timed env steps per measurement")
    parser.add_argument("--quick", action="store_true", help="smoke run: few steps, small render batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the results to this JSON file")
    args = parser.parse_args()

    steps = min(args.steps, 200) if args.quick else args.steps
    warmup = 20 if args.quick else max(100, steps // 10)
    n_render, repeats = (256, 1) if args.quick else (4096, 5)
    ensure_original_venv()

    rows: list[dict[str, Any]] = []
    for port_name, orig_name in EMBODIMENTS:
        print(f"[{port_name}] original State@384 ...", flush=True)
        base = {"mode": "speed", "embodiment": orig_name, "steps": steps, "warmup": warmup, "seed": args.seed}
        orig_state = run_original({**base, "obs": "State", "res": 384})["steps_per_s"]
        print(f"[{port_name}] original Pixels@112 ...", flush=True)
        orig_pixels = run_original({**base, "obs": "Pixels", "res": 112})["steps_per_s"]
        print(f"[{port_name}] port state / pixels@112 / batched render ...", flush=True)
        port_state = port_speed(port_name, "state", steps, warmup, args.seed)
        port_pixels = port_speed(port_name, "pixels", steps, warmup, args.seed)
        fps, fps_reused = batched_render_fps(port_name, n_render, repeats, args.seed)
        rows.append(
            {
                "embodiment": port_name,
                "original_state_384": orig_state,
                "original_pixels_112": orig_pixels,
                "port_state": port_state,
                "port_pixels_112": port_pixels,
                "ratio_state": port_state / orig_state,
                "ratio_pixels": port_pixels / orig_pixels,
                "batched_render_fps": fps,
                "batched_render_fps_reused": fps_reused,
            }
        )

    print()
    print(
        f"Env steps/s ({steps} timed steps after {warmup} warm-up, random actions, seed {args.seed}); "
        f"batched render: N={n_render}, {repeats} timed call(s) after one warm-up call, "
        f"{numba.get_num_threads()} numba threads."
    )
    print()
    print(markdown_table(rows))
    if args.json is not None:
        meta = {
            "steps": steps,
            "warmup": warmup,
            "seed": args.seed,
            "render_batch": n_render,
            "render_repeats": repeats,
            "quick": args.quick,
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "mqme_bench": mqme_bench.__version__,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"meta": meta, "results": rows}, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
