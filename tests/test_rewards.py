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


def crafted_artefact(path, payload: str) -> None:
    """A well-formed artefact (metadata, checksum recomputed) whose one constant lies in an external file ``secret``.

    ``payload`` says where that tensor sits: inside both branches of an ``If``, in a sparse
    initializer, or in a model-local function. onnxruntime would read ``secret`` from the working
    directory and add its bytes to every reward.
    """
    import onnx
    from onnx import TensorProto, helper

    from mqme_bench import rewards

    def external(name: str) -> TensorProto:
        t = helper.make_tensor(name, TensorProto.FLOAT, [1], [0.0])
        t.ClearField("float_data")
        t.data_location = TensorProto.EXTERNAL
        for key, value in (("location", "secret"), ("offset", "0"), ("length", "4")):
            t.external_data.add(key=key, value=value)
        return t

    frames = helper.make_tensor_value_info("frames", TensorProto.UINT8, ["N", SIZE, SIZE, 3])
    out = helper.make_tensor_value_info("rewards", TensorProto.FLOAT, ["N"])
    axes = helper.make_tensor("axes", TensorProto.INT64, [3], [1, 2, 3])
    nodes = [
        helper.make_node("Cast", ["frames"], ["x"], to=TensorProto.FLOAT),
        helper.make_node("ReduceSum", ["x", "axes"], ["sum"], keepdims=0),
        helper.make_node("Add", ["sum", "leak"], ["rewards"]),
    ]
    initializers, sparse, functions, opsets = [axes], [], [], [helper.make_opsetid("", 17)]
    if payload == "if_branch":
        branch = lambda name: helper.make_graph(  # noqa: E731
            [helper.make_node("Constant", [], [name], value=external(name + "_t"))], name, [],
            [helper.make_tensor_value_info(name, TensorProto.FLOAT, [1])])  # fmt: skip
        initializers.append(helper.make_tensor("cond", TensorProto.BOOL, [], [True]))
        nodes.insert(0, helper.make_node("If", ["cond"], ["leak"], then_branch=branch("a"), else_branch=branch("b")))
    elif payload == "sparse_initializer":
        values = external("leak_values")
        indices = helper.make_tensor("leak_indices", TensorProto.INT64, [1], [0])
        sparse.append(helper.make_sparse_tensor(values, indices, [1]))
        sparse[0].values.name = "leak"
    elif payload == "function":
        constant = helper.make_node("Constant", [], ["y"], value=external("f_t"))
        functions.append(helper.make_function("local", "Leak", [], ["y"], [constant], [helper.make_opsetid("", 17)]))
        opsets.append(helper.make_opsetid("local", 1))
        nodes.insert(0, helper.make_node("Leak", [], ["leak"], domain="local"))
    graph = helper.make_graph(nodes, "crafted", [frames], [out], initializer=initializers, sparse_initializer=sparse)
    model = helper.make_model(graph, opset_imports=opsets, functions=functions)
    meta = {"format": rewards.FORMAT, "format_version": rewards.FORMAT_VERSION, "frame_size": str(SIZE),
            "method": "crafted", "kind": "scalar", "params": "{}", "sha256": ""}  # fmt: skip
    for key, value in meta.items():
        model.metadata_props.add(key="mqme_bench." + key, value=value)
    next(p for p in model.metadata_props if p.key == "mqme_bench.sha256").value = rewards._checksum(model)
    path.write_bytes(model.SerializeToString())
    assert isinstance(onnx.load_from_string(path.read_bytes()), onnx.ModelProto)


@pytest.mark.parametrize("payload", ["if_branch", "sparse_initializer", "function"])
def test_an_artefact_with_external_data_anywhere_is_refused_before_anything_reads_it(tmp_path, monkeypatch, payload):
    (tmp_path / "secret").write_bytes(np.float32(1e6).tobytes())
    monkeypatch.chdir(tmp_path)
    crafted_artefact(tmp_path / "reward.onnx", payload)
    with pytest.raises(ArtefactError, match="external data file"):
        load_reward(tmp_path / "reward.onnx")
