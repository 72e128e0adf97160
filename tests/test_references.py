"""The published reference scores: the committed leaderboard's random and ground-truth rows, by name."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

from mqme_bench import EMBODIMENTS, references
from mqme_bench.leaderboard import build
from mqme_bench.references import REFERENCE_SCORES, reference_scores

ROOT = Path(__file__).resolve().parent.parent


def test_the_package_references_are_the_committed_leaderboards_reference_rows():
    groups = build.group_rows(build.load_rows(ROOT / "leaderboard" / "submissions"))
    committed = {
        (g.config, g.embodiment): (g.random, g.oracle) for g in groups if g.random is not None and g.oracle is not None
    }
    assert {key: (r.random, r.gt_sac) for key, r in REFERENCE_SCORES.items()} == committed
    for g in groups:  # each reference is a mean over exactly the published seeds
        for row in g.ranked:
            if row.method in build.REFERENCE_METHODS:
                assert tuple(row.seeds) == references.SEEDS


def test_a_score_normalises_to_0_at_the_random_policy_and_100_at_ground_truth_sac():
    ref = reference_scores("MediumStick")  # embodiment names are case-insensitive
    assert ref == REFERENCE_SCORES[("quick", "mediumstick")]
    assert ref.normalize(ref.random) == 0.0
    assert ref.normalize(ref.gt_sac) == pytest.approx(100.0)
    assert ref.normalize(ref.gt_sac + (ref.gt_sac - ref.random)) == pytest.approx(200.0)  # not a ceiling


def test_every_embodiment_has_quick_config_references():
    assert {e for c, e in REFERENCE_SCORES if c == "quick"} == set(EMBODIMENTS)


@pytest.mark.parametrize(
    ("embodiment", "config", "message"),
    [
        ("mediumstick", "paper", "no reference scores for config 'paper'"),
        ("mediumstick", "quick-custom", "published for configs ['quick']"),
        ("hexstick", "quick", "unknown embodiment 'hexstick'"),
    ],
)
def test_an_unpublished_reference_is_refused_naming_what_is_published(embodiment, config, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        reference_scores(embodiment, config)


def test_the_module_example_runs():
    result = doctest.testmod(references)
    assert result.attempted > 0 and result.failed == 0
