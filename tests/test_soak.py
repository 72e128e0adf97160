"""Soak: 4,000 resets with random shapes and colours at 384 px keep memory flat (the renderer cache is bounded).

Every reset draws a new style, so from the 64th on every reset would add a renderer to an unbounded cache:
the 2,000 resets measured, 30 times the cache's size, would grow it by 800 MB.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench  # noqa: F401 - registers the environments
from mqme_bench.envs import render

RESETS = 4_000


def rss_mb() -> float:
    """Resident set size of this process in MB (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads RSS from /proc")
def test_rss_stays_flat_over_thousands_of_resets_of_new_styles():
    env = gym.make("MQME-Sweep-MediumStick-v0", obs_type="pixels", render_size=384, random_shapes=True,
                   random_colors=True)  # fmt: skip
    samples = {}
    for seed in range(RESETS):
        obs, _ = env.reset(seed=seed)  # every seed draws a new style: a new renderer if nothing were evicted
        assert obs.shape[-1] == 3 and obs.dtype == np.uint8
        if seed + 1 in (1_000, 2_000, RESETS):
            samples[seed + 1] = rss_mb()
    env.close()
    assert len(render._CACHE) <= render.CACHE_SIZE
    # Unbounded, the cache grew about 0.4 MB per new style at 384 px: 800 MB more between 2,000 and 4,000.
    growth = samples[RESETS] - samples[2_000]
    assert growth < 64, f"RSS grew {growth:.0f} MB from 2,000 to {RESETS:,} resets: {samples}"
