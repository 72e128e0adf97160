"""The gymnasium face of SweepToTop: spaces, observation types, ground-truth reward, info."""

from __future__ import annotations

import inspect
from typing import Any, Final

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from numpy.typing import NDArray

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import DYNAMICS_RANGES, EMBODIMENTS, Dynamics, get_embodiment
from mqme_bench.envs.render import SceneStyle, get_renderer
from mqme_bench.envs.world import CONTROL_HZ, Scene, World, as_real, check_world_state, state_observation

OBS_TYPES: Final = ("state", "pixels", "state_pixels")
LAYOUTS: Final = ("random", "demo")
POSITION_BOUND: Final = 1.2  # arena half-size 1.1 plus what contacts can press a body past it


class SweepEnv(gym.Env):
    """
    ## Description
    A top-down 2-D pushing task ported from X-MAGICAL's *SweepToTop*: one robot must sweep
    three debris blocks into the goal zone, a band along the top of a 2.2 x 2.2 arena.
    Four embodiments share the task (``Gripper``, ``ShortStick``, ``MediumStick``,
    ``LongStick``); they differ in body shape, mass distribution and, for the gripper, a
    pair of motorised fingers. Physics is pymunk at 8 Hz control with 10 sub-steps of
    12.5 ms and 10 solver iterations.

    ## Action Space
    ``Box(-1, 1, (2,), float32)`` for sticks, ``(3,)`` for the gripper:

    | index | meaning | effect |
    |---|---|---|
    | 0 | forward speed | target speed ``clip(a0, -0.8, 0.8)`` units/s along the body's +y |
    | 1 | turn | heading target ``clip(a1, -1.5, 1.5)`` rad ahead; turn rate saturates at 2.5 rad/s |
    | 2 | grip (gripper) | finger target ``clip(pi/8 - a2, 0, pi/8)``: a2 <= 0 open, a2 >= 0.393 closed |

    Out-of-range actions are not rejected: they are clipped exactly as the original does
    (the table above), so a0 = 5 drives at 0.8 units/s. NaN or inf raise ``ValueError``, as do
    actions that are not real numbers (ints or floats of any width): strings, complex, bool,
    object and masked arrays.

    ## Observation Space
    ``obs_type="state"`` (default): ``Box(float32)`` of 16 (17 for the gripper), the
    original's layout, world frame:

    | index | content |
    |---|---|
    | 0-1 | robot x, y (world units) |
    | 2-7 | debris 1..3 x, y |
    | 8-9 | cos, sin of the robot heading |
    | 10-12 | robot-to-debris distances / 2.8284 |
    | 13-15 | ``abs(1 - y)`` of each debris / 2.8284 |
    | 16 | finger width in [0, 1] (gripper only; 1 = open) |

    ``obs_type="pixels"``: ``Box(0, 255, (H, W, 3), uint8)``, default 112 x 112.
    ``obs_type="state_pixels"``: ``Dict(state=..., pixels=...)``.

    ## Rewards
    Sparse, at every step: the fraction of debris whose bounding box lies fully inside the
    goal's (0, 1/3, 2/3 or 1). Episode return is in [0, 100] ([0, 50] for LongStick).
    ``dense_reward=True`` gives the original's unused dense shaping instead.

    ## Starting State
    Robot at (0, -0.6) facing up. ``layout="random"`` (default, the original's TestLayout that
    XIRL trained on): the three debris share one y ~ U(-0.1, 0.5) and take three of the
    x-slots {-0.8, -0.32, 0.16, 0.64}. ``layout="demo"``: debris at (-0.5, 0), (0, 0), (0.5, 0).
    ``reset(seed=s, options={"world_state": w})`` starts from the poses of a ``(20,)`` world
    state ``w`` instead (at rest; the seed still draws the scene: shapes, colours, dynamics);
    ``w`` is checked (shape, finite, bodies inside the arena, no fingers on a stick). Any other
    option is refused.

    ## Copying
    ``copy.deepcopy(env)`` and ``pickle`` work at any time, and the copy steps exactly as the
    original (the same observations, rewards and infos, bit for bit, under the same actions): it
    rebuilds its world by replaying the episode from its reset (``World.replay``), since pymunk
    does not copy Chipmunk's contact caches. A copy thus costs about one step's time per step
    played so far (at most 100).

    ## Episode End
    Truncation only, after 100 steps (50 for LongStick), by the registered ``TimeLimit``.

    ## Info
    ``blocks_in_goal`` (int), ``eval_score`` (``blocks_in_goal / 3``: the original's per-step
    ``eval_score``), ``success`` (all three in), ``world_state`` (``(20,)`` float64 body poses
    that determine the frame; see ``geometry``). The episode's shapes and colours are
    ``env.unwrapped.style``.

    ## Arguments
    ``gymnasium.make("MQME-Sweep-MediumStick-v0", obs_type="state", render_size=112,
    view="allo", layout="random", random_shapes=False, random_colors=False,
    random_dynamics=False, dense_reward=False, render_mode="rgb_array")``.
    The original's variants map to: Demo = ``layout="demo"``; TestLayout = default;
    TestShape / TestColor / TestDynamics = ``layout="demo"`` plus the matching flag;
    TestAll = all three flags with ``layout="random"``.

    ## Registered Configurations
    ``MQME-Sweep-Gripper-v0``, ``MQME-Sweep-ShortStick-v0``, ``MQME-Sweep-MediumStick-v0``,
    ``MQME-Sweep-LongStick-v0``. Each id fixes its embodiment (and its episode length):
    ``gymnasium.make("MQME-Sweep-LongStick-v0", embodiment="gripper")`` is refused.

    ## Version History
    * v0: initial port of X-MAGICAL 0.0.4 SweepToTop to pymunk 7 and gymnasium 1.x.
    """

    metadata: Final = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}  # type: ignore[misc]
    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        """The registration this env was made from (``gymnasium.make`` sets it; checked against the embodiment)."""
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        registered = next((e for e in EMBODIMENTS.values() if spec is not None and e.env_id == spec.id), None)
        if registered is not None and spec is not None and registered.name != self.embodiment.name:
            raise ValueError(
                f"{spec.id} is the {registered.name} environment; embodiment={self.embodiment.name!r} would build "
                f"another embodiment under its id (and its {registered.max_episode_steps}-step limit): "
                f"use gymnasium.make({self.embodiment.env_id!r})"
            )
        self._spec = spec

    def __init__(
        self,
        embodiment: str = "mediumstick",
        obs_type: str = "state",
        render_size: int | tuple[int, int] = 112,
        view: str = "allo",
        layout: str = "random",
        random_shapes: bool = False,
        random_colors: bool = False,
        random_dynamics: bool = False,
        dense_reward: bool = False,
        render_mode: str | None = "rgb_array",
        **unknown: Any,
    ):
        if unknown:
            valid = [k for k in inspect.signature(SweepEnv).parameters if k != "unknown"]
            raise ValueError(f"unknown argument(s) {sorted(unknown)} for SweepEnv; valid arguments are {valid}")
        self.embodiment = get_embodiment(embodiment)
        flags = {"random_shapes": random_shapes, "random_colors": random_colors}
        flags.update(random_dynamics=random_dynamics, dense_reward=dense_reward)
        for name, value in flags.items():
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}")
        for name, choice, choices in (("obs_type", obs_type, OBS_TYPES), ("layout", layout, LAYOUTS)):
            if choice not in choices:
                raise ValueError(f"unknown {name} {choice!r}; choose one of {list(choices)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; choose None or 'rgb_array'")
        self.obs_type = obs_type
        self.layout = layout
        self.random_shapes = random_shapes
        self.random_colors = random_colors
        self.random_dynamics = random_dynamics
        self.dense_reward = dense_reward
        self.render_mode = render_mode
        self.view = view
        self.render_size = render_size
        probe = get_renderer(SceneStyle(embodiment=self.embodiment.name, view=view), render_size)
        self._frame_shape = (probe.height, probe.width, 3)

        dim = self.embodiment.action_dim
        self.action_space: spaces.Box = spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self.observation_space = self._observation_space()
        self._world: World | None = None
        self._state: NDArray[np.float64] | None = None
        self._style: SceneStyle | None = None

    def _observation_space(self) -> spaces.Space:
        n = self.embodiment.state_dim
        low = np.full(n, -POSITION_BOUND, np.float32)
        high = np.full(n, POSITION_BOUND, np.float32)
        low[8:10], high[8:10] = -1.0, 1.0
        low[10:], high[10:] = 0.0, 1.2  # distances / D_MAX; the finger width is in [0, 1]
        if self.embodiment.is_gripper:
            high[16] = 1.0
        state = spaces.Box(low, high, dtype=np.float32)
        pixels = spaces.Box(0, 255, self._frame_shape, np.uint8)
        if self.obs_type == "state":
            return state
        if self.obs_type == "pixels":
            return pixels
        return spaces.Dict({"state": state, "pixels": pixels})

    def _sample_scene(self) -> Scene:
        """Draw this episode's scene from ``np_random`` in the original's order of draws."""
        rng = self.np_random
        dynamics = Dynamics()
        if self.random_dynamics:
            dynamics = Dynamics(**{k: float(rng.uniform(*r)) for k, r in DYNAMICS_RANGES.items()})
        goal_color = "red"
        if self.random_colors:
            goal_color = g.COLOR_NAMES[rng.integers(len(g.COLOR_NAMES))]
        debris_xy: tuple[tuple[float, float], ...] = g.DEMO_DEBRIS_XY
        if self.layout == "random":
            y = float(rng.uniform(*g.RANDOM_LAYOUT_Y_RANGE))
            xs = rng.choice(g.RANDOM_LAYOUT_X_SLOTS, size=g.NUM_DEBRIS, replace=False)
            debris_xy = tuple((float(x), y) for x in xs)
        shapes: tuple[str, ...] = ("square",) * g.NUM_DEBRIS
        if self.random_shapes:
            shapes = tuple(g.DEBRIS_SHAPES[i] for i in rng.integers(len(g.DEBRIS_SHAPES), size=g.NUM_DEBRIS))
        colors: tuple[str, ...] = ("red",) * g.NUM_DEBRIS
        if self.random_colors:
            colors = tuple(g.COLOR_NAMES[i] for i in rng.integers(len(g.COLOR_NAMES), size=g.NUM_DEBRIS))
        return Scene(debris_xy, shapes, colors, goal_color, dynamics)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        options = dict(options or {})
        start = options.pop("world_state", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; the one option is 'world_state'")
        if start is not None:
            start = check_world_state(start, self.embodiment)
        super().reset(seed=seed)
        scene = self._sample_scene()
        self._world = World(self.embodiment, scene)
        if start is not None:
            self._world.set_state(start)
        self._style = SceneStyle(
            self.embodiment.name, scene.debris_shapes, scene.debris_colors, scene.goal_color, self.view
        )
        self._state = self._world.state()
        return self._observation(), self._info(self._count_in_goal())

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        a = as_real(action, "action", self.action_space.shape[0])
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        self._world.step(a)
        self._state = self._world.state()
        blocks = self._count_in_goal()
        reward = self._dense_reward() if self.dense_reward else blocks / g.NUM_DEBRIS
        return self._observation(), reward, False, False, self._info(blocks)

    def __getstate__(self) -> dict[str, Any]:
        """What ``copy.deepcopy`` and ``pickle`` keep: everything, the world as its scene and history."""
        state = dict(self.__dict__)
        world = state.pop("_world")
        state["_world"] = None if world is None else (world.scene, world.history)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        recipe = state.pop("_world")
        self.__dict__.update(state)
        self._world = None if recipe is None else World.replay(self.embodiment, *recipe)

    def _count_in_goal(self) -> int:
        assert self._state is not None and self._world is not None  # set by reset()
        return int(g.blocks_in_goal(self._state, self._world.scene.debris_shapes)[0])

    def _dense_reward(self) -> float:
        assert self._state is not None  # set by reset()
        ys = self._state[4:12:3]
        return -float(np.mean([0.0 if y > 0.88 else abs(g.GOAL_LINE_Y - y) for y in ys]))

    def _observation(self):
        if self.obs_type == "pixels":
            return self.render()
        assert self._state is not None  # set by reset()
        state = state_observation(self._state, self.embodiment)
        if self.obs_type == "state":
            return state
        return {"state": state, "pixels": self.render()}

    def _info(self, blocks: int) -> dict[str, Any]:
        assert self._state is not None  # set by reset()
        return {
            "blocks_in_goal": blocks,
            "eval_score": blocks / g.NUM_DEBRIS,
            "success": blocks == g.NUM_DEBRIS,
            "world_state": self._state.copy(),
        }

    @property
    def style(self) -> SceneStyle:
        """This episode's appearance (shapes, colours, view): with ``world_state`` it fixes the frame."""
        if self._style is None:
            raise RuntimeError("call reset() first")
        return self._style

    def render(self) -> NDArray[np.uint8]:
        """The current frame ``(H, W, 3)`` uint8, whatever ``render_mode`` and ``obs_type`` are."""
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        return get_renderer(self.style, self.render_size).render(self._state)
