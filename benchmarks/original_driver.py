"""Drive the ORIGINAL X-MAGICAL 0.0.4 SweepToTop for benchmarks/compare_original.py and fidelity.py.

Runs inside the original's Python 3.8 venv (gym 0.23.1, pymunk 5.6), NOT the project venv,
and does not import mqme_bench. Takes one JSON job as argv[1] (or on stdin when argv[1] is
missing or "-") and prints one JSON object on stdout; every other print (pygame's banner,
pymunk's "Loading chipmunk") goes to stderr.

Jobs:

* ``{"mode": "speed", "embodiment": "Mediumstick", "obs": "State", "res": 384, "steps": 2000,
  "seed": 0, "warmup": 200}`` -> ``{"steps_per_s": ..., "steps": ..., "seconds": ...,
  "resets": ...}``: seeded uniform random actions, reset whenever ``done``.
* ``{"mode": "trajectory", "embodiment": "Gripper", "actions": [[a0, a1, a2], ...]}`` ->
  ``{"states": [[...20 floats...], ...], "rewards": [...], "dones": [...]}``: resets the
  ``...-State-Allo-Demo-v0`` env and steps the actions open loop. ``states[0]`` is the reset
  pose; ``states[t]`` follows action t-1. Each state is laid out like the port's world state:
  robot x, y, angle; debris 0..2 x, y, angle; pupil angles (2); finger x, y, angle (2 x 3,
  zeros for sticks).

Example::

    .cache/xmagical-venv/bin/python benchmarks/original_driver.py \
        '{"mode": "speed", "embodiment": "Gripper", "obs": "Pixels", "res": 112, "steps": 500}'
"""

import json
import os
import sys
import time
import warnings

EMBODIMENTS = ("Gripper", "Shortstick", "Mediumstick", "Longstick")


def _make(embodiment, obs, res=None):
    import gym
    import xmagical

    xmagical.register_envs()
    name = embodiment[:1].upper() + embodiment[1:].lower()
    if name not in EMBODIMENTS:
        raise ValueError(f"unknown embodiment {embodiment!r}; choose one of {EMBODIMENTS}")
    env_id = f"SweepToTop-{name}-{obs}-Allo-Demo-v0"
    kwargs = {} if res is None else {"res_hw": (int(res), int(res))}
    return gym.make(env_id, **kwargs)


def _pose(body):
    return [float(body.position[0]), float(body.position[1]), float(body.angle)]


def _world_state(env):
    u = env.unwrapped
    robot = u._robot
    state = _pose(robot.body)
    debris = [e.shape_body for e in u._entities if hasattr(e, "shape_body")]
    for body in debris:
        state += _pose(body)
    state += [float(b.angle) for b in getattr(robot, "pupil_bodies", [])][:2]
    fingers = list(getattr(robot, "finger_bodies", []) or [])
    for body in fingers[:2]:
        state += _pose(body)
    state += [0.0] * (20 - len(state))
    return state


def speed(job):
    import numpy as np

    env = _make(job["embodiment"], job.get("obs", "State"), job.get("res"))
    steps = int(job.get("steps", 2000))
    warmup = int(job.get("warmup", 200))
    rng = np.random.default_rng(int(job.get("seed", 0)))
    dim = env.action_space.shape[0]
    actions = rng.uniform(-1.0, 1.0, size=(warmup + steps, dim)).astype(np.float32)
    env.reset()
    for a in actions[:warmup]:
        if env.step(a)[2]:
            env.reset()
    env.reset()
    resets = 0
    t0 = time.perf_counter()
    for a in actions[warmup:]:
        if env.step(a)[2]:
            env.reset()
            resets += 1
    seconds = time.perf_counter() - t0
    env.close()
    return {"steps_per_s": steps / seconds, "steps": steps, "seconds": seconds, "resets": resets}


def trajectory(job):
    env = _make(job["embodiment"], "State")
    env.reset()
    states, rewards, dones = [_world_state(env)], [], []
    for a in job["actions"]:
        _, reward, done, _ = env.step([float(x) for x in a])
        states.append(_world_state(env))
        rewards.append(float(reward))
        dones.append(bool(done))
    env.close()
    return {"states": states, "rewards": rewards, "dones": dones}


def main():
    raw = sys.argv[1] if len(sys.argv) > 1 and sys.argv[1] != "-" else sys.stdin.read()
    job = json.loads(raw)
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    warnings.simplefilter("ignore")
    real_stdout, sys.stdout = sys.stdout, sys.stderr  # keep library chatter off the JSON channel
    try:
        modes = {"speed": speed, "trajectory": trajectory}
        if job.get("mode") not in modes:
            raise ValueError(f"unknown mode {job.get('mode')!r}; choose one of {sorted(modes)}")
        result = modes[job["mode"]](job)
    finally:
        sys.stdout = real_stdout
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
