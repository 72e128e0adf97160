"""X-RLHF-Robust's own pieces: a training palette disjoint from the stress test's, its losses, its scaled reward."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import load_module

from mqme_bench.envs.geometry import COLOR_NAMES, DEBRIS_SHAPES
from mqme_bench.envs.render import SceneStyle, base_color, render_states
from mqme_bench.metrics import recoloured_style

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"


@pytest.fixture(scope="module")
def robust():
    return load_module(ALGORITHMS / "xrlhf_robust.py", "algorithm_xrlhf_robust")


def test_the_training_palette_never_comes_near_a_colour_the_recoloured_stress_set_draws(robust):
    rng = np.random.default_rng(0)
    own = np.array([base_color(robust.own_palette_colour(rng)) for _ in range(5000)])
    named = np.array([base_color(c) for c in COLOR_NAMES])
    distances = np.linalg.norm(own[:, None] - named[None], axis=2)
    assert distances.min() >= robust.PALETTE_MARGIN
    stress_colours = set()
    style_of = recoloured_style(0)
    for episode_id in range(200):
        style = style_of(type("E", (), {"episode_id": episode_id, "embodiment": "mediumstick"})())
        stress_colours |= {style.goal_color, *style.debris_colors}
    assert stress_colours <= set(COLOR_NAMES)  # the stress set draws only named colours


def test_random_styles_are_valid_scenes_in_own_colours_and_any_shape(robust):
    rng = np.random.default_rng(1)
    styles = [robust.random_style("gripper", rng, shapes=True) for _ in range(50)]
    assert all(isinstance(s, SceneStyle) for s in styles)
    assert {shape for s in styles for shape in s.debris_shapes} == set(DEBRIS_SHAPES)
    assert not {c for s in styles for c in (s.goal_color, *s.debris_colors)} & set(COLOR_NAMES)
    squares = robust.random_style("gripper", rng, shapes=False)
    assert squares.debris_shapes == ("square",) * 3


def test_a_hex_colour_draws_the_scene_in_that_colour():
    env = gym.make("MQME-Sweep-MediumStick-v0")
    state = env.reset(seed=0)[1]["world_state"][None]
    default = render_states(state, "mediumstick", size=64)
    own = render_states(state, style=SceneStyle("mediumstick", debris_colors=("#102030",) * 3), size=64)
    changed = np.any(default != own, axis=-1)
    assert changed.any() and (own[changed] == (0x10, 0x20, 0x30)).all(axis=-1).any()
    with pytest.raises(ValueError, match="'#rrggbb'"):
        SceneStyle("mediumstick", goal_color="#12345")


def test_consistency_is_zero_for_equal_views_and_scale_free(robust):
    a = torch.randn(64)
    assert robust.consistency_loss(a, a.clone()).item() == 0.0
    b = a + 0.1 * torch.randn(64)
    assert robust.consistency_loss(10 * a, 10 * b).item() == pytest.approx(robust.consistency_loss(a, b).item(), 1e-4)


def test_the_ranking_term_prefers_increasing_rewards_and_ignores_zero_weight_clips(robust):
    up, down = torch.arange(8.0)[None], torch.arange(8.0).flip(0)[None]
    one = torch.ones(1)
    assert robust.ranking_loss(up, one) < robust.ranking_loss(down, one)
    both = torch.cat([up, down])
    assert robust.ranking_loss(both, torch.tensor([1.0, 0.0])) == pytest.approx(robust.ranking_loss(up, one).item())


def test_win_rates_count_ties_as_half_and_unseen_demos_as_even(robust):
    from mqme_bench.data import PreferenceLabels

    prefs = PreferenceLabels(np.array([0, 1, 0]), np.array([1, 2, 2]), np.array([1.0, 0.5, 0.0]))
    np.testing.assert_allclose(robust.win_rates(prefs, 4), [0.5, 0.25, 0.75, 0.5])


def test_the_scaled_reward_maps_offset_and_width_affinely(robust):
    head = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.LazyLinear(1))
    frames = torch.randint(0, 256, (5, 16, 16, 3), dtype=torch.uint8)
    raw = robust.ScaledReward(head)(frames.float())
    scaled = robust.ScaledReward(head, offset=2.0, width=4.0)(frames.float())
    torch.testing.assert_close(scaled, (raw - 2.0) / 4.0)


def test_grey_frames_carry_luminance_in_every_channel(robust):
    frames = torch.tensor([[[[255, 0, 0], [0, 0, 255]]]], dtype=torch.uint8)
    grey = robust.Grey()(frames)
    assert grey.shape == frames.shape
    torch.testing.assert_close(grey[0, 0, :, 0], torch.tensor([0.299 * 255, 0.114 * 255]))
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
