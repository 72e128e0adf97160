"""The four SweepToTop embodiments: their data, their pymunk bodies, and how an action drives them.

Every embodiment is non-holonomic and shares one control model: a kinematic control body
pulls the robot through a velocity servo (a pivot joint with no position correction) and
a heading servo (a gear joint whose correction rate saturates at 2.5 rad/s). The gripper
adds two motorised fingers. Two "googly eye" bodies hang off every robot on weak rotary
springs; they are cosmetic but simulated, as in the original.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import pymunk as pm
from numpy.typing import NDArray
from pymunk._chipmunk_cffi import lib as cp

# The 80 Hz servo loop talks to Chipmunk directly (pymunk 7's own cffi handle): the property
# layer costs more than the physics here. Only plain getters and setters are used.
from mqme_bench.envs import geometry as g

SPEED_LIMIT: Final = 4.0 * g.ROBOT_RADIUS  # units/s; |a[0]| beyond this saturates
TURN_LIMIT: Final = 1.5  # rad; |a[1]| beyond this is clipped (the [-1, 1] box never reaches it)
ROBOT_GROUP: Final = 1  # pymunk collision group: a robot's own parts never collide
ROBOT_FRICTION: Final = 0.5
FINGER_FRICTION: Final = 5.0


@dataclass(frozen=True)
class Embodiment:
    """What distinguishes one embodiment from another.

    Attributes:
        name: lowercase id used in files and datasets (``"mediumstick"``).
        env_name: the CamelCase form used in env ids (``"MediumStick"``).
        action_dim: 3 for the gripper (speed, turn, grip), else 2 (speed, turn).
        max_episode_steps: 100, or 50 for the long stick (it solves the task quickly).
        stick_width: length of the stick along its body x axis, world units (0 for the gripper).
        eye_offset: local (x, y) of the right eye centre; the left eye mirrors it.
    """

    name: str
    env_name: str
    action_dim: int
    max_episode_steps: int
    stick_width: float
    eye_offset: tuple[float, float]

    @property
    def is_gripper(self) -> bool:
        return self.action_dim == 3

    @property
    def env_id(self) -> str:
        return f"MQME-Sweep-{self.env_name}-v0"

    @property
    def state_dim(self) -> int:
        """Length of the state observation: 16, or 17 with the gripper's finger width."""
        return 4 + 4 * g.NUM_DEBRIS + (1 if self.is_gripper else 0)

    def body_vertices(self) -> NDArray[np.float64]:
        """Local corners of a stick's rectangle (the gripper's body is a circle of ``ROBOT_RADIUS``)."""
        return g.rect_vertices(self.stick_width, STICK_HEIGHT)


STICK_HEIGHT: Final = 0.5 * g.ROBOT_RADIUS
_R = g.ROBOT_RADIUS
EMBODIMENTS: Final[dict[str, Embodiment]] = {
    e.name: e
    for e in (
        Embodiment("gripper", "Gripper", 3, 100, 0.0, (0.4 * _R, 0.3 * _R)),
        Embodiment("shortstick", "ShortStick", 2, 100, 1.5 * _R, (0.3 * _R, 0.0)),
        Embodiment("mediumstick", "MediumStick", 2, 100, 3.0 * _R, (0.3 * _R, 0.0)),
        Embodiment("longstick", "LongStick", 2, 50, 8.0 * _R, (0.3 * _R, 0.0)),
    )
}


def get_embodiment(name: str) -> Embodiment:
    """Look up an embodiment by its lowercase name, with a clear error for unknown names."""
    try:
        return EMBODIMENTS[name.lower()]
    except (KeyError, AttributeError):
        raise ValueError(f"unknown embodiment {name!r}; choose one of {sorted(EMBODIMENTS)}") from None


@dataclass(frozen=True)
class Dynamics:
    """The five joint force limits that the original's dynamics randomisation varies."""

    robot_pos_joint_max_force: float = 5.0
    robot_rot_joint_max_force: float = 1.0
    robot_finger_max_force: float = 4.0
    shape_trans_joint_max_force: float = 1.5
    shape_rot_joint_max_force: float = 0.1


DYNAMICS_RANGES: Final = {
    "robot_pos_joint_max_force": (3.2, 5.5),
    "robot_rot_joint_max_force": (0.7, 1.5),
    "robot_finger_max_force": (2.5, 4.5),
    "shape_trans_joint_max_force": (1.0, 1.8),
    "shape_rot_joint_max_force": (0.07, 0.15),
}


class Robot:
    """A robot's pymunk bodies in a space, and its controller.

    ``set_action`` latches an action once per env step; ``update`` runs before every
    physics sub-step, as in the original.
    """

    def __init__(self, spec: Embodiment, space: pm.Space, dynamics: Dynamics, pose: tuple[float, float, float]):
        self.spec = spec
        x, y, angle = pose
        if spec.is_gripper:
            body = pm.Body(g.ROBOT_MASS, pm.moment_for_circle(g.ROBOT_MASS, 0, g.ROBOT_RADIUS))
        else:
            body = pm.Body(g.ROBOT_MASS, pm.moment_for_box(g.ROBOT_MASS, (spec.stick_width, STICK_HEIGHT)))
        body.position = (x, y)
        body.angle = angle
        space.add(body)
        self.body = body

        self.eyes = []
        for _ in range(2):
            eye = pm.Body(g.ROBOT_MASS / 10, pm.moment_for_circle(g.ROBOT_MASS / 10, 0, g.ROBOT_RADIUS))
            eye.angle = angle
            spring = pm.DampedRotarySpring(body, eye, 0, 0.1, 3e-3)
            # The original sets max_bias 3 and max_force 0.001, but pymunk 5.6 never applies a
            # spring's max_force while pymunk 7 clamps the torque to it. Leaving it unset keeps
            # the original's dynamics: its eyes drag on the robot's turns (measured, see docs/fidelity.md).
            spring.max_bias = 3.0
            space.add(eye, spring)
            self.eyes.append(eye)

        self.fingers: list[pm.Body] = []
        self.finger_motors: list[pm.SimpleMotor] = []
        if spec.is_gripper:
            self._add_fingers(space, dynamics, x, y, angle)

        control = pm.Body(body_type=pm.Body.KINEMATIC)
        control.position = (x, y)
        control.angle = angle
        pivot = pm.PivotJoint(control, body, (0, 0), (0, 0))
        pivot.max_bias = 0
        pivot.max_force = dynamics.robot_pos_joint_max_force
        gear = pm.GearJoint(control, body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = 2.5
        gear.max_force = dynamics.robot_rot_joint_max_force
        space.add(control, pivot, gear)
        self.control = control

        if spec.is_gripper:
            shape: pm.Shape = pm.Circle(body, g.ROBOT_RADIUS)
        else:
            shape = pm.Poly(body, [tuple(v) for v in spec.body_vertices()])
        shape.filter = pm.ShapeFilter(group=ROBOT_GROUP)
        shape.friction = ROBOT_FRICTION
        space.add(shape)
        for finger in self.fingers:
            for part in g.finger_polygons(self._finger_side(finger)):
                poly = pm.Poly(finger, [tuple(v) for v in part])
                poly.filter = pm.ShapeFilter(group=ROBOT_GROUP)
                poly.friction = FINGER_FRICTION
                space.add(poly)

        self.target_speed = 0.0
        self.turn = 0.0
        self.finger_target = g.FINGER_OPEN_ANGLE
        self._bind()

    def _bind(self) -> None:
        """Cache the raw Chipmunk handles ``update`` uses (rebuilt after unpickling)."""
        self._body, self._control = self.body._body, self.control._body
        self._finger_handles = [
            (side, f._body, m._constraint) for side, f, m in zip((-1, 1), self.fingers, self.finger_motors)
        ]

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_body", "_control", "_finger_handles")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def _finger_side(self, finger: pm.Body) -> int:
        return -1 if finger is self.fingers[0] else 1

    def _add_fingers(self, space: pm.Space, dynamics: Dynamics, x: float, y: float, angle: float) -> None:
        c, s = math.cos(angle), math.sin(angle)
        for side in (-1, 1):
            parts = g.finger_polygons(side)
            moment = pm.moment_for_poly(g.FINGER_MASS, [tuple(v) for v in np.concatenate(parts)])
            finger = pm.Body(g.FINGER_MASS, moment)
            lo, hi = (0.0, g.FINGER_OPEN_ANGLE) if side < 0 else (-g.FINGER_OPEN_ANGLE, 0.0)
            finger.angle = angle + (hi if side < 0 else lo)  # start fully open
            px, py = side * g.FINGER_PIVOT[0], g.FINGER_PIVOT[1]
            finger.position = (x + c * px - s * py, y + s * px + c * py)
            pivot = pm.PivotJoint(self.body, finger, finger.position)
            pivot.error_bias = 0.0
            limit = pm.RotaryLimitJoint(self.body, finger, lo, hi)
            limit.error_bias = 0.0
            motor = pm.SimpleMotor(self.body, finger, 0.0)
            motor.max_bias = 0.0
            motor.max_force = dynamics.robot_finger_max_force
            space.add(finger, pivot, limit, motor)
            self.fingers.append(finger)
            self.finger_motors.append(motor)

    def set_action(self, action: NDArray[np.float64]) -> None:
        """Latch an action for the next env step (already validated finite, right shape).

        Speed saturates at +-0.8 units/s, the turn target is clipped to +-1.5 rad and the grip
        target maps a[2] <= 0 to fully open and a[2] >= pi/8 to fully closed, as the original does.
        """
        self.target_speed = min(max(float(action[0]), -SPEED_LIMIT), SPEED_LIMIT)
        self.turn = min(max(float(action[1]), -TURN_LIMIT), TURN_LIMIT)
        if self.spec.is_gripper:
            self.finger_target = min(max(g.FINGER_OPEN_ANGLE - float(action[2]), 0.0), g.FINGER_OPEN_ANGLE)

    def update(self) -> None:
        """Servo targets for one physics sub-step."""
        angle = cp.cpBodyGetAngle(self._body)
        cp.cpBodySetAngle(self._control, angle + self.turn)
        v = self.target_speed
        cp.cpBodySetVelocity(self._control, (-v * math.sin(angle), v * math.cos(angle)))
        for side, finger, motor in self._finger_handles:
            error = cp.cpBodyGetAngle(finger) - angle + side * self.finger_target
            rate = max(-1.0, min(1.0, error * 10))
            cp.cpSimpleMotorSetRate(motor, rate if abs(rate) >= 1e-4 else 0.0)
