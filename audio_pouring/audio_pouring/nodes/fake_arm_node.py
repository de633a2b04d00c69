# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
fake_arm_node: the arm interface of ur5_arm_node on a simulated UR5.

JointTrajectory in (one point, the goal, its time_from_start the arrival
time; no points = stop now with stop_deceleration; several are refused and
the arm stops), JointState out at publish_rate. A deadman stops the arm when
commands stop arriving and, once commanded, turns the source back upright
(arm.Upright: `upright_*`). Its limits and speed caps are read-only. With
`trajectory_controller` it behaves as ros2_control's joint trajectory
controller does (the UR ROS 2 driver's): an empty trajectory is refused and
ignored, there is no deadman, and it says its program runs (robot_program_running).
"""

import math

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from .common import declare
from .common import Diagnostics
from .common import joint_limits_reason
from .common import JOINT_STATES_QOS
from .common import LATCHED_QOS
from .common import OK
from .common import RELIABLE_QOS
from .common import run
from .common import upright_of
from .common import WARN
from .messages import joint_state
from .messages import trajectory_goal
from .param_specs import FAKE_ARM
from ..arm.sim_arm import ArmLimits
from ..arm.sim_arm import SimArm
from ..core import ur5
from ..core.contracts import ARM_READY
from ..core.trajectory_controller import PROGRAM_RUNNING_TOPIC


class FakeArmNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('fake_arm_node', **node_kwargs)
        self.p = declare(self, FAKE_ARM)
        self.names = list(self.p['joint_names'])
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)
        jtc = self.p['trajectory_controller']
        self.arm = SimArm(
            self.p['initial_positions'], self.limits(self.p), None if jtc else upright_of(self.p)
        )
        self.rejected = 0
        self.last_error = ''
        self.pub = self.create_publisher(JointState, 'joint_states', JOINT_STATES_QOS)
        # the simulated arm never faults: it is ready from the start
        self.state_pub = self.create_publisher(String, 'arm_state', LATCHED_QOS)
        self.state_pub.publish(String(data=ARM_READY))
        if jtc:  # and its External Control program runs, as the UR driver reports it
            self.program_pub = self.create_publisher(Bool, PROGRAM_RUNNING_TOPIC, LATCHED_QOS)
            self.program_pub.publish(Bool(data=True))
        self.create_subscription(
            JointTrajectory, 'joint_trajectory', self.on_trajectory, RELIABLE_QOS
        )
        self.dt = 1.0 / self.p['publish_rate']
        self.last_tick = None
        # s: the longest this node went without publishing joint_states while the arm
        # moved (a starved process is a hazard then; at start-up it is only slow)
        self.max_tick_gap = 0.0
        self.was_moving = False
        self.create_timer(self.dt, self.on_timer)
        Diagnostics(self, self.diagnostics, hardware_fn=lambda: 'simulated UR5')

    def validate(self, values):
        """Why these limits cannot be used where the arm starts, or None."""
        reason = joint_limits_reason(values)
        if reason:
            return reason
        lo, hi = values['lower_limits'], values['upper_limits']
        where = values['initial_positions']
        if len(where) != len(self.names):
            return f'initial_positions needs {len(self.names)} values'
        if any(not lo[i] <= q <= hi[i] for i, q in enumerate(where)):
            at = [round(float(q), 3) for q in where]
            return f'the arm at {at} is outside these joint limits'
        return None

    @staticmethod
    def limits(p) -> ArmLimits:
        # (a trajectory controller follows its last goal to the end: no deadman)
        deadman = math.inf if p['trajectory_controller'] else p['deadman_timeout']
        return ArmLimits(
            max_speed=tuple(min(v, p['max_speed']) for v in ur5.MAX_SPEED),
            acceleration=p['acceleration'],
            stop_deceleration=p['stop_deceleration'],
            deadman_timeout=deadman,
            lower=tuple(p['lower_limits']),
            upper=tuple(p['upper_limits']),
        )

    def now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def on_trajectory(self, msg):
        now = self.now()
        if self.p['trajectory_controller'] and not msg.points:
            # as joint_trajectory_controller: refused, and the arm goes on with its last goal
            self.rejected += 1
            self.last_error = 'Empty trajectory received.'
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)
            return
        try:
            command = trajectory_goal(
                msg, self.names, self.p['lower_limits'], self.p['upper_limits']
            )
            if command is None:
                self.arm.stop(now)
            else:
                self.arm.move(now, *command)
        except ValueError as exc:
            # A command we cannot follow must not leave the arm on an old one.
            self.arm.refuse(now)
            self.rejected += 1
            self.last_error = f'rejected trajectory ({exc}); stopping'
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)

    def on_timer(self):
        now = self.now()
        if self.was_moving:
            self.max_tick_gap = max(self.max_tick_gap, now - self.last_tick)
        self.last_tick = now
        halted = self.arm.limit_stops
        status = self.arm.step(now, self.dt)
        if self.arm.limit_stops > halted:
            self.last_error = 'protective stop: a joint reached its limit'
            self.get_logger().error(self.last_error)
        self.was_moving = status.moving
        self.pub.publish(joint_state(self.get_clock().now().to_msg(), self.names, status))

    def diagnostics(self):
        level = WARN if self.rejected or self.arm.limit_stops else OK
        return (
            level,
            self.last_error or ('moving' if self.arm.moving else 'still'),
            {
                'deadman_stops': self.arm.deadman_stops,
                'upright_returns': self.arm.upright_returns,
                'limit_stops': self.arm.limit_stops,
                'rejected_commands': self.rejected,
                'max_speed_rad_s': float(abs(self.arm.vel).max()),
                'max_tick_gap_ms': 1e3 * self.max_tick_gap,
            },
        )


def main(args=None):
    run(FakeArmNode, args)


if __name__ == '__main__':
    main()
