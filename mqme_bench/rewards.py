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
| ``mqme_bench.frame_size`` | ``S`` in pixels |
| ``mqme_bench.method`` | the method that learned it (``"xirl"``, ...) |
| ``mqme_bench.kind`` | what the output is, one of ``KINDS`` (below) |
| ``mqme_bench.params`` | JSON: the reward's constants (``kappa``, goal source, ...) |
| ``mqme_bench.sha256`` | sha256 of the serialised model with this value empty: a damaged or edited file is refused |

Kinds: ``"distance_to_goal"`` (``-kappa * ||phi(o) - g||``), ``"scalar"`` (a head's output),
``"probability"`` (a classifier's sigmoid), ``"reference"`` (a rule with no learning).

``save_reward(module, path, frame_size=..., method=..., kind=...)`` exports a ``torch.nn.Module``
whose ``forward(frames)`` maps that input to that output; ``load_reward(path)`` gives a
``LoadedReward``: a deterministic ``RewardFn`` (``frames -> rewards (N,)`` float64) that knows its
``frame_size``. ``ArtefactError`` names what is wrong with a file that is not a valid artefact.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.results import write_atomic

FORMAT: Final = "mqme-reward"
FORMAT_VERSION: Final = "1"
KINDS: Final = ("distance_to_goal", "scalar", "probability", "reference")
MAX_BYTES: Final = 256 * 2**20
"""Largest artefact read (a ResNet18 reward is about 45 MB)."""
_PREFIX: Final = "mqme_bench."
_KEYS: Final = ("format", "format_version", "frame_size", "method", "kind", "params", "sha256")

__all__ = ["FORMAT", "KINDS", "ArtefactError", "LoadedReward", "load_reward", "save_reward"]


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
    if not isinstance(frame_size, int) or frame_size < 8:
        raise ValueError(f"frame_size must be an int >= 8, got {frame_size!r}")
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
    results are deterministic and independent of ``N`` up to float32 round-off.

    Attributes:
        path: the file it was read from.
        sha256: the file's sha256.
        frame_size: ``S``, the frame size in pixels the reward reads.
        method: the method that learned it.
        kind: one of ``KINDS``.
        params: the reward's recorded constants.
    """

    path: Path
    sha256: str
    frame_size: int
    method: str
    kind: str
    params: dict[str, Any]
    session: Any
    batch: int = 256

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
            out[lo : lo + len(chunk)] = self.session.run(None, {"frames": chunk})[0].reshape(-1)
        return out


def load_reward(path: str | os.PathLike, threads: int = 1) -> LoadedReward:
    """Read, verify and open a reward artefact; ``ArtefactError`` saying what is wrong if it is not valid.

    Checks, before anything runs: a regular file under ``MAX_BYTES``, a parseable ONNX model
    with no external data, the format keys, the checksum, the ONNX checker, and the input and
    output signature. ``threads`` sets onnxruntime's CPU threads (1 suits one run per core).
    """
    import onnx
    import onnxruntime as ort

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
        raise ArtefactError(f"{path}: the checksum does not match: the file was modified or damaged after saving")
    external = [t.name or "(unnamed)" for t in _tensors(model) if _is_external(t)]
    if external:
        raise ArtefactError(
            f"{path}: tensor {external[0]!r} refers to an external data file; an artefact must hold all its weights"
        )
    try:
        onnx.checker.check_model(model)
        frame_size = int(meta["frame_size"])
        params = json.loads(meta["params"], parse_constant=_reject)
        if not isinstance(params, dict) or meta["kind"] not in KINDS or frame_size < 8:
            raise ValueError(f"kind {meta['kind']!r}, frame_size {frame_size}, params {type(params).__name__}")
    except (ValueError, onnx.checker.ValidationError) as err:
        raise ArtefactError(f"{path}: invalid artefact: {err}") from err
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    try:
        session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ArtefactError(f"{path}: onnxruntime cannot run it: {err}") from err
    inputs, outputs = session.get_inputs(), session.get_outputs()
    want_in = [None, frame_size, frame_size, 3]
    shape_in = [d if isinstance(d, int) else None for d in inputs[0].shape] if len(inputs) == 1 else []
    if len(inputs) != 1 or inputs[0].name != "frames" or inputs[0].type != "tensor(uint8)" or shape_in != want_in:
        raise ArtefactError(f"{path}: the graph must take one uint8 input 'frames' of shape (N, S, S, 3)")
    if len(outputs) != 1 or outputs[0].name != "rewards" or len(outputs[0].shape) != 1:
        raise ArtefactError(f"{path}: the graph must give one output 'rewards' of shape (N,)")
    return LoadedReward(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        frame_size=frame_size,
        method=meta["method"],
        kind=meta["kind"],
        params=params,
        session=session,
    )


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
