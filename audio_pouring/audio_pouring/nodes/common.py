# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
What every node shares.

Declaring parameters from param_specs.py, validating them without side effects,
QoS profiles, /diagnostics and the Jazzy main().
"""

import faulthandler
import math
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

from ..arm import Upright
from ..core import ur5
from ..core.contracts import DUMP_STACKS_SIGNAL

# QoS per topic (README "Topics"): streams are sensor data, best effort, so a
# slow subscriber drops old chunks instead of stalling the publisher; readings
# and commands are reliable; the pour state is latched for late joiners.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT
)
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
SENSOR_QOS = qos_profile_sensor_data
# joint_states as ros2_control's joint_state_broadcaster publishes it (reliable, keep last
# 10): a reliable reader (robot_state_publisher, MoveIt) hears no best-effort writer, while
# the best-effort readers here hear either
JOINT_STATES_QOS = RELIABLE_QOS
# Replays and tests: reliable, and transient-local so that a reader the writer
# has matched before the reader has matched the writer (discovery is not
# symmetric; under load the gap was ~0.8 s) still gets what was sent meanwhile.
# The writer keeps the last LOSSLESS_DEPTH for late readers and for those that have not
# acknowledged yet (keep-all and transient-local, it would keep the whole stream): deep
# enough for a reader matched after a fast replay's burst. A reader keeps all it has not
# taken, so that a slow one holds a backlog: keep-last overwrites what it has not taken,
# and those were acknowledged (in its history) all the same.
LOSSLESS_DEPTH = 2000
LOSSLESS_STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOSSLESS_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LOSSLESS_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def stream_qos(lossless: bool) -> QoSProfile:
    """Return the QoS a stream is published with."""
    return LOSSLESS_STREAM_QOS if lossless else STREAM_QOS


def stream_reader_qos(lossless: bool) -> QoSProfile:
    """Return the QoS a stream is subscribed with."""
    return LOSSLESS_READER_QOS if lossless else STREAM_QOS


def declare(node, specs) -> dict:
    """Declare every parameter of a spec table; returns {name: value}."""
    for p in specs:
        d = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.range is not None and isinstance(p.default, bool) is False:
            if isinstance(p.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(p.range[0]), to_value=float(p.range[1]))
                ]
            elif isinstance(p.default, int):
                d.integer_range = [
                    IntegerRange(from_value=int(p.range[0]), to_value=int(p.range[1]))
                ]
        node.declare_parameter(p.name, p.default, d)
    return {p.name: node.get_parameter(p.name).value for p in specs}


def on_set(node, validate, apply):
    """
    Validate proposed values without side effects, then apply them.

    validate(new_values: dict) -> reason or None; apply(new_values) runs only
    after the set succeeded (from a post-set callback), so a rejected set
    changes nothing.
    """

    def check(params):
        values = {p.name: p.value for p in params}
        reason = validate(values)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def post(params):
        apply({p.name: p.value for p in params})

    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(post)


# absolute, whatever a node's namespace: where diagnostic aggregators listen (REP 107)
DIAGNOSTICS_TOPIC = '/diagnostics'


# hardware_id of a node that drives no device (diagnostic_updater's usual word)
NO_HARDWARE = 'none'


class Diagnostics:
    """
    Publishes one DiagnosticStatus for the node on /diagnostics at 1 Hz.

    Its name is the node's fully qualified name; its hardware_id the device the
    node drives, from hardware_fn (called at each publish: a device opens late).
    """

    def __init__(self, node, values_fn, period=1.0, hardware_fn=lambda: NO_HARDWARE):
        self._node, self._values, self._hardware = node, values_fn, hardware_fn
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        node.create_timer(period, self.publish)

    def publish(self):
        level, message, values = self._values()
        status = DiagnosticStatus(
            level=level,
            name=self._node.get_fully_qualified_name(),
            message=message,
            hardware_id=self._hardware(),
        )
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)


def _fmt(v):
    if isinstance(v, float):
        return 'nan' if math.isnan(v) else f'{v:.6g}'
    return str(v)


OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# s a stream that came may fall silent before a node's diagnostics say so: a dead
# microphone upstream shows there, not first as an aborted pour
STREAM_SILENT_S = 1.0


# s a count of trouble (clipped samples, lost time, rejected chunks) warns after it
# last grew: one knock on the table is not a microphone that clips
TROUBLE_WARNS_S = 10.0


class Growth:
    """Whether a count has grown within the last TROUBLE_WARNS_S (asked once a second)."""

    def __init__(self):
        self._value, self._at = 0, None

    def recent(self, value) -> bool:
        if value != self._value:
            self._value, self._at = value, time.monotonic()
        return self._at is not None and time.monotonic() - self._at < TROUBLE_WARNS_S


def silence(last_monotonic, what):
    """'no <what> for N s' once a stream that came has been silent STREAM_SILENT_S, else None."""
    quiet = time.monotonic() - last_monotonic
    return f'no {what} for {quiet:.1f} s' if quiet > STREAM_SILENT_S else None


def joint_names_reason(names):
    """Why joint_names cannot name the UR5's joints, or None."""
    if len(names) != len(ur5.JOINTS) or len(set(names)) != len(names):
        return f'joint_names needs {len(ur5.JOINTS)} different names, UR5 order'
    return None


def joint_limits_reason(values):
    """Why joint_names and lower_limits/upper_limits in `values` are unusable, or None."""
    reason = joint_names_reason(values['joint_names'])
    if reason:
        return reason
    n_joints = len(ur5.JOINTS)
    lower, upper = values['lower_limits'], values['upper_limits']
    for key, limits in (('lower_limits', lower), ('upper_limits', upper)):
        if len(limits) != n_joints:
            return f'{key} needs {n_joints} values'
    if not all(math.isfinite(v) for v in (*lower, *upper)):
        return 'joint limits must be finite'
    if any(lo >= hi for lo, hi in zip(lower, upper)):
        return 'each of lower_limits must be below its upper_limits'
    j, q = values['upright_joint'], values['upright_position']
    if not lower[j] <= q <= upper[j]:
        return f'upright_position {q} rad is outside the limits of joint {j}'
    return None


def upright_of(values) -> Upright:
    """Return the arm's own return upright from its `upright_*` parameters."""
    return Upright(values['upright_joint'], values['upright_position'], values['upright_speed'])


# What a node's inputs raise as it starts (a bad parameter, a missing file, a device or a
# robot that is not there): a user's to fix, so one line. Anything else is a bug.
START_ERRORS = (ValueError, OSError, RuntimeError, ParameterException)


def run(node_cls, args=None):
    """
    Run a node the Jazzy way: spin until Ctrl-C or shutdown, then clean up.

    A node that cannot start (START_ERRORS: a bad parameter, a missing file)
    exits with status 1 and one line that says why, not a traceback; any other
    error while it starts is a bug, raised with its traceback. A node that fails
    once running exits 1 with its traceback, unless the failure came after
    SIGINT or shutdown: a SIGINT that lands while rclpy takes a message
    surfaces as its RuntimeError 'Unable to convert call argument'
    (ros/joint_state_publisher#117), and that is the end that was asked for.

    SIGUSR1 writes every thread's stack to stderr and the node runs on
    (DUMP_STACKS_SIGNAL: `kill -USR1 <pid>` on a node that hangs).
    """
    faulthandler.register(DUMP_STACKS_SIGNAL, all_threads=True)
    interrupted = []

    def on_sigint(signum, frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)  # (before rclpy.init, which chains to it)
    rclpy.init(args=args)
    node = None
    try:
        node = node_cls()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - report, then exit non-zero
        if node is not None and (interrupted or not rclpy.ok()):
            print(f'during shutdown: {type(exc).__name__}: {exc}', file=sys.stderr)
            return
        if node is not None or not isinstance(exc, START_ERRORS):
            raise
        print(f'{node_cls.__name__} cannot start: {type(exc).__name__}: {exc}', file=sys.stderr)
        sys.exit(1)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
