"""The README's leaderboard headline: the built leaderboard's aggregate section and verdicts, copied."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import load_module

ROOT = Path(__file__).resolve().parent.parent
BOARD = """# mqme-bench leaderboard

Intro.

## All held-out embodiments, `quick` config

Definitions of every column.

| method | runs |
|---|---:|
| gt_sac | 20 |

![profile](plots/quick__all__profile.png)

### The paper's conclusions on every held-out embodiment, `quick` config

The rules.

| conclusion | held-out gripper |
|---|---|
| a | holds |

In one line each:

- a: holds on gripper.

## Submitting a result

Steps.
"""


@pytest.fixture(scope="module")
def headline():
    return load_module(ROOT / "scripts" / "leaderboard_summary.py", "leaderboard_summary")


def test_the_aggregate_and_the_verdicts_are_copied_without_headings_or_definitions(headline, tmp_path):
    board = tmp_path / "leaderboard"
    board.mkdir()
    (board / "README.md").write_text(BOARD)
    text = headline.summary(board)
    assert text == (
        "| method | runs |\n|---|---:|\n| gt_sac | 20 |\n\n"
        "![profile](leaderboard/plots/quick__all__profile.png)\n\n"
        "The paper's conclusions, judged on each held-out embodiment:\n\n"
        "- a: holds on gripper.\n"
    )


def test_a_leaderboard_without_the_config_or_its_verdicts_is_refused_by_name(headline, tmp_path):
    (tmp_path / "README.md").write_text(BOARD)
    with pytest.raises(SystemExit, match="'## All held-out embodiments, `paper` config' section"):
        headline.summary(tmp_path, "paper")
    (tmp_path / "README.md").write_text(BOARD.replace("In one line each:", "Verdicts:"))
    with pytest.raises(SystemExit, match="no 'In one line each:' list"):
        headline.summary(tmp_path)


def test_the_committed_leaderboards_headline_links_figures_that_exist(headline):
    text = headline.summary(ROOT / "leaderboard")
    assert text.startswith("| method | runs | IQM [95 % CI] |")
    links = [part.split(")")[0] for part in text.split("](")[1:] if part.startswith("leaderboard/plots/")]
    assert links, "no figure linked"
    assert all((ROOT / link).is_file() for link in links)
