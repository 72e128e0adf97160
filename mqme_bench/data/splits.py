"""The benchmark's split of data by embodiment: which datasets a method learns from and which score it.

A method holds one embodiment out (MediumStick by default). It learns from the *training*
embodiments (the other three) only: the mixed-quality ``MQME_DATASET``, the near-optimal
``EXPERT_DATASET`` and the goal set drawn from it. The held-out embodiment's 400 test demos of
``MQME_DATASET`` are touched only to score a learned reward (``test_demos``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Final

from mqme_bench.data.build import build
from mqme_bench.data.cards import get_card
from mqme_bench.data.dataset import EpisodeSet, data_root, load
from mqme_bench.envs.embodiments import EMBODIMENTS, get_embodiment

MQME_DATASET: Final = "mqme-sweep-v0"
"""Mixed-quality, mixed-embodiment demonstrations: 200 train + 400 test per embodiment."""
EXPERT_DATASET: Final = "mqme-sweep-expert-v0"
"""Near-optimal demonstrations (XIRL's data) and the source of the goal set G*."""


def training_embodiments(held_out: str) -> tuple[str, ...]:
    """The embodiments a method learns from when ``held_out`` is held out, in the package's order."""
    held = get_embodiment(held_out).name
    return tuple(name for name in EMBODIMENTS if name != held)


def load_or_build(
    dataset: str,
    split: str | None = "train",
    embodiments: str | Sequence[str] | None = None,
    root: Path | None = None,
    progress: bool = True,
) -> EpisodeSet:
    """``load`` that first builds the dataset if it is not built yet (about a minute on 2 cores, with a progress bar).

    The build holds the dataset's lock file (``build.lock_file``) from start to end, so concurrent callers build
    it once: the later ones wait and then load the earlier's result. ``load`` itself never builds: it names the
    command that does (``mqme-bench dataset build``).
    """
    root = root or data_root()
    card = get_card(dataset)
    if not (root / card.id).is_dir():
        if progress:
            print(f"{card.id} is not built yet under {root}; building it now (deterministic, about a minute)")
        build(card, root=root, progress=progress)  # reuses it if another process finished it meanwhile
    return load(card, split=split, embodiments=embodiments, root=root)


def test_demos(held_out: str, dataset: str = MQME_DATASET, progress: bool = True) -> EpisodeSet:
    """The held-out embodiment's test demos (400 in ``MQME_DATASET``): what every learned reward is scored on."""
    return load_or_build(dataset, split="test", embodiments=[get_embodiment(held_out).name], progress=progress)
