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

Modules: ``geometry`` (the world state as the experts read it), ``push`` (the sticks' expert),
``gripper`` (the gripper's), ``rollouts`` (``make_expert``, ``success_rate``, ``reference_returns``).

The experts assume the default square debris (a block counts once its bounding box is inside the
goal, ``geometry.blocks_in_goal``); they work on any layout the registered envs draw.
"""

from __future__ import annotations

from mqme_bench.experts.geometry import (
    BLOCK_BEVEL,
    BLOCK_HALF,
    Outline,
    block_bottom,
    block_xy,
    blocks_left,
    to_body,
    turn_action,
    vertical_extent,
    wrap_angle,
)
from mqme_bench.experts.gripper import (
    GRIPPER_OUTLINE,
    GRIPPER_PARAMS,
    GripParams,
    GripperExpert,
    GripPhase,
    finger_width,
)
from mqme_bench.experts.push import (
    NEIGHBOUR_GAP,
    ROW_TOLERANCE,
    STICK_PARAMS,
    PushExpert,
    PushParams,
    PushPhase,
    adjacent,
    max_tilt,
    partitions,
    stick_outline,
)
from mqme_bench.experts.rollouts import REFERENCE_SEED, Expert, make_expert, reference_returns, success_rate

__all__ = [
    "BLOCK_BEVEL",
    "BLOCK_HALF",
    "GRIPPER_OUTLINE",
    "GRIPPER_PARAMS",
    "NEIGHBOUR_GAP",
    "REFERENCE_SEED",
    "ROW_TOLERANCE",
    "STICK_PARAMS",
    "Expert",
    "GripParams",
    "GripPhase",
    "GripperExpert",
    "Outline",
    "PushExpert",
    "PushParams",
    "PushPhase",
    "adjacent",
    "block_bottom",
    "block_xy",
    "blocks_left",
    "finger_width",
    "make_expert",
    "max_tilt",
    "partitions",
    "reference_returns",
    "stick_outline",
    "success_rate",
    "to_body",
    "turn_action",
    "vertical_extent",
    "wrap_angle",
]
