"""Score every reward artefact of a results tree on the stress sets; write ``stress.json`` beside each.

For each ``<root>/<method>/<held-out>/<config>/seed<k>/reward.onnx`` (with its ``reward.json``):

* ``recoloured_test``: the held-out embodiment's test demos, the same world states drawn with
  random debris and goal colours (``metrics.recoloured_style()``): does the reward read the
  task or the palette?
* ``test_<embodiment>``: the test demos of each *training* embodiment (the paper's appendix
  table; the rewards learned from those embodiments' train split only);
* ``nearmiss_test``: the held-out embodiment's episodes of ``mqme-sweep-nearmiss-v0``, where the
  expert is held short of the goal (0-2 blocks in, more across the band's edge): frames that look
  almost like successes.

Only the artefact is run (``load_reward``), never a method's code. A cell whose ``stress.json``
names the artefact's sha256 is skipped. ``--commit`` commits each new file on its own, in the
repository that holds ``--root``.

    python scripts/stress_metrics.py --commit
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final

from mqme_bench.data.splits import test_demos, training_embodiments
from mqme_bench.metrics import recoloured_style, reward_metrics
from mqme_bench.results import read_result
from mqme_bench.rewards import load_reward

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_grid import ROOT, commit, repository

FORMAT: Final = "mqme-stress/1"
NEAR_MISS: Final = "mqme-sweep-nearmiss-v0"


def stress(artefact: Path, held_out: str) -> dict[str, Any]:
    """The stress metrics of one artefact (see the module docstring)."""
    reward = load_reward(artefact)
    sets: dict[str, Any] = {
        "recoloured_test": reward_metrics(reward, test_demos(held_out, progress=False), style=recoloured_style(0))
    }
    for emb in training_embodiments(held_out):
        sets[f"test_{emb}"] = reward_metrics(reward, test_demos(emb, progress=False))
    sets["nearmiss_test"] = reward_metrics(reward, test_demos(held_out, dataset=NEAR_MISS, progress=False))
    return {"format": FORMAT, "artefact_sha256": reward.sha256, "metrics": {k: asdict(v) for k, v in sets.items()}}


def write_json(path: Path, doc: dict[str, Any]) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "results")
    parser.add_argument("--commit", action="store_true")
    parser.add_argument("--methods", default=None, help="comma-separated: only these methods' cells")
    parser.add_argument("--embodiment", default=None, help="only the cells of this held-out embodiment")
    parser.add_argument("--seed", type=int, default=None, help="only the cells of this seed")
    args = parser.parse_args()
    chosen = None if args.methods is None else set(args.methods.split(","))
    repo = repository(args.root) if args.commit else None
    for record_path in sorted(args.root.glob("*/*/*/seed*/reward.json")):
        if chosen is not None and record_path.parents[3].name not in chosen:
            continue
        if args.embodiment is not None and record_path.parents[2].name != args.embodiment:
            continue
        if args.seed is not None and record_path.parent.name != f"seed{args.seed}":
            continue
        cell, artefact = record_path.parent, record_path.parent / "reward.onnx"
        out = cell / "stress.json"
        record = read_result(record_path)
        if out.is_file():
            old = json.loads(out.read_text())
            if old.get("artefact_sha256") == record.reward.artefact_sha256 and "nearmiss_test" in old["metrics"]:
                continue
        doc = stress(artefact, record.embodiment)
        write_json(out, doc)
        taus = {k: round(v["kendall_tau"], 3) for k, v in doc["metrics"].items()}
        print(f"{cell.relative_to(args.root)}: {taus}", flush=True)
        if repo is not None:
            commit(repo, [out], f"Stress metrics: {record.method} seed {record.seed} ({record.config['name']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
