"""How well a reward ranks held-out demonstrations, without RL (the paper's Table 1), and score normalisation.

A reward here is a batched callable from frames ``(N, H, W, 3)`` uint8 to rewards ``(N,)``.
For an episode of ``T`` steps with world states ``s_0 .. s_T``, the reward of step ``t`` is
the reward of the *post-step* frame, ``r_hat(render(s_{t+1}))``, exactly as in the RL protocol;
the reset frame ``s_0`` earns nothing. So the predicted return sums frames ``1..T`` and the
ground-truth return is ``sum(episode.rewards)`` (the ground-truth reward of step ``t`` is the
fraction of blocks in the goal in ``s_{t+1}``).

Ties are exact float equality; every pair of episodes counts once (``i < j``). Pairs are counted,
not listed: ``O(N log^2 N)`` time and ``O(N)`` memory (20,000 episodes take milliseconds), with the
same values as comparing every pair.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mqme_bench.data.dataset import Episode
from mqme_bench.envs.render import SceneStyle, get_renderer

RewardFn = Callable[[NDArray[np.uint8]], ArrayLike]
"""A batched reward: frames ``(N, H, W, 3)`` uint8 -> rewards ``(N,)`` (any real dtype)."""
MAX_BATCH_PIXELS: Final = 256 * 112 * 112
"""Most pixels rendered for and handed to a reward at once: 256 frames of 112 x 112 (9.6 MB), fewer larger ones."""


def apply_reward(reward_fn: RewardFn, frames: NDArray[np.uint8]) -> NDArray[np.float64]:
    """``reward_fn(frames)`` as ``(N,)`` float64; ``ValueError`` if its shape is wrong or a value is not finite."""
    out = np.asarray(reward_fn(frames), dtype=np.float64)
    if out.shape != (len(frames),):
        n = len(frames)
        raise ValueError(f"the reward callable returned shape {out.shape} for {n} frames; want ({n},)")
    if not np.isfinite(out).all():
        raise ValueError("the reward callable returned NaN or inf")
    return out


def reward_frame_size(reward_fn: RewardFn, size: int | None = None) -> int:
    """The frame size in pixels ``reward_fn`` reads: its ``frame_size`` attribute, else ``size``.

    ``ValueError`` if neither says, if they disagree, or if the size is not an int >= 8: a
    reward is only ever handed frames of the size it was learned at.
    """
    own = getattr(reward_fn, "frame_size", None)
    if own is not None and size is not None and own != size:
        raise ValueError(f"the reward reads {own}-pixel frames; size={size} disagrees (leave it out)")
    chosen = own if own is not None else size
    if chosen is None:
        raise ValueError("this reward callable has no frame_size attribute: pass its frame size in pixels")
    if not isinstance(chosen, int) or isinstance(chosen, bool) or chosen < 8:
        raise ValueError(f"frame size must be an int >= 8, got {chosen!r}")
    return chosen


def _as_pair(x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"need two 1-D arrays of the same length, got shapes {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("values must be finite")
    return a, b


@dataclass(frozen=True)
class _PairCounts:
    """How the ``N (N - 1) / 2`` pairs ``i < j`` of two arrays ``a``, ``b`` compare (exact integers).

    ``concordant``/``discordant``: ordered the same/the other way by both; ``tied_a``, ``tied_b``:
    equal in ``a``, in ``b``; ``tied_both``: equal in both.
    """

    pairs: int
    concordant: int
    discordant: int
    tied_a: int
    tied_b: int
    tied_both: int


def _pair_counts(a: NDArray[np.float64], b: NDArray[np.float64]) -> _PairCounts:
    """``_PairCounts`` of two ``(N,)`` arrays: ties from group sizes, discordant pairs by counting inversions."""
    ra, rb = np.unique(a, return_inverse=True)[1], np.unique(b, return_inverse=True)[1]
    n = len(a)
    tied_a, tied_b = _tied_pairs(ra), _tied_pairs(rb)
    tied_both = _tied_pairs(ra * n + rb)
    # Sorted by a, then b: a pair in the wrong order by b is one a orders strictly and b the other way.
    discordant = _inversions(rb[np.lexsort((rb, ra))])
    pairs = n * (n - 1) // 2
    concordant = pairs - tied_a - tied_b + tied_both - discordant
    return _PairCounts(pairs, concordant, discordant, tied_a, tied_b, tied_both)


def _tied_pairs(ranks: NDArray[np.int64]) -> int:
    """Pairs with equal ``ranks``: the sum of ``t (t - 1) / 2`` over groups of size ``t``."""
    t = np.unique(ranks, return_counts=True)[1].astype(np.int64)
    return int((t * (t - 1) // 2).sum())


def _inversions(v: NDArray[np.int64]) -> int:
    """Pairs ``i < j`` with ``v[i] > v[j]`` for ``v`` of ints in ``[0, N)``: a bottom-up merge sort, ``O(N log^2 N)``.

    At each level the array is sorted within blocks of ``width``; for every element of a right
    block, the elements of its left neighbour that exceed it are counted by a binary search (an
    offset per block pair keeps all left blocks in one sorted array), then block pairs are merged.
    """
    n, count, width = len(v), 0, 1
    idx = np.arange(n)
    while width < n:
        pair, right = idx // (2 * width), (idx // width) % 2 == 1
        key = pair * n + v
        left = key[~right]
        above = np.searchsorted(left, key[right], side="right")
        end = np.searchsorted(left, (pair[right] + 1) * n, side="left")
        count += int((end - above).sum())
        v = np.sort(key) - pair * n
        width *= 2
    return count


def kendall_tau(x: ArrayLike, y: ArrayLike) -> float | None:
    """Kendall's tau-b between two ``(N,)`` arrays, in ``[-1, 1]``.

    ``(C - D) / sqrt((P - Tx) (P - Ty))`` over the ``P = N (N - 1) / 2`` pairs, where ``C`` and
    ``D`` count concordant and discordant pairs and ``Tx``, ``Ty`` the pairs tied in ``x``, in ``y``
    (a pair tied in either counts as neither concordant nor discordant). This is scipy's default
    ``kendalltau`` (which agrees to float round-off). ``None`` when undefined: fewer than 2 values,
    or all of ``x`` or all of ``y`` equal.
    """
    c = _pair_counts(*_as_pair(x, y))
    untied_x, untied_y = c.pairs - c.tied_a, c.pairs - c.tied_b
    if untied_x == 0 or untied_y == 0:
        return None
    return float(c.concordant - c.discordant) / math.sqrt(untied_x * untied_y)


def pairwise_accuracy(truth: ArrayLike, pred: ArrayLike) -> tuple[float | None, int]:
    """Fraction of pairs that ``pred`` orders as ``truth`` does, and how many pairs were scored.

    Only pairs whose ``truth`` differs are scored (a tie has no order to agree with). A scored
    pair counts 1 if ``pred`` orders it the same way, 0 if the other way, and 1/2 if ``pred``
    ties it, so a constant ``pred`` scores 0.5, like chance. ``None`` (and 0 pairs) when every
    ``truth`` is equal.
    """
    c = _pair_counts(*_as_pair(truth, pred))
    n = c.pairs - c.tied_a
    if n == 0:
        return None, 0
    return float((c.concordant + 0.5 * (c.tied_b - c.tied_both)) / n), n


def _average_ranks(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """1-based ranks, tied values sharing the mean of their ranks."""
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    last = np.cumsum(counts)
    return (last - (counts - 1) / 2.0)[inverse]


def spearman(x: ArrayLike, y: ArrayLike) -> float | None:
    """Spearman's rank correlation (Pearson's on average ranks), in ``[-1, 1]``; ``None`` if either is constant."""
    a, b = _as_pair(x, y)
    if len(a) < 2 or np.all(a == a[0]) or np.all(b == b[0]):
        return None
    ra, rb = _average_ranks(a), _average_ranks(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float(np.dot(ra, rb) / math.sqrt(np.dot(ra, ra) * np.dot(rb, rb)))


def default_style(episode: Episode) -> SceneStyle:
    """The scene the datasets are drawn in: the episode's embodiment, the default colours and shapes."""
    return SceneStyle(embodiment=episode.embodiment)


def recoloured_style(seed: int = 0) -> Callable[[Episode], SceneStyle]:
    """Styles with random debris and goal colours, drawn per episode from ``default_rng([seed, episode_id])``.

    The stress test of a reward: the same world states in another palette (as the env's
    ``random_colors=True`` draws it), so a reward that reads the task, not the colours, keeps its rank.
    """
    from mqme_bench.envs.geometry import COLOR_NAMES, NUM_DEBRIS

    def style(episode: Episode) -> SceneStyle:
        rng = np.random.default_rng([seed, episode.episode_id])
        goal = COLOR_NAMES[int(rng.integers(len(COLOR_NAMES)))]
        debris = tuple(COLOR_NAMES[int(i)] for i in rng.integers(len(COLOR_NAMES), size=NUM_DEBRIS))
        return SceneStyle(embodiment=episode.embodiment, debris_colors=debris, goal_color=goal)

    return style


def predict_rewards(
    reward_fn: RewardFn,
    episodes: Sequence[Episode],
    size: int | None = None,
    batch: int = 256,
    style: Callable[[Episode], SceneStyle] = default_style,
) -> list[NDArray[np.float64]]:
    """Per episode, the predicted reward of each step, ``(T,)`` float64: ``reward_fn`` of post-step frames ``1..T``.

    Frames are rendered from the world states at the reward's frame size (``reward_frame_size``:
    its ``frame_size`` attribute, else ``size``) with the environment's renderer in each episode's
    ``style(episode)`` (default: the datasets' scene), and handed to ``reward_fn`` ``batch`` at a
    time (fewer where ``batch`` frames would exceed ``MAX_BATCH_PIXELS``), across episode boundaries.
    """
    size = reward_frame_size(reward_fn, size)
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    batch = max(1, min(batch, MAX_BATCH_PIXELS // size**2))
    out: list[NDArray[np.float64]] = [np.empty(0)] * len(episodes)
    by_style: dict[SceneStyle, list[int]] = {}
    for k, e in enumerate(episodes):
        by_style.setdefault(style(e), []).append(k)
    for scene, members in by_style.items():
        renderer = get_renderer(scene, size)
        states = np.concatenate([episodes[k].states[1:] for k in members])
        rewards = np.empty(len(states))
        for lo in range(0, len(states), batch):
            rewards[lo : lo + batch] = apply_reward(reward_fn, renderer.render_batch(states[lo : lo + batch]))
        bounds = np.cumsum([0] + [episodes[k].length for k in members])
        for k, lo, hi in zip(members, bounds[:-1], bounds[1:]):
            out[k] = rewards[lo:hi]
    return out


@dataclass(frozen=True)
class RewardMetrics:
    """How a reward ranks a set of episodes (see the module docstring for conventions).

    Attributes:
        n_episodes: episodes scored.
        kendall_tau: tau-b between ground-truth and predicted returns; ``None`` if undefined.
        pairwise_accuracy: agreement over pairs with different ground-truth returns (a predicted
            tie counts 1/2); ``None`` if all ground-truth returns are equal.
        n_pairs: pairs scored by ``pairwise_accuracy``.
        progress_correlation: mean over episodes of Spearman's rho between the predicted reward of
            each step and the ground-truth reward (fraction of blocks in the goal) of that step,
            over episodes where both vary; ``None`` if there are none.
        n_progress_episodes: episodes averaged into ``progress_correlation``.
        frame_size: frame size in pixels the reward was given (0: it read world states, not frames).
    """

    n_episodes: int
    kendall_tau: float | None
    pairwise_accuracy: float | None
    n_pairs: int
    progress_correlation: float | None
    n_progress_episodes: int
    frame_size: int


def reward_metrics(
    reward_fn: RewardFn,
    episodes: Sequence[Episode],
    size: int | None = None,
    batch: int = 256,
    style: Callable[[Episode], SceneStyle] = default_style,
) -> RewardMetrics:
    """Score ``reward_fn`` on ``episodes`` (the paper: the held-out embodiment's 400 test demos).

    Args:
        reward_fn: frames ``(N, S, S, 3)`` uint8 -> rewards ``(N,)``.
        episodes: at least 2 episodes, any embodiments.
        size: ``S`` in pixels, for a callable without a ``frame_size`` attribute (a loaded
            reward artefact has one).
        batch: frames per ``reward_fn`` call.
        style: the scene each episode is drawn in (``recoloured_style()`` for the colour stress test).
    """
    size = reward_frame_size(reward_fn, size)
    if len(episodes) < 2:
        raise ValueError(f"need at least 2 episodes to rank, got {len(episodes)}")
    return score_predictions(episodes, predict_rewards(reward_fn, episodes, size, batch, style), size)


def ground_truth_metrics(episodes: Sequence[Episode]) -> RewardMetrics:
    """The metrics of the ground-truth reward itself (Kendall's tau 1 by construction: a check of the metric)."""
    return score_predictions(episodes, [np.asarray(e.rewards, np.float64) for e in episodes], 0)


def score_predictions(
    episodes: Sequence[Episode], predicted: Sequence[NDArray[np.float64]], size: int
) -> RewardMetrics:
    """``RewardMetrics`` of per-step predicted rewards (``predicted[i]``: ``(T_i,)`` for episode ``i``)."""
    if len(episodes) < 2 or len(predicted) != len(episodes):
        raise ValueError(f"need at least 2 episodes and one prediction each, got {len(episodes)}, {len(predicted)}")
    truth = np.array([e.ground_truth_return for e in episodes])
    pred = np.array([p.sum() for p in predicted])
    accuracy, n_pairs = pairwise_accuracy(truth, pred)
    progress = [rho for e, p in zip(episodes, predicted) if (rho := spearman(p, e.rewards)) is not None]
    return RewardMetrics(
        n_episodes=len(episodes),
        kendall_tau=kendall_tau(truth, pred),
        pairwise_accuracy=accuracy,
        n_pairs=n_pairs,
        progress_correlation=float(np.mean(progress)) if progress else None,
        n_progress_episodes=len(progress),
        frame_size=size,
    )


def normalized_score(score: float, random_score: float, oracle_score: float) -> float:
    """``100 (score - random) / (oracle - random)``: 0 = the random policy, 100 = ground-truth SAC.

    All three are the same measure (e.g. the final ``eval_score``) on the same embodiment.
    """
    if oracle_score == random_score:
        raise ValueError(f"the oracle and random scores are equal ({oracle_score}); the normalisation is undefined")
    return 100.0 * (score - random_score) / (oracle_score - random_score)
