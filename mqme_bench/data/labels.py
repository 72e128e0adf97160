"""Synthetic labelers over the training embodiments: preferences, ranked triplets, quality buckets, goal sets.

Every labeler is deterministic given its seed and records its parameters in the returned labels
(``params``, with ``labeler_version``), so a results file can say exactly what a method consumed. Every
output also says how many labels it holds (``n_labels``, its docstring saying what one label is): what
``results.LabelsUsed.of`` records, never ``len()`` (the buckets of ``quality_buckets`` are a few, the
ratings behind them hundreds). Every labeler
takes the ``held_out`` embodiment and refuses episode sets that contain it: the held-out
embodiment can never appear in a training label.

No label depends on the order of the input or on where an embodiment sits in it. Episodes are
identified by ``(dataset_id, embodiment, split, episode_id)``; random draws are made over the
episodes sorted by that identity (then mapped back to input indices), and ties in quality are
broken by a per-episode random key: the sha256 of the episode's identity and the seed. Tied
episodes of different embodiments therefore rank in a random (seeded) order, never in input
order. Permuting the input changes the indices in the labels, not which episodes they name.

Quality score: ``q`` = mean ground-truth reward per step (the original code's convention; it
keeps the 50-step LongStick comparable with the 100-step embodiments). Higher is better.
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data.dataset import EpisodeSet
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.render import SceneStyle, get_renderer

# Bumped whenever a labeler's output for the same input and seed changes; recorded in ``params``.
# 2: identity-keyed draws and tie-breaks, ``pairing``, one pair set for every teacher, buckets
# drop their leftovers from the bottom.
LABELER_VERSION = 2
_PAIRINGS = ("cross", "same", "combined")
_DRAW_BLOCK = 4096  # candidate pairs drawn per call; fixed, so a shorter run's pairs are a prefix of a longer one's


class LeakageError(ValueError):
    """A labeler was handed episodes of the held-out embodiment."""


def _check_no_leak(episodes: EpisodeSet, held_out: str) -> None:
    held = get_embodiment(held_out).name
    if held in episodes.embodiments:
        raise LeakageError(f"episodes include the held-out embodiment {held!r}; label only the training embodiments")
    if len(episodes) < 2:
        raise ValueError("need at least 2 episodes to label")


_Identity = tuple[str, str, str, int]


def _identities(episodes: EpisodeSet) -> list[_Identity]:
    """Each episode's ``(dataset_id, embodiment, split, episode_id)``; ``ValueError`` if one repeats."""
    ids = [(e.dataset_id, *e.key) for e in episodes]
    if len(set(ids)) != len(ids):
        dup = next(i for i, c in Counter(ids).items() if c > 1)
        raise ValueError(f"episode {dup} appears more than once; label distinct episodes")
    return ids


def _canonical_order(ids: list[_Identity]) -> NDArray[np.int64]:
    """``(N,)`` input indices of the episodes sorted by identity."""
    return np.array(sorted(range(len(ids)), key=ids.__getitem__), np.int64)


def _tie_keys(ids: list[_Identity], seed: int) -> NDArray[np.uint64]:
    """``(N,)`` a uniform random uint64 per episode, from the sha256 of ``(seed, identity)``."""
    digests = (hashlib.sha256(repr((int(seed), i)).encode()).digest()[:8] for i in ids)
    return np.array([int.from_bytes(d, "big") for d in digests], np.uint64)


@dataclass(frozen=True)
class Teacher:
    """A synthetic teacher (B-Pref's knobs). The default is the rational oracle.

    Attributes:
        beta: Boltzmann rationality; ``inf`` always prefers the higher score, finite values prefer
            it with probability ``sigmoid(beta * (q_first - q_second))``. Equal scores are a fair coin.
        mistake_rate: probability of flipping a (non-tie) label after it is drawn.
        gamma: myopia; step t of a T-step episode weighs ``gamma ** (T - 1 - t)`` in the score
            (1.0 = the plain mean).
        tie_margin: with ``tie_margin > 0``, scores at most this far apart are a tie, labelled 0.5
            (a soft target); with 0 there are no ties.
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


def _teacher_labels(teacher: Teacher, diff: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(P,)`` labels ``p_first`` for ``(P,)`` score differences ``q_first - q_second``.

    ``u`` is ``(P, 2)`` uniforms in [0, 1): ``u[:, 0]`` draws the choice (a fair coin where the
    scores are equal), ``u[:, 1]`` the mistake. Labels are 1.0 (first preferred), 0.0 (second) or
    0.5 (a tie within ``tie_margin``, only if ``tie_margin > 0``; ties are never flipped).
    """
    if math.isinf(teacher.beta):
        p = (np.sign(diff) + 1.0) / 2.0
    else:
        p = 0.5 * (1.0 + np.tanh(0.5 * teacher.beta * diff))  # sigmoid(beta * diff), without overflow
    label = (u[:, 0] < p).astype(np.float64)
    label = np.where(u[:, 1] < teacher.mistake_rate, 1.0 - label, label)
    if teacher.tie_margin > 0:
        label = np.where(np.abs(diff) <= teacher.tie_margin, 0.5, label)
    return label


def quality_scores(episodes: EpisodeSet, gamma: float = 1.0) -> NDArray[np.float64]:
    """``(N,)`` quality of each episode: its (``gamma``-weighted) mean ground-truth reward per step."""
    out = np.empty(len(episodes))
    for i, e in enumerate(episodes):
        w = gamma ** np.arange(e.length - 1, -1, -1.0)
        out[i] = float((w * e.rewards).sum() / w.sum())
    return out


@dataclass(frozen=True)
class PreferenceLabels:
    """``P`` pairs of episodes and who is preferred.

    ``first[i]``, ``second[i]`` (``(P,)`` int64) index the labelled ``EpisodeSet``; ``p_first[i]``
    (``(P,)`` float64) is the label: 1.0 = the first is preferred, 0.0 = the second, 0.5 = a tie.
    Pairs are in random order (the preferred episode is first about half the time). ``params``
    records the labeler.
    """

    first: NDArray[np.int64]
    second: NDArray[np.int64]
    p_first: NDArray[np.float64]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.first)

    @property
    def n_labels(self) -> int:
        """Labels given: one per pair (a teacher's answer to "which of the two is better?")."""
        return len(self.first)


def _eligible_pairs(emb: NDArray[np.str_], q: NDArray[np.float64], pairing: str) -> int:
    """How many unordered pairs match ``pairing`` and differ in ``q``."""

    def pairs(groups: Counter) -> int:
        return sum(c * (c - 1) // 2 for c in groups.values())

    every, same = len(q) * (len(q) - 1) // 2, pairs(Counter(emb.tolist()))
    tied, tied_same = pairs(Counter(q.tolist())), pairs(Counter(zip(emb.tolist(), q.tolist(), strict=True)))
    if pairing == "same":
        return same - tied_same
    if pairing == "cross":
        return (every - same) - (tied - tied_same)
    return every - tied


def preference_pairs(
    episodes: EpisodeSet,
    *,
    held_out: str,
    n_pairs: int = 5000,
    seed: int = 0,
    pairing: Literal["cross", "same", "combined"] = "cross",
    teacher: Teacher = Teacher(),
) -> PreferenceLabels:
    """The paper's pairwise preferences: ``n_pairs`` pairs, preferred = higher mean reward per step.

    Args:
        pairing: ``"cross"`` (default): the two episodes are of different embodiments (the paper's
            cross-embodiment preferences); ``"same"``: of the same embodiment (the original code's
            same-embedding preferences); ``"combined"``: any two episodes.
        teacher: who labels the pairs; the pairs themselves do not depend on it.

    Pairs are drawn uniformly over the episodes in identity order (stream ``[seed, 0]``), without
    repeating a pair and skipping pairs whose true quality (``gamma = 1``) is exactly tied, so
    every teacher with the same seed labels the same pairs. Labels are then drawn from a separate
    stream (``[seed, 1]``): the rational oracle's are all 0 or 1; a noisy teacher gives 0.5 only
    with ``tie_margin > 0``.
    """
    _check_no_leak(episodes, held_out)
    if pairing not in _PAIRINGS:
        raise ValueError(f"unknown pairing {pairing!r}; choose one of {list(_PAIRINGS)}")
    canon = _canonical_order(_identities(episodes))
    true_q = quality_scores(episodes)
    emb = np.array([e.embodiment for e in episodes])
    n = len(episodes)
    available = _eligible_pairs(emb, true_q, pairing)
    if available < n_pairs:
        raise ValueError(
            f"cannot draw {n_pairs} distinct {pairing} pairs of unequal q from {n} episodes: there are {available}"
        )
    pair_rng = np.random.default_rng([seed, 0])
    pairs: list[tuple[int, int]] = []
    seen: set[tuple[int, int]] = set()
    while len(pairs) < n_pairs:
        for i, j in canon[pair_rng.integers(n, size=(_DRAW_BLOCK, 2))].tolist():
            if i == j or true_q[i] == true_q[j] or (min(i, j), max(i, j)) in seen:
                continue
            if (pairing == "cross" and emb[i] == emb[j]) or (pairing == "same" and emb[i] != emb[j]):
                continue
            seen.add((min(i, j), max(i, j)))
            pairs.append((i, j))
            if len(pairs) == n_pairs:
                break
    drawn = np.array(pairs, np.int64).reshape(n_pairs, 2)
    first, second = drawn[:, 0].copy(), drawn[:, 1].copy()
    q = true_q if teacher.gamma == 1.0 else quality_scores(episodes, teacher.gamma)
    labels = _teacher_labels(teacher, q[first] - q[second], np.random.default_rng([seed, 1]).random((n_pairs, 2)))
    params = {
        "labeler": "preference_pairs",
        "labeler_version": LABELER_VERSION,
        "n_pairs": n_pairs,
        "seed": seed,
        "pairing": pairing,
        "teacher": asdict(teacher),
        "held_out": held_out,
        "embodiments": list(episodes.embodiments),
        "score": "mean ground-truth reward per step",
    }
    return PreferenceLabels(first, second, labels, params)


@dataclass(frozen=True)
class TripletLabels:
    """``T`` ranked triplets ``best >= middle >= worst`` by quality: ``(T,)`` int64 indices into the labelled set."""

    best: NDArray[np.int64]
    middle: NDArray[np.int64]
    worst: NDArray[np.int64]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.best)

    @property
    def n_labels(self) -> int:
        """Labels given: one per triplet (a ranking of its three episodes)."""
        return len(self.best)


def ranked_triplets(episodes: EpisodeSet, *, held_out: str, n_triplets: int, seed: int = 0) -> TripletLabels:
    """``n_triplets`` triplets of three distinct episodes, each sorted by quality, highest first.

    As in XTriplets, members are drawn uniformly (over the episodes in identity order) with
    replacement across triplets, so a triplet may contain ties; tied members are ordered by their
    seeded random tie keys (the same keys as ``quality_buckets`` with this seed), not by position.
    """
    _check_no_leak(episodes, held_out)
    ids = _identities(episodes)
    canon = _canonical_order(ids)
    rng = np.random.default_rng(seed)
    q = quality_scores(episodes)
    tie = _tie_keys(ids, seed)
    rows = np.empty((n_triplets, 3), np.int64)
    for t in range(n_triplets):
        idx = canon[rng.choice(len(episodes), size=3, replace=False)]
        rows[t] = sorted(idx.tolist(), key=lambda i: (-q[i], tie[i]))
    params = {
        "labeler": "ranked_triplets",
        "labeler_version": LABELER_VERSION,
        "n_triplets": n_triplets,
        "seed": seed,
        "held_out": held_out,
        "embodiments": list(episodes.embodiments),
        "score": "mean ground-truth reward per step",
    }
    return TripletLabels(rows[:, 0], rows[:, 1], rows[:, 2], params)


@dataclass(frozen=True)
class BucketLabels(Sequence):
    """Ordinal quality buckets: ``buckets[b]`` indexes the labelled ``EpisodeSet``, bucket 0 the lowest quality.

    A sequence of its buckets (``labels[b]``, ``len(labels)`` buckets); ``n_labels`` episodes
    were given a bucket (the human-effort count: one ordinal rating each), not ``len(labels)``.
    """

    buckets: tuple[NDArray[np.int64], ...]
    params: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.buckets)

    def __getitem__(self, b):
        return self.buckets[b]

    @property
    def n_labels(self) -> int:
        """Labels given: one per episode put in a bucket (an ordinal quality rating), summed over the buckets."""
        return sum(len(b) for b in self.buckets)

    @property
    def n_labelled(self) -> int:
        """``n_labels``, by the name method files recorded it with before ``LabelsUsed.of`` read ``n_labels``."""
        return self.n_labels


def quality_buckets(
    episodes: EpisodeSet,
    *,
    held_out: str,
    n_buckets: int | None = None,
    bucket_size: int | None = None,
    seed: int = 0,
) -> BucketLabels:
    """Episodes sorted by quality (ascending, embodiments pooled) cut into contiguous buckets.

    Give exactly one of ``n_buckets`` (the original code's quantile buckets: ``N // n_buckets``
    episodes each) or ``bucket_size`` (the paper's buckets: 600 training episodes with size 32
    give 18 buckets). Equal qualities are ordered by seeded random tie keys (the same keys as
    ``ranked_triplets`` with this seed), so tied episodes of different embodiments mix at random.
    The ``N mod size`` episodes left over are dropped from the bottom, the lowest-quality end
    (at random among its ties): the best demos are always kept.

    Returns:
        ``BucketLabels``: one ``(size,)`` int64 array of indices into ``episodes`` per bucket,
        lowest quality first, and the labeler's ``params``.
    """
    _check_no_leak(episodes, held_out)
    if (n_buckets is None) == (bucket_size is None):
        raise ValueError("give exactly one of n_buckets or bucket_size")
    n = len(episodes)
    size = n // n_buckets if n_buckets else int(bucket_size)  # type: ignore[arg-type]
    count = n_buckets if n_buckets else n // size
    if size < 1 or count < 1:
        raise ValueError(f"cannot make buckets of {size} from {n} episodes")
    order = np.lexsort((_tie_keys(_identities(episodes), seed), quality_scores(episodes))).astype(np.int64)
    kept = order[n - count * size :]
    params = {
        "labeler": "quality_buckets",
        "labeler_version": LABELER_VERSION,
        "n_buckets": count,
        "bucket_size": size,
        "seed": seed,
        "held_out": held_out,
        "embodiments": list(episodes.embodiments),
        "score": "mean ground-truth reward per step",
    }
    return BucketLabels(tuple(kept[b * size : (b + 1) * size] for b in range(count)), params)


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

    @property
    def n_labels(self) -> int:
        """Labels given: one per goal state (a successful expert demo's final state, marked as a goal)."""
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
    """The final states of successful expert demos, at most ``per_embodiment`` per embodiment.

    Demos are taken in identity order (dataset, embodiment, split, episode id), so the set and
    its row order do not depend on the input order.
    """
    _check_no_leak(expert_episodes, held_out)
    states: list[NDArray[np.float64]] = []
    names: list[str] = []
    taken: Counter[str] = Counter()
    for i in _canonical_order(_identities(expert_episodes)).tolist():
        e = expert_episodes[i]
        if e.final_blocks == 3 and taken[e.embodiment] < per_embodiment:
            taken[e.embodiment] += 1
            states.append(e.states[-1])
            names.append(e.embodiment)
    params = {
        "labeler": "goal_set",
        "labeler_version": LABELER_VERSION,
        "per_embodiment": per_embodiment,
        "held_out": held_out,
        "embodiments": list(expert_episodes.embodiments),
        "source": expert_episodes[0].dataset_id,
    }
    return GoalSet(np.array(states), np.array(names), params)
