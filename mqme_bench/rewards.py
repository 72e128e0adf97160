"""Reward artefacts: a method's whole reward as one ONNX file that loads without its code and without pickle.

A reward artefact holds everything from pixels to reward: preprocessing, the network, the goal
embedding and the scale (kappa) are all inside one ONNX graph with

* input ``frames``: uint8 ``(N, S, S, 3)``, RGB frames of ``S`` = ``frame_size`` pixels as the
  renderer draws them (``Episode.frames(S)``, ``render_states(..., size=S)``);
* output ``rewards``: float32 ``(N,)``, one reward per frame.

ONNX is protocol-buffer data: reading it runs no code (``torch.save``/``torch.export`` files
unpickle, which is why they are not used here), and ``onnxruntime`` executes only the standard
operators. The file's ``metadata_props`` carry

| key | content |
|---|---|
| ``mqme_bench.format`` | ``"mqme-reward"`` |
| ``mqme_bench.format_version`` | ``"1"`` |
| ``mqme_bench.frame_size`` | ``S`` in pixels, 8 to ``MAX_FRAME_SIZE``, plain decimal digits |
| ``mqme_bench.method`` | the method that learned it (``"xirl"``, ...) |
| ``mqme_bench.kind`` | what the output is, one of ``KINDS`` (below) |
| ``mqme_bench.params`` | JSON object: the reward's constants (``kappa``, goal source, ...), no duplicate keys |
| ``mqme_bench.sha256`` | sha256 of the serialised model with this value empty: detects damage, not edits |

The checksum catches a damaged file (a flipped bit, a truncated copy); it proves nothing about
who made the file, since anyone who edits an artefact can recompute it. What makes an artefact
from a stranger safe to run is what ``load_reward`` checks, not the checksum: no external data,
standard operators only, bounded sizes.

Kinds: ``"distance_to_goal"`` (``-kappa * ||phi(o) - g||``), ``"scalar"`` (a head's output),
``"probability"`` (a classifier's sigmoid), ``"reference"`` (a rule with no learning).

``save_reward(module, path, frame_size=..., method=..., kind=...)`` exports a ``torch.nn.Module``
whose ``forward(frames)`` maps that input to that output; ``load_reward(path)`` gives a
``LoadedReward``: a deterministic ``RewardFn`` (``frames -> rewards (N,)`` float64) that knows its
``frame_size``. ``ArtefactError`` names what is wrong with a file that is not a valid artefact,
and with a run that fails (onnxruntime's error, or an output that is not ``N`` finite floats).

Memory: a reward reads at most ``MAX_BYTES`` of file and frames of at most ``MAX_FRAME_SIZE``
pixels, ``LoadedReward.batch`` of them per run (at most ``MAX_BATCH_PIXELS`` pixels). While it
runs, every tensor onnxruntime allocates (intermediates, outputs) comes from one CPU arena per
process, shared by all loaded rewards and capped at ``MAX_SESSION_BYTES``: a graph that asks for
more (a ``ConstantOfShape`` of any size) fails with ``ArtefactError`` instead of allocating.
When it loads, onnxruntime precomputes the graph's constant subexpressions outside that arena;
``load_reward`` refuses a graph whose constant tensors (those onnxruntime may precompute, sized
by ONNX shape inference) would exceed ``MAX_CONSTANT_BYTES`` in total or have a size that cannot
be known before running. Weights themselves are bounded by ``MAX_BYTES``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.metrics import MAX_BATCH_PIXELS
from mqme_bench.results import write_atomic

FORMAT: Final = "mqme-reward"
FORMAT_VERSION: Final = "1"
KINDS: Final = ("distance_to_goal", "scalar", "probability", "reference")
MAX_BYTES: Final = 256 * 2**20
"""Largest artefact read (a ResNet18 reward is about 45 MB)."""
MAX_FRAME_SIZE: Final = 256
"""Largest frame size in pixels an artefact may read (the paper's is 112)."""
MAX_RUN_FRAMES: Final = 256
"""Most frames per onnxruntime run; fewer above 112 pixels, so that a run reads at most ``MAX_BATCH_PIXELS``."""
MAX_SESSION_BYTES: Final = 4 * 2**30
"""Cap on the memory onnxruntime allocates for tensors while rewards run (one arena per process)."""
MAX_CONSTANT_BYTES: Final = 2 * 2**30
"""Cap on the constant tensors onnxruntime may precompute when it loads an artefact (a nearest-goal
reward of 300 goals at 256 pixels needs about 0.9 GiB)."""
MAX_PARAMS_DEPTH: Final = 8
"""Deepest nesting of lists and objects in an artefact's ``params``."""
_PREFIX: Final = "mqme_bench."
_FRAME_SIZE: Final = re.compile(r"[0-9]{1,4}")
_FLOAT_OUTPUTS: Final = ("tensor(float)", "tensor(double)", "tensor(float16)")
_KEYS: Final = ("format", "format_version", "frame_size", "method", "kind", "params", "sha256")

__all__ = ["FORMAT", "KINDS", "MAX_FRAME_SIZE", "ArtefactError", "LoadedReward", "load_reward", "save_reward"]


class ArtefactError(ValueError):
    """A file is not a valid, intact reward artefact; the message says what is wrong."""


def _checksum(model: Any) -> str:
    """sha256 of ``model`` serialised with its ``mqme_bench.sha256`` value empty (restored afterwards)."""
    entry = next(p for p in model.metadata_props if p.key == _PREFIX + "sha256")
    kept, entry.value = entry.value, ""
    digest = hashlib.sha256(model.SerializeToString(deterministic=True)).hexdigest()
    entry.value = kept
    return digest


def _strip_trace(model: Any) -> None:
    """Drop the exporter's per-node metadata (Python stack traces with the learning machine's absolute paths).

    They would leak local paths and make the same weights give different bytes on another checkout.
    """
    for node in [*model.graph.node, *(n for f in model.functions for n in f.node)]:
        del node.metadata_props[:]
    for info in [*model.graph.input, *model.graph.output, *model.graph.value_info, *model.graph.initializer]:
        if hasattr(info, "metadata_props"):
            del info.metadata_props[:]


def save_reward(
    module: Any,
    path: str | os.PathLike,
    *,
    frame_size: int,
    method: str,
    kind: str,
    params: dict[str, Any] | None = None,
    check_frames: NDArray[np.uint8] | None = None,
) -> str:
    """Export ``module`` (a ``torch.nn.Module``, frames uint8 ``(N, S, S, 3)`` -> rewards ``(N,)``) to ``path``.

    The module is exported in eval mode for any batch size, then loaded back and run on
    ``check_frames`` (default: 8 random frames): ``ValueError`` if the artefact disagrees with
    the module beyond float32 round-off. The file is written atomically. Returns its sha256.
    """
    import onnx
    import torch

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not isinstance(frame_size, int) or isinstance(frame_size, bool) or not 8 <= frame_size <= MAX_FRAME_SIZE:
        raise ValueError(f"frame_size must be an int in [8, {MAX_FRAME_SIZE}], got {frame_size!r}")
    module = module.eval()
    example = torch.zeros((2, frame_size, frame_size, 3), dtype=torch.uint8)
    batch = torch.export.Dim("batch", min=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            module,
            (example,),
            input_names=["frames"],
            output_names=["rewards"],
            dynamic_shapes={"frames": {0: batch}},
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    assert program is not None  # dynamo=True always returns an ONNXProgram
    model = program.model_proto
    _strip_trace(model)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "frame_size": str(frame_size),
        "method": method,
        "kind": kind,
        "params": json.dumps(params or {}, sort_keys=True, allow_nan=False),
        "sha256": "",
    }
    del model.metadata_props[:]
    for key, value in meta.items():
        model.metadata_props.add(key=_PREFIX + key, value=value)
    next(p for p in model.metadata_props if p.key == _PREFIX + "sha256").value = _checksum(model)
    onnx.checker.check_model(model)
    data = model.SerializeToString(deterministic=True)
    path = Path(path)
    write_atomic(path, data)
    if check_frames is None:
        check_frames = np.random.default_rng(0).integers(0, 256, (8, frame_size, frame_size, 3), dtype=np.uint8)
    with torch.no_grad():
        want = module(torch.from_numpy(np.ascontiguousarray(check_frames))).double().numpy()
    got = load_reward(path)(check_frames)
    if not np.allclose(got, want, rtol=1e-4, atol=1e-4 * max(1.0, float(np.abs(want).max()))):
        raise ValueError(f"the exported reward disagrees with the module (max diff {np.abs(got - want).max():.3g})")
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class LoadedReward:
    """A reward artefact ready to run: ``reward(frames)`` with frames uint8 ``(N, S, S, 3)`` -> ``(N,)`` float64.

    Frames go through the graph ``batch`` at a time, so memory stays bounded for any ``N``;
    results are deterministic and independent of ``N`` up to float32 round-off. Each run must
    give exactly one finite float per frame; anything else, and any onnxruntime error, is an
    ``ArtefactError`` naming the file.

    Attributes:
        path: the file it was read from.
        sha256: the file's sha256.
        frame_size: ``S``, the frame size in pixels the reward reads.
        method: the method that learned it.
        kind: one of ``KINDS``.
        params: the reward's recorded constants.
        session: the onnxruntime ``InferenceSession``.
        batch: frames per run: ``MAX_RUN_FRAMES``, fewer above 112 pixels (``run_frames``).
    """

    path: Path
    sha256: str
    frame_size: int
    method: str
    kind: str
    params: dict[str, Any]
    session: Any
    batch: int

    def __call__(self, frames: NDArray[np.uint8]) -> NDArray[np.float64]:
        frames = np.asarray(frames)
        s = self.frame_size
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != (s, s, 3):
            raise ValueError(
                f"this reward reads uint8 frames of shape (N, {s}, {s}, 3) (its frame_size is {s}); "
                f"got {frames.dtype} {frames.shape}: render at frame_size={s}"
            )
        out = np.empty(len(frames), np.float64)
        for lo in range(0, len(frames), self.batch):
            chunk = np.ascontiguousarray(frames[lo : lo + self.batch])
            out[lo : lo + len(chunk)] = self._run(chunk)
        return out

    def _run(self, chunk: NDArray[np.uint8]) -> NDArray[np.floating]:
        """One onnxruntime run: exactly ``len(chunk)`` finite floats, else ``ArtefactError``."""
        try:
            (got,) = self.session.run(None, {"frames": chunk})
        except Exception as err:  # onnxruntime raises its own exception types (out of arena memory, bad shapes)
            raise ArtefactError(f"{self.path}: onnxruntime failed running the reward: {err}") from err
        if not isinstance(got, np.ndarray) or got.dtype.kind != "f" or got.shape != (len(chunk),):
            what = f"{got.dtype} {got.shape}" if isinstance(got, np.ndarray) else type(got).__name__
            n = len(chunk)
            raise ArtefactError(f"{self.path}: the reward gave {what} for {n} frames; want ({n},) floats")
        if not np.isfinite(got).all():
            raise ArtefactError(f"{self.path}: the reward gave NaN or inf")
        return got


def run_frames(frame_size: int) -> int:
    """Frames per onnxruntime run at ``frame_size`` pixels: ``MAX_RUN_FRAMES``, at most ``MAX_BATCH_PIXELS`` pixels."""
    return max(1, min(MAX_RUN_FRAMES, MAX_BATCH_PIXELS // frame_size**2))


def load_reward(path: str | os.PathLike, threads: int = 1) -> LoadedReward:
    """Read, verify and open a reward artefact; ``ArtefactError`` saying what is wrong if it is not valid.

    Checks, before anything runs: a regular file under ``MAX_BYTES``, a parseable ONNX model
    with no external data anywhere, the format keys (each once), the checksum, the ONNX checker,
    the metadata (``frame_size`` in [8, ``MAX_FRAME_SIZE``], ``params`` a JSON object), the size of
    the constants onnxruntime would precompute (``MAX_CONSTANT_BYTES``), and the input and output
    signature. ``threads`` sets onnxruntime's CPU threads (1 suits one run per core).
    """
    import onnx

    path = Path(path)
    if not path.is_file():
        raise ArtefactError(f"{path}: not a file")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ArtefactError(f"{path}: {size} bytes is larger than a reward artefact may be ({MAX_BYTES})")
    data = path.read_bytes()
    try:
        model = onnx.load_from_string(data)
    except Exception as err:  # protobuf raises DecodeError and others on damaged bytes
        raise ArtefactError(f"{path}: not an ONNX reward artefact (truncated or damaged?): {err}") from err
    keys = [p.key[len(_PREFIX) :] for p in model.metadata_props if p.key.startswith(_PREFIX)]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ArtefactError(f"{path}: metadata keys {twice} appear more than once")
    meta = {p.key[len(_PREFIX) :]: p.value for p in model.metadata_props if p.key.startswith(_PREFIX)}
    missing = [k for k in _KEYS if k not in meta]
    if missing:
        raise ArtefactError(f"{path}: not an mqme-bench reward artefact (metadata lacks {missing})")
    if meta["format"] != FORMAT or meta["format_version"] != FORMAT_VERSION:
        raise ArtefactError(
            f"{path}: format {meta['format']!r} version {meta['format_version']!r}; this mqme-bench reads "
            f"{FORMAT!r} version {FORMAT_VERSION!r}"
        )
    if _checksum(model) != meta["sha256"]:
        raise ArtefactError(
            f"{path}: the checksum does not match: the file is damaged (the checksum detects damage, not edits)"
        )
    external = [t.name or "(unnamed)" for t in _tensors(model) if _is_external(t)]
    if external:
        raise ArtefactError(
            f"{path}: tensor {external[0]!r} refers to an external data file; an artefact must hold all its weights"
        )
    try:
        onnx.checker.check_model(model)
        frame_size, params = _frame_size(meta["frame_size"]), _params(meta["params"])
        if meta["kind"] not in KINDS:
            raise ValueError(f"kind {meta['kind']!r} is not one of {KINDS}")
        constants = _constant_bytes(model)
        if constants is None or constants > MAX_CONSTANT_BYTES:
            amount = "an unknown number of" if constants is None else str(constants)
            raise ValueError(
                f"its constant tensors (onnxruntime precomputes them on loading) take {amount} bytes; "
                f"at most {MAX_CONSTANT_BYTES} are allowed, of a size known before running"
            )
    except (ValueError, onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as err:
        raise ArtefactError(f"{path}: invalid artefact: {err}") from err
    session = _session(path, data, threads)
    inputs, outputs = session.get_inputs(), session.get_outputs()
    want_in = [None, frame_size, frame_size, 3]
    shape_in = [d if isinstance(d, int) else None for d in inputs[0].shape] if len(inputs) == 1 else []
    if len(inputs) != 1 or inputs[0].name != "frames" or inputs[0].type != "tensor(uint8)" or shape_in != want_in:
        raise ArtefactError(f"{path}: the graph must take one uint8 input 'frames' of shape (N, S, S, 3)")
    if (
        len(outputs) != 1
        or outputs[0].name != "rewards"
        or len(outputs[0].shape) != 1
        or outputs[0].type not in _FLOAT_OUTPUTS
    ):
        raise ArtefactError(f"{path}: the graph must give one float output 'rewards' of shape (N,)")
    return LoadedReward(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        frame_size=frame_size,
        method=meta["method"],
        kind=meta["kind"],
        params=params,
        session=session,
        batch=run_frames(frame_size),
    )


def _frame_size(text: str) -> int:
    """The metadata's ``frame_size``: plain decimal digits (no sign, space or ``_``) in [8, ``MAX_FRAME_SIZE``]."""
    if not _FRAME_SIZE.fullmatch(text) or not 8 <= int(text) <= MAX_FRAME_SIZE:
        raise ValueError(f"frame_size {text[:20]!r} must be a whole number of pixels in [8, {MAX_FRAME_SIZE}]")
    return int(text)


def _params(text: str) -> dict[str, Any]:
    """The metadata's ``params``: a JSON object, no duplicate keys, NaN or inf, nested at most ``MAX_PARAMS_DEPTH``."""

    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"params has duplicate keys {twice[:3]}")
        return dict(pairs)

    try:
        params = json.loads(text, parse_constant=_reject, object_pairs_hook=unique)
    except RecursionError:
        raise ValueError(f"params nests deeper than {MAX_PARAMS_DEPTH} levels") from None
    stack = [(params, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_PARAMS_DEPTH:
            raise ValueError(f"params nests deeper than {MAX_PARAMS_DEPTH} levels")
        children = value.values() if isinstance(value, dict) else value
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    if not isinstance(params, dict):
        raise ValueError(f"params must be a JSON object, got {type(params).__name__}")
    return params


@functools.cache
def _register_arena() -> None:
    """Register this process's onnxruntime CPU arena, capped at ``MAX_SESSION_BYTES`` (once; every session uses it).

    It grows by exactly what is asked (no doubling), so the cap is what the process may hold.
    """
    import onnxruntime as ort

    info = ort.OrtMemoryInfo("Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT)
    ort.create_and_register_allocator(info, ort.OrtArenaCfg({"max_mem": MAX_SESSION_BYTES, "arena_extend_strategy": 1}))


def _session(path: Path, data: bytes, threads: int) -> Any:
    """An onnxruntime CPU session of ``data`` that allocates from the capped arena; ``ArtefactError`` if it fails."""
    import onnxruntime as ort

    _register_arena()
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 4  # errors reach the caller as ArtefactError, not as log lines
    options.enable_mem_pattern = False  # no block planned ahead from the first run's shapes
    options.add_session_config_entry("session.use_env_allocators", "1")
    try:
        return ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ArtefactError(f"{path}: onnxruntime cannot run it: {err}") from err


def _constant_bytes(model: Any) -> int | None:
    """Bytes of the tensors onnxruntime may precompute when it loads ``model``, or ``None`` if one's size is unknown.

    A node's output is such a constant when every input is (initializers, and ``Shape``/``Size``
    of a tensor whose shape is fully known), in the graph and in every subgraph, with the model's
    local functions inlined (as onnxruntime does). Sizes come from ONNX shape inference with data
    propagation, so a ``ConstantOfShape`` of a constant shape is sized before anything runs.
    """
    import onnx
    import onnx.inliner

    inferred = onnx.shape_inference.infer_shapes(
        onnx.inliner.inline_local_functions(model), check_type=True, data_prop=True
    )
    kinds = onnx.AttributeProto

    def graph(g: Any, outer: set[str], known: dict[str, Any]) -> int | None:
        known = {**known, **{v.name: v.type for v in (*g.input, *g.value_info, *g.output)}}
        constant = outer | {t.name for t in g.initializer} | {s.values.name for s in g.sparse_initializer}
        total = 0
        for node in g.node:
            for a in node.attribute:
                for sub in [a.g] if a.type == kinds.GRAPH else list(a.graphs) if a.type == kinds.GRAPHS else []:
                    inner = graph(sub, constant, known)
                    if inner is None:
                        return None
                    total += inner
            inputs = [i for i in node.input if i]
            if node.op_type in ("Shape", "Size"):
                folds = _static_bytes(known.get(inputs[0])) is not None
            else:
                folds = all(i in constant for i in inputs)
            if not folds:
                continue
            for name in node.output:
                size = _static_bytes(known.get(name))
                if size is None:
                    return None
                total += size
                constant.add(name)
        return total

    return graph(inferred.graph, set(), {})


def _static_bytes(value_type: Any) -> int | None:
    """Bytes of a tensor of ``value_type`` (an ONNX ``TypeProto``) if its shape is fully known, else ``None``."""
    import onnx

    if value_type is None or not value_type.HasField("tensor_type"):
        return None
    tensor = value_type.tensor_type
    if not tensor.HasField("shape") or any(not d.HasField("dim_value") for d in tensor.shape.dim):
        return None
    if tensor.elem_type == onnx.TensorProto.STRING:
        return None
    itemsize = np.dtype(onnx.helper.tensor_dtype_to_np_dtype(tensor.elem_type)).itemsize
    return itemsize * math.prod(d.dim_value for d in tensor.shape.dim)


def _is_external(tensor: Any) -> bool:
    import onnx

    return tensor.data_location == onnx.TensorProto.EXTERNAL or len(tensor.external_data) > 0


def _tensors(model: Any) -> Iterator[Any]:
    """Every ``TensorProto`` in ``model``, wherever it sits.

    The graph's initializers and sparse initializers (values and indices), every node attribute
    (``TENSOR``, ``TENSORS``, ``SPARSE_TENSOR(S)``), recursing into subgraphs (``GRAPH``,
    ``GRAPHS``: the branches of ``If``, the bodies of ``Loop`` and ``Scan``), and the nodes and
    attribute defaults of the model's local functions. onnxruntime reads an external tensor
    from any of these places, so a check that misses one lets an artefact read a file.
    """
    import onnx

    kinds = onnx.AttributeProto

    def sparse(s: Any) -> Iterator[Any]:
        yield s.values
        yield s.indices

    def attributes(attrs: Iterable[Any]) -> Iterator[Any]:
        for a in attrs:
            if a.type == kinds.TENSOR:
                yield a.t
            elif a.type == kinds.TENSORS:
                yield from a.tensors
            elif a.type == kinds.SPARSE_TENSOR:
                yield from sparse(a.sparse_tensor)
            elif a.type == kinds.SPARSE_TENSORS:
                for s in a.sparse_tensors:
                    yield from sparse(s)
            elif a.type == kinds.GRAPH:
                yield from graph(a.g)
            elif a.type == kinds.GRAPHS:
                for g in a.graphs:
                    yield from graph(g)

    def graph(g: Any) -> Iterator[Any]:
        yield from g.initializer
        for s in g.sparse_initializer:
            yield from sparse(s)
        for node in g.node:
            yield from attributes(node.attribute)

    yield from graph(model.graph)
    for function in model.functions:
        yield from attributes(function.attribute_proto)
        for node in function.node:
            yield from attributes(node.attribute)


def _reject(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON")
