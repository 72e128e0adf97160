"""The methods the benchmark ships, by the name their results carry, and how each one runs (``METHODS``).

A method is a file ``algorithms/<file>.py`` and the arguments that select it (one file may run
several methods: ``xirl`` and ``xirl_mixed``); ``MethodSpec.reward`` says whether it learns a
reward (a reward stage, then an RL stage). A name not shipped is a method file of one's own,
``algorithms/<name>.py`` (``OWN_METHOD``), which learns a reward. The sweep runs these and the
leaderboard draws the shipped ones in this order; this module imports neither.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal

ALGORITHMS_DIR: Final = Path("algorithms")


@dataclass(frozen=True)
class MethodSpec:
    """How to run one method: its file under ``algorithms/``, the arguments that select it, whether it learns a reward.

    ``reward`` is ``"learned"`` (a reward stage then an RL stage, an artefact per seed),
    ``"ground_truth"`` or ``"none"`` (the random policy, which takes no protocol flags).
    """

    file: str
    args: tuple[str, ...] = ()
    reward: Literal["learned", "ground_truth", "none"] = "learned"


METHODS: Final[dict[str, MethodSpec]] = {
    "random": MethodSpec("random_policy.py", reward="none"),
    "gt_sac": MethodSpec("gt_sac.py", reward="ground_truth"),
    "xirl": MethodSpec("xirl.py", ("--data", "expert")),
    "xirl_mixed": MethodSpec("xirl.py", ("--data", "mqme")),
    "goal_classifier": MethodSpec("goal_classifier.py"),
    "xrlhf": MethodSpec("xrlhf.py"),
    "xprefs": MethodSpec("xprefs.py"),
    "xtriplets": MethodSpec("xtriplets.py"),
    "xirl_buckets": MethodSpec("xirl_buckets.py"),
    "gt_dense_sac": MethodSpec("gt_dense_sac.py", reward="ground_truth"),
    "xrlhf_1k": MethodSpec("xrlhf.py", ("--n-pairs", "1000", "--exp-name", "xrlhf_1k")),  # a fifth of the labels
    "xrlhf_robust": MethodSpec("xrlhf_robust.py"),  # beyond the paper (docs/methods.md)
    # xrlhf_robust's strongest ablation (scripts/ablation.py): no appearance randomisation
    "xrlhf_robust_no_restyle": MethodSpec(
        "xrlhf_robust.py", ("--restyle", "0", "--exp-name", "xrlhf_robust_no_restyle")
    ),
    # Null rows (algorithms/null_rewards.py, algorithms/pixel_distance.py): rewards without learning
    "pixel_distance": MethodSpec("pixel_distance.py"),
    "nearest_goal": MethodSpec("null_rewards.py", ("--kind", "nearest_goal")),
    "untrained_distance": MethodSpec("null_rewards.py", ("--kind", "untrained_distance")),
    "untrained_scalar": MethodSpec("null_rewards.py", ("--kind", "untrained_scalar")),
}
"""Every method the benchmark ships, by the name its results carry."""
NULL_ROWS: Final = ("pixel_distance", "nearest_goal", "untrained_distance", "untrained_scalar")
"""The shipped rewards that learn nothing: the reward-quality table's floor, never RL rows."""


def learned_methods(repo: str | os.PathLike = ".") -> list[str]:
    """Every method that learns a reward: the shipped ones (``METHODS``, null rows excluded) and every method
    file of one's own in ``repo/algorithms/`` (a file no shipped method runs), by name."""
    shipped = [m for m, spec in METHODS.items() if spec.reward == "learned" and m not in NULL_ROWS]
    files = {spec.file for spec in METHODS.values()}
    own = sorted(p.stem for p in (Path(repo) / ALGORITHMS_DIR).glob("*.py")
                 if p.name not in files and OWN_METHOD.fullmatch(p.stem))  # fmt: skip
    return shipped + own


OWN_METHOD: Final = re.compile(r"[a-z0-9]+(_[a-z0-9]+)*")
"""A method file of one's own, ``algorithms/<name>.py``: its name is lower-case letters, digits, single underscores."""


def method_spec(name: str) -> MethodSpec:
    """How to run ``name``: a shipped method (``METHODS``), else a method file of one's own that learns a reward.

    A name that is not shipped runs ``algorithms/<name>.py`` (``docs/adding-a-method.md``), whose
    results carry ``name`` (the file's name), as every learned method does.
    """
    return METHODS.get(name) or MethodSpec(f"{name}.py")
