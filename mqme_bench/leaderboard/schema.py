"""JSON Schema (draft 2020-12) documents of the results file and the submission manifest, for other tools.

The results file's schema is written from ``mqme_bench.results.RESULT``, the declaration
``results.validate`` checks with (``mqme_bench.jsonspec``): the two agree by construction, and the
schema's description lists the rules only the Python check makes (``final`` equals the last curve
point, steps increase, a dataset id's version matches ``version``, ...). The manifest's schema
describes what ``manifest.read_manifest`` checks. ``mqme-bench leaderboard schema --out DIR``
writes them; ``leaderboard/schemas/`` holds the committed copies.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Final

from mqme_bench import results
from mqme_bench.leaderboard import manifest
from mqme_bench.results import RESULT, SCHEMA_VERSION

DRAFT: Final = "https://json-schema.org/draft/2020-12/schema"
NAME: Final = {"type": "string", "pattern": results.NAME_PATTERN.pattern}
SHA256: Final = {"type": "string", "pattern": results.SHA256_PATTERN.pattern}
TEXT: Final = r"[^\u0000-\u001f\u007f]"
"""A character of one line of free text (the Python check also refuses format characters such as bidi overrides)."""
CODE: Final = r"[^`|\u0000-\u001f\u007f]"
"""A character of free text shown as code: no backtick, no pipe."""


def _object(properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": properties, "required": list(properties), "additionalProperties": False}


def result_schema() -> dict[str, Any]:
    """The results file, schema version ``SCHEMA_VERSION``: ``results.RESULT`` as JSON Schema."""
    python_only = "; ".join(RESULT.python_only())
    return {
        "$schema": DRAFT,
        "$id": f"https://mqme-bench.invalid/schemas/result-v{SCHEMA_VERSION}.schema.json",
        "title": f"mqme-bench results file, schema version {SCHEMA_VERSION}",
        "description": "One run (method, stage, protocol config, held-out embodiment, seed); see mqme_bench.results. "
        f"Checked by mqme_bench.results.validate alone: {python_only}.",
        **RESULT.json_schema(),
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
