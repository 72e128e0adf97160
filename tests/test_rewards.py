"""Reward artefacts: one ONNX file that runs without the method's code, refuses damage, and knows its frame size."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from torch import nn

from mqme_bench.metrics import reward_metrics
from mqme_bench.rewards import ArtefactError, load_reward, save_reward

SIZE = 16


class Toy(nn.Module):
    """A conv, BatchNorm and a distance to a goal: the shape of the methods' rewards."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(3, 4, 3, 2, 1), nn.BatchNorm2d(4), nn.ReLU(), nn.Flatten())
        self.register_buffer("goal", torch.linspace(0, 1, 4 * (SIZE // 2) ** 2))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        z = self.net(frames.permute(0, 3, 1, 2).float() / 255.0)
        return -torch.linalg.vector_norm(z - self.goal, dim=1)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    module = Toy().eval()
    path = tmp_path_factory.mktemp("artefact") / "reward.onnx"
    sha = save_reward(module, path, frame_size=SIZE, method="toy", kind="distance_to_goal", params={"kappa": 1.0})
    return module, path, sha


def frames(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8)


def test_a_loaded_artefact_gives_the_modules_rewards_for_any_batch_size(saved):
    module, path, sha = saved
    reward = load_reward(path)
    x = frames(300)
    with torch.no_grad():
        want = module(torch.from_numpy(x)).double().numpy()
    np.testing.assert_allclose(reward(x), want, rtol=1e-5, atol=1e-5)
    one_by_one = np.concatenate([reward(x[i : i + 1]) for i in range(len(x))])
    np.testing.assert_allclose(one_by_one, reward(x), rtol=1e-6, atol=1e-6)
    assert reward.sha256 == sha and reward.frame_size == SIZE and reward.method == "toy"
    assert reward.kind == "distance_to_goal" and reward.params == {"kappa": 1.0}


def test_a_fresh_process_without_the_model_code_gives_the_same_rewards(saved, tmp_path):
    _, path, _ = saved
    x = frames(20)
    np.save(tmp_path / "x.npy", x)
    code = (
        "import sys, numpy as np; from mqme_bench.rewards import load_reward; "
        f"np.save(sys.argv[2], load_reward(sys.argv[1])(np.load('{tmp_path / 'x.npy'}')))"
    )
    subprocess.run([sys.executable, "-c", code, str(path), str(tmp_path / "y.npy")], check=True, cwd=tmp_path)
    np.testing.assert_array_equal(np.load(tmp_path / "y.npy"), load_reward(path)(x))


def test_a_damaged_or_truncated_artefact_is_refused(saved, tmp_path):
    import onnx

    _, path, _ = saved
    model = onnx.load_from_string(path.read_bytes())
    weights = next(t for t in model.graph.initializer if t.raw_data)
    raw = bytearray(weights.raw_data)
    raw[0] ^= 0x01  # one bit of one weight: still a well-formed model
    weights.raw_data = bytes(raw)
    edited = tmp_path / "edited.onnx"
    edited.write_bytes(model.SerializeToString())
    with pytest.raises(ArtefactError, match="checksum does not match"):
        load_reward(edited)
    original = path.read_bytes()
    for offset in (len(original) // 3, len(original) // 2):  # a flipped byte anywhere: wire format or checksum
        data = bytearray(original)
        data[offset] ^= 0x01
        flipped = tmp_path / f"flipped{offset}.onnx"
        flipped.write_bytes(bytes(data))
        with pytest.raises(ArtefactError, match=r"checksum does not match|truncated or damaged"):
            load_reward(flipped)
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ArtefactError, match="truncated or damaged"):
        load_reward(truncated)
    with pytest.raises(ArtefactError, match="not a file"):
        load_reward(tmp_path / "missing.onnx")


def test_a_pickle_renamed_onnx_is_never_unpickled(tmp_path):
    import pickle

    class Boom:
        def __reduce__(self):
            return (open, (str(tmp_path / "pwned"), "w"))

    bad = tmp_path / "reward.onnx"
    bad.write_bytes(pickle.dumps(Boom()))
    with pytest.raises(ArtefactError):
        load_reward(bad)
    assert not (tmp_path / "pwned").exists()


def test_frames_of_another_size_get_a_clear_error(saved):
    _, path, _ = saved
    with pytest.raises(ValueError, match=r"reads uint8 frames of shape \(N, 16, 16, 3\).*render at frame_size=16"):
        load_reward(path)(np.zeros((2, 32, 32, 3), np.uint8))


def test_reward_metrics_take_the_frame_size_from_the_artefact(saved, tiny_episodes):
    _, path, _ = saved
    reward = load_reward(path)
    metrics = reward_metrics(reward, tiny_episodes)
    assert metrics.frame_size == SIZE and metrics.n_episodes == len(tiny_episodes)
    with pytest.raises(ValueError, match="reads 16-pixel frames; size=64 disagrees"):
        reward_metrics(reward, tiny_episodes, size=64)


@pytest.fixture(scope="module")
def tiny_episodes():
    from conftest import play_up

    return [play_up("longstick", seed, k, split="test") for k, seed in enumerate(range(3))]


def test_an_artefact_holds_no_paths_of_the_machine_that_saved_it(saved, tmp_path):
    """Same weights, same bytes on any checkout: the exporter's per-node stack traces are dropped."""
    module, path, sha = saved
    data = path.read_bytes()
    assert __file__.encode() not in data and b"stack_trace" not in data
    again = tmp_path / "elsewhere" / "reward.onnx"
    assert save_reward(module, again, frame_size=SIZE, method="toy", kind="distance_to_goal",
                       params={"kappa": 1.0}) == sha  # fmt: skip
