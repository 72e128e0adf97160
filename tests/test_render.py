"""The renderer: one function for env and datasets, batched, deterministic, and close to the original's look."""

from __future__ import annotations

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from conftest import DATA

import mqme_bench
from mqme_bench.envs.render import BACKGROUND, SceneStyle, get_renderer, to_bytes

FRAMES = DATA / "xmagical-frames"


def _random_states(env_id: str, n: int = 64, **kwargs) -> tuple[np.ndarray, SceneStyle]:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    states = []
    for _ in range(n):
        states.append(env.step(env.action_space.sample())[4]["world_state"])
    return np.array(states), env.unwrapped.style


@pytest.mark.parametrize("view", ["allo", "ego"])
@pytest.mark.parametrize("obs_type", ["pixels", "state"])
def test_render_equals_render_states_of_the_world_state(env_id, view, obs_type):
    env = gym.make(env_id, obs_type=obs_type, view=view, random_shapes=True, random_colors=True)
    obs, info = env.reset(seed=3)
    for _ in range(5):
        obs, _, _, _, info = env.step(env.action_space.sample())
    frame = env.render()
    if obs_type == "pixels":
        np.testing.assert_array_equal(obs, frame)
    from_state = mqme_bench.render_states(info["world_state"], style=env.unwrapped.style)
    np.testing.assert_array_equal(from_state[0], frame)


def test_batched_rendering_equals_one_frame_at_a_time(env_id):
    states, style = _random_states(env_id, random_shapes=True)
    renderer = get_renderer(style, 112)
    batch = renderer.render_batch(states)
    singles = np.stack([renderer.render(s) for s in states])
    np.testing.assert_array_equal(batch, singles)
    np.testing.assert_array_equal(batch, renderer.render_batch(states))


@pytest.mark.parametrize("size", [112, 384, (96, 128)])
def test_frames_have_the_requested_size(size):
    env = gym.make("MQME-Sweep-MediumStick-v0", obs_type="pixels", render_size=size)
    obs, _ = env.reset(seed=0)
    h, w = (size, size) if isinstance(size, int) else size
    assert obs.shape == (h, w, 3) and obs.dtype == np.uint8
    assert obs in env.observation_space


def test_state_mode_draws_no_frame_until_asked(monkeypatch):
    env = gym.make("MQME-Sweep-MediumStick-v0", obs_type="state")
    calls = []
    draw = mqme_bench.Renderer.render
    monkeypatch.setattr(mqme_bench.Renderer, "render", lambda self, s: calls.append(s) or draw(self, s))
    env.reset(seed=0)
    for _ in range(10):
        env.step(env.action_space.sample())
    assert calls == []
    env.render()
    assert len(calls) == 1


@pytest.mark.parametrize("size", [112, 384])
@pytest.mark.parametrize("embodiment", ["gripper", "shortstick", "mediumstick", "longstick"])
def test_demo_reset_frame_looks_like_the_originals(embodiment, size):
    env = gym.make(mqme_bench.get_embodiment(embodiment).env_id, layout="demo", render_size=size)
    env.reset(seed=0)
    ours = env.render().astype(int)
    theirs = iio.imread(FRAMES / f"{embodiment}_allo_demo_reset_{size}.png")[..., :3].astype(int)
    assert ours.shape == theirs.shape
    # Anti-aliased edges and sub-pixel placement differ; the picture must not.
    assert np.abs(ours - theirs).mean() < 2.5
    assert (np.abs(ours - theirs).max(axis=2) > 60).mean() < 0.01


@pytest.mark.parametrize("embodiment", ["gripper", "mediumstick"])
def test_ego_view_looks_like_the_originals(embodiment):
    env = gym.make(mqme_bench.get_embodiment(embodiment).env_id, layout="demo", render_size=384, view="ego")
    env.reset(seed=0)
    theirs = iio.imread(FRAMES / f"{embodiment}_ego_demo_reset_384.png")[..., :3].astype(int)
    assert np.abs(env.render().astype(int) - theirs).mean() < 2.5


def test_colours_are_the_originals():
    frame = get_renderer(SceneStyle(), 384).render(
        gym.make("MQME-Sweep-MediumStick-v0").reset(seed=0)[1]["world_state"]
    )
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    for rgb in [(255, 255, 255), (250, 190, 209), (245, 129, 165), (162, 163, 175), to_bytes(BACKGROUND)]:
        assert rgb in colours
    assert to_bytes(BACKGROUND) == (231, 231, 234)


def test_a_forked_child_renders_the_same_frames():
    import os

    states, style = _random_states("MQME-Sweep-MediumStick-v0", n=16)
    parent = get_renderer(style, 112).render_batch(states)
    pid = os.fork()
    if pid == 0:  # the child: numba's OpenMP layer would abort a parallel kernel here
        ok = np.array_equal(get_renderer(style, 112).render_batch(states), parent)
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_the_renderer_cache_stays_bounded_however_many_styles_are_drawn():
    from mqme_bench.envs import render

    env = gym.make("MQME-Sweep-ShortStick-v0", obs_type="pixels", random_colors=True, random_shapes=True)
    for seed in range(3 * render.CACHE_SIZE):
        env.reset(seed=seed)
    assert len(render._CACHE) <= render.CACHE_SIZE
    style = env.unwrapped.style
    assert render.get_renderer(style, 112) is render.get_renderer(style, 112)  # the last used is kept
