"""The method files repeat their common blocks, CleanRL-style, and every copy stays the same to the byte.

``algorithms/*.py`` are single files that copy the pixel scaling, the small CNN, ``make_encoder``, the
augmenter, the Bradley-Terry loss and the distance-to-goal reward from one another, so each reads top to
bottom on its own. Any top-level def, class or name that two files define must have the same source text in
both, so a fix to one is a fix to all. The files themselves never change (their sha256 identifies committed
submissions), so this check lives beside them. The shared names are found from the files, not listed by
hand: a new method file that copies a block is held to it from its first commit.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"
PER_METHOD = {
    "Args": "each method has its own hyperparameters",
    "learn_reward": "the method itself: its data, labels, loss and training loop",
    "PAPER": "each method's paper preset has its own paper's settings",
}
KNOWN_VARIANTS = {
    ("null_rewards", "embed"): "embeds once on the CPU with an encoder that is never trained, so it has no device "
    "or eval() and no batch argument",
}


def top_level_blocks(path: Path) -> dict[str, str]:
    """Source text of each top-level def, class and assignment to a plain name in ``path``, by name."""
    source = path.read_text()
    blocks = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names = [node.name]
        elif isinstance(node, ast.Assign):
            names = [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names = [node.target.id]
        else:
            continue
        for name in names:
            blocks[name] = ast.get_source_segment(source, node)
    return blocks


def shared_blocks() -> dict[str, dict[str, str]]:
    """``{name: {file stem: source}}`` for every name at least two method files define, but ``PER_METHOD``."""
    by_name: dict[str, dict[str, str]] = defaultdict(dict)
    for path in sorted(ALGORITHMS.glob("*.py")):
        for name, source in top_level_blocks(path).items():
            if name not in PER_METHOD and (path.stem, name) not in KNOWN_VARIANTS:
                by_name[name][path.stem] = source
    return {name: files for name, files in sorted(by_name.items()) if len(files) >= 2}


SHARED = shared_blocks()


def test_the_encoder_blocks_are_among_those_shared():
    assert {"Pixels", "SmallCNN", "make_encoder", "augmenter", "bradley_terry_loss"} <= SHARED.keys()


@pytest.mark.parametrize("name", sorted(SHARED))
def test_a_block_copied_into_several_method_files_is_the_same_in_each(name):
    files = SHARED[name]
    variants = defaultdict(list)
    for stem, source in files.items():
        variants[source].append(stem)
    assert len(variants) == 1, (
        f"{name} differs between the method files: {sorted(variants.values())}; make every copy the same, rename it "
        "where it really is another block, or give PER_METHOD a reason"
    )


@pytest.mark.parametrize(("stem", "name"), sorted(KNOWN_VARIANTS))
def test_each_known_variant_still_exists_and_still_differs(stem, name):
    own = top_level_blocks(ALGORITHMS / f"{stem}.py")[name]
    assert name in SHARED and own != next(iter(SHARED[name].values()))
