"""The geometry of SweepToTop: arena, goal, debris, bodies, and the world-state layout.

Pure numbers and numpy, shared by the physics (``world.py``), the renderer (``render.py``)
and the reward, so that all three agree on every vertex by construction.

Units are world units (the arena spans [-1.1, 1.1] on both axes, y up) and radians
(counter-clockwise positive). Local vertex lists are ``(K, 2)`` float64 arrays in the
owning body's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numba
import numpy as np
from numpy.typing import NDArray

ROBOT_RADIUS: Final = 0.2
ROBOT_MASS: Final = 1.0
SHAPE_SIZE: Final = 0.6 * ROBOT_RADIUS
DEBRIS_MASS: Final = 0.01
NUM_DEBRIS: Final = 3

ARENA_HALF: Final = 1.1
WALL_RADIUS: Final = 1.0
ZOOM_OUT: Final = 1.02
VIEW_HALF: Final = ARENA_HALF * ZOOM_OUT

GOAL_LEFT, GOAL_RIGHT, GOAL_BOTTOM, GOAL_TOP = -1.2, 1.2, 0.76, 1.16
D_MAX: Final = 2.8284271247461903  # the original's "arena diagonal" (really 2*sqrt(2))
GOAL_LINE_Y: Final = 1.0

DEMO_ROBOT_POSE: Final = (0.0, -0.6, 0.0)
DEMO_DEBRIS_XY: Final = ((-0.5, 0.0), (0.0, 0.0), (0.5, 0.0))
RANDOM_LAYOUT_X_SLOTS: Final = (-0.8, -0.32, 0.16, 0.64)
RANDOM_LAYOUT_Y_RANGE: Final = (-0.1, 0.5)

DEBRIS_SHAPES: Final = ("square", "pentagon", "star", "circle")
COLOR_NAMES: Final = ("red", "green", "blue", "yellow")

# World-state layout: one float64 vector of length STATE_DIM fully determines a frame.
STATE_DIM: Final = 20
ROBOT_SLICE: Final = slice(0, 3)  # x, y, angle


def debris_slice(i: int) -> slice:
    """Slice of debris ``i`` (x, y, angle) in a world state."""
    return slice(3 + 3 * i, 6 + 3 * i)


PUPIL_ANGLES: Final = slice(12, 14)  # absolute angles of the left and right pupil bodies


def finger_slice(i: int) -> slice:
    """Slice of gripper finger ``i`` (0 = left, 1 = right; x, y, angle); zeros for sticks."""
    return slice(14 + 3 * i, 17 + 3 * i)


def rect_vertices(width: float, height: float) -> NDArray[np.float64]:
    """Corners of a centred ``width`` x ``height`` rectangle, clockwise from top left."""
    w, h = width / 2, height / 2
    return np.array([(-w, h), (w, h), (w, -h), (-w, -h)])


def regular_polygon_vertices(n_sides: int, circumradius: float) -> NDArray[np.float64]:
    """Regular polygon with its first vertex on +y, counter-clockwise."""
    angles = np.arange(n_sides) * (2 * math.pi / n_sides)
    return np.stack([-np.sin(angles) * circumradius, np.cos(angles) * circumradius], axis=1)


def star_convex_parts(outer: float, inner: float, n_points: int = 5) -> list[NDArray[np.float64]]:
    """An exact convex decomposition of a star: the inner polygon plus one triangle per point."""
    out_angles = np.arange(n_points) * (2 * math.pi / n_points)
    in_angles = out_angles + math.pi / n_points
    tips = np.stack([-np.sin(out_angles) * outer, np.cos(out_angles) * outer], axis=1)
    dips = np.stack([-np.sin(in_angles) * inner, np.cos(in_angles) * inner], axis=1)
    parts = [dips.copy()]
    for k in range(n_points):
        parts.append(np.stack([dips[k - 1], tips[k], dips[k]]))
    return parts


@dataclass(frozen=True)
class DebrisGeometry:
    """Collision and drawing geometry of one debris type, in the debris' local frame.

    ``parts`` are convex polygons (their union is the shape); a circle has no parts and a
    ``circle_radius``. ``bevel`` is the polygon corner radius pymunk adds around ``parts``.
    """

    name: str
    parts: tuple[NDArray[np.float64], ...]
    bevel: float = 0.0
    circle_radius: float = 0.0

    @property
    def extent(self) -> float:
        """Largest distance of any point of the shape from its centre, in world units."""
        if self.circle_radius:
            return self.circle_radius
        return max(float(np.linalg.norm(p, axis=1).max()) for p in self.parts) + self.bevel


def _pentagon_circumradius() -> float:
    # A regular pentagon with the area of a circle of radius SHAPE_SIZE.
    p_n = math.pi / 5
    side = 2 * SHAPE_SIZE * math.sqrt(p_n * math.tan(p_n))
    return side / (2 * math.sin(p_n))


SQUARE_SIDE: Final = math.sqrt(math.pi) * SHAPE_SIZE
STAR_OUTER: Final = 1.3 * SHAPE_SIZE
STAR_INNER: Final = 0.5 * STAR_OUTER
STAR_INSET: Final = 0.015  # the star's lighter inner body is drawn inset by this much

DEBRIS_GEOMETRY: Final[dict[str, DebrisGeometry]] = {
    "square": DebrisGeometry("square", (rect_vertices(SQUARE_SIDE, SQUARE_SIDE),), bevel=0.01 * SQUARE_SIDE),
    "pentagon": DebrisGeometry("pentagon", (regular_polygon_vertices(5, _pentagon_circumradius()),)),
    "star": DebrisGeometry("star", tuple(star_convex_parts(STAR_OUTER, STAR_INNER))),
    "circle": DebrisGeometry("circle", (), circle_radius=SHAPE_SIZE),
}

# Gripper fingers (finger-local frame: origin at the pivot, upper arm pointing up).
FINGER_THICKNESS: Final = 0.25 * ROBOT_RADIUS
FINGER_UPPER: Final = 1.1 * ROBOT_RADIUS
FINGER_LOWER: Final = 0.7 * ROBOT_RADIUS
FINGER_PIVOT: Final = (0.45 * ROBOT_RADIUS, 0.1 * ROBOT_RADIUS)  # x is mirrored per side
FINGER_OPEN_ANGLE: Final = math.pi / 8
FINGER_MASS: Final = ROBOT_MASS / 8
LINE_THICKNESS: Final = 0.01  # world-unit inset of the fingers' light inner polygons


def finger_polygons(
    side: int, upper: float = FINGER_UPPER, lower: float = FINGER_LOWER, thickness: float = FINGER_THICKNESS
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Upper arm and forearm of a finger (``side`` -1 = left, +1 = right), forearm bent inward by pi/8.

    Vertex order follows the original (counter-clockwise from top right) so that pymunk
    builds identical polygons.
    """

    def ccw_rect(w: float, h: float) -> NDArray[np.float64]:
        return np.array([(w / 2, h / 2), (-w / 2, h / 2), (-w / 2, -h / 2), (w / 2, -h / 2)])

    rot = side * math.pi / 8
    c, s = math.cos(rot), math.sin(rot)
    upper_arm = ccw_rect(thickness, upper) + (0.0, upper / 2)
    ox, oy = -side * thickness / 2, lower / 2
    centre = np.array([side * thickness / 2 + c * ox - s * oy, upper + s * ox + c * oy])
    fore = ccw_rect(thickness, lower) @ np.array([[c, s], [-s, c]]) + centre
    return upper_arm, fore


def finger_inner_polygons(side: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The lighter inset polygons drawn on top of each finger."""
    inset = 2 * LINE_THICKNESS
    polys = finger_polygons(side, FINGER_UPPER - inset, FINGER_LOWER - inset, FINGER_THICKNESS - inset)
    return tuple(p + (0.0, LINE_THICKNESS) for p in polys)  # type: ignore[return-value]


_DebrisTables = tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]


def _debris_tables(shapes: tuple[str, ...]) -> _DebrisTables:
    """Packed local vertices ``(V, 2)``, per-debris vertex ranges ``(3, 2)`` and (bevel, circle radius) ``(3, 2)``."""
    verts, ranges, pads = [], [], []
    n = 0
    for name in shapes:
        geo = DEBRIS_GEOMETRY[name]
        local = np.concatenate(geo.parts) if geo.parts else np.zeros((1, 2))
        verts.append(local)
        ranges.append((n, n + len(local)))
        pads.append((geo.bevel, geo.circle_radius))
        n += len(local)
    return np.concatenate(verts), np.array(ranges, np.int64), np.array(pads)


_TABLES: dict[tuple[str, ...], _DebrisTables] = {}


@numba.njit(cache=True, nogil=True)
def _box(x, y, a, verts, first, last, bevel, radius):  # pragma: no cover - compiled
    """Axis-aligned box (lo_x, hi_x, lo_y, hi_y) of one debris at pose (x, y, a)."""
    if radius > 0.0:  # circle: its centre plus or minus its radius
        return x - radius, x + radius, y - radius, y + radius
    c, s = math.cos(a), math.sin(a)
    lo_x, hi_x, lo_y, hi_y = 1e30, -1e30, 1e30, -1e30
    for v in range(first, last):
        wx = x + c * verts[v, 0] - s * verts[v, 1]
        wy = y + s * verts[v, 0] + c * verts[v, 1]
        lo_x, hi_x, lo_y, hi_y = min(lo_x, wx), max(hi_x, wx), min(lo_y, wy), max(hi_y, wy)
    return lo_x - bevel, hi_x + bevel, lo_y - bevel, hi_y + bevel


@numba.njit(cache=True, nogil=True)
def _count_in_goal(states, verts, ranges, pads, out):  # pragma: no cover - compiled
    for n in range(states.shape[0]):
        count = 0
        for i in range(ranges.shape[0]):
            x, y, a = states[n, 3 + 3 * i], states[n, 4 + 3 * i], states[n, 5 + 3 * i]
            lo_x, hi_x, lo_y, hi_y = _box(x, y, a, verts, ranges[i, 0], ranges[i, 1], pads[i, 0], pads[i, 1])
            if lo_x >= GOAL_LEFT and lo_y >= GOAL_BOTTOM and hi_x <= GOAL_RIGHT and hi_y <= GOAL_TOP:
                count += 1
        out[n] = count


@numba.njit(cache=True, nogil=True)
def _boxes(states, verts, ranges, pads, out):  # pragma: no cover - compiled
    for n in range(states.shape[0]):
        for i in range(ranges.shape[0]):
            x, y, a = states[n, 3 + 3 * i], states[n, 4 + 3 * i], states[n, 5 + 3 * i]
            box = _box(x, y, a, verts, ranges[i, 0], ranges[i, 1], pads[i, 0], pads[i, 1])
            for k in range(4):
                out[n, i, k] = box[k]


def debris_boxes(states: NDArray[np.floating], shapes: tuple[str, ...]) -> NDArray[np.float64]:
    """``(N, NUM_DEBRIS, 4)`` axis-aligned boxes ``(lo_x, hi_x, lo_y, hi_y)`` of the debris, per world state.

    The boxes ``blocks_in_goal`` tests (polygon bevels included).
    """
    arr = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, STATE_DIM)
    if shapes not in _TABLES:
        _TABLES[shapes] = _debris_tables(shapes)
    out = np.empty((arr.shape[0], NUM_DEBRIS, 4))
    _boxes(arr, *_TABLES[shapes], out)
    return out


def blocks_across_goal_edge(states: NDArray[np.floating], shapes: tuple[str, ...]) -> NDArray[np.int64]:
    """``(N,)`` number of debris whose box crosses the goal's lower edge: partly in the band, not counted in."""
    boxes = debris_boxes(states, shapes)
    lo_y, hi_y = boxes[..., 2], boxes[..., 3]
    return ((lo_y < GOAL_BOTTOM) & (hi_y > GOAL_BOTTOM)).sum(axis=1).astype(np.int64)


def blocks_in_goal(states: NDArray[np.floating], shapes: tuple[str, ...]) -> NDArray[np.int64]:
    """Number of debris whose bounding box lies fully inside the goal's, per world state.

    This is the original's containment test (pymunk ``BB.contains`` on the shapes'
    axis-aligned boxes, bounds inclusive; polygon bevels included).

    Args:
        states: world states ``(N, STATE_DIM)`` (or one state ``(STATE_DIM,)``).
        shapes: the debris type of each of the ``NUM_DEBRIS`` debris.

    Returns:
        ``(N,)`` int64 counts in 0..NUM_DEBRIS.
    """
    arr = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, STATE_DIM)
    if shapes not in _TABLES:
        _TABLES[shapes] = _debris_tables(shapes)
    out = np.empty(arr.shape[0], np.int64)
    _count_in_goal(arr, *_TABLES[shapes], out)
    return out
