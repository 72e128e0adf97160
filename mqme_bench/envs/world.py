"""The pymunk world of SweepToTop: arena walls, debris with ground friction, one robot.

A ``World`` is built fresh for every episode (as the original does) and advanced one env
step at a time: 8 Hz control, 10 sub-steps of 12.5 ms, 10 solver iterations. It knows
nothing of rendering, observations or rewards; it only simulates and reports its
``state()``, the vector of body poses from which everything else is derived.

A world keeps its ``history`` (every ``set_state`` and ``step`` since it was built), so
``World.replay`` rebuilds it bit for bit: Chipmunk's solver state (its cached contacts and their
impulses) is not copied by pymunk, so a ``copy.deepcopy`` of a ``World`` (pymunk's copy of the
bodies) may drift from the original by round-off after contacts. The env copies by replay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

import numba
import numpy as np
import pymunk as pm
from numpy.typing import NDArray
from pymunk._chipmunk_cffi import lib as cp

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import Dynamics, Embodiment, Robot

CONTROL_HZ: Final = 8
SUBSTEPS: Final = 10
SOLVER_ITERATIONS: Final = 10
COLLISION_SLOP: Final = 0.01
WALL_FRICTION: Final = 0.8
DEBRIS_FRICTION: Final = 0.5
STAR_GROUP_BASE: Final = 1000  # each star gets its own collision group, so only its own parts ignore each other


@dataclass(frozen=True)
class Scene:
    """Everything drawn at reset that stays fixed for an episode.

    Attributes:
        debris_xy: initial (x, y) of each debris, world units.
        debris_shapes: type of each debris (see ``geometry.DEBRIS_SHAPES``).
        debris_colors: colour name of each debris.
        goal_color: colour name of the goal zone.
        dynamics: the joint force limits in force this episode.
    """

    debris_xy: tuple[tuple[float, float], ...] = g.DEMO_DEBRIS_XY
    debris_shapes: tuple[str, ...] = ("square",) * g.NUM_DEBRIS
    debris_colors: tuple[str, ...] = ("red",) * g.NUM_DEBRIS
    goal_color: str = "red"
    dynamics: Dynamics = field(default_factory=Dynamics)


class World:
    """One episode's physics. ``step`` advances one env step (1/8 s)."""

    def __init__(self, embodiment: Embodiment, scene: Scene):
        self.embodiment = embodiment
        self.scene = scene
        space = pm.Space()
        space.collision_slop = COLLISION_SLOP
        space.iterations = SOLVER_ITERATIONS
        self.space = space
        self._add_walls()
        self.debris = [
            self._add_debris(i, xy, shape) for i, (xy, shape) in enumerate(zip(scene.debris_xy, scene.debris_shapes))
        ]
        self.robot = Robot(embodiment, space, scene.dynamics, g.DEMO_ROBOT_POSE)
        self._dt = 1.0 / CONTROL_HZ / SUBSTEPS
        self.history: list[tuple[str, NDArray[np.float64]]] = []
        self._bind()

    @classmethod
    def replay(cls, embodiment: Embodiment, scene: Scene, history: list[tuple[str, NDArray[np.float64]]]) -> World:
        """A fresh world of ``scene`` taken through ``history``: bit for bit the world that lived it.

        ``history`` is a world's ``history``: ``("set_state", state)`` and ``("step", action)``
        entries in order. The same operations from the same start give the same Chipmunk state,
        contact caches included, which no copy of the bodies carries.
        """
        world = cls(embodiment, scene)
        for kind, value in history:
            if kind == "set_state":
                world.set_state(value)
            else:
                world.step(value)
        return world

    def _bind(self) -> None:
        """Cache the raw Chipmunk handles the hot loops use (rebuilt after unpickling)."""
        self._pose_bodies = [b._body for b in (self.robot.body, *self.debris)]
        self._eye_bodies = [b._body for b in self.robot.eyes]
        self._finger_bodies = [b._body for b in self.robot.fingers]

    def __getstate__(self) -> dict:
        """Pickle the pymunk objects (pymunk copies bodies, shapes and joints) without the raw handles."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_pose_bodies", "_eye_bodies", "_finger_bodies")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def _add_walls(self) -> None:
        # Thick segments whose inner surfaces lie exactly on the arena bounds.
        body = pm.Body(body_type=pm.Body.STATIC)
        o = g.ARENA_HALF + g.WALL_RADIUS
        corners = [(-o, o), (o, o), (o, -o), (-o, -o)]
        segments = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            seg = pm.Segment(body, a, b, g.WALL_RADIUS)
            seg.friction = WALL_FRICTION
            segments.append(seg)
        self.space.add(body, *segments)

    def _add_debris(self, index: int, xy: tuple[float, float], shape: str) -> pm.Body:
        geo = g.DEBRIS_GEOMETRY[shape]
        dyn = self.scene.dynamics
        if shape == "square":
            body = pm.Body()  # pymunk derives mass and moment from the shape's mass
            shapes: list[pm.Shape] = [pm.Poly(body, [tuple(v) for v in geo.parts[0]], radius=geo.bevel)]
            shapes[0].mass = g.DEBRIS_MASS
        elif shape == "circle":
            body = pm.Body(g.DEBRIS_MASS, pm.moment_for_circle(g.DEBRIS_MASS, 0, geo.circle_radius))
            shapes = [pm.Circle(body, geo.circle_radius)]
        else:
            hull = g.regular_polygon_vertices(5, g.STAR_OUTER) if shape == "star" else geo.parts[0]
            body = pm.Body(g.DEBRIS_MASS, pm.moment_for_poly(g.DEBRIS_MASS, [tuple(v) for v in hull]))
            shapes = [pm.Poly(body, [tuple(v) for v in part]) for part in geo.parts]
            if shape == "star":  # a star's convex parts must not collide with each other
                for s in shapes:
                    s.filter = pm.ShapeFilter(group=STAR_GROUP_BASE + index)
        body.position = xy
        body.angle = 0.0
        for s in shapes:
            s.friction = DEBRIS_FRICTION
        self.space.add(body, *shapes)
        # "Ground friction": velocity-only joints to the static body damp sliding and spinning.
        slide = pm.PivotJoint(self.space.static_body, body, (0, 0), (0, 0))
        slide.max_bias = 0
        slide.max_force = dyn.shape_trans_joint_max_force
        spin = pm.GearJoint(self.space.static_body, body, 0.0, 1.0)
        spin.max_bias = 0
        spin.max_force = dyn.shape_rot_joint_max_force
        self.space.add(slide, spin)
        return body

    def step(self, action: NDArray[np.float64]) -> None:
        """Advance one env step under ``action`` (finite, shape ``(action_dim,)``)."""
        self.history.append(("step", np.array(action, np.float64)))
        robot, dt = self.robot, self._dt
        robot.set_action(action)
        # cpSpaceStep directly: pymunk's Space.step only adds bookkeeping for callbacks and
        # deferred additions/removals, none of which this world uses.
        space = self.space._space
        for _ in range(SUBSTEPS):
            robot.update()
            cp.cpSpaceStep(space, dt)

    def set_state(self, state: NDArray[np.float64]) -> None:
        """Place every body at the poses of ``state`` (``(STATE_DIM,)``, as ``state()`` lays it out), at rest.

        Velocities are zero and the robot's controller is aligned with its body, as at a reset;
        the caller checks that ``state`` is valid (``check_world_state``).
        """
        self.history.append(("set_state", np.array(state, np.float64)))
        poses = [(state[k], state[k + 1], state[k + 2]) for k in range(0, 12, 3)]
        for body, (x, y, angle) in zip((self.robot.body, *self.debris), poses):
            body.position, body.angle = (float(x), float(y)), float(angle)
        for i, eye in enumerate(self.robot.eyes):
            eye.position, eye.angle = self.robot.body.position, float(state[g.PUPIL_ANGLES][i])
        for i, finger in enumerate(self.robot.fingers):
            x, y, angle = state[g.finger_slice(i)]
            finger.position, finger.angle = (float(x), float(y)), float(angle)
        control = self.robot.control
        control.position, control.angle = self.robot.body.position, self.robot.body.angle
        for body in (self.robot.body, *self.debris, *self.robot.eyes, *self.robot.fingers, control):
            body.velocity, body.angular_velocity = (0.0, 0.0), 0.0
        self.space.reindex_static()

    def state(self) -> NDArray[np.float64]:
        """The world state: ``(STATE_DIM,)`` float64 poses, laid out as in ``geometry``."""
        values: list[float] = []
        for b in self._pose_bodies:
            p = cp.cpBodyGetPosition(b)
            values += (p.x, p.y, cp.cpBodyGetAngle(b))
        for b in self._eye_bodies:
            values.append(cp.cpBodyGetAngle(b))
        for b in self._finger_bodies:
            p = cp.cpBodyGetPosition(b)
            values += (p.x, p.y, cp.cpBodyGetAngle(b))
        out = np.zeros(g.STATE_DIM)
        out[: len(values)] = values
        return out


POSITION_LIMIT: Final = 1.2
"""How far from the centre a body may sit in a world state handed to ``reset`` (the walls are at 1.1)."""


def as_real(value: Any, name: str, size: int) -> NDArray[np.float64]:
    """``value`` as a float64 array if it holds real numbers (ints or floats, of any width), else ``ValueError``.

    Refused, naming ``name`` and its ``size`` real numbers: strings (``"0.5"``) and arrays of
    them, complex numbers (their imaginary part would be dropped), bools, objects, masked arrays
    (their mask would be ignored) and anything numpy cannot make an array of.
    """
    want = f"{name} must be {size} real numbers (ints or floats)"
    if np.ma.isMaskedArray(value):
        raise ValueError(f"{want}, got a masked array")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{want}, got {type(value).__name__}") from err
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{want}, got {type(value).__name__} of dtype {arr.dtype}")
    return arr.astype(np.float64)


def check_world_state(state: Any, embodiment: Embodiment) -> NDArray[np.float64]:
    """``state`` as a ``(STATE_DIM,)`` float64 world state, or ``ValueError`` saying what is wrong with it."""
    arr = as_real(state, "world_state", g.STATE_DIM)
    if arr.shape != (g.STATE_DIM,):
        raise ValueError(f"world_state must have shape ({g.STATE_DIM},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("world_state must be finite")
    xy = np.concatenate([arr[k : k + 2] for k in range(0, 12, 3)])
    if embodiment.is_gripper:
        xy = np.concatenate([xy, arr[g.finger_slice(0)][:2], arr[g.finger_slice(1)][:2]])
    elif np.any(arr[g.finger_slice(0).start :] != 0):
        raise ValueError(f"world_state of the {embodiment.name} has no fingers: entries 14-19 must be 0")
    if np.abs(xy).max() > POSITION_LIMIT:
        raise ValueError(f"world_state puts a body outside the arena (|x|, |y| <= {POSITION_LIMIT})")
    return arr


def state_observation(state: NDArray[np.float64], embodiment: Embodiment) -> NDArray[np.float32]:
    """The original's state observation from a world state.

    Layout (16, or 17 for the gripper): robot x, y; debris x, y (x3); cos, sin of the robot
    angle; robot-to-debris distances / D_MAX (x3); ``abs(1 - y)`` of each debris / D_MAX (x3);
    finger width in [0, 1] (gripper only, 1 = open).
    """
    out = np.empty(embodiment.state_dim, np.float32)
    _observe(state, out)
    return out


@numba.njit(cache=True, nogil=True)
def _observe(state, out):  # pragma: no cover - compiled
    rx, ry, ra = state[0], state[1], state[2]
    out[0], out[1] = rx, ry
    for i in range(g.NUM_DEBRIS):
        x, y = state[3 + 3 * i], state[4 + 3 * i]
        out[2 + 2 * i], out[3 + 2 * i] = x, y
        out[10 + i] = math.sqrt((rx - x) ** 2 + (ry - y) ** 2) / g.D_MAX
        out[13 + i] = abs(g.GOAL_LINE_Y - y) / g.D_MAX
    out[8], out[9] = math.cos(ra), math.sin(ra)
    if out.shape[0] > 16:
        out[16] = finger_width(state)


@numba.njit(cache=True, nogil=True)
def finger_width(state: NDArray[np.float64]) -> float:
    """The gripper's opening in [0, 1] from a world state: 1 = fully open, 0 = closed (the original's units)."""
    diff = math.degrees(state[16] - state[19]) / 45  # left finger angle minus right finger angle
    return min(max(diff, 0.0), 1.0)
