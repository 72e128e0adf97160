"""The reward-quality table (the paper's Table 1) from a results tree, as Markdown.

Reads ``<root>/<method>/<held-out>/<config>/seed<k>/reward.json`` (and ``stress.json`` where
present) and prints two tables for one held-out embodiment and config, and a third over all of them:

1. per method: Kendall's tau, pairwise accuracy and progress correlation on the held-out test
   demos, mean +- standard deviation over the seeds, the paper's values beside them, the
   reward-learning wall time and images per seed, and the command of a cell;
2. per method: the gain over the best null row of the same kind of reward (distance to goal,
   or a scalar / probability), with its standard deviation over seeds, and the stress columns
   (recoloured test demos, near misses, each training embodiment's test demos);
3. ``--readme`` only (``transfer_table``): per method, Kendall's tau on each held-out
   embodiment's test demos and the mean over embodiments, with the stress sets' means.

``--readme README.md`` writes each table between its markers wherever they are: in that file and in
every ``docs/*.md`` beside it (``<!-- reward-table:start -->`` ... ``<!-- reward-table:end -->`` holds
tables 1 and 2, ``<!-- reward-transfer:start -->`` ... ``<!-- reward-transfer:end -->`` table 3,
``<!-- ablation:start -->`` ... ``<!-- ablation:end -->`` the ablation table of ``scripts/ablation.py``,
``<!-- robust-targets:start -->`` ... ``<!-- robust-targets:end -->`` that of ``scripts/robust_targets.py``,
``<!-- label-study:start -->`` ... ``<!-- label-study:end -->`` that of ``scripts/label_study.py``,
``<!-- grid-cost:start -->`` ... ``<!-- grid-cost:end -->`` the paragraph of ``scripts/grid_cost.py``,
``<!-- leaderboard-summary:start -->`` ... ``<!-- leaderboard-summary:end -->`` the leaderboard's headline,
``scripts/leaderboard_summary.py``),
and names the files it changed.

    python scripts/reward_table.py --embodiment mediumstick --config quick
    python scripts/reward_table.py --readme README.md      # README.md and docs/*.md, by marker
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Final

from mqme_bench.data.splits import test_demos, training_embodiments
from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.metrics import ground_truth_metrics
from mqme_bench.results import Result, read_result
from mqme_bench.rewards import load_reward
from mqme_bench.run_key import RunKey

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_grid import LEARNED, METHODS, ROOT

PAPER: Final = {  # Table 1 / appendix table of the MQME paper: (Kendall's tau, pairwise accuracy)
    "mediumstick": {"xirl": (0.78, 0.84), "xirl_mixed": (0.61, 0.75), "goal_classifier": (0.61, 0.76),
                    "xrlhf": (0.80, 0.85), "xtriplets": (0.44, 0.67), "xirl_buckets": (0.52, 0.71)},
    "gripper": {"xirl": (0.72, 0.79), "xirl_mixed": (0.57, 0.72), "goal_classifier": (0.46, 0.67),
                "xrlhf": (0.79, 0.83), "xtriplets": (0.54, 0.71), "xirl_buckets": (0.58, 0.73)},
    "longstick": {"xirl": (0.81, 0.83), "xirl_mixed": (0.69, 0.77), "goal_classifier": (0.75, 0.80),
                  "xrlhf": (0.81, 0.83), "xtriplets": (0.65, 0.75), "xirl_buckets": (0.53, 0.69)},
    "shortstick": {"xirl": (0.76, 0.82), "xirl_mixed": (0.57, 0.72), "goal_classifier": (0.47, 0.68),
                   "xrlhf": (0.80, 0.84), "xtriplets": (0.22, 0.55), "xirl_buckets": (0.60, 0.74)},
}  # fmt: skip
NULLS: Final = {  # reference rows: no learning; their kind of reward
    "pixel_distance": "distance",
    "nearest_goal": "distance",
    "untrained_distance": "distance",
    "untrained_scalar": "scalar",
}
KIND: Final = {"distance_to_goal": "distance", "scalar": "scalar", "probability": "scalar"}


def cells(root: Path, method: str, embodiment: str, config: str) -> list[tuple[Result, dict[str, Any] | None]]:
    """The finished reward results of ``method`` (by seed) and their stress metrics (or None)."""
    out = []
    for path in sorted((root / method / embodiment / config).glob("seed*/reward.json")):
        result = read_result(path)
        stress = path.parent / "stress.json"
        doc = json.loads(stress.read_text()) if stress.is_file() else None
        if doc is not None and doc.get("artefact_sha256") != result.reward.artefact_sha256:
            doc = None  # stale: another artefact
        if result.status == "finished":
            out.append((result, doc))
    return sorted(out, key=lambda c: c[0].seed)


def mean_sd(values: list[float], digits: int = 3) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def command(method: str, embodiment: str, config: str) -> str:
    script, extra = METHODS[method]
    flags = " ".join([*extra, "--stage", "reward", "--config", config, "--embodiment", embodiment, "--seed", "K"])
    return f"`python algorithms/{script} {flags}`"


def tau(metrics: Any) -> float:
    value = metrics.kendall_tau if hasattr(metrics, "kendall_tau") else metrics["kendall_tau"]
    return float("nan") if value is None else float(value)


def table(root: Path, embodiment: str, config: str) -> str:
    paper = PAPER.get(embodiment, {})
    truth = ground_truth_metrics(test_demos(embodiment, progress=False))
    rows = [
        "| method | seeds | Kendall's tau | pairwise accuracy | progress correlation | paper tau / accuracy "
        "| learning time per seed | images per seed | command |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
        f"| ground truth (check of the metric) | – | {truth.kendall_tau:.3f} | {truth.pairwise_accuracy:.3f} "
        f"| {truth.progress_correlation:.3f} | – | – | – | `mqme_bench.metrics.ground_truth_metrics` |",
    ]
    found: dict[str, list[tuple[Result, dict[str, Any] | None]]] = {}
    for method in [*LEARNED, *NULLS]:
        found[method] = got = cells(root, method, embodiment, config)
        if not got:
            continue
        ms = [r.reward_metrics for r, _ in got]
        label = method if method in LEARNED else f"*null:* {method}"
        p = paper.get(method)
        minutes = [r.reward.learning_wall_time_s / 60 for r, _ in got]
        images = [r.reward.learning_images for r, _ in got]
        rows.append(
            f"| {label} | {len(got)} | {mean_sd([tau(m) for m in ms])} "
            f"| {mean_sd([m.pairwise_accuracy for m in ms])} | {mean_sd([m.progress_correlation for m in ms])} "
            f"| {'–' if p is None else f'{p[0]:.2f} / {p[1]:.2f}'} | {statistics.mean(minutes):.1f} min "
            f"| {statistics.mean(images):,.0f} | {command(method, embodiment, config)} |"
        )
    best_null = {}
    for kind in ("distance", "scalar"):
        options = [(statistics.mean(tau(r.reward_metrics) for r, _ in found[n]), n)
                   for n, k in NULLS.items() if k == kind and found[n]]  # fmt: skip
        if options:
            best_null[kind] = max(options)
    trains = training_embodiments(embodiment)
    gain_rows = [
        "| method | kind | best null of its kind (tau) | gain over it | beats it? | recoloured test tau "
        "| near-miss tau | " + " | ".join(f"{e} test tau" for e in trains) + " |",
        "|---|---|---|---:|---|---:|---:|" + "---:|" * len(trains),
    ]
    for method in [*LEARNED, *NULLS]:
        got = found[method]
        if not got:
            continue
        artefact = RunKey(method, embodiment, config, got[0][0].seed).results_dir(root) / "reward.onnx"
        kind = KIND[load_reward(artefact).kind] if method in LEARNED else NULLS[method]
        taus = [tau(r.reward_metrics) for r, _ in got]
        null = best_null.get(kind)
        if method in NULLS or null is None:
            gain, verdict, null_text = "–", "–", "–" if null is None else f"{null[1]} ({null[0]:.3f})"
        else:
            diffs = [t - null[0] for t in taus]
            gain = mean_sd(diffs)
            low = statistics.mean(diffs) - (statistics.stdev(diffs) if len(diffs) > 1 else 0.0)
            verdict = "yes" if low > 0 else ("no" if statistics.mean(diffs) <= 0 else "within 1 sd")
            null_text = f"{null[1]} ({null[0]:.3f})"
        stress = [doc for _, doc in got if doc is not None]
        recoloured = mean_sd([tau(d["metrics"]["recoloured_test"]) for d in stress])
        near = mean_sd([tau(d["metrics"]["nearmiss_test"]) for d in stress if "nearmiss_test" in d["metrics"]])
        per_emb = [mean_sd([tau(d["metrics"][f"test_{e}"]) for d in stress]) for e in trains]
        label = method if method in LEARNED else f"*null:* {method}"
        gain_rows.append(
            f"| {label} | {kind} | {null_text} | {gain} | {verdict} | {recoloured} | {near} | "
            + " | ".join(per_emb)
            + " |"
        )
    return "\n".join(rows) + "\n\n" + "\n".join(gain_rows) + "\n"


def transfer_table(root: Path, config: str) -> str:
    """Kendall's tau of every method on each held-out embodiment's test demos (mean +- sd over seeds), and means.

    A row's mean over embodiments (of the per-embodiment means) is given once every held-out
    embodiment has a result; the recoloured and near-miss columns are means over the embodiments
    whose stress metrics are in.
    """
    head = " | ".join(f"held-out {e}" for e in EMBODIMENTS)
    rows = [
        f"| method | {head} | mean over embodiments | recoloured (mean) | near-miss (mean) |",
        "|---|" + "---:|" * (len(EMBODIMENTS) + 3),
    ]
    for method in [*LEARNED, *NULLS]:
        per_emb = {e: cells(root, method, e, config) for e in EMBODIMENTS}
        if not any(per_emb.values()):
            continue
        means, recoloured, near = [], [], []
        texts = []
        for got in per_emb.values():
            taus = [tau(r.reward_metrics) for r, _ in got]
            texts.append(mean_sd(taus))
            if taus:
                means.append(statistics.mean(taus))
            stress = [d["metrics"] for _, d in got if d is not None]
            if stress:
                recoloured.append(statistics.mean(tau(m["recoloured_test"]) for m in stress))
                near.append(statistics.mean(tau(m["nearmiss_test"]) for m in stress if "nearmiss_test" in m))
        overall = f"{statistics.mean(means):.3f}" if len(means) == len(EMBODIMENTS) else "–"
        label = method if method in LEARNED else f"*null:* {method}"
        stress_cells = [f"{statistics.mean(v):.3f} ({len(v)})" if v else "–" for v in (recoloured, near)]
        rows.append(f"| {label} | " + " | ".join([*texts, overall, *stress_cells]) + " |")
    return "\n".join(rows) + "\n"


def blocks(root: Path, embodiment: str, config: str) -> dict[str, str]:
    """The text of every generated block, by marker name: tables 1 and 2, table 3, the ablation of
    ``xrlhf_robust`` (``scripts/ablation.py``, its cells in ``ablation/`` beside ``root``), its targets
    (``scripts/robust_targets.py``, with ``scores.csv`` and ``ablation/`` beside ``root``), the label studies
    (``scripts/label_study.py``, ``label-study/`` beside ``root``), what the runs cost
    (``scripts/grid_cost.py``) and the leaderboard's headline (``scripts/leaderboard_summary.py``, from the
    ``README.md`` built beside ``root``)."""
    from ablation import table as ablation_table
    from grid_cost import paragraph as cost_paragraph
    from label_study import table as label_table
    from leaderboard_summary import summary as leaderboard_summary
    from robust_targets import table as targets_table

    return {
        "reward-table": table(root, embodiment, config),
        "reward-transfer": transfer_table(root, config),
        "ablation": ablation_table(root.parent / "ablation") + "\n",
        "robust-targets": targets_table(root, root.parent / "scores.csv", root.parent / "ablation"),
        "label-study": label_table(root.parent / "label-study"),
        "grid-cost": cost_paragraph(root.parent),
        "leaderboard-summary": leaderboard_summary(root.parent, config),
    }


def _markers(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- {re.escape(name)}:start -->\n).*?(<!-- {re.escape(name)}:end -->)", re.DOTALL)


def marked_files(readme: Path, names: Iterable[str]) -> list[Path]:
    """``readme`` and every ``docs/*.md`` beside it that hold the markers of one of the blocks ``names``."""
    candidates = [readme, *sorted((readme.parent / "docs").glob("*.md"))]
    return [p for p in candidates if any(_markers(n).search(p.read_text()) for n in names)]


def replace_blocks(doc: str, texts: dict[str, str]) -> str:
    """``doc`` with the text between each ``<!-- <name>:start -->`` / ``<!-- <name>:end -->`` pair replaced."""
    for name, text in texts.items():
        doc = _markers(name).sub(lambda m, text=text: m.group(1) + text + m.group(2), doc)
    return doc


def write_blocks(readme: Path, texts: dict[str, str]) -> list[Path]:
    """Rewrite every marked block of ``readme`` and ``docs/*.md`` beside it; the files that changed.

    Raises ``SystemExit`` naming the markers of a block that no file holds.
    """
    docs = {p: p.read_text() for p in marked_files(readme, texts)}
    missing = [n for n in texts if not any(_markers(n).search(d) for d in docs.values())]
    if missing:
        where = f"{readme} and {readme.parent / 'docs'}/*.md"
        raise SystemExit(f"{where} hold no <!-- {missing[0]}:start --> ... <!-- {missing[0]}:end --> markers")
    changed = []
    for path, doc in docs.items():
        new = replace_blocks(doc, texts)
        if new != doc:
            path.write_text(new)
            changed.append(path)
    return changed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "results")
    parser.add_argument("--embodiment", default="mediumstick")
    parser.add_argument("--config", default="quick")
    parser.add_argument(
        "--readme", type=Path, help="write the tables between their markers in this file and in the docs/*.md beside it"
    )
    args = parser.parse_args()
    if args.readme is None:
        print(table(args.root, args.embodiment, args.config), end="")
        return 0
    changed = write_blocks(args.readme, blocks(args.root, args.embodiment, args.config))
    if changed:
        print(f"wrote the reward-quality tables into {', '.join(map(str, changed))}")
    else:
        print(f"the reward-quality tables in {args.readme} and the docs/*.md beside it are up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
