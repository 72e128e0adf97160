"""Reward artefacts: one ONNX file that runs without the method's code, refuses damage, and knows its frame size."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from torch import nn

from mqme_bench.metrics import MAX_BATCH_PIXELS, predict_rewards, reward_metrics
from mqme_bench.rewards import MAX_FRAME_SIZE, ArtefactError, load_reward, save_reward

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
    seal(helper.make_model(graph, opset_imports=opsets, functions=functions), path)
    assert isinstance(onnx.load_from_string(path.read_bytes()), onnx.ModelProto)


def seal(model, path, **meta: str):
    """Give ``model`` an artefact's metadata (``meta`` overrides any value) and a recomputed checksum; write it."""
    from mqme_bench import rewards

    values = {"format": rewards.FORMAT, "format_version": rewards.FORMAT_VERSION, "frame_size": str(SIZE),
              "method": "crafted", "kind": "scalar", "params": "{}", **meta, "sha256": ""}  # fmt: skip
    for key, value in values.items():
        model.metadata_props.add(key="mqme_bench." + key, value=value)
    next(p for p in model.metadata_props if p.key == "mqme_bench.sha256").value = rewards._checksum(model)
    path.write_bytes(model.SerializeToString())
    return path


@pytest.mark.parametrize("payload", ["if_branch", "sparse_initializer", "function"])
def test_an_artefact_with_external_data_anywhere_is_refused_before_anything_reads_it(tmp_path, monkeypatch, payload):
    (tmp_path / "secret").write_bytes(np.float32(1e6).tobytes())
    monkeypatch.chdir(tmp_path)
    crafted_artefact(tmp_path / "reward.onnx", payload)
    with pytest.raises(ArtefactError, match="external data file"):
        load_reward(tmp_path / "reward.onnx")


def graph_artefact(path, nodes, *, size=SIZE, out_type=None, initializers=(), **meta: str):
    """A sealed artefact whose graph ``nodes`` map ``frames`` (uint8 ``(N, size, size, 3)``) to ``rewards``."""
    from onnx import TensorProto, helper

    frames = helper.make_tensor_value_info("frames", TensorProto.UINT8, ["N", size, size, 3])
    out = helper.make_tensor_value_info("rewards", out_type or TensorProto.FLOAT, ["N"])
    graph = helper.make_graph(nodes, "crafted", [frames], [out], initializer=list(initializers))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    return seal(model, path, **{"frame_size": str(size), **meta})


def pixel_sum(out: str = "rewards") -> list:
    """Nodes giving ``out``: each frame's sum of pixel values, float ``(N,)``."""
    from onnx import TensorProto, helper

    return [
        helper.make_node("Cast", ["frames"], ["x"], to=TensorProto.FLOAT),
        helper.make_node("Constant", [], ["axes"], value=helper.make_tensor("a", TensorProto.INT64, [3], [1, 2, 3])),
        helper.make_node("ReduceSum", ["x", "axes"], [out], keepdims=0),
    ]


def test_frame_size_above_the_cap_is_refused_on_save_and_on_load(tmp_path):
    with pytest.raises(ValueError, match=rf"frame_size must be an int in \[8, {MAX_FRAME_SIZE}\], got 512"):
        save_reward(Toy(), tmp_path / "big.onnx", frame_size=512, method="toy", kind="scalar")
    path = graph_artefact(tmp_path / "big.onnx", pixel_sum(), size=2048)
    with pytest.raises(ArtefactError, match=r"frame_size '2048' must be a whole number of pixels in \[8, 256\]"):
        load_reward(path)


@pytest.mark.parametrize("text", ["3_2", " 32", "32 ", "+32", "032.0", "0x20", "\u0663\u0662", "", "32" * 1000])
def test_frame_size_metadata_is_plain_decimal_digits_only(tmp_path, text):
    path = graph_artefact(tmp_path / "r.onnx", pixel_sum(), size=32, frame_size=text)
    with pytest.raises(ArtefactError, match=r"frame_size .* must be a whole number of pixels"):
        load_reward(path)


def test_the_largest_frames_go_through_the_graph_and_the_metrics_in_bounded_batches(tmp_path, tiny_episodes):
    reward = load_reward(graph_artefact(tmp_path / "r.onnx", pixel_sum(), size=MAX_FRAME_SIZE))
    assert reward.batch == MAX_BATCH_PIXELS // MAX_FRAME_SIZE**2 == 49
    x = np.random.default_rng(0).integers(0, 256, (100, MAX_FRAME_SIZE, MAX_FRAME_SIZE, 3), dtype=np.uint8)
    np.testing.assert_allclose(reward(x), x.reshape(100, -1).sum(axis=1), rtol=1e-6)
    calls = []

    def recorded(frames):
        calls.append(len(frames))
        return np.zeros(len(frames))

    predict_rewards(recorded, tiny_episodes, size=MAX_FRAME_SIZE, batch=256)
    assert max(calls) == 49 and sum(calls) == sum(e.length for e in tiny_episodes)
    assert load_reward(saved_toy(tmp_path)).batch == 256  # 112 pixels and fewer: 256 frames a run, as always


def saved_toy(tmp_path):
    torch.manual_seed(0)
    path = tmp_path / "toy.onnx"
    save_reward(Toy().eval(), path, frame_size=SIZE, method="toy", kind="distance_to_goal")
    return path


def test_a_graph_asking_for_unbounded_memory_is_refused_or_fails_as_an_artefact_error(tmp_path):
    from onnx import TensorProto, helper

    def ones(shape_input: str) -> list:  # rewards = pixel sum + sum(ConstantOfShape(shape)) * 0
        return [
            helper.make_node("ConstantOfShape", [shape_input], ["big"], value=helper.make_tensor("v", 1, [1], [1.0])),
            helper.make_node("ReduceSum", ["big"], ["b"], keepdims=0),
            helper.make_node("Mul", ["b", "zero"], ["b0"]),
            *pixel_sum("s"),
            helper.make_node("Add", ["s", "b0"], ["rewards"]),
        ]

    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    fixed = helper.make_tensor("shape", TensorProto.INT64, [1], [2**31])  # 8 GiB of float32, known at load
    path = graph_artefact(tmp_path / "fixed.onnx", ones("shape"), initializers=[zero, fixed])
    with pytest.raises(ArtefactError, match=r"constant tensors .* take 85899346\d\d bytes"):
        load_reward(path)
    per_frame = [  # 2**31 floats per frame: known only when it runs, so the capped arena refuses it
        helper.make_node("Shape", ["frames"], ["n"], start=0, end=1),
        helper.make_node("Mul", ["n", "huge"], ["shape"]),
        *ones("shape"),
    ]
    huge = helper.make_tensor("huge", TensorProto.INT64, [1], [2**31])
    reward = load_reward(graph_artefact(tmp_path / "runtime.onnx", per_frame, initializers=[zero, huge]))
    with pytest.raises(ArtefactError, match=r"runtime\.onnx: onnxruntime failed running the reward"):
        reward(frames(2))


@pytest.mark.parametrize("case", ["one value for all", "two per frame", "nan"])
def test_each_run_gives_exactly_one_finite_float_per_frame(tmp_path, case):
    from onnx import TensorProto, helper

    if case == "one value for all":  # a (1,) output would broadcast to every frame
        nodes = [*pixel_sum("s"), helper.make_node("ReduceSum", ["s", "axis"], ["rewards"], keepdims=1)]
        extra, want = [helper.make_tensor("axis", TensorProto.INT64, [1], [0])], r"gave float32 \(1,\) for 3 frames"
    elif case == "two per frame":
        nodes = [*pixel_sum("s"), helper.make_node("Concat", ["s", "s"], ["rewards"], axis=0)]
        extra, want = [], r"gave float32 \(6,\) for 3 frames; want \(3,\) floats"
    else:
        nodes = [*pixel_sum("s"), helper.make_node("Mul", ["s", "nan"], ["rewards"])]
        extra, want = [helper.make_tensor("nan", TensorProto.FLOAT, [], [np.nan])], "NaN or inf"
    reward = load_reward(graph_artefact(tmp_path / "r.onnx", nodes, initializers=extra))
    with pytest.raises(ArtefactError, match=want):
        reward(frames(3))


@pytest.mark.parametrize("out_type", ["INT64", "BOOL", "STRING"])
def test_an_output_that_is_not_float_is_refused_on_load(tmp_path, out_type):
    from onnx import TensorProto, helper

    kind = getattr(TensorProto, out_type)
    nodes = [*pixel_sum("s"), helper.make_node("Cast", ["s"], ["rewards"], to=kind)]
    with pytest.raises(ArtefactError, match="one float output 'rewards'"):
        load_reward(graph_artefact(tmp_path / "r.onnx", nodes, out_type=kind))


@pytest.mark.parametrize(
    ("params", "want"),
    [
        ('{"a": ' + "[" * 100_000 + "]" * 100_000 + "}", "nests deeper than 8 levels"),
        ('{"a": ' + "[" * 8 + "]" * 8 + "}", "nests deeper than 8 levels"),
        ('{"kappa": 1.0, "kappa": 2.0}', r"duplicate keys \['kappa'\]"),
        ("[1.0]", "params must be a JSON object"),
        ('{"kappa": NaN}', "NaN is not valid JSON"),
    ],
)
def test_params_metadata_is_a_shallow_json_object_without_duplicate_keys(tmp_path, params, want):
    path = graph_artefact(tmp_path / "r.onnx", pixel_sum(), params=params)
    with pytest.raises(ArtefactError, match=want):
        load_reward(path)
    ok = graph_artefact(tmp_path / "ok.onnx", pixel_sum(), params='{"a": ' + "[" * 7 + "]" * 7 + "}")
    assert load_reward(ok).params == {"a": [[[[[[[]]]]]]]}


def test_a_metadata_key_given_twice_is_refused(tmp_path):
    path = graph_artefact(tmp_path / "r.onnx", pixel_sum())
    import onnx

    model = onnx.load_from_string(path.read_bytes())
    model.metadata_props.add(key="mqme_bench.kind", value="probability")
    path.write_bytes(model.SerializeToString())
    with pytest.raises(ArtefactError, match=r"metadata keys \['kind'\] appear more than once"):
        load_reward(path)


def test_the_checksum_detects_damage_not_edits(saved, tmp_path):
    """Anyone can recompute the checksum: an edited artefact that does so loads (what load_reward checks is what
    makes an artefact from a stranger safe to run, not the checksum)."""
    import onnx

    from mqme_bench import rewards

    _, path, _ = saved
    model = onnx.load_from_string(path.read_bytes())
    goal = next(t for t in model.graph.initializer if t.raw_data and len(t.raw_data) == 4 * 4 * (SIZE // 2) ** 2)
    goal.raw_data = np.zeros(4 * (SIZE // 2) ** 2, np.float32).tobytes()
    next(p for p in model.metadata_props if p.key == "mqme_bench.sha256").value = rewards._checksum(model)
    edited = tmp_path / "edited.onnx"
    edited.write_bytes(model.SerializeToString())
    assert not np.allclose(load_reward(edited)(frames(4)), load_reward(path)(frames(4)))
    damaged = bytearray(edited.read_bytes())
    damaged[len(damaged) // 2] ^= 0x01
    edited.write_bytes(bytes(damaged))
    with pytest.raises(ArtefactError, match=r"checksum does not match: the file is damaged|truncated or damaged"):
        load_reward(edited)
