"""Synthetic labelers over the training embodiments: preferences, ranked triplets, quality buckets, goal sets.

Every labeler is deterministic given its seed and records its parameters in the returned
labels (``params``), so a results file can say exactly what a method consumed. Every labeler
takes the ``held_out`` embodiment and refuses episode sets that contain it: the held-out
embodiment can never appear in a training label.

Quality score: ``q`` = mean ground-truth reward per step (the original code's convention; it
keeps the 50-step LongStick comparable with the 100-step embodiments). Higher is better.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data.dataset import EpisodeSet
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.render import SceneStyle, get_renderer


class LeakageError(ValueError):
    """A labeler was handed episodes of the held-out embodiment."""


def _check_no_leak(episodes: EpisodeSet, held_out: str) -> None:
    held = get_embodiment(held_out).name
    if held in episodes.embodiments:
        raise LeakageError(f"episodes include the held-out embodiment {held!r}; label only the training embodiments")
    if len(episodes) < 2:
        raise ValueError("need at least 2 episodes to label")


@dataclass(frozen=True)
class Teacher:
    """A synthetic teacher (B-Pref's knobs). The default is the rational oracle.

    Attributes:
        beta: Boltzmann rationality; ``inf`` always prefers the higher score, finite values prefer
            it with probability ``sigmoid(beta * (q_first - q_second))``.
        mistake_rate: probability of flipping a label after it is drawn.
        gamma: myopia; step t of a T-step episode weighs ``gamma ** (T - 1 - t)`` in the score
            (1.0 = the plain mean).
        tie_margin: scores closer than this are a tie, labelled 0.5 (a soft target).
    """

    beta: float = math.inf
    mistake_rate: float = 0.0
    gamma: float = 1.0
    tie_margin: float = 0.0

    def __post_init__(self) -> None:
        if not self.beta > 0:
            raise ValueError(f"beta must be > 0 (inf = rational), got {self.beta}")
        if not 0.0 <= self.mistake_rate <= 0.5:
            raise ValueError(f"mistake_rate must lie in [0, 0.5], got {self.mistake_rate}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if self.tie_margin < 0:
            raise ValueError(f"tie_margin must be >= 0, got {self.tie_margin}")

    @property
    def is_oracle(self) -> bool:
        return math.isinf(self.beta) and self.mistake_rate == 0 and self.gamma == 1.0 and self.tie_margin == 0


def quality_scores(episodes: EpisodeSet, gamma: float = 1.0) -> NDArray[np.float64]:
    """``(N,)`` quality of each episode: its (``gamma``-weighted) mean ground-truth reward per step."""
    out = np.empty(len(episodes))
    for i, e in enumerate(episodes):
        w = gamma ** np.arange(e.length - 1, -1, -1.0)
        out[i] = float((w * e.rewards).sum() / w.sum())
    return out


@dataclass(frozen=True)
class PreferenceLabels:
    """Pairs of episodes and who is preferred.

    ``first[i]``, ``second[i]`` index the labelled ``EpisodeSet``; ``p_first[i]`` is the label:
    1.0 = the first is preferred, 0.0 = the second, 0.5 = a tie. Pairs are in random order
    (the preferred episode is first about half the time). ``params`` records the labeler.
    """

    first: NDArray[np.int64]
    second: NDArray[np.int64]
    p_first: NDArray[np.float64]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.first)


def preference_pairs(
    episodes: EpisodeSet,
    *,
    held_out: str,
    n_pairs: int = 5000,
    seed: int = 0,
    cross_embodiment: bool = True,
    teacher: Teacher = Teacher(),
) -> PreferenceLabels:
    """The paper's pairwise preferences: ``n_pairs`` pairs, preferred = higher mean reward per step.

    Pairs are drawn uniformly (with ``cross_embodiment``, from two different embodiments, as the
    paper's cross-embodiment preferences), without repeating a pair. A rational oracle skips
    exact ties, so its labels are all 0 or 1; noisy teachers may give any label.
    """
    _check_no_leak(episodes, held_out)
    rng = np.random.default_rng(seed)
    true_q = quality_scores(episodes)
    q = quality_scores(episodes, teacher.gamma)
    emb = np.array([e.embodiment for e in episodes])
    n = len(episodes)
    first, second, labels, seen = [], [], [], set()
    attempts = 0
    while len(first) < n_pairs:
        attempts += 1
        if attempts > 100 * n_pairs:
            raise ValueError(f"cannot draw {n_pairs} distinct labelled pairs from {n} episodes")
        i, j = (int(v) for v in rng.integers(n, size=2))
        if i == j or (cross_embodiment and emb[i] == emb[j]) or (min(i, j), max(i, j)) in seen:
            continue
        if teacher.is_oracle and true_q[i] == true_q[j]:
            continue
        seen.add((min(i, j), max(i, j)))
        diff = q[i] - q[j]
        if abs(diff) <= teacher.tie_margin and (teacher.tie_margin > 0 or diff == 0):
            label = 0.5
        elif math.isinf(teacher.beta):
            label = 1.0 if diff > 0 else 0.0
        else:
            label = float(rng.random() < 1.0 / (1.0 + math.exp(-teacher.beta * diff)))
        if label != 0.5 and rng.random() < teacher.mistake_rate:
            label = 1.0 - label
        first.append(i)
        second.append(j)
        labels.append(label)
    params = {
        "labeler": "preference_pairs",
        "n_pairs": n_pairs,
        "seed": seed,
        "cross_embodiment": cross_embodiment,
        "teacher": asdict(teacher),
        "held_out": held_out,
        "embodiments": list(episodes.embodiments),
        "score": "mean ground-truth reward per step",
    }
    return PreferenceLabels(np.array(first), np.array(second), np.array(labels), params)


@dataclass(frozen=True)
class TripletLabels:
    """Ranked triplets ``best > middle > worst`` by quality (indices into the labelled set)."""

    best: NDArray[np.int64]
    middle: NDArray[np.int64]
    worst: NDArray[np.int64]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.best)


def ranked_triplets(episodes: EpisodeSet, *, held_out: str, n_triplets: int, seed: int = 0) -> TripletLabels:
    """``n_triplets`` triplets of three distinct episodes, each sorted by quality, highest first.

    As in XTriplets, members are drawn uniformly with replacement across triplets; equal scores
    keep the lower index first, so a triplet may contain ties.
    """
    _check_no_leak(episodes, held_out)
    rng = np.random.default_rng(seed)
    q = quality_scores(episodes)
    rows = np.empty((n_triplets, 3), np.int64)
    for t in range(n_triplets):
        idx = rng.choice(len(episodes), size=3, replace=False)
        rows[t] = sorted(idx.tolist(), key=lambda i: (-q[i], i))
    params = {
        "labeler": "ranked_triplets",
        "n_triplets": n_triplets,
        "seed": seed,
        "held_out": held_out,
        "embodiments": list(episodes.embodiments),
        "score": "mean ground-truth reward per step",
    }
    return TripletLabels(rows[:, 0], rows[:, 1], rows[:, 2], params)


def quality_buckets(
    episodes: EpisodeSet, *, held_out: str, n_buckets: int | None = None, bucket_size: int | None = None
) -> list[NDArray[np.int64]]:
    """Episodes sorted by quality (ascending, embodiments pooled) cut into contiguous buckets.

    Give exactly one of ``n_buckets`` (the original code's quantile buckets: ``N // n_buckets``
    episodes each) or ``bucket_size`` (the paper's buckets: 600 training episodes with size 32
    give 18 buckets). Episodes left over at the top are dropped. Ties sort by position.
    """
    _check_no_leak(episodes, held_out)
    if (n_buckets is None) == (bucket_size is None):
        raise ValueError("give exactly one of n_buckets or bucket_size")
    order = np.argsort(quality_scores(episodes), kind="stable")
    size = len(order) // n_buckets if n_buckets else int(bucket_size)  # type: ignore[arg-type]
    count = n_buckets if n_buckets else len(order) // size
    if size < 1 or count < 1:
        raise ValueError(f"cannot make buckets of {size} from {len(order)} episodes")
    return [order[b * size : (b + 1) * size] for b in range(count)]


@dataclass(frozen=True)
class GoalSet:
    """Goal states G*: the last world state of expert demos of the training embodiments.

    Attributes:
        states: ``(N, 20)`` float64 world states.
        embodiments: ``(N,)`` the embodiment of each.
        params: how the set was chosen.
    """

    states: NDArray[np.float64]
    embodiments: NDArray[np.str_]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.states)

    def frames(self, size: int | tuple[int, int] = 112) -> NDArray[np.uint8]:
        """``(N, H, W, 3)`` uint8 goal frames, each drawn with its own embodiment."""
        renderer = get_renderer(SceneStyle(), size)
        out = np.empty((len(self), renderer.height, renderer.width, 3), np.uint8)
        for name in np.unique(self.embodiments):
            mask = self.embodiments == name
            out[mask] = get_renderer(SceneStyle(embodiment=str(name)), size).render_batch(self.states[mask])
        return out


def goal_set(expert_episodes: EpisodeSet, *, held_out: str, per_embodiment: int = 800) -> GoalSet:
    """The final states of successful expert demos, at most ``per_embodiment`` per embodiment, in order."""
    _check_no_leak(expert_episodes, held_out)
    states, names = [], []
    for emb in expert_episodes.embodiments:
        chosen = [e for e in expert_episodes.where([emb]) if e.final_blocks == 3][:per_embodiment]
        states += [e.states[-1] for e in chosen]
        names += [emb] * len(chosen)
    params = {
        "labeler": "goal_set",
        "per_embodiment": per_embodiment,
        "held_out": held_out,
        "embodiments": list(expert_episodes.embodiments),
        "source": expert_episodes[0].dataset_id,
    }
    return GoalSet(np.array(states), np.array(names), params)
