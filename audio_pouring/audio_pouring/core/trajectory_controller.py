# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The controller's commands as ros2_control's joint trajectory controller takes them.

That controller (the UR ROS 2 driver's scaled_joint_trajectory_controller) refuses
an empty trajectory, this package's stop, and has no deadman: it follows its last
goal to the end. pour_controller_node's `arm_driver: ur_driver` sends through this.
"""

from typing import Optional

from .control import Command
from .control import Move
from .control import Stop

# what takes the commands: this package's arms, or a joint trajectory controller
ARM_DRIVERS = ('audio_pouring', 'ur_driver')
# goal_horizon is at least this many control periods: a goal outlasts the next tick's, late by
# up to a period (shorter, each goal ends before the next is sent: the tilt stops and starts)
GOAL_HORIZON_PERIODS = 2
HOLD_S = 0.05  # s: a stop for a trajectory controller, a goal where the arm is, reached in this
# The UR driver has no arm_state: its io_and_status_controller publishes (std_msgs/Bool,
# latched) whether the External Control program runs, which alone lets it move the arm
PROGRAM_RUNNING_TOPIC = 'robot_program_running'
DRIVER_PROGRAM_RUNNING = '/io_and_status_controller/robot_program_running'  # the driver's name


def driver_fault(program_running: Optional[bool]) -> Optional[str]:
    """Return the arm's fault as the UR driver's robot_program_running says (None: unheard)."""
    if program_running is None:
        return (f'no {PROGRAM_RUNNING_TOPIC} from the UR driver yet '
                f'(its io_and_status_controller publishes {DRIVER_PROGRAM_RUNNING})')
    if not program_running:
        return ("the UR driver's External Control program is not running (a protective or "
                'emergency stop, or stopped on the pendant): clear it, then resend the program '
                '(io_and_status_controller/resend_robot_program)')
    return None


def for_trajectory_controller(cmd: Command, here, horizon_s: float) -> Optional[Move]:
    """
    Return cmd as a trajectory controller takes it, from the arm at `here`.

    A Stop becomes a Move to where the arm is (a controller without a deadman holds
    it); a Move is cut to horizon_s of its travel, so that the arm runs on that
    long at most once the commands stop. None, to send nothing, where `here` is None
    (the arm not heard lately): a hold at an old position would swing the arm back
    there, and the controller holds at the end of its last goal, horizon_s away at most.
    """
    if here is None:
        return None
    if isinstance(cmd, Stop):
        return Move(tuple(here), HOLD_S)
    if cmd.duration <= horizon_s:
        return cmd
    share = horizon_s / cmd.duration
    goal = tuple(h + (g - h) * share for g, h in zip(cmd.positions, here))
    return Move(goal, horizon_s)


def tick_for_trajectory_controller(ctl, now: float, horizon_s: float) -> Optional[Move]:
    """Tick a PourController; return its command for a trajectory controller, from fresh joints."""
    cmd = ctl.tick(now)
    return None if cmd is None else for_trajectory_controller(
        cmd, ctl.fresh_positions(now), horizon_s
    )
