"""The submission manifest: who made a submission and how, parsed as untrusted data and written by the sweep.

Manifest, version 1 (all keys required, no others):

| key | type | content |
|---|---|---|
| ``manifest_version`` | int | 1 |
| ``method`` | str | the method name every result carries |
| ``description`` | str | one paragraph: what the method learns from and how (at most 2,000 characters) |
| ``code_url`` | str | where the code lives: a URL, or a path in this repository |
| ``method_file`` | object | ``path`` and ``sha256`` of the file that produced every result |
| ``command`` | str | the command that produced each seed, ``{seed}`` standing for the seed |

The strings are free text that the published leaderboard shows, so they are one line each: no
control or format characters (line breaks, bidirectional overrides) anywhere, and ``command``
and ``code_url``, which the README prints as code, hold no backtick and no pipe either.
"""

from __future__ import annotations

import ast
import hashlib
import json
import unicodedata
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

from mqme_bench import results
from mqme_bench.results import ResultsError

MANIFEST_VERSION: Final = 1
MANIFEST_KEYS: Final = ("manifest_version", "method", "description", "code_url", "method_file", "command")
MAX_MANIFEST_BYTES: Final = 64 * 2**10
MAX_DESCRIPTION: Final = 2000
LIMITS: Final = {"description": MAX_DESCRIPTION, "code_url": 500, "command": 2000}
"""The free-text keys and their most characters."""
CODE_TEXT: Final = ("code_url", "command")
"""Free text shown as code: besides control characters, no backtick (it would close the code span) or pipe."""


@dataclass(frozen=True)
class Manifest:
    """Who made a submission and how; see the module docstring for the fields."""

    method: str
    description: str
    code_url: str
    method_file: dict[str, str]
    command: str
    manifest_version: int = MANIFEST_VERSION

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        return {k: data[k] for k in MANIFEST_KEYS}


def text_problem(value: str, code: bool = False) -> str | None:
    """Why ``value`` cannot be shown as one line of free text (``code``: as code), or None if it can."""
    for ch in value:
        if unicodedata.category(ch) in ("Cc", "Cf"):
            return f"holds the control character {ch!r}: free text is one line of printable characters"
        if code and ch in "`|":
            return f"holds {ch!r}, which would end the code it is shown as (a backtick) or the table cell (a pipe)"
    return None


def read_manifest(path: Path) -> Manifest:
    """Parse and check a manifest file; ``ResultsError`` listing what is wrong."""
    return manifest_from(results.parse_json(path, MAX_MANIFEST_BYTES), path)


def manifest_from(data: Any, source: str | Path) -> Manifest:
    """Check parsed manifest data (see the module docstring); ``ResultsError`` naming ``source`` and each problem."""
    wrong: list[str] = []
    if not isinstance(data, dict):
        raise ResultsError(f"{source}: a manifest is a JSON object, got {type(data).__name__}")
    missing = [k for k in MANIFEST_KEYS if k not in data]
    extra = sorted(set(data) - set(MANIFEST_KEYS))
    if missing:
        wrong.append(f"missing keys {missing}")
    if extra:
        wrong.append(f"unknown keys {extra}")
    if not missing:
        if data["manifest_version"] != MANIFEST_VERSION or type(data["manifest_version"]) is not int:
            wrong.append(f"manifest_version must be {MANIFEST_VERSION}, got {data['manifest_version']!r}")
        if not isinstance(data["method"], str) or not results.NAME_PATTERN.match(data["method"]):
            wrong.append(f"method must be a name of letters, digits and _ . + -, got {data['method']!r}")
        for key, limit in LIMITS.items():
            value = data[key]
            if not isinstance(value, str) or not value.strip() or len(value) > limit:
                wrong.append(f"{key} must be a non-empty string of at most {limit} characters")
            elif problem := text_problem(value, code=key in CODE_TEXT):
                wrong.append(f"{key} {problem}")
        if isinstance(data["command"], str) and "{seed}" not in data["command"]:
            wrong.append("command must show where the seed goes, as {seed}")
        mf = data["method_file"]
        if not (isinstance(mf, dict) and set(mf) == {"path", "sha256"} and isinstance(mf["path"], str)
                and isinstance(mf["sha256"], str) and results.SHA256_PATTERN.match(mf["sha256"])):  # fmt: skip
            wrong.append("method_file must be {path: str, sha256: 64 lowercase hex digits}")
    if wrong:
        raise ResultsError(f"{source}: " + "; ".join(wrong))
    return Manifest(
        method=data["method"], description=data["description"], code_url=data["code_url"],
        method_file=dict(data["method_file"]), command=data["command"],
    )  # fmt: skip


def describe(method_file: Path) -> str:
    """The first paragraph of a method file's docstring (read with ``ast``, never imported), on one line."""
    doc = ast.get_docstring(ast.parse(method_file.read_text()))
    return " ".join((doc or method_file.stem).split("\n\n")[0].split())


def manifest_for(method: str, method_file: Path, command: str, repo: Path, description: str | None = None) -> Manifest:
    """The manifest of a benchmark method run from ``repo`` (its code is the file in this repository)."""
    rel = method_file.resolve().relative_to(repo.resolve()).as_posix()
    digest = hashlib.sha256(method_file.read_bytes()).hexdigest()
    return Manifest(method, description or describe(method_file), rel, {"path": rel, "sha256": digest}, command)


def manifest_json(manifest: Manifest) -> bytes:
    """The manifest file's bytes (indented JSON, one trailing newline)."""
    return (json.dumps(manifest.to_dict(), indent=2) + "\n").encode()


DESCRIPTIONS: Final = {
    "random": "The uniform-random policy on the protocol's evaluation episodes: the zero of normalised scores. "
    "No reward, no training.",
    "gt_sac": "SAC trained with the environment's own sparse reward (the fraction of blocks in the goal) on the "
    "held-out embodiment: the oracle every learned reward is measured against (100 on the normalised scale).",
    "xirl": "XIRL (Zakka et al., 2021): a ResNet-style encoder trained with temporal cycle-consistency (TCC) on "
    "near-optimal demo videos of the three training embodiments; the reward is the negative distance, scaled, "
    "from the embedding of the current frame to the mean embedding of the demos' final frames.",
    "xirl_mixed": "XIRL trained on the mixed-quality, mixed-embodiment demos (0 to 3 blocks pushed in) instead "
    "of near-optimal ones; goal embedding from the goal set of successful final frames.",
    "goal_classifier": "A frame classifier trained to tell goal-set frames (successful final frames) from frames "
    "of the mixed-quality demos; the reward is its probability of the goal.",
    "xrlhf": "X-RLHF: a scalar reward network trained end to end from pairwise preferences between "
    "mixed-quality demos of different training embodiments (Bradley-Terry loss, synthetic teacher).",
    "xprefs": "XPrefs: a representation trained from pairwise preferences through a distance-to-goal reward "
    "(the preferred demo ends closer to the goal embedding); reward = negative distance to the goal.",
    "xtriplets": "XTriplets: a representation trained with a triplet loss on ranked triplets of mixed-quality "
    "demos; reward = negative distance to the goal-set embedding.",
    "xirl_buckets": "XIRL-Buckets: TCC computed only among demos of one quality bucket (demos sorted by return "
    "into buckets), rewarded by distance to the goal-set embedding.",
}
"""One paragraph per benchmark method, for the manifests the sweep writes."""
