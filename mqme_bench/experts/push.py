"""The sticks' expert: push a group of blocks straight up from below (``PushExpert``, ``STICK_PARAMS``).

A cycle is: reverse down the column just cleared until the stick can swing under the row of
blocks without touching it (a "V": reversing towards the next group while the row allows),
drive forward onto the group's column (pure pursuit), push with a heading correction that keeps
the group centred, stop when every block of the group is in the goal. The MediumStick pushes two
adjacent blocks (slot spacing 0.48) at once when it can, the LongStick all three in one push.
The gripper's expert pushes its first block the same way.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import STICK_HEIGHT, Embodiment
from mqme_bench.experts.geometry import (
    Outline,
    block_bottom,
    block_xy,
    blocks_left,
    to_body,
    turn_action,
    vertical_extent,
    wrap_angle,
)


@dataclass(frozen=True)
class PushParams:
    """Tunable parameters of ``PushExpert``. Lengths in world units, angles in radians.

    Attributes:
        outline: the robot's outline in its body frame, for row and floor clearances.
        contact: robot centre to block centre while pushing.
        stage: robot centre to block centre below which the robot must be aligned with the block's
            column (within ``tol_x`` and ``tol_heading``), else it backs off and tries again.
        tol_x: lateral alignment tolerance at the stage.
        tol_heading: heading tolerance at the stage.
        group_size: most blocks pushed at once (adjacent blocks of one row only, unless 3).
        centre_limit: bound on the x of a group's aim point (keeps a long stick off the walls).
        nearest_first: pick the nearest block next instead of the shortest tour.
        cycle_cost: tour cost of one more push cycle, in units of lateral travel.
        tilt_max: largest heading away from +y while approaching.
        lookahead: pursuit look-ahead along the block's column while approaching.
        k_reverse: reverse steering gain towards the next column (rad per unit of lateral error).
        converge: vertical run needed per unit of lateral error before approaching forwards.
        base: extra vertical run before approaching forwards.
        clearance: gap kept between the robot and the row of blocks while swinging under it.
        floor_gap: gap kept between the robot and the bottom wall.
        k_heading: turn command per radian of heading error.
        slow_error: heading error above which the approach slows to ``slow_speed`` (speed command).
        slow_speed: speed command while turning hard.
        push_tilt: largest heading correction while pushing.
        k_lateral: heading correction per unit of the group's offset from the pusher's centre.
        deadband: group offset tolerated without correction while pushing.
        done_margin: how far inside the goal (above its bottom edge) a block's box must be to count as done.
        grip_at: (gripper) close the fingers once the block is this close ahead; 0 = never.
        engage: the push starts once the group is this much farther ahead than ``contact``...
        engage_width: ...and less than this far off the robot's centre line.
    """

    outline: Outline
    contact: float = 0.156
    stage: float = 0.2
    tol_x: float = 0.05
    tol_heading: float = 0.2
    group_size: int = 1
    centre_limit: float = 1.0
    nearest_first: bool = False
    cycle_cost: float = 2.0
    tilt_max: float = 1.0
    lookahead: float = 0.25
    k_reverse: float = 3.0
    converge: float = 0.6
    base: float = 0.0
    clearance: float = 0.04
    floor_gap: float = 0.02
    k_heading: float = 0.15
    slow_error: float = 0.6
    slow_speed: float = 0.3
    push_tilt: float = 0.4
    k_lateral: float = 4.0
    deadband: float = 0.03
    done_margin: float = 0.02
    grip_at: float = 0.0
    engage: float = 0.06
    engage_width: float = 0.12


class PushPhase(enum.Enum):
    RETREAT = "retreat"  # reverse until the approach to the next group can converge
    APPROACH = "approach"  # drive onto the group's column
    PUSH = "push"  # push the group up


ROW_TOLERANCE: Final = 0.1  # blocks whose centres differ less than this in y share a row, units
NEIGHBOUR_GAP: Final = 0.6  # blocks of one row closer than this in x sit in neighbouring slots (0.48 apart), units


def adjacent(state: NDArray[np.float64], group: tuple[int, ...]) -> bool:
    """Whether the blocks of ``group`` sit side by side in one row (neighbouring slots)."""
    xs = sorted(block_xy(state, i)[0] for i in group)
    ys = [block_xy(state, i)[1] for i in group]
    return max(ys) - min(ys) < ROW_TOLERANCE and all(b - a < NEIGHBOUR_GAP for a, b in itertools.pairwise(xs))


def partitions(order: tuple[int, ...]) -> list[list[tuple[int, ...]]]:
    """All ways to cut ``order`` into consecutive non-empty groups."""
    out = []
    for cuts in itertools.product((False, True), repeat=len(order) - 1):
        groups, current = [], [order[0]]
        for cut, i in zip(cuts, order[1:]):
            if cut:
                groups.append(tuple(current))
                current = [i]
            else:
                current.append(i)
        groups.append(tuple(current))
        out.append(groups)
    return out


class PushExpert:
    """Pushes groups of blocks straight up from below (all sticks; the gripper's first block)."""

    def __init__(self, embodiment: Embodiment, params: PushParams):
        self.embodiment = embodiment
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.phase = PushPhase.RETREAT
        self.group: tuple[int, ...] | None = None

    def aim(self, state: NDArray[np.float64], group: tuple[int, ...]) -> tuple[float, float]:
        """Where to push ``group``: the centre x of its span (bounded) and its lowest block's y, units."""
        xs = [block_xy(state, i)[0] for i in group]
        limit = self.params.centre_limit
        return min(max((min(xs) + max(xs)) / 2, -limit), limit), min(block_xy(state, i)[1] for i in group)

    def choose(self, state: NDArray[np.float64], left: list[int]) -> tuple[int, ...]:
        """The next group: the first of the cheapest tour (lateral travel plus a cost per cycle)."""
        p = self.params
        rx = float(state[0])
        if p.nearest_first:
            return (min(left, key=lambda i: abs(block_xy(state, i)[0] - rx)),)
        if p.group_size >= g.NUM_DEBRIS:
            return tuple(left)
        best: tuple[float, tuple[int, ...]] | None = None
        for order in itertools.permutations(left):
            for groups in partitions(order):
                if any(len(q) > p.group_size or (len(q) > 1 and not adjacent(state, q)) for q in groups):
                    continue
                x, cost = rx, 0.0
                for q in groups:
                    cx = self.aim(state, q)[0]
                    cost += abs(cx - x) + p.cycle_cost
                    x = cx
                if best is None or cost < best[0] - 1e-9:
                    best = (cost, groups[0])
        assert best is not None
        return best[1]

    def group_done(self, state: NDArray[np.float64]) -> bool:
        """Whether the current group has been pushed into the goal (False before the first group is chosen)."""
        unfinished = blocks_left(state, self.params.done_margin)
        return self.group is not None and not any(i in unfinished for i in self.group)

    def act(self, world_state: NDArray[np.float64]) -> NDArray[np.float32]:
        p, s = self.params, world_state
        if self.group is None or self.group_done(s):
            pending = blocks_left(s, 0.0)  # blocks in the goal are never pushed again
            if not pending:
                return self._action(0.0, 0.0, -1.0)
            if self.group is not None:
                self.phase = PushPhase.RETREAT
            self.group = self.choose(s, pending)
        left = blocks_left(s, p.done_margin)
        bx, by = self.aim(s, tuple(i for i in self.group if i in left))
        if self.phase is PushPhase.RETREAT:
            action = self._retreat(s, left, bx, by)
            if action is not None:
                return action
            self.phase = PushPhase.APPROACH
        ahead, right = to_body(s, bx, by)
        if self.phase is PushPhase.APPROACH and ahead <= p.contact + p.engage and abs(right) < p.engage_width:
            self.phase = PushPhase.PUSH
        if self.phase is PushPhase.APPROACH:
            return self._approach(s, bx, by)
        return self._push(s, ahead, right)

    def _retreat(self, s: NDArray[np.float64], left: list[int], bx: float, by: float) -> NDArray[np.float32] | None:
        """Reverse (steering towards column ``bx`` once the row allows); None once the approach can start."""
        p = self.params
        rx, ry, heading = float(s[0]), float(s[1]), float(s[2])
        room = min(block_bottom(s, i) for i in left) - p.clearance - ry  # below the row
        floor_room = ry + g.ARENA_HALF - p.floor_gap
        up, _ = vertical_extent(p.outline, 0.0)
        vertical_run = by - p.stage - ry
        ready = up <= room and vertical_run >= p.converge * abs(bx - rx) + p.base
        if ready or floor_room < vertical_extent(p.outline, heading)[1] + p.floor_gap:
            return None
        tilt = max_tilt(p.outline, p.tilt_max, room, floor_room)
        target = -min(max(p.k_reverse * (rx - bx), -tilt), tilt)
        return self._action(-1.0, turn_action(heading, target, p.k_heading), -1.0)

    def _approach(self, s: NDArray[np.float64], bx: float, by: float) -> NDArray[np.float32]:
        """Drive onto the column ``x = bx`` below the group; back off if misaligned at the stage."""
        p = self.params
        rx, ry, heading = float(s[0]), float(s[1]), float(s[2])
        dx, dy = bx - rx, by - ry
        if dy < p.stage and (abs(dx) > p.tol_x or abs(wrap_angle(heading)) > p.tol_heading):
            target = min(max(math.atan2(dx, p.lookahead), -p.tilt_max), p.tilt_max)
            return self._action(-1.0, turn_action(heading, target, p.k_heading), -1.0)
        target = min(max(math.atan2(-dx, max(p.lookahead, dy - p.stage)), -p.tilt_max), p.tilt_max)
        speed = 1.0 if abs(wrap_angle(target - heading)) < p.slow_error else p.slow_speed
        return self._action(speed, turn_action(heading, target, p.k_heading), -1.0)

    def _push(self, s: NDArray[np.float64], ahead: float, right: float) -> NDArray[np.float32]:
        """Push forwards, turning towards the group when it drifts off the pusher's centre."""
        p = self.params
        offset = math.copysign(max(0.0, abs(right) - p.deadband), right)
        target = min(max(-p.k_lateral * offset, -p.push_tilt), p.push_tilt)
        grip = 1.0 if p.grip_at and ahead < p.grip_at else -1.0
        return self._action(1.0, turn_action(float(s[2]), target, p.k_heading), grip)

    def _action(self, speed: float, turn: float, grip: float) -> NDArray[np.float32]:
        return np.array((speed, turn, grip)[: self.embodiment.action_dim], np.float32)


def max_tilt(outline: Outline, limit: float, room_above: float, room_below: float, steps: int = 20) -> float:
    """Largest heading in [0, ``limit``] (rad, on a grid of ``steps``) at which the outline fits the vertical room."""
    for k in range(steps, -1, -1):
        tilt = limit * k / steps
        up, down = vertical_extent(outline, tilt)
        if up <= room_above and down <= room_below:
            return tilt
    return 0.0


def stick_outline(width: float) -> Outline:
    """Corners of a stick of ``width`` (units) in its body frame."""
    w, h = width / 2, STICK_HEIGHT / 2
    return ((-w, h), (w, h), (w, -h), (-w, -h))


STICK_PARAMS: Final[dict[str, PushParams]] = {
    "shortstick": PushParams(outline=stick_outline(0.3)),
    "mediumstick": PushParams(outline=stick_outline(0.6), group_size=2, converge=0.8, base=0.1),
    "longstick": PushParams(
        outline=stick_outline(1.6),
        group_size=3,
        centre_limit=0.2,
        tilt_max=0.3,
        lookahead=0.5,
        converge=2.0,
        base=0.1,
        push_tilt=0.1,
        k_lateral=1.0,
        deadband=0.0,
    ),
}
