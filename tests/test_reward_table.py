"""The README's reward-quality tables are what ``leaderboard/reward_table.py`` makes of the committed results."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_table_module():
    spec = importlib.util.spec_from_file_location("reward_table", ROOT / "leaderboard" / "reward_table.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_the_readme_tables_match_the_committed_results():
    results = ROOT / "leaderboard" / "results"
    if not any(results.glob("*/mediumstick/quick/seed*/reward.json")):
        pytest.skip("no committed reward results")
    text = _load_table_module().table(results, "mediumstick", "quick")
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- reward-table:start -->\n", 1)[1].split("<!-- reward-table:end -->", 1)[0]
    assert block == text, "rerun: python leaderboard/reward_table.py --readme README.md"


@pytest.mark.slow
def test_the_readme_transfer_table_matches_the_committed_results():
    module = _load_table_module()
    text = module.transfer_table(ROOT / "leaderboard" / "results", "quick")
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- reward-transfer:start -->\n", 1)[1].split("<!-- reward-transfer:end -->", 1)[0]
    assert block == text, "rerun: python leaderboard/reward_table.py --readme README.md"
    assert "| held-out gripper | held-out shortstick | held-out mediumstick | held-out longstick |" in text
