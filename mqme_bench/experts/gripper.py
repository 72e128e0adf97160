"""The gripper's expert: the first block pushed from below, every later one grabbed from the side (``GripperExpert``).

The gripper cradles the first block in its open fingers from below (``PushExpert`` with
``GRIPPER_PARAMS.first``), closes them and carries it up. Every later block is grabbed from the
*side*: the gripper reverses down a free column next to it (the slot just cleared or the unused
slot) to the block's height, turns to face it, closes the fingers on it, swings it up and
carries it into the goal. That avoids the long detour below the row, which does not fit three
times into 100 steps for low rows.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import Embodiment
from mqme_bench.experts.geometry import (
    Outline,
    block_bottom,
    block_xy,
    blocks_left,
    to_body,
    turn_action,
    wrap_angle,
)
from mqme_bench.experts.push import PushExpert, PushParams


def finger_width(state: NDArray[np.float64]) -> float:
    """The gripper's opening in [0, 1] (1 = fully open), the state observation's units."""
    return min(max(math.degrees(float(state[16] - state[19])) / 45, 0.0), 1.0)


# An open gripper: its disc (radius 0.2) and the tips and elbows of its open fingers, body frame.
GRIPPER_OUTLINE: Final[Outline] = (
    (-0.2, 0.0),
    (0.2, 0.0),
    (0.0, -0.2),
    (-0.2, 0.36),
    (0.2, 0.36),
    (-0.14, 0.14),
    (0.14, 0.14),
)


@dataclass(frozen=True)
class GripParams:
    """Tunable parameters of ``GripperExpert``. Lengths in world units, angles in radians.

    Attributes:
        first: how the first block is pushed (and carried) from below.
        cup: robot centre to the centre of a block held in the fingers.
        side_x: robot centre to block centre when turning to face a block from the side.
        column_halfwidth: a column is free when no pending block is closer (in x) to its centre.
        wall_margin: a free column's centre stays this far inside the side walls.
        grip_at: close the fingers once the block is this close ahead.
        grip_width: finger width (1 = open) below which the block counts as held.
        open_width: finger width above which the fingers count as open.
        open_y: open the fingers once the carried block's centre is above this y.
        brake: distance over which the descent slows down to a stop.
        descend_slow: slowest descent speed command.
        descend_tilt: largest heading while reversing down to a column.
        descend_lookahead: shortest look-ahead of the descent's pursuit.
        finger_reach: how far the open fingers reach ahead of the robot centre.
        turn_start: height above the block at which the gripper starts turning to face it.
        turn_tol: heading tolerance before inserting the block between the fingers.
        insert_slow: distance over which the insertion slows down.
        insert_min_speed: slowest insertion speed command.
        k_lateral: heading correction (rad) per unit of lateral offset while inserting, for small offsets.
        swing_tol: heading tolerance (from +y) that ends the swing.
        swing_move: heading error below which the gripper drives while swinging the block up.
        hold_slack: how far a carried block may sit from its place in the fingers before it counts as lost.
        k_heading: turn command per radian of heading error.
        done_margin: how far inside the goal a block's box must be to count as done.
    """

    first: PushParams
    cup: float = 0.306
    side_x: float = 0.5
    column_halfwidth: float = 0.35
    wall_margin: float = 0.25
    grip_at: float = 0.36
    grip_width: float = 0.92
    open_width: float = 0.97
    open_y: float = 0.85
    brake: float = 0.15
    descend_slow: float = 0.3
    descend_tilt: float = 1.0
    descend_lookahead: float = 0.3
    finger_reach: float = 0.38
    turn_start: float = 0.06
    turn_tol: float = 0.08
    insert_slow: float = 0.2
    insert_min_speed: float = 0.2
    k_lateral: float = 0.5
    swing_tol: float = 0.1
    swing_move: float = 1.2
    hold_slack: float = 0.15
    k_heading: float = 0.15
    done_margin: float = 0.02


class GripPhase(enum.Enum):
    FIRST = "first"  # push the first block from below, as a stick would (fingers close on it)
    RELEASE = "release"  # open the fingers, pick the next block and its free column
    DESCEND = "descend"  # reverse down the free column to the block's height
    TURN = "turn"  # turn on the spot to face the block
    INSERT = "insert"  # drive until the block sits between the fingers
    GRIP = "grip"  # close the fingers
    SWING = "swing"  # turn back to face +y, the block swinging up in front
    CARRY = "carry"  # drive up until the block is in the goal


class GripperExpert:
    """The gripper's oracle: the first block is pushed from below, the others are grabbed from the side."""

    def __init__(self, embodiment: Embodiment, params: GripParams):
        self.embodiment = embodiment
        self.params = params
        self.first = PushExpert(embodiment, params.first)
        self._handlers: dict[GripPhase, Callable[[NDArray[np.float64]], NDArray[np.float32] | None]] = {
            GripPhase.FIRST: self._first,
            GripPhase.RELEASE: self._release,
            GripPhase.DESCEND: self._descend,
            GripPhase.TURN: self._turn,
            GripPhase.INSERT: self._insert,
            GripPhase.GRIP: self._grip,
            GripPhase.SWING: self._swing,
            GripPhase.CARRY: self._carry,
        }
        self.reset()

    def reset(self) -> None:
        self.first.reset()
        self.phase = GripPhase.FIRST
        self.target = 0
        self.column = 0.0

    def free_column(self, state: NDArray[np.float64], target: int, pending: list[int]) -> float | None:
        """x of the free column beside block ``target`` nearest the robot, or None if neither side is free."""
        p = self.params
        bx = block_xy(state, target)[0]
        columns = [bx + side * p.side_x for side in (-1.0, 1.0)]
        free = [
            x
            for x in columns
            if abs(x) <= g.ARENA_HALF - p.wall_margin
            and all(abs(block_xy(state, i)[0] - x) >= p.column_halfwidth for i in pending if i != target)
        ]
        return min(free, key=lambda x: abs(x - float(state[0])), default=None)

    def choose(self, state: NDArray[np.float64], pending: list[int]) -> tuple[int, float] | None:
        """The pending block whose free column is nearest the robot, with that column; None if none has one."""
        options = [(t, x) for t in pending if (x := self.free_column(state, t, pending)) is not None]
        return min(options, key=lambda o: abs(o[1] - float(state[0])), default=None)

    def act(self, world_state: NDArray[np.float64]) -> NDArray[np.float32]:
        # Each phase handler returns its action, or None after moving on to the next phase. No chain of
        # hand-overs goes round twice: right after RELEASE lets go the fingers are open, so GRIP acts.
        for _ in range(2 * len(GripPhase)):
            action = self._handlers[self.phase](world_state)
            if action is not None:
                return action
        raise RuntimeError(f"gripper expert made no progress in phase {self.phase}")

    def _face(self, s: NDArray[np.float64]) -> float:
        """The heading (rad) that faces the target block from its free column."""
        return -math.copysign(math.pi / 2, block_xy(s, self.target)[0] - self.column)

    def _first(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        if not self.first.group_done(s):
            return self.first.act(s)
        self.phase = GripPhase.RELEASE
        return None

    def _release(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        pending = blocks_left(s, 0.0)  # blocks in the goal are never grabbed again
        if finger_width(s) < self.params.open_width or not pending:
            return self._action(0.0, 0.0, -1.0)
        choice = self.choose(s, pending)
        if choice is None:  # no free column: push the next block from below
            self.first.reset()
            self.phase = GripPhase.FIRST
            return self.first.act(s)
        self.target, self.column = choice
        self.phase = GripPhase.DESCEND
        return None

    def _descend(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        """Reverse towards (column, block height), straight while the fingers still reach round a block."""
        p = self.params
        rx, ry, heading = float(s[0]), float(s[1]), float(s[2])
        height = ry - block_xy(s, self.target)[1]
        if height <= p.turn_start:
            self.phase = GripPhase.TURN
            return None
        target = math.atan2(self.column - rx, max(height, p.descend_lookahead))
        target = min(max(target, -p.descend_tilt), p.descend_tilt)
        if self._fingers_near_done_block(s):
            target = 0.0
        speed = -min(max(height / p.brake, p.descend_slow), 1.0)
        return self._action(speed, turn_action(heading, target, p.k_heading), -1.0)

    def _turn(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        """Turn on the spot to face the block, still braking the descent."""
        p = self.params
        heading, face = float(s[2]), self._face(s)
        if abs(wrap_angle(face - heading)) < p.turn_tol:
            self.phase = GripPhase.INSERT
            return None
        height = float(s[1]) - block_xy(s, self.target)[1]
        speed = -min(max(height / p.brake, 0.0), 1.0)
        return self._action(speed, turn_action(heading, face, p.k_heading), -1.0)

    def _insert(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        """Drive at the block, slowing down, until it is between the fingers."""
        p = self.params
        ahead, right = to_body(s, *block_xy(s, self.target))
        if ahead <= p.grip_at:
            self.phase = GripPhase.GRIP
            return None
        target = self._face(s) - math.atan(p.k_lateral * right)
        speed = min(max((ahead - p.cup) / p.insert_slow, p.insert_min_speed), 1.0)
        return self._action(speed, turn_action(float(s[2]), target, p.k_heading), -1.0)

    def _grip(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        if finger_width(s) > self.params.grip_width:
            return self._action(0.0, turn_action(float(s[2]), self._face(s), self.params.k_heading), 1.0)
        self.phase = GripPhase.SWING
        return None

    def _swing(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        """Turn back to face +y holding the block, driving once the turn is nearly done."""
        p = self.params
        error = wrap_angle(-float(s[2]))
        if abs(error) < p.swing_tol:
            self.phase = GripPhase.CARRY
            return None
        speed = math.cos(error) if abs(error) < p.swing_move else 0.0
        return self._action(speed, turn_action(float(s[2]), 0.0, p.k_heading), 1.0)

    def _carry(self, s: NDArray[np.float64]) -> NDArray[np.float32] | None:
        """Drive up until the block is in the goal, opening the fingers near the top; re-plan if it slipped out."""
        p = self.params
        ahead, right = to_body(s, *block_xy(s, self.target))
        held = abs(ahead - p.cup) < p.hold_slack and abs(right) < p.hold_slack
        if self.target not in blocks_left(s, p.done_margin) or not held:
            self.phase = GripPhase.RELEASE
            return None
        grip = -1.0 if block_xy(s, self.target)[1] > p.open_y else 1.0
        return self._action(1.0, turn_action(float(s[2]), 0.0, p.k_heading), grip)

    def _fingers_near_done_block(self, s: NDArray[np.float64]) -> bool:
        """Whether the open fingers still reach round a block already in the goal, so turning would drag it."""
        p = self.params
        rx, ry = float(s[0]), float(s[1])
        pending = blocks_left(s, 0.0)
        return any(
            abs(block_xy(s, i)[0] - rx) < p.column_halfwidth and ry + p.finger_reach > block_bottom(s, i)
            for i in range(g.NUM_DEBRIS)
            if i not in pending
        )

    def _action(self, speed: float, turn: float, grip: float) -> NDArray[np.float32]:
        return np.array((speed, turn, grip), np.float32)


GRIPPER_PARAMS: Final = GripParams(
    first=PushParams(
        outline=GRIPPER_OUTLINE,
        contact=0.306,
        stage=0.5,
        tol_x=0.03,
        tol_heading=0.12,
        nearest_first=True,
        converge=0.8,
        base=0.1,
        grip_at=0.326,
    )
)
