"""The world state as the scripted experts read it: blocks, the robot's frame, outlines, headings.

The state vector is ``envs.geometry``'s (``(20,)`` float64: robot x, y, heading, then x, y,
angle of each block, ...). Lengths are world units (the arena spans [-1.1, 1.1]), angles
radians, 0 = facing +y.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.envs import geometry as g

Outline = tuple[tuple[float, float], ...]
"""Points of a robot's outline in its body frame (x to the right, y ahead), units."""

BLOCK_HALF: Final = g.SQUARE_SIDE / 2  # half side of a square block, units
BLOCK_BEVEL: Final = 0.01 * g.SQUARE_SIDE  # pymunk corner radius of a square block, units


def wrap_angle(angle: float) -> float:
    """``angle`` (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def block_xy(state: NDArray[np.float64], i: int) -> tuple[float, float]:
    """Centre (x, y) of block ``i``, units."""
    return float(state[3 + 3 * i]), float(state[4 + 3 * i])


def block_bottom(state: NDArray[np.float64], i: int) -> float:
    """Lowest y of block ``i``'s bounding box (a square at its current angle), units."""
    angle = float(state[5 + 3 * i])
    half = BLOCK_HALF * (abs(math.cos(angle)) + abs(math.sin(angle))) + BLOCK_BEVEL
    return float(state[4 + 3 * i]) - half


def blocks_left(state: NDArray[np.float64], margin: float) -> list[int]:
    """Indices of the blocks whose bounding box is not yet ``margin`` units inside the goal's bottom edge."""
    return [i for i in range(g.NUM_DEBRIS) if block_bottom(state, i) < g.GOAL_BOTTOM + margin]


def to_body(state: NDArray[np.float64], x: float, y: float) -> tuple[float, float]:
    """World point (x, y) in the robot's frame: (distance ahead along the heading, distance to the right)."""
    rx, ry, heading = float(state[0]), float(state[1]), float(state[2])
    dx, dy = x - rx, y - ry
    c, s = math.cos(heading), math.sin(heading)
    return -dx * s + dy * c, dx * c + dy * s


def vertical_extent(outline: Outline, heading: float) -> tuple[float, float]:
    """How far the robot outline reaches above and below its centre at ``heading``, units."""
    c, s = math.cos(heading), math.sin(heading)
    ys = [s * x + c * y for x, y in outline]
    return max(ys), -min(ys)


def turn_action(heading: float, target: float, gain: float) -> float:
    """Turn command a[1] that steers ``heading`` towards ``target`` (rad); ``gain`` in a[1] per rad."""
    return min(max(gain * wrap_angle(target - heading), -1.0), 1.0)
