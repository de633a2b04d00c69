"""
The arm behind one interface: move toward a goal by a time, or stop now.

Two backends implement `Arm`: sim_arm.SimArm (fake_arm_node, the lockstep
loop) and ur_rtde.URArm (ur5_arm_node). Times are seconds on the caller's
clock, positions radians in the arm's joint order. Neither imports ROS.
"""

from dataclasses import dataclass
from typing import Protocol
from typing import runtime_checkable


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
        the caller should then stop the arm.
        """

    def stop(self, now: float) -> None:
        """Stop at the arm's stop deceleration."""

    def step(self, now: float) -> ArmStatus:
        """Run the arm up to now and report it."""
