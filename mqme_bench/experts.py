"""Scripted oracle controllers ("experts") for SweepToTop, one per embodiment, for demonstration datasets.

Every expert is closed-loop: it reads the world state (``info["world_state"]``, see
``envs.geometry``) at every step and returns an action in ``[-1, 1]^action_dim``. Its only
memory is a small episode-local state machine (which block it works on, which phase it is in),
cleared by ``reset()``; there is no randomness, so the same world states give the same actions.

Strategies (units are world units, the arena spans [-1.1, 1.1]; angles in radians, 0 = facing +y):

* **Sticks** (``PushExpert``) push a *group* of blocks straight up from below. A cycle is:
  reverse down the column just cleared until the stick can swing under the row of blocks
  without touching it (a "V": reversing towards the next group while the row allows),
  drive forward onto the group's column (pure pursuit), push with a heading correction that keeps
  the group centred, stop when every block of the group is in the goal. The MediumStick pushes two
  adjacent blocks (slot spacing 0.48) at once when it can, the LongStick all three in one push.
* **Gripper** (``GripperExpert``) cradles the first block in its open fingers from below, closes
  them and carries it up. Every later block is grabbed from the *side*: the gripper reverses down
  a free column next to it (the slot just cleared or the unused slot) to the block's height, turns
  to face it, closes the fingers on it, swings it up and carries it into the goal. That avoids the
  long detour below the row, which does not fit three times into 100 steps for low rows.

The experts assume the default square debris (a block counts once its bounding box is inside the
goal, ``geometry.blocks_in_goal``); they work on any layout the registered envs draw.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import STICK_HEIGHT, Embodiment, get_embodiment

Outline = tuple[tuple[float, float], ...]

BLOCK_HALF: Final = g.SQUARE_SIDE / 2  # half side of a square block, units
BLOCK_BEVEL: Final = 0.01 * g.SQUARE_SIDE  # pymunk corner radius of a square block, units


class Expert(Protocol):
    """A scripted controller for one embodiment."""

    embodiment: Embodiment

    def reset(self) -> None:
        """Forget the episode; call at every env reset."""

    def act(self, world_state: NDArray[np.float64]) -> NDArray[np.float32]:
        """The action for ``world_state`` (``(20,)`` float64), in ``[-1, 1]^action_dim``."""


# --- geometry of the world state -------------------------------------------------------------------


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


def finger_width(state: NDArray[np.float64]) -> float:
    """The gripper's opening in [0, 1] (1 = fully open), the state observation's units."""
    return min(max(math.degrees(float(state[16] - state[19])) / 45, 0.0), 1.0)


def turn_action(heading: float, target: float, gain: float) -> float:
    """Turn command a[1] that steers ``heading`` towards ``target`` (rad); ``gain`` in a[1] per rad."""
    return min(max(gain * wrap_angle(target - heading), -1.0), 1.0)


def stick_outline(width: float) -> Outline:
    """Corners of a stick of ``width`` (units) in its body frame."""
    w, h = width / 2, STICK_HEIGHT / 2
    return ((-w, h), (w, h), (w, -h), (-w, -h))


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


# --- pushing from below -------------------------------------------------------------------------------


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


# --- the gripper: first block from below, the others grabbed from the side ----------------------------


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


# --- registry and evaluation -------------------------------------------------------------------------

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


def make_expert(embodiment: str) -> Expert:
    """The oracle for ``embodiment`` (``gripper``, ``shortstick``, ``mediumstick`` or ``longstick``)."""
    spec = get_embodiment(embodiment)
    if spec.is_gripper:
        return GripperExpert(spec, GRIPPER_PARAMS)
    return PushExpert(spec, STICK_PARAMS[spec.name])


def success_rate(embodiment: str, episodes: int = 200, seed: int = 0, progress: bool = False) -> float:
    """Fraction of ``episodes`` (env default layouts, ``reset(seed=seed + i)``) whose final step has all 3 blocks in.

    Args:
        embodiment: lowercase embodiment name.
        episodes: number of episodes.
        seed: seed of the first episode.
        progress: show a tqdm progress bar.
    """
    spec = get_embodiment(embodiment)
    env = gym.make(spec.env_id)
    expert = make_expert(spec.name)
    successes = 0
    for i in tqdm(range(episodes), desc=f"{spec.name} expert", unit="episode", disable=not progress):
        _, info = env.reset(seed=seed + i)
        expert.reset()
        truncated = terminated = False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(expert.act(info["world_state"]))
        successes += info["blocks_in_goal"] == g.NUM_DEBRIS
    env.close()
    return successes / episodes


REFERENCE_SEED: Final = 2_000_000_000
"""First ``reset`` seed of ``reference_returns``'s episodes (apart from datasets' and the protocol's seeds)."""


def reference_returns(embodiment: str, episodes: int = 50, seed: int = REFERENCE_SEED) -> tuple[float, float]:
    """Mean ground-truth return of the uniform-random policy and of the scripted expert, same episodes.

    Episodes reset with ``seed + i`` (env default layouts); random actions come from
    ``numpy.random.default_rng(seed)``. These are D4RL's / Minari's ``ref_min_score`` and
    ``ref_max_score`` of the embodiment.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    spec = get_embodiment(embodiment)
    env = gym.make(spec.env_id)
    rng = np.random.default_rng(seed)
    expert = make_expert(spec.name)
    means = []
    for policy in ("random", "expert"):
        total = 0.0
        for i in range(episodes):
            _, info = env.reset(seed=seed + i)
            expert.reset()
            done = False
            while not done:
                if policy == "random":
                    action = rng.uniform(-1.0, 1.0, spec.action_dim).astype(np.float32)
                else:
                    action = expert.act(info["world_state"])
                _, reward, terminated, truncated, info = env.step(action)
                total += reward
                done = terminated or truncated
        means.append(total / episodes)
    env.close()
    return means[0], means[1]
