"""Golden numbers: what a refactor of the library must not move.

The leaderboard's rows were made at many commits and are compared as if by one program, so a tiny,
fixed run of each stage is pinned here to the bit: the reward artefact (``reward.onnx``) of a preference
method (xrlhf) and a distance-to-goal method (xirl), and of a tiny SAC run with the ground truth and one
with xrlhf's reward, every ``eval_score`` and ``eval_return`` of the evaluation curve and the trained
policy's parameters (at 100 steps the curve is all zeros, so the parameters are what shows SAC moving).

The values are keyed by ``GOLDEN_PROTOCOL`` (the protocol has no version constant of its own yet). A
change that moves them, a refactor, a dependency upgrade or the protocol itself, must bump
``GOLDEN_PROTOCOL`` on purpose and record the new values beside the old, with the reason in the commit;
a failing test prints the new value. Recorded on CPU (AMD EPYC) with torch 2.14.1, onnx 1.23.2,
stable-baselines3 2.9.2 and numpy 2.4.6: each value came out the same in four fresh processes, two at
commit b43aee7 and two in a working tree with other changes to the library.

Float round-off is the CPU's: torch's and onnxruntime's kernels sum in an order set by the SIMD width
they dispatch to. So each value is the list of its recordings, one per CPU it differs on, and a run must
give one of them (a change to the library moves a value on every CPU, so it matches none). The second
recordings are an AMD EPYC whose torch CPU capability is AVX512, in two fresh processes (torch 2.14.1,
onnx 1.24.0, onnxruntime 1.32.0): xirl's artefact moved there (its tau did not), and so did the policy
SAC trains on xrlhf's reward (same artefact, other onnxruntime round-off in its rewards; same curve);
the other two values are the same on both. Each run here is the method
file in a fresh process, as the command line runs it: torch's numerics depend on the state of its thread
pool when ``--torch-threads`` takes effect (xrlhf's tiny reward stage trains to other weights if anything
called into torch's thread pool first, ``torch.get_num_threads()`` alone is enough), so a run inside the test
process, after other tests, is not the program the leaderboard's rows came from.
"""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch
from conftest import ALGORITHMS

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("golden")]  # one worker: reward_runs is made once

GOLDEN_PROTOCOL = 1
# Frozen: the golden values belong to these flags (tests/test_algorithms.py's TINY_SAC on the day of recording).
TINY_SAC = (
    "--embodiment", "longstick", "--seed", "0", "--device", "cpu", "--torch-threads", "1", "--no-progress",
    "--protocol.total-steps", "100", "--protocol.learning-starts", "50", "--protocol.batch-size", "16",
    "--protocol.hidden-sizes", "16", "16", "--protocol.eval-every", "50", "--protocol.eval-episodes", "2",
    "--protocol.checkpoint-every", "50",
)  # fmt: skip
REWARD_FLAGS = {
    "xrlhf": ("--iterations", "3", "--n-pairs", "50"),
    "xirl": ("--iterations", "3"),
}
ZERO_CURVE = [(0, 0.0, 0.0), (50, 0.0, 0.0), (100, 0.0, 0.0)]
GOLDEN = {  # each value: its recordings, one per CPU whose round-off gives another (the module docstring)
    1: {
        "reward": {
            "xrlhf": [("e0ca123adc7746606c035e48a9bd519b5d3251f53fe7a2a03af0afb9ae5b757e", -0.2564157883864827)],
            "xirl": [
                ("0dbd5c588c3de3087b3641d53cc7e581d39602757860c2bd750f3c9644a533b6", 0.6347763855855904),
                ("4feda9b5b4dd0d6e7ad5710a3bb67ddd4403aaf4384585f94fc853515ce2e17e", 0.6347763855855904),  # AVX512
            ],
        },
        "sac": {
            "gt_sac": [(ZERO_CURVE, "ab706975f56f89307cee532841e0bb43508971b10b137f6213065a0fdc124bee")],
            "xrlhf": [
                (ZERO_CURVE, "10bc4dfc04d19e2694843df3e408d3bf96593d0f769a1771df5dfcce226be17b"),
                (ZERO_CURVE, "29d6027a1cff8785f8f7b350c578acec03be34cd0e4128978eee174ec4cc037c"),  # AVX512
            ],
        },
    },
}
MOVED = f"moved: bump GOLDEN_PROTOCOL (now {GOLDEN_PROTOCOL}) on purpose and record the new value"


def _run(script: str, *args: str) -> None:
    """``python algorithms/<script> <TINY_SAC> <args>`` in a fresh process (the module docstring says why)."""
    done = subprocess.run([sys.executable, str(ALGORITHMS / script), *TINY_SAC, *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]


def policy_digest(model_zip: Path) -> str:
    """sha256 over the names and float bytes of SB3's saved actor and critics (the zip itself holds timestamps)."""
    state = torch.load(io.BytesIO(zipfile.ZipFile(model_zip).read("policy.pth")), weights_only=True)
    digest = hashlib.sha256()
    for name in sorted(state):
        digest.update(name.encode())
        digest.update(state[name].numpy().tobytes())
    return digest.hexdigest()


def _assert_golden_sac(name: str, out: Path) -> None:
    recorded = GOLDEN[GOLDEN_PROTOCOL]["sac"][name]
    points = json.loads((out / "result.json").read_text())["curve"]
    got = [(p["step"], p["eval_score"], p["eval_return"]) for p in points]
    assert got in [curve for curve, _ in recorded], f"{name}'s evaluation curve {got} {MOVED}"
    got_policy = policy_digest(out / "model.zip")
    assert (got, got_policy) in recorded, f"{name}'s trained policy (sha256 {got_policy}) {MOVED}"


@pytest.fixture(scope="module")
def reward_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each method's reward stage at its tiny setting, run once: ``{method: run folder}``."""
    runs = {}
    for name, flags in REWARD_FLAGS.items():
        runs[name] = tmp_path_factory.mktemp(name)
        _run(f"{name}.py", "--stage", "reward", *flags, "--out-dir", str(runs[name]))
    return runs


@pytest.mark.parametrize("name", sorted(REWARD_FLAGS))
def test_a_tiny_reward_stage_writes_the_same_artefact_to_the_byte(name, reward_runs):
    recorded = GOLDEN[GOLDEN_PROTOCOL]["reward"][name]
    out = reward_runs[name]
    got = hashlib.sha256((out / "reward.onnx").read_bytes()).hexdigest()
    assert got in [sha256 for sha256, _ in recorded], f"{name}'s reward.onnx (sha256 {got}) {MOVED}"
    tau = json.loads((out / "reward.json").read_text())["reward_metrics"]["kendall_tau"]
    assert (got, tau) in recorded, f"{name}'s Kendall tau {tau!r} {MOVED}"


def test_tiny_sac_with_the_ground_truth_gives_the_same_curve_and_policy(tmp_path):
    _run("gt_sac.py", "--out-dir", str(tmp_path))
    _assert_golden_sac("gt_sac", tmp_path)


def test_tiny_sac_with_a_learned_reward_gives_the_same_curve_and_policy(reward_runs):
    out = reward_runs["xrlhf"]
    _run("xrlhf.py", "--stage", "rl", *REWARD_FLAGS["xrlhf"], "--out-dir", str(out))
    _assert_golden_sac("xrlhf", out)
