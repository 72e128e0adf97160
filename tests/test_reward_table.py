"""The reward-quality tables of the README and of ``docs/*.md`` are what ``leaderboard/reward_table.py`` makes of
the committed results, and ``--readme README.md`` rewrites every one of them, wherever its markers are."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import load_module

ROOT = Path(__file__).resolve().parent.parent


def _load_table_module():
    return load_module(ROOT / "scripts" / "reward_table.py", "reward_table")


def _block(doc: str, name: str) -> str:
    return doc.split(f"<!-- {name}:start -->\n", 1)[1].split(f"<!-- {name}:end -->", 1)[0]


@pytest.mark.slow
def test_every_marked_table_matches_the_committed_results():
    results = ROOT / "leaderboard" / "results"
    if not any(results.glob("*/mediumstick/quick/seed*/reward.json")):
        pytest.skip("no committed reward results")
    module = _load_table_module()
    texts = module.blocks(results, "mediumstick", "quick")
    files = module.marked_files(ROOT / "README.md", texts)
    for name, text in texts.items():
        holders = [p for p in files if f"<!-- {name}:start -->" in p.read_text()]
        assert holders, f"no file holds the {name} markers"
        for path in holders:
            assert _block(path.read_text(), name) == text, (
                f"{path.relative_to(ROOT)}: rerun python scripts/reward_table.py --readme README.md"
            )
    transfer_head = "| held-out gripper | held-out shortstick | held-out mediumstick | held-out longstick |"
    assert transfer_head in texts["reward-transfer"]


def test_the_readme_keeps_the_transfer_table_and_the_methods_page_the_per_method_tables():
    assert "<!-- reward-transfer:start -->" in (ROOT / "README.md").read_text()
    methods = (ROOT / "docs" / "methods.md").read_text()
    assert "<!-- reward-table:start -->" in methods and "<!-- ablation:start -->" in methods


def test_readme_rewrites_the_blocks_of_the_readme_and_of_the_docs_pages_beside_it(tmp_path):
    module = _load_table_module()
    (tmp_path / "docs").mkdir()
    readme, page, other = tmp_path / "README.md", tmp_path / "docs" / "page.md", tmp_path / "docs" / "other.md"
    readme.write_text("# R\n<!-- b:start -->\nold\n<!-- b:end -->\ntail\n")
    page.write_text("<!-- a:start -->\nold\n<!-- a:end -->\n\n<!-- b:start -->\n<!-- b:end -->\n")
    other.write_text("no markers\n")

    changed = module.write_blocks(readme, {"a": "A\n", "b": "B\n"})

    assert changed == [readme, page]
    assert readme.read_text() == "# R\n<!-- b:start -->\nB\n<!-- b:end -->\ntail\n"
    assert page.read_text() == "<!-- a:start -->\nA\n<!-- a:end -->\n\n<!-- b:start -->\nB\n<!-- b:end -->\n"
    assert other.read_text() == "no markers\n"
    assert module.write_blocks(readme, {"a": "A\n", "b": "B\n"}) == []  # up to date: nothing written


def test_a_block_whose_markers_no_file_holds_is_an_error(tmp_path):
    module = _load_table_module()
    (tmp_path / "README.md").write_text("<!-- a:start -->\n<!-- a:end -->\n")
    with pytest.raises(SystemExit, match="<!-- b:start -->"):
        module.write_blocks(tmp_path / "README.md", {"a": "A\n", "b": "B\n"})
