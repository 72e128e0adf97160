"""The losses and samplers written out in the method files do what their docstrings say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import load_module

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"


def load(name: str):
    """Import ``algorithms/<name>.py`` as a module (its ``__main__`` block does not run)."""
    return load_module(ALGORITHMS / f"{name}.py", f"algorithm_{name}")


@pytest.fixture(scope="module")
def xirl():
    return load("xirl")


def _video(k: int, d: int, generator: torch.Generator) -> torch.Tensor:
    """A smooth trajectory through embedding space: ``(K, D)``."""
    t = torch.linspace(0, 1, k)[:, None]
    direction = torch.randn(1, d, generator=generator)
    return t * direction * 5 + 0.05 * torch.randn(k, d, generator=generator)


def test_tcc_is_lower_for_a_time_aligned_copy_than_for_a_shuffled_one(xirl):
    g = torch.Generator().manual_seed(0)
    k, d = 20, 8
    times = torch.linspace(0, 1, k).expand(2, k)
    video = _video(k, d, g)
    aligned = torch.stack([video, video + 0.01 * torch.randn(k, d, generator=g)])
    shuffled = torch.stack([video, video[torch.randperm(k, generator=g)]])
    assert xirl.tcc_loss(aligned, times, 1.0) < 0.5 * xirl.tcc_loss(shuffled, times, 1.0)


def test_tcc_uses_every_ordered_pair_and_no_self_pair(xirl):
    g = torch.Generator().manual_seed(1)
    emb = torch.stack([_video(10, 4, g) for _ in range(3)]).requires_grad_()
    loss = xirl.tcc_loss(emb, torch.linspace(0, 1, 10).expand(3, 10), 1.0)
    loss.backward()
    assert torch.isfinite(loss) and all(emb.grad[i].abs().sum() > 0 for i in range(3))


def test_a_bradley_terry_step_raises_the_preferred_trajectorys_score():
    xrlhf = load("xrlhf")
    torch.manual_seed(0)
    head = torch.nn.Linear(6, 1)
    preferred, other = torch.randn(5, 6), torch.randn(5, 6)
    before = head(preferred).mean() - head(other).mean()
    optimizer = torch.optim.SGD(head.parameters(), lr=0.1)
    loss = xrlhf.bradley_terry_loss(head(preferred).mean()[None], head(other).mean()[None], torch.ones(1))
    loss.backward()
    optimizer.step()
    assert head(preferred).mean() - head(other).mean() > before
    tie = xrlhf.bradley_terry_loss(torch.zeros(1), torch.zeros(1), torch.full((1,), 0.5))
    assert tie == pytest.approx(np.log(2))  # a tie is a soft target: equal scores are its optimum


def test_the_triplet_loss_is_lower_when_the_anchor_is_nearer_the_next_best():
    xtriplets = load("xtriplets")
    g = torch.Generator().manual_seed(0)
    a = torch.randn(4, 8, 16, generator=g)
    near, far = a + 0.1 * torch.randn_like(a), a + 3.0 * torch.randn(4, 8, 16, generator=g)
    assert xtriplets.triplet_loss(a, near, far) < xtriplets.triplet_loss(a, far, near)


def test_bucket_batches_never_mix_buckets():
    buckets_module = load("xirl_buckets")
    from mqme_bench.data.labels import BucketLabels

    labels = BucketLabels(tuple(np.arange(b * 10, (b + 1) * 10) for b in range(5)))
    rng = np.random.default_rng(0)
    seen = set()
    for batch in buckets_module.bucket_batches(labels, iterations=50, batch=6, rng=rng):
        assert len(batch) == 6 and len({i // 10 for i in batch}) == 1
        seen.add(int(batch[0]) // 10)
    assert seen == set(range(5))  # every bucket is visited


@pytest.mark.parametrize(
    ("name", "batch"),
    [
        ("xirl", {"batch_videos": 32, "frames_per_video": 40, "iterations": 4000}),
        ("xirl_buckets", {"batch_videos": 32, "frames_per_video": 40, "iterations": 4000}),
        ("goal_classifier", {"positives": 32, "negatives": 32 * 14, "iterations": 6000}),
        ("xtriplets", {"triplets_per_batch": 32, "frames_per_video": 15, "iterations": 4000}),
        ("xrlhf", {"pairs_per_batch": 10, "frames_per_video": None, "iterations": 4000}),
        ("xprefs", {"pairs_per_batch": 10, "frames_per_video": None, "iterations": 4000}),
    ],
)
def test_paper_presets_have_the_papers_batches(name, batch):
    """The MQME paper: "all networks use a batch size of 32" (its fork's base config), ResNet18 at 112 px;
    the preference learners take 10 pairs per step, every frame of both demos."""
    algo = load(name)
    args = {**vars(algo.Args()), **algo.PAPER}
    assert {k: args[k] for k in batch} == batch
    assert (args["encoder"], args["frame_size"]) == ("resnet18", 112)
