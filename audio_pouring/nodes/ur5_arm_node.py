"""
ur5_arm_node: the arm interface of fake_arm_node on a real UR5, through ur_rtde.

JointTrajectory in (one point, the goal, its time_from_start the arrival
time; no points = stop with stop_deceleration; several are refused and the
arm stops), JointState out at publish_rate from RTDE receive, `arm_state`
latched: READY, CONNECTING: ..., FAULT: .... ur_rtde runs in a child process
(arm.ur_link), so a connection that hangs never freezes this node's executor.

A protective stop, an emergency stop or a lost link is a fault: reported,
and no motion until `~/reset` is called (after the robot itself is cleared).
A lost link also drops the connection and reconnects with back-off; a sample
is published once, so while the robot's clock does not advance no
joint_states are published (stale positions must not look fresh). `~/reset`
clears a fault only while the robot is connected and seen. Every exit path
stops the arm: a deadman when commands stop, and the child stops it when
this node dies.
"""

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .common import declare
from .common import Diagnostics
from .common import ERROR
from .common import joint_limits_reason
from .common import LATCHED_QOS
from .common import OK
from .common import on_set
from .common import RELIABLE_QOS
from .common import run
from .common import SENSOR_QOS
from .messages import ARM_READY
from .messages import trajectory_goal
from .param_specs import UR5_ARM
from ..arm.ur_rtde import URLink

FIRST_RETRY_S = 0.5
WORKER_TIMEOUT_S = 0.5  # no state from the ur_rtde process this long: it hangs
STREAM_START_GRACE_S = 1.0  # for the robot clock to start after connecting
LEG_START_TIMEOUT_S = 0.3  # a leg not started after this long is sent again
# ur_rtde restarts its control script by itself after a hiccup; a script that
# stays stopped this long was stopped (the pendant, a URScript error)
SCRIPT_GRACE_S = 0.5
FAULT_RANK = {'emergency stop': 3, 'protective stop': 2, 'the control script is not running': 1}


class UR5ArmNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('ur5_arm_node', **node_kwargs)
        self.p = declare(self, UR5_ARM)
        self.names = list(self.p['joint_names'])
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)
        on_set(self, self.validate, self.p.update)
        self.link = None
        self.closing = None  # the link dropped last, while its child winds down
        self.connected = False
        self.state = None  # the last RobotState
        self.published_timestamp = None  # robot clock of the last sample published
        self.clock_advanced_at = None  # time.monotonic() the robot clock last moved
        self.fault = ''
        self.status = ''
        self.error = ''  # why the last connection attempt failed
        self.retry_s, self.next_try = FIRST_RETRY_S, 0.0
        self.goal = None  # (q, speed) of the move running, None when stopped
        self.moved_since_stop = False  # a move or leg was sent after the last stop
        self.segment = None  # the goal of the leg the robot was last sent
        self.segment_sent_at = 0.0
        self.script_stopped_at = None  # time.monotonic() the control script was seen stopped
        self.counts = {
            'deadman_stops': 0,
            'rejected_commands': 0,
            'ticks': 0,
            'faults': 0,
            'max_clock_gap_ms': 0.0,  # longest the robot clock stood still (link quality)
            'deadman_silence_ms': 0.0,  # how long the last deadman stop had heard nothing
        }
        self.pub = self.create_publisher(JointState, 'joint_states', SENSOR_QOS)
        self.state_pub = self.create_publisher(String, 'arm_state', LATCHED_QOS)
        self.create_subscription(
            JointTrajectory, 'joint_trajectory', self.on_trajectory, RELIABLE_QOS
        )
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_timer(1.0 / self.p['publish_rate'], self.on_timer)
        Diagnostics(self, self.diagnostics)
        if not self.p['robot_ip']:
            raise ValueError('robot_ip is not set (-p robot_ip:=<the UR controller address>)')
        self.set_status('CONNECTING: ' + self.p['robot_ip'])

    def validate(self, changes):
        return joint_limits_reason({**self.p, **changes}, len(self.names))

    # --- the link -----------------------------------------------------------
    def connect(self):
        # (ur_rtde takes -1 for the controller's own rate)
        rate = self.p['rtde_frequency'] or -1.0
        self.link = URLink(self.p['robot_ip'], rate, self.p['publish_rate'])
        self.connected, self.state, self.clock_advanced_at = False, None, None
        self.script_stopped_at = None

    def drop(self, reason, now):
        """Give up the connection; try again after a doubling back-off."""
        if self.link is not None:
            self.link.close()
        self.closing = self.link
        self.link, self.connected, self.goal = None, False, None
        self.error = reason
        self.next_try = now + self.retry_s
        self.get_logger().error(f'{reason} (next try in {self.retry_s:.1f} s)')
        self.retry_s = min(2 * self.retry_s, self.p['retry_max_interval'])

    def set_fault(self, reason):
        if not self.fault:
            self.counts['faults'] += 1
        # a protective stop also ends the control script, and one sample can show
        # the second before the first: the more specific reason wins
        if not self.fault or FAULT_RANK.get(reason, 0) > FAULT_RANK.get(self.fault, 0):
            self.fault = reason
            self.get_logger().error(f'fault: {reason}; no motion until ~/reset')
        if self.link is not None and self.connected:
            self.link.send('stop', self.p['stop_deceleration'])
        self.goal, self.moved_since_stop = None, False

    def set_status(self, text):
        if text != self.status:
            self.status = text
            self.state_pub.publish(String(data=text))

    # --- the loop -----------------------------------------------------------
    def on_timer(self):
        now = time.monotonic()
        self.counts['ticks'] += 1
        if self.link is None:
            # A UR refuses the RTDE input registers to a second client (IN_USE) while
            # the old child still holds them, stopping the arm and disconnecting.
            if now >= self.next_try and not (self.closing and self.closing.alive):
                self.connect()
        else:
            self.poll_link(now)
        if self.connected and self.goal is not None and self.state is not None:
            self.advance(np.array(self.state.q))
        if self.fault:
            self.set_status('FAULT: ' + self.fault)
        elif self.connected:
            self.set_status(ARM_READY)
        else:
            self.set_status('CONNECTING: ' + (self.error or self.p['robot_ip']))

    def poll_link(self, now):
        for kind, *body in self.link.receive():
            if kind == 'error':
                if self.connected:  # it failed under a running arm: a fault, as a lost link
                    self.set_fault(body[0])
                self.drop(body[0], now)
                return
            if kind == 'connected':
                self.connected, self.error, self.retry_s = True, '', FIRST_RETRY_S
                self.clock_advanced_at = now + STREAM_START_GRACE_S
                self.get_logger().info(f'connected to {body[0]}')
            elif kind == 'state':
                self.on_state(body[0], now)
            elif kind == 'deadman':
                self.goal = None
                self.counts['deadman_stops'] += 1
                self.counts['deadman_silence_ms'] = 1e3 * body[0]
                self.get_logger().warn(
                    f'no command for {body[0]:.3f} s (deadman_timeout '
                    f'{self.p["deadman_timeout"]:.3f} s): stopped'
                )
        if not self.connected:
            if not self.link.alive:
                self.drop('the ur_rtde process ended', now)
            elif now - self.link.started_at > self.p['connect_timeout']:
                self.drop(
                    f'no answer from {self.p["robot_ip"]} within connect_timeout '
                    f'{self.p["connect_timeout"]:.1f} s',
                    now,
                )
            return
        # judged on the child's sample times, so a stall of this node (or of the
        # pipe) is not taken for a stall of the robot
        s = self.state
        if s is None and now <= self.clock_advanced_at:
            return  # connected; the first state is on its way
        stale = s is None or s.sent_at - self.clock_advanced_at > self.p['link_timeout']
        hung = s is None or now - s.sent_at > WORKER_TIMEOUT_S
        lost = not self.link.alive or (s is not None and not s.connected)
        if lost or stale or hung:
            self.set_fault(f'link to {self.p["robot_ip"]} lost')
            self.drop(f'link to {self.p["robot_ip"]} lost', now)
            return
        if s.protective_stop:
            self.set_fault('protective stop')
        elif s.emergency_stop:
            self.set_fault('emergency stop')
        elif s.program_running:
            self.script_stopped_at = None
        elif self.script_stopped_at is None:
            self.script_stopped_at = now
        elif now - self.script_stopped_at > SCRIPT_GRACE_S:
            self.set_fault('the control script is not running')
        if s.timestamp != self.published_timestamp:  # a sample repeated is not fresh
            self.published_timestamp = s.timestamp
            self.publish_joints(s)

    def on_state(self, s, now):
        previous = self.state.timestamp if self.state is not None else None
        if s.timestamp > 0.0 and s.timestamp != previous:
            if previous is not None:
                gap = s.sent_at - self.clock_advanced_at
                self.counts['max_clock_gap_ms'] = max(self.counts['max_clock_gap_ms'], 1e3 * gap)
            self.clock_advanced_at = s.sent_at
        self.state = s

    def publish_joints(self, s):
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = self.names
        msg.position = list(s.q)
        msg.velocity = list(s.qd)
        self.pub.publish(msg)

    # --- commands -----------------------------------------------------------
    def on_trajectory(self, msg):
        try:
            command = trajectory_goal(
                msg, self.names, self.p['lower_limits'], self.p['upper_limits']
            )
        except ValueError as exc:
            return self.refuse(str(exc))
        if command is None:
            self.stop()
            return
        goal, duration = np.array(command[0]), max(command[1], 1e-3)
        reason = self.refusal()
        if reason:
            return self.refuse(reason)
        if self.goal is not None:
            self.link.send('beat')
        here = np.array(self.state.q)
        speed = float(np.clip(np.abs(goal - here).max() / duration, 1e-3, self.p['max_speed']))
        if self.goal is not None:
            q0, s0 = self.goal
            if np.abs(goal - q0).max() < 1e-4 and abs(speed - s0) <= 0.05 * s0:
                return  # the heartbeat of the same move
        self.goal, self.segment = (goal, speed), None
        self.advance(here, 'move')

    def advance(self, here, kind='leg'):
        """
        Send the next leg of the move when the current one is half done.

        A UR finishes an asynchronous moveJ even when the link to it is gone,
        so the arm is never sent further than move_horizon seconds of travel
        ahead: that bounds how far it can go on without us. (Re-sending every
        heartbeat instead would restart the move each time: a UR does.)
        """
        goal, speed = self.goal
        reach = speed * self.p['move_horizon']
        now = time.monotonic()
        if self.segment is not None:
            left = np.abs(self.segment - here).max()
            # a leg the robot never started (ur_rtde restarting its script drops
            # commands) is sent again
            ignored = (
                now - self.segment_sent_at > LEG_START_TIMEOUT_S
                and left > 1e-3
                and np.abs(self.state.qd).max() < 1e-3
            )
            if not ignored and (left > 0.5 * reach or np.abs(self.segment - goal).max() < 1e-9):
                return
        self.segment_sent_at = now
        step = goal - here
        scale = min(1.0, reach / max(np.abs(step).max(), 1e-12))
        self.segment = here + step * scale
        p = self.p
        self.moved_since_stop = True
        self.link.send(
            kind,
            tuple(self.segment),
            speed,
            p['acceleration'],
            p['deadman_timeout'],
            p['stop_deceleration'],
        )

    def refuse(self, reason):
        # a command we cannot follow must not leave the arm on an old one
        self.stop()
        self.counts['rejected_commands'] += 1
        self.get_logger().error(f'refused a trajectory: {reason}', throttle_duration_sec=1.0)

    def refusal(self) -> str:
        """Why no move can be sent now, or ''."""
        if self.fault:
            return f'the arm is in fault ({self.fault}); call ~/reset'
        if not self.connected or self.state is None:
            return 'not connected to the robot'
        return ''

    def stop(self):
        # Forwarded unless the child has had a stop since its last move: the goal
        # cannot tell, as a deadman report still in the pipe may have cleared the goal
        # of a move that started after it.
        if self.link is not None and self.connected and self.moved_since_stop:
            self.link.send('stop', self.p['stop_deceleration'])
        self.moved_since_stop = False
        self.goal = None

    def on_reset(self, request, response):
        response.success = False
        if self.fault and not (self.connected and self.state is not None):
            # cleared now, the fault would let the arm move whenever the link returns
            response.message = 'not connected to the robot: reset once it is reachable again'
            return response
        s = self.state
        if s is not None and (s.protective_stop or s.emergency_stop):
            response.message = 'the robot is still stopped: clear it on the teach pendant first'
            return response
        was = self.fault
        self.fault = ''
        if (
            self.link is not None
            and self.connected
            and self.state is not None
            and not self.state.program_running
        ):
            # the control script died with the stop: a new connection uploads it again
            self.drop('reconnecting to restart the control script', time.monotonic())
            self.next_try = 0.0
        response.success, response.message = True, f'cleared: {was}' if was else 'no fault'
        self.get_logger().info(response.message)
        return response

    def diagnostics(self):
        level = ERROR if self.fault or not self.connected else OK
        s = self.state
        return (
            level,
            self.status,
            {
                'robot_ip': self.p['robot_ip'],
                'connected': self.connected,
                'last_error': self.error,
                'moving': self.goal is not None,
                'max_speed_rad_s': float(np.abs(s.qd).max()) if s else 0.0,
                **self.counts,
            },
        )

    def destroy_node(self):
        if self.link is not None:
            self.link.close(wait=True)  # the child stops the arm as it goes
        super().destroy_node()


def main(args=None):
    run(UR5ArmNode, args)


if __name__ == '__main__':
    main()
