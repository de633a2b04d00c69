# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Watch and drive a node graph from this process: the monitor node, a pour's record, a session.

Session joins the graph of a NodeProcesses with a Monitor node, waits until the
graph is connected (services ready, topics flowing), starts pours through the
`start` service and records what happens; every wait has a timeout. The tests,
`audio-pouring demo` and the benchmarks use it. A Monitor subclass can watch
more (the latency bench's, in bench/latency.py): Session(procs, monitor_class=...).
"""

from dataclasses import dataclass
from dataclasses import field
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from sensor_msgs.msg import Range
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import Float64
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .processes import NodeProcesses
from ..core.contracts import ARM_READY
from ..core.contracts import AudioMessageError
from ..core.contracts import unpack_audio
from ..nodes.common import LATCHED_QOS
from ..nodes.common import RELIABLE_QOS
from ..nodes.common import SENSOR_QOS
from ..nodes.common import STREAM_QOS
from ..nodes.messages import reading_of
from ..nodes.messages import seconds


def spin_until(executor, predicate, timeout=10.0, what='the condition', check=None):
    """Spin until predicate() holds; TimeoutError after timeout s; check() on each turn."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout:.0f} s waiting for {what}')
        if check is not None:
            check()
        executor.spin_once(timeout_sec=0.02)


@dataclass
class Record:
    """What the monitor saw of one pour."""

    target_m: float
    states: list = field(default_factory=list)  # (t, text)
    truth: list = field(default_factory=list)  # (t, H_a m)
    readings: list = field(default_factory=list)  # (t, H_a m or nan)
    stop_commands: list = field(default_factory=list)  # t
    stop_latency: float = None  # s, audio chunk -> first stop command (bench's LatencyMonitor)
    stop_src: float = None  # when the first stop command was published
    flow: list = field(default_factory=list)
    spilled_m3: float = 0.0
    start_t: float = 0.0
    audio: list = field(default_factory=list)  # (t received, samples, rate): for plots

    @property
    def final_state(self) -> str:
        return self.states[-1][1] if self.states else ''

    @property
    def final_m(self) -> float:
        return self.truth[-1][1] if self.truth else float('nan')

    def perception_error_before_stop(self, window_s=1.0) -> float:
        """
        Mean reading - truth (m) over the window_s before the first stop command.

        What the controller believed against what was there when it decided: a
        final error of the same size and opposite sign is perception's, not the
        stop compensation's.
        """
        if not self.stop_commands or not self.truth:
            return float('nan')
        stop = self.stop_commands[0]
        window = [r for r in self.readings if stop - window_s <= r[0] <= stop]
        if not window:
            return float('nan')
        t, h = np.array(window).T
        tt, th = np.array(self.truth).T
        return float(np.nanmean(h - np.interp(t, tt, th)))


class Monitor(Node):
    """An rclpy node in this process that watches the graph; fills `record` during a pour."""

    def __init__(self, context=None, namespace=''):
        super().__init__('pour_monitor', context=context, namespace=namespace)
        self.record = None
        self.state = ''
        # when the controller published `state` (DDS), as arm_states' times are
        self.state_sent_at = None
        self.truth = None
        self.flow = 0.0
        self.spilled = 0.0
        self.counts = {'audio': 0, 'air_column': 0, 'truth': 0}
        self.reading_t = []  # per air_column message: receipt time
        self.reading_stamp = []  # per air_column message: header stamp
        self.reading_values = []  # per air_column message: H_a m or None
        self.create_subscription(String, 'pour_state', self.on_state, LATCHED_QOS)
        self.create_subscription(Range, 'sim/air_column', self.on_truth, RELIABLE_QOS)
        self.create_subscription(Float64, 'sim/flow', self.on_flow, RELIABLE_QOS)
        self.create_subscription(Float64, 'sim/spilled', self.on_spilled, RELIABLE_QOS)
        # reliable and keep-all (a replay test counts every reading), but volatile:
        # it must match inference_node's volatile publisher as well as its
        # lossless (transient-local) one
        self.reading_sub = self.create_subscription(
            Range,
            'air_column',
            self.on_reading,
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.create_subscription(Float32MultiArray, 'audio', self.on_audio, STREAM_QOS)
        self.create_subscription(JointTrajectory, 'joint_trajectory', self.on_traj, RELIABLE_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_joints, SENSOR_QOS)
        # (t, max |joint velocity|, joint positions, the arm's stamp)
        self.joint_log = []
        # (t, text); t: the arm node's DDS publication time, so a busy test
        # process's own delay in receiving it does not count
        self.arm_states = []
        self.create_subscription(String, 'arm_state', self.on_arm_state, LATCHED_QOS)
        self.diagnostics = {}  # node name -> (level, message, {key: value})
        self.diagnostics_count = {}
        self.diagnostics_stamp = {}  # node name -> its last status's stamp (the node's clock)
        self.hardware = {}  # node name -> the hardware_id it names
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 50)
        self.start_client = self.create_client(Trigger, 'pour_controller_node/start')
        self.abort_client = self.create_client(Trigger, 'pour_controller_node/abort')
        self.sim_reset_client = self.create_client(Trigger, 'sim/reset')
        self.param_client = self.create_client(
            SetParameters, 'pour_controller_node/set_parameters'
        )

    def t(self):
        return time.time()

    def on_state(self, msg, info):
        self.state, self.state_sent_at = msg.data, 1e-9 * info['source_timestamp']
        if self.record is not None:
            self.record.states.append((self.t(), msg.data))

    def on_truth(self, msg):
        self.truth = msg.range
        self.counts['truth'] += 1
        if self.record is not None:
            self.record.truth.append((self.t(), msg.range))

    def on_flow(self, msg):
        self.flow = msg.data
        if self.record is not None:
            self.record.flow.append((self.t(), msg.data))

    def on_spilled(self, msg):
        self.spilled = msg.data

    def on_audio(self, msg):
        """Count a chunk and return its (samples, rate), None if malformed."""
        self.counts['audio'] += 1
        t = self.t()
        try:
            samples, rate = unpack_audio(msg)
        except AudioMessageError:
            return None  # a test's malformed chunk: spectrogram_node frames nothing of it
        if self.record is not None:
            self.record.audio.append((t, samples, rate))
        return samples, rate

    def on_reading(self, msg):
        self.counts['air_column'] += 1
        self.reading_t.append(self.t())
        self.reading_stamp.append(seconds(msg.header.stamp))
        v = reading_of(msg)
        self.reading_values.append(v)
        if self.record is not None:
            self.record.readings.append((self.reading_t[-1], np.nan if v is None else v))

    def on_traj(self, msg, info):
        if not msg.points and self.record is not None:
            if not self.record.stop_commands:
                self.record.stop_src = 1e-9 * info['source_timestamp']
            self.record.stop_commands.append(self.t())

    def on_joints(self, msg):
        speed = max(map(abs, msg.velocity), default=0.0)
        stamp = seconds(msg.header.stamp)
        self.joint_log.append((self.t(), speed, tuple(msg.position), stamp))
        if len(self.joint_log) > 20000:
            del self.joint_log[:10000]

    def on_arm_state(self, msg, info):
        self.arm_states.append((1e-9 * info['source_timestamp'], msg.data))

    def on_diagnostics(self, msg):
        for st in msg.status:
            # /diagnostics is one topic for every namespace: keep this graph's nodes only,
            # by their bare names
            node_ns, _, name = st.name.rpartition('/')
            if (node_ns or '/') != self.get_namespace():
                continue
            self.diagnostics[name] = (
                st.level[0] if isinstance(st.level, bytes) else st.level,
                st.message,
                {kv.key: kv.value for kv in st.values},
            )
            self.diagnostics_count[name] = self.diagnostics_count.get(name, 0) + 1
            self.diagnostics_stamp[name] = seconds(msg.header.stamp)
            self.hardware[name] = st.hardware_id

    def on_pour_end(self, rec):
        """Session.pour hands each finished pour's record here (for a subclass)."""


class Session:
    """
    An in-process monitor node on the graph of a NodeProcesses.

    It has the waits and calls a test or the demo needs; every wait has a timeout.
    monitor_class: Monitor or a subclass of it, built with context=.
    """

    def __init__(self, procs: NodeProcesses, monitor_class=Monitor):
        self.procs = procs
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = monitor_class(context=self.context, namespace=procs.namespace)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def spin_until(self, predicate, timeout, what):
        spin_until(self.executor, predicate, timeout, what, check=self.procs.check_alive)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_listened(self, nodes, timeout=60.0):
        """
        Wait until each node's diagnostics say its output has a matched subscriber.

        And until the monitor's air_column reader has matched its publisher. The
        graph seen from here (count_subscribers) fills in before either end has
        matched the other, and what a volatile publisher sends before the match
        is lost to that reader.
        """
        d = self.node.diagnostics

        def listened(name):
            return int(d.get(name, (0, '', {}))[2].get('subscribers', '0')) > 0

        self.spin_until(
            lambda: all(map(listened, nodes)) and self.node.reading_sub.get_publisher_count() > 0,
            timeout,
            f'subscribers matched by {nodes}',
        )

    def wait_connected(self, timeout=60.0, need_controller=True):
        n = self.node
        self.spin_until(
            lambda: n.counts['audio'] > 5 and n.counts['air_column'] > 5,
            timeout,
            'audio and air_column to flow',
        )
        if need_controller:
            self.spin_until(
                lambda: n.start_client.service_is_ready()
                and n.state
                and n.param_client.service_is_ready(),
                timeout,
                'the controller (start service, pour_state)',
            )
        # Past the start-up burst (every process importing and loading at once):
        # a second of readings (~62 frames) after everything is connected.
        settled = n.counts['air_column'] + 62
        self.spin_until(lambda: n.counts['air_column'] >= settled, timeout, 'a steady stream')

    def add_ur5_arm(self, host, params=None, timeout=60.0):
        """
        Start ur5_arm_node on the robot at host once the rest of the graph runs.

        (Five processes importing torch and rclpy at once on two cores is the
        worst stall a Python UR stand-in sees.)
        """
        n = self.node
        self.wait_connected(timeout, need_controller=False)
        self.procs.start('ur5_arm_node', {'robot_ip': host, **(params or {})})
        self.spin_until(
            lambda: n.arm_states and n.arm_states[-1][1] == ARM_READY, timeout, 'the arm'
        )
        self.wait_connected(timeout)

    def call(self, client, request, timeout=10.0):
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'a reply from {client.srv_name}')
        return future.result()

    def set_controller_params(self, **values):
        req = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        return self.call(self.node.param_client, req).results

    def reset_world(self):
        n = self.node
        self.spin_until(n.sim_reset_client.service_is_ready, 10.0, 'sim/reset')
        self.call(n.sim_reset_client, Trigger.Request())
        self.spin_until(lambda: n.truth is not None and n.flow == 0.0, 10.0, 'an empty world')

    def pour_until_heard(self, min_fill_s=1.0, target_m=0.03):
        """Start a pour and return once the stream has run for min_fill_s (for fault tests)."""
        n = self.node
        self.reset_world()
        self.set_controller_params(target_air_column=target_m)
        self.spin_until(
            lambda: self.call(n.start_client, Trigger.Request()).success, 30.0, 'a start'
        )
        self.spin_until(lambda: n.flow > 0.0 or n.state.startswith('ABORTED'), 30.0, 'the stream')
        self.spin_for(min_fill_s)
        if n.state != 'POURING':
            raise RuntimeError(f'the pour did not run: {n.state}')

    def pour(self, target_m, timeout=90.0, settle_s=1.0) -> Record:
        """One pour to target_m: start, wait for DONE/ABORTED and the last drop."""
        n = self.node
        results = self.set_controller_params(target_air_column=float(target_m))
        if not all(r.successful for r in results):
            raise ValueError('; '.join(r.reason for r in results))
        n.record = rec = Record(target_m, start_t=n.t())
        deadline = time.monotonic() + 30.0
        while True:  # until the controller sees the arm, perception and reset
            reply = self.call(n.start_client, Trigger.Request())
            if reply.success:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f'start refused: {reply.message}')
            self.spin_for(0.1)
        rec.start_t = n.t()
        # (judged on this pour's own state messages: the latched DONE of the
        # previous pour must not end this one)
        self.spin_until(
            lambda: any(st.startswith(('DONE', 'ABORTED')) for _, st in rec.states),
            timeout,
            'the pour to end',
        )
        quiet = time.monotonic()

        def settled():
            nonlocal quiet
            if n.flow > 0.0:
                quiet = time.monotonic()
            return time.monotonic() - quiet > settle_s

        self.spin_until(settled, 30.0, 'the stream to stop')
        rec.spilled_m3 = n.spilled
        n.record = None
        n.on_pour_end(rec)
        return rec
