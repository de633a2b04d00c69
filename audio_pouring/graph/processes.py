"""
Start the node graph as separate processes, run pours, collect, stop.

There is no `launch` on a PyPI ROS install, so this small orchestrator does
what a launch file would: start each node as its own process (with the same
`--ros-args` a user would pass), wait until they are connected (services
ready, topics flowing), start pours through the `start` service, record what
happens, and stop everything it started, also on errors. `make demo`, the
closed-loop tests and the latency benchmark use it.
"""

from dataclasses import dataclass
from dataclasses import field
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from bench.latency import chunk_publication
import numpy as np

from .env import apply_to_this_process
from .env import clean_dead_shm
from .env import DUMP_STACKS_SIGNAL
from .env import restore_this_process
from .env import ros_env
from ..nodes.messages import ARM_READY
from ..nodes.param_specs import NODES
from ..resources import SOURCE_ROOT

NODE_MODULES = {node: f'audio_pouring.nodes.{node}' for node in NODES}
BENCH_NODE_MODULES = {'dds_floor': 'bench.dds_floor'}  # not installed executables
STACK_DUMP_S = 0.5  # s a node that would not stop gets to write its stacks before SIGKILL


def ros_arg(value) -> str:
    """Format a Python value as a `-p name:=value` literal of the right ROS type."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if ('.' in repr(value) or 'e' in repr(value)) else f'{value}.0'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(ros_arg(v) for v in value) + ']'
    return str(value)


def _prepare_node_process():
    """
    Have a node die with the process that started it, and take SIGINT.

    Without the first, a test runner killed mid-test leaves its graph running, and
    the next runs share the CPU with it. SIGINT is how stop_all ends a node, but a
    process started from a background job inherits it ignored (bash ignores SIGINT
    in asynchronous commands without job control), and so did its nodes until their
    own handler was in place: a local CI run's fake_arm_node lost a SIGINT sent
    during its imports, spun on, and was killed 5 s later. At its default, such a
    SIGINT ends the node there (-SIGINT, which stop_all takes as a clean end).
    """
    import ctypes

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


class NodeProcesses:
    """
    Node processes of one isolated ROS graph; a context manager that kills them.

    Their logs go to workdir (a new temporary folder by default). A temporary
    one is removed when the block ends cleanly and kept, with a note on
    stderr, when it ends in an error or a node had to be killed, or always
    with keep_logs.
    """

    def __init__(self, domain_id=None, workdir=None, keep_logs=False):
        self._remove_workdir = workdir is None and not keep_logs
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix='audio_pouring_graph_'))
        self.env = ros_env(domain_id, self.workdir)
        self.procs = {}
        self.one_shot = set()
        self.killed = False  # a process died without closing its shared memory
        self.hung = False  # a node had to be killed at the end

    def start(self, exe, params=None, remaps=None, name=None, one_shot=False, env=None):
        """Start a node; one_shot: it may end by itself (exit 0), e.g. a replay; env: extra."""
        name = name or exe
        if one_shot:
            self.one_shot.add(name)
        module = NODE_MODULES.get(exe) or BENCH_NODE_MODULES[exe]
        args = [sys.executable, '-m', module, '--ros-args', '-r', f'__node:={name}']
        for k, v in (params or {}).items():
            args += ['-p', f'{k}:={ros_arg(v)}']
        for a, b in (remaps or {}).items():
            args += ['-r', f'{a}:={b}']
        with open(self.workdir / f'{name}.log', 'w') as log:
            self.procs[name] = subprocess.Popen(
                args,
                env={**self.env, **(env or {})},
                cwd=SOURCE_ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=_prepare_node_process,
            )
        return self.procs[name]

    def log(self, name) -> str:
        p = self.workdir / f'{name}.log'
        return p.read_text() if p.exists() else ''

    def _failure(self, what: dict) -> RuntimeError:
        details = '\n'.join(f'--- {n} {why}:\n{self.log(n)[-3000:]}' for n, why in what.items())
        return RuntimeError(f'node processes failed: {sorted(what)}\n{details}')

    def _died(self, name, p) -> bool:
        return p.poll() is not None and not (name in self.one_shot and p.returncode == 0)

    def check_alive(self):
        dead = {n: f'exited {p.returncode}' for n, p in self.procs.items() if self._died(n, p)}
        if dead:
            raise self._failure(dead)

    def reap(self, name, timeout=60.0) -> int:
        """Wait for a node that must end by itself (a refused start-up): its exit code."""
        code = self.procs[name].wait(timeout=timeout)  # (on a timeout, stop_all stops it)
        del self.procs[name]
        self.killed = self.killed or code < 0
        return code

    def kill(self, name, sig=signal.SIGKILL):
        """Kill a node on purpose (a fault test): it is no longer watched."""
        p = self.procs.pop(name)
        p.send_signal(sig)
        p.wait(timeout=10)
        self.killed = True

    def stop_all(self, timeout=5.0) -> dict:
        """
        SIGINT every node, SIGKILL those still running after timeout.

        Returns {name: what went wrong} for each node that had died before it
        was asked to stop, or exited non-zero on SIGINT. A node that had to be
        killed is only reported on stderr: under load, 2 of the ~60 graphs of a
        CI run had a node still in its shutdown after 5 s (it had done its work).
        Before the kill it is asked for its threads' stacks, which land in its
        log, and the logs are kept.
        """
        trouble = {}
        for n, p in self.procs.items():
            if self._died(n, p):
                trouble[n] = f'had exited {p.returncode} before the end'
            elif p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for n, p in self.procs.items():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.send_signal(DUMP_STACKS_SIGNAL)
                try:
                    p.wait(timeout=STACK_DUMP_S)  # (it runs on: faulthandler's dump)
                except subprocess.TimeoutExpired:
                    pass
                p.kill()
                p.wait()
                self.killed = self.hung = True
                print(
                    f'{n} did not stop within {timeout:g} s of SIGINT: killed; the stacks '
                    f'of its threads are at the end of {self.workdir / f"{n}.log"}',
                    file=sys.stderr,
                )
                continue
            # (-SIGINT: the signal came before the node's own handler was in place)
            if p.returncode not in (0, -signal.SIGINT):
                trouble.setdefault(n, f'exited {p.returncode} on SIGINT')
            self.killed = self.killed or p.returncode < 0
        return trouble

    def __enter__(self):
        # the in-process monitor joins the same graph, and leaves it at the end
        self._saved_env = apply_to_this_process(self.env)
        return self

    def __exit__(self, exc_type, *exc):
        trouble = self.stop_all()
        restore_this_process(self._saved_env)
        if self.killed:
            clean_dead_shm()
        keep = exc_type is not None or trouble or self.hung
        if self._remove_workdir and not keep:
            shutil.rmtree(self.workdir, ignore_errors=True)
        elif self._remove_workdir:
            print(f'node logs kept in {self.workdir}', file=sys.stderr)
        if trouble and exc_type is None:
            # a node that crashed after the last check, or on its way out
            raise self._failure(trouble)


def pour_graph(
    procs: NodeProcesses,
    container='glass',
    controller=None,
    mic=None,
    arm=None,
    arm_node='fake_arm_node',
):
    """Start the five nodes of the simulated pour loop; arm_node None: all but the arm."""
    from ..core.control import PourConfig

    start_pose = list(PourConfig().start_pose)
    if arm_node == 'fake_arm_node':
        arm = {'initial_positions': start_pose, **(arm or {})}
    if arm_node:
        procs.start(arm_node, arm)
    procs.start('fake_mic_node', {'container': container, **(mic or {})})
    procs.start('spectrogram_node')
    procs.start('inference_node', {'container': container})
    procs.start(
        'pour_controller_node',
        {'container': container, 'start_pose': start_pose, **(controller or {})},
    )


@dataclass
class Record:
    """What the monitor saw of one pour."""

    target_m: float
    states: list = field(default_factory=list)  # (t, text)
    truth: list = field(default_factory=list)  # (t, H_a m)
    readings: list = field(default_factory=list)  # (t, H_a m or nan)
    stop_commands: list = field(default_factory=list)  # t
    stop_latency: float = None  # s, audio chunk published -> first stop command published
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
        """Mean reading - truth (m) over the window_s before the first stop command.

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


def make_monitor():
    """Define the monitor: an rclpy node in this process that watches the graph."""
    from bench.dds_floor import OUT_TOPIC as FLOOR_TOPIC
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import Image
    from sensor_msgs.msg import JointState
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float32MultiArray
    from std_msgs.msg import Float64
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    from ..nodes.common import LATCHED_QOS
    from ..nodes.common import RELIABLE_QOS
    from ..nodes.common import SENSOR_QOS
    from ..nodes.common import STREAM_QOS
    from ..nodes.messages import AudioMessageError
    from ..nodes.messages import reading_of
    from ..nodes.messages import seconds
    from ..nodes.messages import unpack_audio

    class Monitor(Node):
        def __init__(self, context=None):
            super().__init__('pour_monitor', context=context)
            self.record = None
            self.state = ''
            self.truth = None
            self.flow = 0.0
            self.spilled = 0.0
            self.counts = {'audio': 0, 'air_column': 0, 'truth': 0}
            # Latency, from publication to publication (DDS source timestamps, the
            # same wall clock in every process): the audio chunk that completed a
            # frame (latency.chunk_publication) -> the frame's air_column -> a stop.
            self.chunk_t = []  # receipt time of each audio chunk
            self.chunk_seq, self.chunk_src = [], []  # its publication: number, time
            self.chunk_shape = set()  # (samples, rate) of the chunks
            self.frame_no = {}  # spectrogram stamp -> its publication: (number, time)
            self.reading_t = []  # per air_column message: receipt time
            self.reading_src = []  # per air_column message: publication time
            self.reading_stamp = []  # per air_column message: header stamp
            self.reading_values = []  # per air_column message: H_a m or None
            self.stop_latency = []  # audio chunk -> stop command (s), pours that ended DONE
            # (receipt time, audio chunk -> dds_floor's last hop (s), the chunk's publication)
            self.floor = []
            self.create_subscription(Range, FLOOR_TOPIC, self.on_floor, STREAM_QOS)
            self.create_subscription(String, 'pour_state', self.on_state, LATCHED_QOS)
            self.create_subscription(Range, 'sim/air_column', self.on_truth, RELIABLE_QOS)
            self.create_subscription(Float64, 'sim/flow', self.on_flow, RELIABLE_QOS)
            self.create_subscription(Float64, 'sim/spilled', self.on_spilled, RELIABLE_QOS)
            # reliable and deep (a replay test counts every reading), but volatile:
            # it must match inference_node's volatile publisher as well as its
            # lossless (transient-local) one
            self.reading_sub = self.create_subscription(
                Range,
                'air_column',
                self.on_reading,
                QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE),
            )
            self.create_subscription(Float32MultiArray, 'audio', self.on_audio, STREAM_QOS)
            self.create_subscription(Image, 'spectrogram', self.on_spectrogram, STREAM_QOS)
            self.create_subscription(
                JointTrajectory, 'joint_trajectory', self.on_traj, RELIABLE_QOS
            )
            self.create_subscription(JointState, 'joint_states', self.on_joints, SENSOR_QOS)
            # (t, max |joint velocity|, joint positions, the arm's stamp)
            self.joint_log = []
            # (t, text); t: the arm node's DDS publication time, so a busy test
            # process's own delay in receiving it does not count
            self.arm_states = []
            self.create_subscription(String, 'arm_state', self.on_arm_state, LATCHED_QOS)
            self.diagnostics = {}  # node name -> (level, message, {key: value})
            self.diagnostics_count = {}
            self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 50)
            self.start_client = self.create_client(Trigger, 'start')
            self.abort_client = self.create_client(Trigger, 'abort')
            self.sim_reset_client = self.create_client(Trigger, 'sim/reset')
            self.param_client = self.create_client(
                SetParameters, 'pour_controller_node/set_parameters'
            )

        def t(self):
            return time.time()

        def on_state(self, msg):
            self.state = msg.data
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

        def on_audio(self, msg, info):
            self.counts['audio'] += 1
            self.chunk_t.append(self.t())
            try:
                samples, rate = unpack_audio(msg)
            except AudioMessageError:
                return  # a test's malformed chunk: spectrogram_node frames nothing of it
            # (one audio publisher: sequence numbers are per publisher)
            self.chunk_seq.append(info['publication_sequence_number'])
            self.chunk_src.append(1e-9 * info['source_timestamp'])
            self.chunk_shape.add((len(samples), rate))
            if self.record is not None:
                self.record.audio.append((self.chunk_t[-1], samples, rate))

        def on_spectrogram(self, msg, info):
            self.frame_no[seconds(msg.header.stamp)] = (
                info['publication_sequence_number'],
                1e-9 * info['source_timestamp'],
            )

        def on_reading(self, msg, info):
            self.counts['air_column'] += 1
            self.reading_t.append(self.t())
            self.reading_src.append(1e-9 * info['source_timestamp'])
            self.reading_stamp.append(seconds(msg.header.stamp))
            v = reading_of(msg)
            self.reading_values.append(v)
            if self.record is not None:
                self.record.readings.append((self.reading_t[-1], np.nan if v is None else v))

        def on_floor(self, msg, info):
            chunk_src = seconds(msg.header.stamp)
            self.floor.append((self.t(), 1e-9 * info['source_timestamp'] - chunk_src, chunk_src))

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
                name = st.hardware_id
                self.diagnostics[name] = (
                    st.level[0] if isinstance(st.level, bytes) else st.level,
                    st.message,
                    {kv.key: kv.value for kv in st.values},
                )
                self.diagnostics_count[name] = self.diagnostics_count.get(name, 0) + 1

        def completing_chunks(self):
            """
            Pair each reading with the publication of the chunk that completed its frame.

            Returns those times (nan: not known) and the share of the frames that voted
            for the pairing (latency.chunk_publication); None where the chunks differ in
            size or rate (mic_node's blocks): the framing arithmetic needs one of each.
            """
            if len(self.chunk_shape) != 1:
                return None
            (samples, rate), = self.chunk_shape
            # (a spectrogram frame lost on its way here leaves its reading out)
            known = [j for j, st in enumerate(self.reading_stamp) if st in self.frame_no]
            out, agreement = np.full(len(self.reading_stamp), np.nan), 0.0
            if known:
                numbers, published = zip(*(self.frame_no[self.reading_stamp[j]] for j in known))
                out[known], agreement = chunk_publication(
                    numbers,
                    published,
                    self.chunk_seq,
                    self.chunk_src,
                    samples,
                    rate,
                )
            return out, agreement

        def frame_latencies(self, windows):
            """
            Return chunk -> air_column, as published (s), and the pairing's vote share.

            For the frames received in one of the (since, until) windows.
            """
            paired = self.completing_chunks()
            if paired is None:
                raise RuntimeError(
                    f'latency needs audio chunks of one size and rate, got {self.chunk_shape}'
                )
            chunks, agreement = paired
            lat = np.array(self.reading_src) - chunks
            inside = _within(self.reading_t, windows)
            return lat[np.isfinite(lat) & inside], agreement

        def floor_latencies(self, windows):
            """Audio chunk -> dds_floor's air_column, as published (s), in the windows."""
            t, lat, _ = np.array(self.floor).reshape(-1, 3).T
            return lat[_within(t, windows)]

        def stop_latency_of(self, rec):
            """Audio chunk published -> rec's first stop command published (s), or None."""
            paired = self.completing_chunks() if rec.stop_src is not None else None
            if paired is None:
                return None
            # the reading that made the controller stop: the last one published before it
            j = int(np.searchsorted(self.reading_src, rec.stop_src, side='right')) - 1
            chunk = paired[0][j] if j >= 0 else np.nan
            return None if not np.isfinite(chunk) else rec.stop_src - chunk

    return rclpy, Monitor


def _within(t, windows) -> np.ndarray:
    """Which of the times t fall in one of the (since, until) windows."""
    t = np.asarray(t, float)
    inside = np.zeros(len(t), bool)
    for since, until in windows:
        inside |= (t >= since) & (t <= until)
    return inside


class Session:
    """
    An in-process monitor node on the graph of a NodeProcesses.

    It has the waits and calls a test or the demo needs; every wait has a timeout.
    """

    def __init__(self, procs: NodeProcesses):
        self.procs = procs
        self.rclpy, monitor_cls = make_monitor()
        from rclpy.executors import SingleThreadedExecutor

        self.context = self.rclpy.Context()
        self.rclpy.init(context=self.context)
        self.node = monitor_cls(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def spin_until(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out after {timeout:.0f} s waiting for {what}')
            self.procs.check_alive()
            self.executor.spin_once(timeout_sec=0.02)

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
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.msg import ParameterType
        from rcl_interfaces.msg import ParameterValue
        from rcl_interfaces.srv import SetParameters

        req = SetParameters.Request()
        for k, v in values.items():
            pv = ParameterValue()
            if isinstance(v, bool):
                pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, v
            elif isinstance(v, float):
                pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, v
            elif isinstance(v, int):
                pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, v
            else:
                pv.type, pv.string_value = ParameterType.PARAMETER_STRING, str(v)
            req.parameters.append(Parameter(name=k, value=pv))
        return self.call(self.node.param_client, req).results

    def reset_world(self):
        from std_srvs.srv import Trigger

        n = self.node
        self.spin_until(n.sim_reset_client.service_is_ready, 10.0, 'sim/reset')
        self.call(n.sim_reset_client, Trigger.Request())
        self.spin_until(lambda: n.truth is not None and n.flow == 0.0, 10.0, 'an empty world')

    def pour_until_heard(self, min_fill_s=1.0, target_m=0.03):
        """Start a pour and return once the stream has run for min_fill_s (for fault tests)."""
        from std_srvs.srv import Trigger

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
        from std_srvs.srv import Trigger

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
        rec.stop_latency = n.stop_latency_of(rec)
        if rec.final_state == 'DONE' and rec.stop_latency is not None:
            n.stop_latency.append(rec.stop_latency)
        return rec
