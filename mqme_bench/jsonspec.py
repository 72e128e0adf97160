"""Declared JSON documents: one declaration is both the Python check and the JSON Schema (draft 2020-12).

A document's shape is a tree of nodes (``Obj``, ``Arr``, ``Int``, ``Num``, ``Str``, ``Enum``, ...).
``node.check(value)`` lists every problem as ``path: must be <want>, got <value>`` (``curve[3].eval_score:
must be a number in [0, 1], got 1.5``); ``node.json_schema()`` is the same shape as JSON Schema, so a
tool that reads the schema and ``mqme_bench.results.validate`` agree by construction.

Cross-field rules are ``Rule``s of an object: checked once the fields they read are valid, and
written into its JSON Schema (``allOf``) where JSON Schema can say them; the rest are listed in the
schema's description as Python checks. Two gaps remain by design: JSON Schema's ``integer`` admits
``3.0`` (the Python check wants an int), and a rule without a JSON Schema form is Python's alone.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

Problems = list[str]
"""``path: message`` lines, in the order found."""


def is_int(v: Any) -> bool:
    """An int, not a bool (JSON's ``true`` is not ``1``)."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v: Any) -> bool:
    """A finite int or float, not a bool."""
    return (is_int(v) or isinstance(v, float)) and math.isfinite(v)


def is_json_data(v: Any) -> bool:
    """Strict JSON data: objects with string keys, lists, strings, bools, null, finite numbers."""
    if isinstance(v, Mapping):
        return all(isinstance(k, str) and is_json_data(x) for k, x in v.items())
    if isinstance(v, list):
        return all(is_json_data(x) for x in v)
    return v is None or isinstance(v, (str, bool)) or is_number(v)


def join(path: str, key: str | int) -> str:
    """The path of ``key`` inside ``path`` (``""`` is the top level): ``a.b``, ``a[3]``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


class Node:
    """A JSON value's declared shape."""

    def check(self, value: Any, path: str, problems: Problems) -> bool:
        """Append ``value``'s problems at ``path``; whether there were none."""
        raise NotImplementedError

    def json_schema(self) -> dict[str, Any]:
        raise NotImplementedError


@dataclass(frozen=True)
class Leaf(Node):
    """A value judged as a whole: ``ok(value)``, else ``path: must be <want>, got <value!r>``."""

    want: str
    ok: Callable[[Any], bool]
    schema: dict[str, Any]

    def check(self, value: Any, path: str, problems: Problems) -> bool:
        if self.ok(value):
            return True
        problems.append(f"{path}: must be {self.want}, got {value!r}")
        return False

    def json_schema(self) -> dict[str, Any]:
        return dict(self.schema)


def _bounds(lo: float | None, hi: float | None) -> str:
    if hi is None:
        return f" >= {lo:,}" if lo is not None else ""
    return f" in [{lo:,}, {hi:,}]"


def Int(lo: int | None = None, hi: int | None = None, want: str | None = None) -> Leaf:
    """An int (not a bool) in ``[lo, hi]``."""
    schema: dict[str, Any] = {"type": "integer"}
    schema |= {"minimum": lo} if lo is not None else {}
    schema |= {"maximum": hi} if hi is not None else {}

    def ok(v: Any) -> bool:
        return is_int(v) and (lo is None or v >= lo) and (hi is None or v <= hi)

    return Leaf(want or f"an int{_bounds(lo, hi)}", ok, schema)


def Num(lo: float | None = None, hi: float | None = None, want: str | None = None) -> Leaf:
    """A finite number in ``[lo, hi]``."""
    schema: dict[str, Any] = {"type": "number"}
    schema |= {"minimum": lo} if lo is not None else {}
    schema |= {"maximum": hi} if hi is not None else {}

    def ok(v: Any) -> bool:
        return is_number(v) and (lo is None or v >= lo) and (hi is None or v <= hi)

    return Leaf(want or f"a number{_bounds(lo, hi)}", ok, schema)


def portable(pattern: str) -> str:
    """An anchored ``^...$`` regex rewritten to read alike in Python's ``re`` and JSON Schema's ECMA 262.

    Python's ``\\d`` admits any Unicode digit and its ``$`` a final newline; ``[0-9]`` and ``(?!\\n)$``
    mean the same in both dialects (and in ``jsonschema``, which searches with ``re``).
    """
    if not (pattern.startswith("^") and pattern.endswith("$")):
        raise ValueError(f"anchor the pattern {pattern!r} (^...$)")
    return pattern[:-1].replace(r"\d", "[0-9]") + r"(?!\n)$"


def Str(want: str, pattern: str | None = None, min_length: int = 0) -> Leaf:
    """A string of ``min_length`` or more characters matching the anchored ``pattern`` (``portable``)."""
    schema: dict[str, Any] = {"type": "string"}
    schema |= {"minLength": min_length} if min_length else {}
    compiled = None
    if pattern is not None:
        schema["pattern"] = portable(pattern)
        compiled = re.compile(schema["pattern"])

    def ok(v: Any) -> bool:
        return isinstance(v, str) and len(v) >= min_length and (compiled is None or bool(compiled.search(v)))

    return Leaf(want, ok, schema)


def Enum(values: Sequence[str], want: str | None = None) -> Leaf:
    """One of ``values`` (strings)."""
    options = tuple(values)
    return Leaf(
        want or f"one of {list(options)}", lambda v: isinstance(v, str) and v in options, {"enum": list(options)}
    )


def Const(value: int) -> Leaf:
    return Leaf(repr(value), lambda v: is_int(v) and v == value, {"const": value})


def Bool() -> Leaf:
    return Leaf("a bool", lambda v: isinstance(v, bool), {"type": "boolean"})


def Json(want: str = "strict JSON data") -> Leaf:
    """Any strict JSON value."""
    return Leaf(want, is_json_data, {})


def JsonObject(want: str = "an object of JSON data") -> Leaf:
    """An object of any strict JSON data."""
    return Leaf(want, lambda v: isinstance(v, Mapping) and is_json_data(v), {"type": "object"})


@dataclass(frozen=True)
class Nullable(Node):
    """``null`` or ``inner``; a leaf's message says ``null or <want>``."""

    inner: Node

    def check(self, value: Any, path: str, problems: Problems) -> bool:
        if value is None:
            return True
        if isinstance(self.inner, Leaf):
            return Leaf(f"null or {self.inner.want}", self.inner.ok, {}).check(value, path, problems)
        return self.inner.check(value, path, problems)

    def json_schema(self) -> dict[str, Any]:
        return {"anyOf": [self.inner.json_schema(), {"type": "null"}]}


@dataclass(frozen=True)
class Rule:
    """A rule across an object's fields, checked once the fields in ``reads`` are present and valid.

    ``check(value)`` gives ``(where, message)`` problems, ``where`` a path inside the value
    (``"seed"``, ``"[3].step"``; ``""`` for the value itself); ``schema`` is the rule as a JSON
    Schema fragment of the object, None where JSON Schema cannot say it: then ``doc`` is listed in
    the schema's description.
    """

    reads: tuple[str, ...]
    doc: str
    check: Callable[[Any], list[tuple[str, str]]]
    schema: dict[str, Any] | None = None


@dataclass(frozen=True)
class Obj(Node):
    """An object with ``fields`` (all required unless ``required`` names fewer) and no other keys.

    ``extra`` admits other keys, each value checked by it. ``rules`` are checked after the fields.
    """

    fields: Mapping[str, Node]
    required: tuple[str, ...] | None = None
    extra: Node | None = None
    rules: tuple[Rule, ...] = ()

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.fields)

    def check(self, value: Any, path: str, problems: Problems) -> bool:
        where = path or "(top level)"
        if not isinstance(value, Mapping):
            problems.append(f"{where}: must be an object, got {type(value).__name__}")
            return False
        before = len(problems)
        required = self.keys if self.required is None else self.required
        missing = [k for k in required if k not in value]
        unknown = sorted(k for k in value if k not in self.fields) if self.extra is None else []
        if missing:
            problems.append(f"{where}: missing key(s) {missing}")
        if unknown:
            problems.append(f"{where}: unknown key(s) {unknown}")
        valid = set()
        for k, v in value.items():
            node = self.fields.get(k, self.extra)
            if node is not None and node.check(v, join(path, k), problems):
                valid.add(k)
        for rule in self.rules:
            if all(k in valid for k in rule.reads):
                problems.extend(f"{_at(path, k) or where}: {m}" for k, m in rule.check(value))
        return len(problems) == before

    def json_schema(self) -> dict[str, Any]:
        extra = False if self.extra is None else self.extra.json_schema()
        schema: dict[str, Any] = {
            "type": "object",
            "properties": {k: node.json_schema() for k, node in self.fields.items()},
            "required": list(self.keys if self.required is None else self.required),
            "additionalProperties": extra,
        }
        rules = [r.schema for r in self.rules if r.schema is not None]
        return schema | ({"allOf": rules} if rules else {})

    def python_only(self, path: str = "") -> list[str]:
        """The docs of the rules (here and in nested objects) that the JSON Schema cannot say, by path."""
        out = [f"{path or '(top level)'}: {r.doc}" for r in self.rules if r.schema is None]
        for k, node in self.fields.items():
            out += _python_only(node, join(path, k))
        return out


@dataclass(frozen=True)
class Arr(Node):
    """A list of ``items``; ``rules`` over the whole list are checked once every item is valid."""

    items: Node
    rules: tuple[Rule, ...] = field(default=())

    def check(self, value: Any, path: str, problems: Problems) -> bool:
        if not isinstance(value, list):
            problems.append(f"{path}: must be a list, got {value!r}")
            return False
        before = len(problems)
        ok = [self.items.check(v, join(path, k), problems) for k, v in enumerate(value)]
        if all(ok):
            for rule in self.rules:
                problems.extend(f"{_at(path, k)}: {m}" for k, m in rule.check(value))
        return len(problems) == before

    def json_schema(self) -> dict[str, Any]:
        return {"type": "array", "items": self.items.json_schema()}


def _at(path: str, where: str) -> str:
    """``where`` (a rule's path inside the value at ``path``: ``"seed"``, ``"[3].step"``, ``""``) from the top."""
    return path + where if not where or where.startswith("[") else join(path, where)


def _python_only(node: Node, path: str) -> list[str]:
    if isinstance(node, Nullable):
        return _python_only(node.inner, path)
    if isinstance(node, Obj):
        return node.python_only(path)
    if isinstance(node, Arr):
        return [f"{path}: {r.doc}" for r in node.rules if r.schema is None] + _python_only(node.items, f"{path}[]")
    return []
