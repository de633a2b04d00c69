# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The arm behind one interface: move toward a goal by a time, or stop now.

Two backends implement `Arm`: sim_arm.SimArm (fake_arm_node, the lockstep
loop) and ur_rtde.URArm (ur5_arm_node). Times are seconds on the caller's
clock, positions radians in the arm's joint order. Neither imports ROS.

Upright is the safe state of a pour: an arm stopped while tilted keeps
pouring. So both arms, once commanded, turn the tilt joint back upright by
themselves (at Upright.speed, no other joint moving) when the commands stop
for their deadman timeout: a controller that died or stalls leaves no arm
pouring.
"""

from dataclasses import dataclass
from typing import Optional
from typing import Protocol
from typing import runtime_checkable

from ..core import ur5


@dataclass(frozen=True)
class Upright:
    """Where an arm returns the source by itself, and how fast."""

    joint: int = 5  # the tilt joint, as the controller's tilt_joint
    position: float = ur5.HOME[5]  # rad: the source upright, as start_pose's tilt joint
    speed: float = 0.3  # rad/s
    tolerance: float = 0.01  # rad: nearer than this it is upright

    def goal(self, positions) -> Optional[tuple]:
        """Return positions with the tilt joint upright, or None when it is already."""
        if abs(positions[self.joint] - self.position) <= self.tolerance:
            return None
        goal = list(positions)
        goal[self.joint] = self.position
        return tuple(goal)


@dataclass(frozen=True)
class ArmStatus:
    """What an arm reports after a step."""

    positions: tuple  # rad; () before the arm has reported any
    velocities: tuple  # rad/s
    moving: bool  # some joint moves faster than 1e-4 rad/s
    fresh: bool = True  # the positions are a sample not reported before
    fault: str = ''  # why the arm will not move until it is reset; '' when none
    connecting: str = ''  # while not connected: to what, or why the last try failed

    @property
    def ready(self) -> bool:
        return not self.fault and not self.connecting


@runtime_checkable
class Arm(Protocol):
    """An arm that follows goals, stops, and is stepped by its caller's loop."""

    def move(self, now: float, goal, duration: float) -> None:
        """
        Head for goal, arriving after duration (s); sent again each tick as a heartbeat.

        Raises ValueError when the arm cannot follow it (the reason says why);
        the caller should then refuse() it.
        """

    def stop(self, now: float) -> None:
        """Stop at the arm's stop deceleration."""

    def refuse(self, now: float) -> None:
        """
        Stop for a command that could not be followed (a move refused, or malformed).

        Not a sign of life: the deadman's clock runs on from the last command taken,
        so a stream of bad commands still ends upright, and a return upright goes on.
        """

    def step(self, now: float) -> ArmStatus:
        """Run the arm up to now and report it."""
