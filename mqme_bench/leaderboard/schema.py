"""JSON Schema (draft 2020-12) documents of the results file and the submission manifest, for other tools.

They describe the shape ``mqme_bench.results.validate`` and ``manifest.read_manifest`` check;
the Python checks remain the reference and add what a schema cannot say (``final`` equals the
last curve point, steps increase, a dataset id's version matches ``version``, provenance rules
by stage and reward kind). ``mqme-bench leaderboard schema --out DIR`` writes them;
``leaderboard/schemas/`` holds the committed copies.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any, Final

from mqme_bench import results
from mqme_bench.data.cards import ID_PATTERN
from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.leaderboard import manifest
from mqme_bench.metrics import RewardMetrics
from mqme_bench.results import (
    CONFIG_COUNTS,
    DATASET_ROLES,
    HARDWARE_KEYS,
    MAX_CONFIG_COUNT,
    MAX_SEED_VALUE,
    REWARD_KINDS,
    SCHEMA_VERSION,
    STAGES,
    STATUSES,
    TOP_KEYS,
)

DRAFT: Final = "https://json-schema.org/draft/2020-12/schema"
NAME: Final = {"type": "string", "pattern": r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$"}
SHA256: Final = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
TEXT: Final = r"[^\u0000-\u001f\u007f]"
"""A character of one line of free text (the Python check also refuses format characters such as bidi overrides)."""
CODE: Final = r"[^`|\u0000-\u001f\u007f]"
"""A character of free text shown as code: no backtick, no pipe."""


def _nullable(schema: dict[str, Any]) -> dict[str, Any]:
    return {"anyOf": [schema, {"type": "null"}]}


def _object(properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": properties, "required": list(properties), "additionalProperties": False}


def result_schema() -> dict[str, Any]:
    """The results file, schema version ``SCHEMA_VERSION``."""
    point = _object({
        "step": {"type": "integer", "minimum": 0},
        "eval_score": {"type": "number", "minimum": 0, "maximum": 1},
        "eval_return": {"type": "number", "minimum": 0},
    })  # fmt: skip
    bounded = {"kendall_tau": (-1, 1), "pairwise_accuracy": (0, 1), "progress_correlation": (-1, 1)}
    metrics = _object({
        f.name: _nullable({"type": "number", "minimum": bounded[f.name][0], "maximum": bounded[f.name][1]})
        if f.name in bounded else {"type": "integer", "minimum": 0}
        for f in fields(RewardMetrics)
    })  # fmt: skip
    properties: dict[str, Any] = {
        "schema_version": {"const": SCHEMA_VERSION},
        "status": {"enum": list(STATUSES)},
        "method": NAME,
        "stage": {"enum": list(STAGES)},
        "config": {
            "type": "object",
            "properties": {
                "name": NAME,
                **{
                    k: {"type": "integer", "minimum": lo, "maximum": MAX_CONFIG_COUNT}
                    for k, lo in CONFIG_COUNTS.items()
                },
            },
            "required": ["name"],
            "additionalProperties": {"type": ["number", "string", "boolean", "array", "null"]},
        },
        "embodiment": {"enum": list(EMBODIMENTS)},
        "seed": {"type": "integer", "minimum": 0, "maximum": MAX_SEED_VALUE},
        "reward": _object(
            {
                "kind": {"enum": list(REWARD_KINDS)},
                "frame_size": _nullable({"type": "integer", "minimum": 8}),
                "artefact_sha256": _nullable(SHA256),
                "learning_wall_time_s": _nullable({"type": "number", "minimum": 0}),
                "learning_images": _nullable({"type": "integer", "minimum": 0}),
            }
        ),
        "datasets": {
            "type": "array",
            "items": _object(
                {
                    "id": {"type": "string", "pattern": ID_PATTERN.pattern},
                    "version": {"type": "integer", "minimum": 0},
                    "role": {"enum": list(DATASET_ROLES)},
                }
            ),
        },
        "labels": {
            "type": "array",
            "items": _object(
                {
                    "type": NAME,
                    "count": {"type": "integer", "minimum": 0},
                    "params": {"type": "object"},
                }
            ),
        },
        "method_file": _nullable(
            _object(
                {
                    "path": {"type": "string", "minLength": 1},
                    "sha256": SHA256,
                    "git_clean": {"type": ["boolean", "null"]},
                }
            )
        ),
        "method_args": {"type": "object"},
        "package_version": {"type": "string"},
        "git_commit": _nullable({"type": "string", "pattern": "^[0-9a-f]{40}$"}),
        "git_dirty": {"type": ["boolean", "null"]},
        "curve": {"type": "array", "items": point},
        "final": _nullable(point),
        "reward_metrics": _nullable(metrics),
        "wall_time_s": {"type": "number", "minimum": 0},
        "resumed_at": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "hardware": {"type": "object", "required": list(HARDWARE_KEYS)},
        "created": {"type": "string", "format": "date-time"},
    }
    assert tuple(properties) == TOP_KEYS
    return {
        "$schema": DRAFT,
        "$id": f"https://mqme-bench.invalid/schemas/result-v{SCHEMA_VERSION}.schema.json",
        "title": f"mqme-bench results file, schema version {SCHEMA_VERSION}",
        "description": "One run (method, stage, protocol config, held-out embodiment, seed); see mqme_bench.results.",
        **_object(properties),
    }


def manifest_schema() -> dict[str, Any]:
    """The submission manifest, version ``manifest.MANIFEST_VERSION``."""
    properties = {
        "manifest_version": {"const": manifest.MANIFEST_VERSION},
        "method": NAME,
        "description": {
            "type": "string",
            "minLength": 1,
            "maxLength": manifest.MAX_DESCRIPTION,
            "pattern": f"^{TEXT}*$",
        },
        "code_url": {"type": "string", "minLength": 1, "maxLength": 500, "pattern": f"^{CODE}*$"},
        "method_file": _object({"path": {"type": "string"}, "sha256": SHA256}),
        "command": {"type": "string", "minLength": 1, "maxLength": 2000, "pattern": f"^{CODE}*\\{{seed\\}}{CODE}*$"},
    }
    assert tuple(properties) == manifest.MANIFEST_KEYS
    return {
        "$schema": DRAFT,
        "$id": f"https://mqme-bench.invalid/schemas/manifest-v{manifest.MANIFEST_VERSION}.schema.json",
        "title": f"mqme-bench submission manifest, version {manifest.MANIFEST_VERSION}",
        "description": "Who made a submission and how; see mqme_bench.leaderboard.manifest.",
        **_object(properties),
    }


def write_schemas(out: Path) -> list[Path]:
    """Write ``schema_files()`` into the folder ``out`` (made if absent, never a link); the paths written.

    Each file is written atomically (``results.write_atomic``): a link at a file's path is
    replaced, never written through.
    """
    if out.is_symlink():
        raise ValueError(f"{out} is a symbolic link: schemas are written into a real folder only")
    written = []
    for name, text in schema_files().items():
        results.write_atomic(out / name, text.encode())
        written.append(out / name)
    return written


def schema_files() -> dict[str, str]:
    """File name -> JSON text of every published schema."""
    docs = {
        f"result-v{SCHEMA_VERSION}.schema.json": result_schema(),
        f"manifest-v{manifest.MANIFEST_VERSION}.schema.json": manifest_schema(),
    }
    return {name: json.dumps(doc, indent=2) + "\n" for name, doc in docs.items()}
