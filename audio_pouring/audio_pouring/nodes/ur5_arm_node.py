# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
ur5_arm_node: the arm interface of fake_arm_node on a real UR5, through ur_rtde.

JointTrajectory in (one point, the goal, its time_from_start the arrival
time; no points = stop with stop_deceleration; several are refused and the
arm stops), JointState out at publish_rate from RTDE receive, `arm_state`
latched: READY, CONNECTING: ..., FAULT: .... The UR logic is arm.ur_rtde.URArm;
ur_rtde runs in a child process (URLink), so a connection that hangs never
freezes this node's executor.

A protective stop, an emergency stop or a lost link is a fault: reported,
and no motion until `~/reset` is called (after the robot itself is cleared).
A lost link also drops the connection and reconnects with back-off; a sample
is published once, so while the robot's clock does not advance no
joint_states are published (stale positions must not look fresh). `~/reset`
clears a fault only while the robot is connected and seen. Every exit path
stops the arm: a deadman when commands stop (then, once commanded, it turns
the source upright at upright_speed: an arm stopped tilted keeps pouring),
and the child stops it when this node dies (where it is: nothing is left to
steer it upright).
"""

import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .common import declare
from .common import Diagnostics
from .common import ERROR
from .common import joint_limits_reason
from .common import JOINT_STATES_QOS
from .common import LATCHED_QOS
from .common import OK
from .common import on_set
from .common import RELIABLE_QOS
from .common import run
from .common import upright_of
from .messages import joint_state
from .messages import trajectory_goal
from .param_specs import UR5_ARM
from ..arm.ur_rtde import URArm
from ..arm.ur_rtde import URConfig
from ..arm.ur_rtde import URLink
from ..core.contracts import ARM_READY


class UR5ArmNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('ur5_arm_node', **node_kwargs)
        self.p = declare(self, UR5_ARM)
        self.names = list(self.p['joint_names'])
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)
        on_set(self, self.validate, self.apply)
        self.arm = URArm(self.config(self.p), URLink, self.get_logger())
        self.status = ''
        self.counts = {'rejected_commands': 0, 'ticks': 0}
        self.pub = self.create_publisher(JointState, 'joint_states', JOINT_STATES_QOS)
        self.state_pub = self.create_publisher(String, 'arm_state', LATCHED_QOS)
        self.create_subscription(
            JointTrajectory, 'joint_trajectory', self.on_trajectory, RELIABLE_QOS
        )
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_timer(1.0 / self.p['publish_rate'], self.on_timer)
        Diagnostics(self, self.diagnostics, hardware_fn=lambda: f'UR5 at {self.p["robot_ip"]}')
        if not self.p['robot_ip']:
            raise ValueError('robot_ip is not set (-p robot_ip:=<the UR controller address>)')
        self.set_status('CONNECTING: ' + self.p['robot_ip'])

    def validate(self, changes):
        return joint_limits_reason({**self.p, **changes})

    @staticmethod
    def config(p) -> URConfig:
        return URConfig(
            host=p['robot_ip'],
            acceleration=p['acceleration'],
            stop_deceleration=p['stop_deceleration'],
            deadman_timeout=p['deadman_timeout'],
            max_speed=p['max_speed'],
            move_horizon=p['move_horizon'],
            link_timeout=p['link_timeout'],
            connect_timeout=p['connect_timeout'],
            retry_max_interval=p['retry_max_interval'],
            rtde_frequency=p['rtde_frequency'],
            stream_hz=p['publish_rate'],
            upright=upright_of(p),
        )

    def apply(self, changes):
        self.p.update(changes)
        self.arm.config = self.config(self.p)

    @property
    def goal(self):
        """Return the move the arm runs, (goal, speed), or None."""
        return self.arm.goal

    def set_status(self, text):
        if text != self.status:
            self.status = text
            self.state_pub.publish(String(data=text))

    def on_timer(self):
        self.counts['ticks'] += 1
        status = self.arm.step(time.monotonic())
        if status.fresh:
            self.pub.publish(joint_state(self.get_clock().now().to_msg(), self.names, status))
        if status.fault:
            self.set_status('FAULT: ' + status.fault)
        elif status.connecting:
            self.set_status('CONNECTING: ' + status.connecting)
        else:
            self.set_status(ARM_READY)

    def on_trajectory(self, msg):
        now = time.monotonic()
        try:
            command = trajectory_goal(
                msg, self.names, self.p['lower_limits'], self.p['upper_limits']
            )
            if command is None:
                self.arm.stop(now)
            else:
                self.arm.move(now, *command)
        except ValueError as exc:
            # a command we cannot follow must not leave the arm on an old one
            self.arm.refuse(now)
            self.counts['rejected_commands'] += 1
            self.get_logger().error(f'refused a trajectory: {exc}', throttle_duration_sec=1.0)

    def on_reset(self, request, response):
        response.success, response.message = self.arm.reset(time.monotonic())
        if response.success:
            self.get_logger().info(response.message)
        return response

    def diagnostics(self):
        arm = self.arm
        level = ERROR if arm.fault or not arm.connected else OK
        s = arm.state
        return (
            level,
            self.status,
            {
                'robot_ip': self.p['robot_ip'],
                'connected': arm.connected,
                'last_error': arm.error,
                'moving': arm.goal is not None,
                'max_speed_rad_s': float(max(map(abs, s.qd))) if s else 0.0,
                **arm.counts,
                **self.counts,
            },
        )

    def destroy_node(self):
        self.arm.close()
        super().destroy_node()


def main(args=None):
    run(UR5ArmNode, args)


if __name__ == '__main__':
    main()
