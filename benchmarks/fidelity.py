"""Step-by-step fidelity of this port against the ORIGINAL X-MAGICAL 0.0.4 SweepToTop.

Run with the project venv from the repository root::

    .venv/bin/python benchmarks/fidelity.py                    # 5 random + scripted sequences per embodiment
    .venv/bin/python benchmarks/fidelity.py --seeds 2          # fewer random sequences
    .venv/bin/python benchmarks/fidelity.py --json fid.json    # also write per-step error curves

Both envs start from the Demo layout (robot at (0, -0.6), debris at (-0.5, 0), (0, 0),
(0.5, 0)) and receive IDENTICAL open-loop action sequences for a full episode (100 steps,
50 for LongStick). The original runs in its Python 3.8 venv (``.cache/xmagical-venv``,
pymunk 5.6; create it with ``benchmarks/compare_original.py``) through
``benchmarks/original_driver.py``; the port is ``gymnasium.make("MQME-Sweep-<Emb>-v0",
layout="demo", obs_type="state")`` with ``reset(seed=0)``, read through
``info["world_state"]``.

Sequences per embodiment:

* ``random-<k>``: seeded uniform random actions in the [-1, 1] box;
* ``forward``: full speed straight ahead (pushes the middle block into the goal);
* ``forward-grip`` (Gripper only): full speed ahead, fingers closing from step 5 on.

Errors per step: robot position ``|dxy|`` (Euclidean), robot heading ``|dtheta|``, and the
largest debris position ``|dxy|`` over the three blocks. Rewards are compared as blocks in
goal (reward x 3).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

import mqme_bench  # noqa: F401  (registers the envs)

REPO = Path(__file__).resolve().parents[1]
DRIVER = REPO / "benchmarks" / "original_driver.py"
ORIGINAL_PYTHON = REPO / ".cache" / "xmagical-venv" / "bin" / "python"

# (port env name, original env name, action dim, episode length)
EMBODIMENTS: tuple[tuple[str, str, int, int], ...] = (
    ("Gripper", "Gripper", 3, 100),
    ("ShortStick", "Shortstick", 2, 100),
    ("MediumStick", "Mediumstick", 2, 100),
    ("LongStick", "Longstick", 2, 50),
)
REPORT_STEPS = (1, 10, 50)
ONSET_THRESHOLDS = (1e-9, 1e-6, 1e-3, 1e-2, 1e-1)


@dataclass
class Comparison:
    embodiment: str
    sequence: str
    steps: int
    robot_pos: list[float]  # per step t = 0..T, |dxy| of the robot
    robot_angle: list[float]  # |dtheta| of the robot
    debris_pos: list[float]  # max over debris of |dxy|
    debris_angle: list[float]  # max over debris of |dtheta|
    finger_angle: list[float]  # max over fingers of |dtheta| (0 for sticks)
    pupil_angle: list[float]  # max over the two googly-eye pupils of |dtheta| (cosmetic bodies)
    reward_agreement: float  # fraction of steps with equal blocks-in-goal
    final_blocks_original: int
    final_blocks_port: int
    first_reward_mismatch: int | None  # step (1-based) of the first disagreement
    onset: dict[str, int | None]  # threshold -> first step any body position error exceeds it


def action_sequences(dim: int, length: int, seeds: int) -> dict[str, NDArray[np.float64]]:
    seqs: dict[str, NDArray[np.float64]] = {}
    for k in range(seeds):
        seqs[f"random-{k}"] = np.random.default_rng(1000 + k).uniform(-1.0, 1.0, (length, dim)).astype(np.float32)
    forward = np.zeros((length, dim))
    forward[:, 0] = 1.0
    seqs["forward"] = forward
    if dim == 3:
        grip = forward.copy()
        grip[5:, 2] = 1.0
        seqs["forward-grip"] = grip
    # float32 round trip so that both sides see exactly the same numbers
    return {k: np.asarray(v, dtype=np.float32).astype(np.float64) for k, v in seqs.items()}


def original_rollout(emb: str, actions: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    if not ORIGINAL_PYTHON.exists():
        sys.exit(f"{ORIGINAL_PYTHON} is missing: run benchmarks/compare_original.py --quick once to create it")
    job = json.dumps({"mode": "trajectory", "embodiment": emb, "actions": actions.tolist()})
    proc = subprocess.run([str(ORIGINAL_PYTHON), str(DRIVER), "-"], input=job, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"original driver failed:\n{proc.stderr[-4000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    blocks = np.rint(np.asarray(out["rewards"]) * 3).astype(np.int64)
    return np.asarray(out["states"], dtype=np.float64), blocks


def port_rollout(emb: str, actions: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    env = gymnasium.make(f"MQME-Sweep-{emb}-v0", layout="demo", obs_type="state")
    _, info = env.reset(seed=0)
    states = [np.array(info["world_state"], dtype=np.float64)]
    blocks: list[int] = []
    for t, a in enumerate(actions):
        _, reward, term, trunc, info = env.step(a.astype(np.float32))
        states.append(np.array(info["world_state"], dtype=np.float64))
        blocks.append(round(float(reward) * 3))
        if term or trunc:
            if t != len(actions) - 1 or term:
                raise RuntimeError(f"{emb}: episode ended at step {t + 1} (terminated={term}), expected {len(actions)}")
    env.close()
    return np.stack(states), np.asarray(blocks, dtype=np.int64)


def _angle_diff(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def compare(emb: str, name: str, actions: NDArray[np.float64], is_gripper: bool) -> Comparison:
    so, bo = original_rollout(emb_original(emb), actions)
    sp, bp = port_rollout(emb, actions)
    if so.shape != sp.shape:
        raise RuntimeError(f"{emb}/{name}: state shapes differ, original {so.shape} vs port {sp.shape}")
    robot_pos = np.hypot(*(so[:, 0:2] - sp[:, 0:2]).T)
    robot_angle = _angle_diff(so[:, 2], sp[:, 2])
    dxy = np.stack([np.hypot(*(so[:, 3 + 3 * i : 5 + 3 * i] - sp[:, 3 + 3 * i : 5 + 3 * i]).T) for i in range(3)])
    dth = np.stack([_angle_diff(so[:, 5 + 3 * i], sp[:, 5 + 3 * i]) for i in range(3)])
    finger = np.zeros(len(so))
    if is_gripper:
        finger = np.maximum(_angle_diff(so[:, 16], sp[:, 16]), _angle_diff(so[:, 19], sp[:, 19]))
    pupil = np.maximum(_angle_diff(so[:, 12], sp[:, 12]), _angle_diff(so[:, 13], sp[:, 13]))
    any_pos = np.maximum(robot_pos, dxy.max(axis=0))
    onset = {f"{th:g}": _first(any_pos > th) for th in ONSET_THRESHOLDS}
    equal = bo == bp
    mismatch = _first(~equal)
    return Comparison(
        embodiment=emb,
        sequence=name,
        steps=len(actions),
        robot_pos=robot_pos.tolist(),
        robot_angle=robot_angle.tolist(),
        debris_pos=dxy.max(axis=0).tolist(),
        debris_angle=dth.max(axis=0).tolist(),
        finger_angle=finger.tolist(),
        pupil_angle=pupil.tolist(),
        reward_agreement=float(equal.mean()),
        final_blocks_original=int(bo[-1]),
        final_blocks_port=int(bp[-1]),
        first_reward_mismatch=None if mismatch is None else mismatch + 1,
        onset=onset,
    )


def _first(mask: NDArray[np.bool_]) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def emb_original(emb: str) -> str:
    return next(o for p, o, _, _ in EMBODIMENTS if p == emb)


def _fmt(x: float) -> str:
    return "0" if x == 0 else f"{x:.1e}"


def _at(curve: list[float], steps: int) -> list[float]:
    return [curve[s] for s in REPORT_STEPS if s < steps] + [curve[steps]]


def detail_table(results: list[Comparison]) -> str:
    cols = "@1 / @10 / @50 / @final"
    lines = [
        f"| embodiment | sequence | robot \\|dxy\\| {cols} | robot \\|dθ\\| @final | debris max \\|dxy\\| {cols} "
        "| max over episode (robot / debris) | onset >1e-6 / >1e-3 / >1e-2 | reward agree | final blocks orig/port |",
        "|---|---|---|---:|---|---|---|---:|---:|",
    ]
    for r in results:
        robot = " / ".join(_fmt(v) for v in _at(r.robot_pos, r.steps))
        debris = " / ".join(_fmt(v) for v in _at(r.debris_pos, r.steps))
        onset = " / ".join(str(r.onset[k]) if r.onset[k] is not None else "–" for k in ("1e-06", "0.001", "0.01"))
        lines.append(
            f"| {r.embodiment} | {r.sequence} | {robot} | {_fmt(r.robot_angle[-1])} | {debris} "
            f"| {_fmt(max(r.robot_pos))} / {_fmt(max(r.debris_pos))} | {onset} | {100 * r.reward_agreement:.0f} % "
            f"| {r.final_blocks_original} / {r.final_blocks_port} |"
        )
    return "\n".join(lines) + "\n"


def summary_table(results: list[Comparison]) -> str:
    lines = [
        "| embodiment | sequences | robot \\|dxy\\| mean / max over all steps | debris \\|dxy\\| mean / max "
        "| robot \\|dθ\\| mean / max | pupil \\|dθ\\| max | reward agree (mean) | final blocks equal |",
        "|---|---:|---|---|---|---|---:|---:|",
    ]
    for emb, *_ in EMBODIMENTS:
        rs = [r for r in results if r.embodiment == emb]
        if not rs:
            continue
        rp = np.concatenate([r.robot_pos for r in rs])
        dp = np.concatenate([r.debris_pos for r in rs])
        ra = np.concatenate([r.robot_angle for r in rs])
        pa = np.concatenate([r.pupil_angle for r in rs])
        agree = np.mean([r.reward_agreement for r in rs])
        finals = sum(r.final_blocks_original == r.final_blocks_port for r in rs)
        lines.append(
            f"| {emb} | {len(rs)} | {_fmt(rp.mean())} / {_fmt(rp.max())} | {_fmt(dp.mean())} / {_fmt(dp.max())} "
            f"| {_fmt(ra.mean())} / {_fmt(ra.max())} | {_fmt(pa.max())} | {100 * agree:.1f} % | {finals}/{len(rs)} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5, help="random action sequences per embodiment")
    parser.add_argument("--quick", action="store_true", help="smoke run: 1 random sequence per embodiment")
    parser.add_argument("--json", type=Path, default=None, help="write per-step error curves to this JSON file")
    args = parser.parse_args()
    seeds = 1 if args.quick else args.seeds

    results: list[Comparison] = []
    for emb, _, dim, length in EMBODIMENTS:
        for name, actions in action_sequences(dim, length, seeds).items():
            print(f"[{emb}] {name} ...", flush=True)
            results.append(compare(emb, name, actions, is_gripper=dim == 3))

    print()
    print(
        "Errors are |original - port| in world units (arena 2.2 wide) and radians; "
        "onset = first step at which any body's position error exceeds the threshold (– = never)."
    )
    print()
    print(detail_table(results))
    print(summary_table(results))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload: dict[str, Any] = {
            "report_steps": REPORT_STEPS,
            "results": [asdict(r) for r in results],
        }
        args.json.write_text(json.dumps(payload, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
