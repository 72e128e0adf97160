"""The published 0 and 100 of normalised scores: random-policy and ground-truth-SAC final scores.

A final ``eval_score`` R (the fraction of blocks in the goal at the end of an evaluation
episode, averaged over the protocol's evaluation episodes, in [0, 1]) normalises as

    100 (R - R_random) / (R_gt - R_random)

so that 0 is the uniform-random policy and 100 is SAC trained on the ground-truth reward of the
same held-out embodiment, under the same protocol config. 100 is a reference, not a ceiling: a
learned reward that shapes better than the ground truth scores above it. The scale is x100
(papers' convention), unlike ``minari.get_normalized_score``'s 0-1.

Each reference is the mean over seeds 0-4 of the final ``eval_score`` of the committed leaderboard
rows ``random`` and ``gt_sac`` (``leaderboard/submissions/<method>__<embodiment>__<config>/``,
which hold every seed's results file and the command that made it); a test checks these numbers
against the committed leaderboard, so the two cannot drift apart. They hold for the renderer,
environment and protocol of this package version: a change to any of them reruns both rows.

These are not the ``ref_min_score`` / ``ref_max_score`` of Minari exports
(``mqme_bench.data.export``), which are episode *returns* of the random policy and the scripted
expert on the dataset's embodiment, as Minari defines them.

    >>> from mqme_bench.references import reference_scores
    >>> ref = reference_scores("mediumstick")  # the quick config
    >>> round(ref.normalize(ref.gt_sac), 6)
    100.0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.metrics import normalized_score

SEEDS: Final = (0, 1, 2, 3, 4)
"""The seeds every reference row is the mean over."""


@dataclass(frozen=True)
class ReferenceScores:
    """The two references of one protocol config and held-out embodiment (final ``eval_score``, in [0, 1])."""

    config: str
    embodiment: str
    random: float
    gt_sac: float

    def normalize(self, score: float) -> float:
        """``100 (score - random) / (gt_sac - random)`` for a final ``eval_score`` of this config and embodiment."""
        return normalized_score(score, self.random, self.gt_sac)


REFERENCE_SCORES: Final[dict[tuple[str, str], ReferenceScores]] = {
    (r.config, r.embodiment): r
    for r in (
        ReferenceScores("quick", "gripper", random=0.002666666666666667, gt_sac=0.2066666666666667),
        ReferenceScores("quick", "shortstick", random=0.0013333333333333335, gt_sac=0.22266666666666665),
        ReferenceScores("quick", "mediumstick", random=0.005333333333333334, gt_sac=0.4119999999999999),
        ReferenceScores("quick", "longstick", random=0.0, gt_sac=0.9493333333333333),
    )
}
"""Every published reference, by ``(config name, embodiment name)``."""


def reference_scores(embodiment: str, config: str = "quick") -> ReferenceScores:
    """The references of held-out ``embodiment`` under protocol ``config`` (by name).

    Raises:
        ValueError: an unknown embodiment, or a config with no published references (the ``paper``
            config's rows are not run yet; a customised config has none by definition).
    """
    name = get_embodiment(embodiment).name
    try:
        return REFERENCE_SCORES[(config, name)]
    except KeyError:
        known = sorted({c for c, _ in REFERENCE_SCORES})
        raise ValueError(
            f"no reference scores for config {config!r} (held-out {name}); published for configs {known}: "
            "run the random and gt_sac rows of that config over seeds 0-4 (mqme-bench sweep) to make your own"
        ) from None
