"""The leaderboard's headline for the README: the aggregate over all held-out embodiments and the paper's
conclusions judged on each, as Markdown, copied from the built ``leaderboard/README.md``.

The leaderboard builder (``mqme-bench leaderboard build``) is the one place these numbers are made; this
copies its "All held-out embodiments" section (the ranked table with its intervals, what they support,
the probability-of-improvement and performance-profile figures, the runs so far) without its heading and
definitions paragraph, and the one-line verdicts of "The paper's conclusions", with the figure paths
made relative to the folder holding ``board`` (the README's). ``scripts/reward_table.py --readme
README.md`` writes it between ``<!-- leaderboard-summary:start -->`` and ``<!-- leaderboard-summary:end -->``.

    python scripts/leaderboard_summary.py --config quick
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Final

ROOT: Final = Path(__file__).resolve().parent.parent
AGGREGATE_HEADING: Final = "## All held-out embodiments, `{config}` config"
CLAIMS_HEADING: Final = "### The paper's conclusions on every held-out embodiment, `{config}` config"
VERDICTS: Final = "In one line each:"


def _section(lines: list[str], heading: str, where: Path) -> list[str]:
    """The lines after ``heading`` up to the next heading of any level; ``SystemExit`` if it is missing."""
    if heading not in lines:
        raise SystemExit(f"{where} has no {heading!r} section: rebuild it with mqme-bench leaderboard build")
    start = lines.index(heading) + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("#")), len(lines))
    return lines[start:end]


def summary(board: Path, config: str = "quick") -> str:
    """The headline of the leaderboard in ``board`` (its ``README.md``) for ``config``, as Markdown."""
    path = board / "README.md"
    lines = path.read_text().splitlines()
    aggregate = _section(lines, AGGREGATE_HEADING.format(config=config), path)
    body = "\n".join(aggregate).strip().split("\n\n")[1:]  # the definitions paragraph stays on the leaderboard
    claims = _section(lines, CLAIMS_HEADING.format(config=config), path)
    if VERDICTS not in claims:
        raise SystemExit(f"{path}: its conclusions section has no {VERDICTS!r} list")
    verdicts = "\n".join(claims[claims.index(VERDICTS) + 1 :]).strip()
    text = "\n\n".join([*body, "The paper's conclusions, judged on each held-out embodiment:", verdicts])
    return text.replace("](plots/", f"]({board.name}/plots/") + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--board", type=Path, default=ROOT / "leaderboard", help="the folder of the built leaderboard")
    parser.add_argument("--config", default="quick")
    args = parser.parse_args()
    print(summary(args.board, args.config), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
