# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Node tests: one node in this process, a fresh context, real DDS loopback."""

import array
import math
import time

from audio_pouring.core import ur5
from audio_pouring.core.dsp import Resampler
from audio_pouring.core.dsp import spectrogram_db
from audio_pouring.graph.monitor import spin_until
from audio_pouring.nodes.common import RELIABLE_QOS
from audio_pouring.nodes.common import SENSOR_QOS
from audio_pouring.nodes.common import STREAM_QOS
from audio_pouring.nodes.messages import pack_audio
from audio_pouring.nodes.messages import unpack_spectrogram
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from sensor_msgs.msg import Range
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import MultiArrayDimension


def wait_matched(executor, pub, timeout=10.0):
    spin_until(executor, lambda: pub.get_subscription_count() > 0, timeout)


class Probe(Node):
    def __init__(self):
        super().__init__('probe')
        self.frames, self.ranges, self.diag, self.status, self.hardware = [], [], {}, {}, {}
        self.audio = self.create_publisher(Float32MultiArray, 'audio', STREAM_QOS)
        self.spec_pub = self.create_publisher(Image, 'spectrogram', STREAM_QOS)
        self.create_subscription(Image, 'spectrogram', lambda m: self.frames.append(m), STREAM_QOS)
        self.create_subscription(
            Range, 'air_column', lambda m: self.ranges.append(m), RELIABLE_QOS
        )
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)

    def on_diag(self, msg):
        for s in msg.status:
            node = s.name.rsplit('/', 1)[-1]
            self.diag[node] = {kv.key: kv.value for kv in s.values}
            self.status[node] = (s.level, s.message)
            self.hardware[node] = s.hardware_id


@pytest.fixture
def graph(ros):
    ex = SingleThreadedExecutor()
    probe = Probe()
    ex.add_node(probe)
    yield ex, probe
    ex.shutdown()
    probe.destroy_node()


def assert_frames_are_the_batch_dsps(ex, probe, mono, rate):
    """Wait for spectrogram_node's frames of mono samples at rate: the batch DSP's."""
    ref = spectrogram_db(Resampler(rate).push(np.asarray(mono, np.float32)))
    spin_until(ex, lambda: len(probe.frames) >= len(ref))
    got = np.concatenate([unpack_spectrogram(m, 257) for m in probe.frames])
    np.testing.assert_allclose(got, ref, atol=1e-3)


def test_spectrogram_node_streams_what_the_batch_dsp_computes(graph):
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    ex, probe = graph
    node = SpectrogramNode()
    ex.add_node(node)
    wait_matched(ex, probe.audio)
    x = np.random.default_rng(0).standard_normal(44100 // 2).astype(np.float32) * 0.1
    for i in range(0, len(x), 706):
        probe.audio.publish(pack_audio(x[i:i + 706], 44100))
        ex.spin_once(timeout_sec=0.001)
    assert_frames_are_the_batch_dsps(ex, probe, x, 44100)
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in probe.frames]
    assert np.all(np.diff(stamps) >= 0)
    node.destroy_node()


def test_spectrogram_node_stamps_audio_chunks_with_their_capture_time(graph):
    from audio_pouring.nodes.messages import pack_audio_chunk
    from audio_pouring.nodes.messages import seconds
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode
    from audio_pouring_interfaces.msg import AudioChunk
    from rclpy.duration import Duration

    ex, probe = graph
    node = SpectrogramNode(parameter_overrides=[Parameter('audio_input', value='audio_chunk')])
    ex.add_node(node)
    pub = probe.create_publisher(AudioChunk, 'audio_chunk', STREAM_QOS)
    wait_matched(ex, pub)
    x = np.random.default_rng(1).standard_normal(48000 // 2).astype(np.float32) * 0.1
    # heard 5 s before it is sent (a recording's time, a slow link): the frames say so
    t0 = node.get_clock().now() - Duration(seconds=5.0)
    for i in range(0, len(x), 480):
        stamp = (t0 + Duration(nanoseconds=int(i / 48000 * 1e9))).to_msg()
        pub.publish(pack_audio_chunk(x[i:i + 480], 48000, stamp))
        ex.spin_once(timeout_sec=0.001)
    assert_frames_are_the_batch_dsps(ex, probe, x, 48000)
    stamps = np.array([seconds(m.header.stamp) for m in probe.frames])
    # frame k ends at 16 kHz sample 511 + 256 k of the stream, behind its resampler's delay
    want = t0.nanoseconds * 1e-9 + (511 + 256 * np.arange(len(stamps))) / 16000
    delay = node.resampler.delay_s
    np.testing.assert_allclose(stamps + delay, want, atol=1e-4)
    node.destroy_node()


def test_spectrogram_node_reads_audio_common_audio_as_its_info_says(graph):
    from audio_common_msgs.msg import AudioDataStamped
    from audio_common_msgs.msg import AudioInfo
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    ex, probe = graph
    node = SpectrogramNode(parameter_overrides=[Parameter('audio_input', value='audio_common')])
    ex.add_node(node)
    data_pub = probe.create_publisher(AudioDataStamped, 'audio_stamped', STREAM_QOS)
    info_pub = probe.create_publisher(AudioInfo, 'audio_info', RELIABLE_QOS)
    wait_matched(ex, data_pub)
    wait_matched(ex, info_pub)
    rng = np.random.default_rng(0)
    stereo = np.round(rng.standard_normal((48000 // 2, 2)) * 0.1 * 32768).astype('<i2')

    def send(block):
        msg = AudioDataStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.audio.data = block.tobytes()
        data_pub.publish(msg)

    send(stereo[:480])  # before its AudioInfo: the bytes mean nothing yet
    spin_until(ex, lambda: node.counts['rejected'] == 1, timeout=3.0)
    assert 'audio_info' in node.last_error
    info_pub.publish(AudioInfo(channels=2, sample_rate=48000, sample_format='S16LE',
                               coding_format='wave'))
    spin_until(ex, lambda: node.audio_info is not None, timeout=3.0)
    for i in range(0, len(stereo), 480):
        send(stereo[i:i + 480])
        ex.spin_once(timeout_sec=0.001)
    assert_frames_are_the_batch_dsps(ex, probe, stereo.mean(axis=1) / 32768, 48000)
    info_pub.publish(AudioInfo(channels=1, sample_rate=48000, sample_format='S16LE',
                               coding_format='mp3'))
    spin_until(ex, lambda: node.audio_info.coding_format == 'mp3', timeout=3.0)
    send(stereo[:480])
    spin_until(ex, lambda: node.counts['rejected'] == 2, timeout=3.0)
    assert 'raw PCM' in node.last_error
    node.destroy_node()


def _bad_audio():
    def msg(data, label='mono@44100Hz', size=None):
        m = Float32MultiArray()
        m.layout.dim = [
            MultiArrayDimension(
                label=label, size=len(data) if size is None else size, stride=len(data)
            )
        ]
        m.data = array.array('f', np.asarray(data, np.float32).tobytes())
        return m

    return [
        msg([0.1, float('nan')] * 300),
        msg([float('inf')] * 600),
        msg([]),
        msg(np.zeros(600), label='mono'),
        msg(np.zeros(600), label='mono@48000Hz'),
        msg(np.zeros(600), size=5),
        msg(np.full(600, 3276.7)),  # int16 PCM sent unscaled
        msg(np.zeros(600), label='mono@44101Hz'),  # 16000/44101: no device's rate
    ]


def test_spectrogram_node_survives_and_counts_bad_audio(graph):
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    ex, probe = graph
    node = SpectrogramNode()
    node.set_parameters([Parameter('expected_sample_rate', value=44100)])
    ex.add_node(node)
    wait_matched(ex, probe.audio)
    bad = _bad_audio()
    for m in bad:
        probe.audio.publish(m)
    spin_until(ex, lambda: node.counts['rejected'] == len(bad), timeout=3)
    ex.spin_once(timeout_sec=0.1)
    assert probe.frames == [] and node.counts['frames'] == 0
    # and it still works afterwards
    probe.audio.publish(pack_audio(np.zeros(2000, np.float32), 44100))
    spin_until(ex, lambda: len(probe.frames) > 0)
    # (a tick before the last reject would say fewer)
    spin_until(
        ex,
        lambda: probe.diag.get('spectrogram_node', {}).get('rejected') == str(len(bad)),
        timeout=3.0,
    )
    node.destroy_node()


def test_spectrogram_node_counts_clipped_samples_and_warns(graph):
    from audio_pouring.nodes.common import OK
    from audio_pouring.nodes.common import WARN
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    node = SpectrogramNode()
    quiet = 0.1 * np.sin(np.arange(2000) / 5.0).astype(np.float32)
    node.on_audio(pack_audio(quiet, 44100))
    assert node.counts['clipped_samples'] == 0 and node.diagnostics()[0] == OK
    hot = np.clip(1.02 * np.sin(np.arange(2000) / 5.0), -1, 1).astype(np.float32)
    node.on_audio(pack_audio(hot, 44100))  # its peaks clipped: heard, counted
    level, msg, values = node.diagnostics()
    assert 100 < values['clipped_samples'] < 500 and level == WARN and 'clipped' in msg
    square = np.sign(np.sin(np.arange(2000) / 5.0)).astype(np.float32)  # full scale
    node.on_audio(pack_audio(square, 44100))  # the clipping's sound: refused
    assert node.counts['rejected'] == 1 and '% of the samples clipped' in node.last_error
    node.destroy_node()


def test_spectrogram_node_warns_while_the_audio_rate_keeps_changing(graph):
    from audio_pouring.nodes.common import OK
    from audio_pouring.nodes.common import WARN
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    node = SpectrogramNode()
    for _ in range(3):
        node.on_audio(pack_audio(np.zeros(2000, np.float32), 44100))
    assert node.diagnostics()[0] == OK
    frames = node.counts['frames']
    for k in range(20):  # two publishers on `audio`, at 44.1 and 16 kHz
        node.on_audio(pack_audio(np.zeros(200, np.float32), (16000, 44100)[k % 2]))
    level, msg, values = node.diagnostics()
    assert level == WARN and '20 audio rate changes' in msg and values['frames'] == frames
    assert node.counts['rejected'] == 0
    node.destroy_node()


def test_spectrogram_node_warns_of_audio_sampled_below_what_the_model_hears(graph):
    from audio_pouring.nodes.common import OK
    from audio_pouring.nodes.common import WARN
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    for rate, level in ((8000, WARN), (11025, WARN), (16000, OK), (48000, OK)):
        node = SpectrogramNode()
        node.on_audio(pack_audio(np.zeros(2000, np.float32), rate))  # 8 kHz: telephony
        got, msg, _ = node.diagnostics()
        assert got == level and (f'holds nothing above {rate // 2} Hz' in msg) == (level == WARN)
        node.destroy_node()


def test_inference_node_reads_each_frame_and_resets(graph, tiny_model):
    from audio_pouring.nodes.inference_node import InferenceNode
    from audio_pouring.nodes.messages import pack_spectrogram
    from std_srvs.srv import Trigger

    ex, probe = graph
    node = InferenceNode(parameter_overrides=[Parameter('model_path', value=str(tiny_model))])
    ex.add_node(node)
    wait_matched(ex, probe.spec_pub)
    frames = np.random.default_rng(1).normal(-60, 20, (12, 257)).astype(np.float32)
    for f in frames:
        probe.spec_pub.publish(pack_spectrogram(f[None], node.get_clock().now().to_msg()))
    bad = Image(encoding='mono8', height=3, width=1, data=b'abc')
    probe.spec_pub.publish(bad)
    spin_until(ex, lambda: len(probe.ranges) == 13)
    values = [m.range for m in probe.ranges]
    assert sum(math.isnan(v) for v in values) == 1  # the malformed image: REP 117 invalid
    assert node.counts['frames'] == 12
    assert all(m.radiation_type == Range.ULTRASOUND for m in probe.ranges)
    cli = probe.create_client(Trigger, 'inference_node/reset')
    spin_until(ex, cli.service_is_ready)
    fut = cli.call_async(Trigger.Request())
    spin_until(ex, fut.done)
    assert fut.result().success and node.counts['resets'] == 1
    assert not node.set_parameters([Parameter('spike_threshold', value=-0.001)])[0].successful
    assert node.readout.spikes.threshold_mm == pytest.approx(3.0)
    assert node.set_parameters([Parameter('spike_threshold', value=0.0)])[0].successful
    assert node.readout.spikes.threshold_mm == 0.0
    node.destroy_node()


def test_inference_node_gives_its_readings_the_ensembles_spread_as_variance(graph, tmp_path):
    from audio_pouring.core.model import ensemble
    from audio_pouring.core.model import ModelConfig
    from audio_pouring.core.model import PouringNet
    from audio_pouring.core.model import save_model
    from audio_pouring.nodes.inference_node import InferenceNode
    from audio_pouring.nodes.messages import pack_spectrogram
    import torch

    cfg = ModelConfig(  # presence threshold 0: a reading on every frame
        norm_mean=tuple([-60.0] * 257), norm_std=tuple([20.0] * 257), presence_threshold=0.0
    )
    members = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        members.append(PouringNet(cfg).eval())
    path = tmp_path / 'pair.pt'
    save_model(ensemble(members), path)
    ex, probe = graph
    node = InferenceNode(parameter_overrides=[
        Parameter('model_path', value=str(path)), Parameter('spike_threshold', value=0.0),
    ])
    ex.add_node(node)
    wait_matched(ex, probe.spec_pub)
    frames = np.random.default_rng(1).normal(-60, 20, (5, 257)).astype(np.float32)
    for f in frames:
        probe.spec_pub.publish(pack_spectrogram(f[None], node.get_clock().now().to_msg()))
    spin_until(ex, lambda: len(probe.ranges) == 5)
    assert all(math.isfinite(m.range) for m in probe.ranges)
    assert all(m.variance > 0.0 for m in probe.ranges)
    assert probe.ranges[-1].variance == pytest.approx(node.readout.net.variance_mm2 / 1e6)
    node.destroy_node()


def test_inference_node_fuses_the_tracker_only_when_told_the_container(graph, tiny_model):
    from audio_pouring.nodes.inference_node import InferenceNode

    node = InferenceNode(parameter_overrides=[Parameter('model_path', value=str(tiny_model))])
    assert node.readout.tracker is None
    refused = node.set_parameters([Parameter('tracker_weight', value=0.75)])[0]
    assert not refused.successful and 'container' in refused.reason
    assert node.readout.tracker is None
    for name, value in (('container', 'glass'), ('tracker_weight', 0.75)):
        assert node.set_parameters([Parameter(name, value=value)])[0].successful
    glass = node.containers['glass']
    assert node.readout.tracker_weight == 0.75
    assert node.readout.tracker.grid_mm[-1] == pytest.approx(1e3 * glass.height + 10.0)
    # mid-pour, the same values again or a new weight keep the tracker (and where it is)
    tracker = node.readout.tracker
    for name, value in (('container', 'glass'), ('tracker_weight', 0.75)):
        assert node.set_parameters([Parameter(name, value=value)])[0].successful
    assert node.set_parameters([Parameter('tracker_weight', value=0.5)])[0].successful
    assert node.readout.tracker is tracker
    assert node.readout.tracker_weight == 0.5
    # while the controller pours, no new container nor a tracker taken away or added: a
    # tracker started afresh reads as if the container were empty (a late stop)
    from audio_pouring.nodes.common import LATCHED_QOS
    from std_msgs.msg import String

    ex, probe = graph
    ex.add_node(node)
    controller = probe.create_publisher(String, 'pour_state', LATCHED_QOS)
    controller.publish(String(data='POURING'))
    spin_until(ex, lambda: node.pour_state == 'POURING', timeout=10.0)
    for name, value in (('container', 'mug'), ('tracker_weight', 0.0)):
        refused = node.set_parameters([Parameter(name, value=value)])[0]
        assert not refused.successful and 'while a pour runs (POURING)' in refused.reason
    assert node.readout.tracker is tracker and node.p['container'] == 'glass'
    assert node.set_parameters([Parameter('container', value='glass')])[0].successful
    # a controller gone mid-pour leaves POURING here, and no pour runs: a container is taken
    probe.destroy_publisher(controller)
    spin_until(ex, lambda: node.count_publishers('pour_state') == 0, timeout=10.0)
    assert node.set_parameters([Parameter('container', value='mug')])[0].successful
    assert node.set_parameters([Parameter('container', value='glass')])[0].successful
    ex.remove_node(node)
    assert not node.set_parameters([Parameter('container', value='')])[0].successful
    assert node.set_parameters([Parameter('tracker_weight', value=0.0)])[0].successful
    assert node.readout.tracker is None
    node.destroy_node()


def test_inference_node_reads_a_bottle_by_the_network_alone(graph, tiny_model, tmp_path):
    from audio_pouring.nodes.inference_node import InferenceNode

    (tmp_path / 'containers.yaml').write_text(
        'containers:\n'
        '  carafe: {profile: [[0.0, 0.048], [0.15, 0.048], [0.19, 0.022], [0.25, 0.022]]}\n'
        '  glass: {profile: [[0.0, 0.03], [0.12, 0.03]]}\n'
    )
    node = InferenceNode(parameter_overrides=[
        Parameter('model_path', value=str(tiny_model)),
        Parameter('containers_file', value=str(tmp_path / 'containers.yaml')),
        Parameter('container', value='carafe'),
        Parameter('tracker_weight', value=0.75),
    ])
    assert node.readout.tracker is None  # its neck: the tracker would read it ~160 mm off
    assert node.set_parameters([Parameter('container', value='glass')])[0].successful
    assert node.readout.tracker is not None
    assert node.set_parameters([Parameter('container', value='carafe')])[0].successful
    assert node.readout.tracker is None
    node.destroy_node()


def test_inference_node_counts_frames_lost_upstream_and_warns(graph, tiny_model):
    from audio_pouring.nodes.common import OK
    from audio_pouring.nodes.common import WARN
    from audio_pouring.nodes.inference_node import InferenceNode
    from audio_pouring.nodes.messages import pack_spectrogram
    from builtin_interfaces.msg import Time as TimeMsg

    node = InferenceNode(parameter_overrides=[Parameter('model_path', value=str(tiny_model))])
    frame = np.full((1, 257), -60.0, np.float32)

    def at(t):
        node.on_spectrogram(pack_spectrogram(frame, TimeMsg(sec=int(t), nanosec=int(t % 1 * 1e9))))

    for k in range(10):
        at(100.0 + 0.016 * k)
    assert node.counts['lost_frames'] == 0 and node.diagnostics()[0] == OK
    at(100.0 + 0.016 * 13)  # frames 10-12 never came
    level, msg, values = node.diagnostics()
    assert values['lost_frames'] == 3 and level == WARN and 'gap of 64 ms' in msg
    at(105.0)  # a new stream, not a loss
    at(90.0)  # a clock that went back
    assert node.counts['lost_frames'] == 3 and node.counts['frames'] == 13
    node.destroy_node()


def test_spectrogram_node_diagnostics_warn_once_its_audio_stops(graph):
    from audio_pouring.nodes.common import OK
    from audio_pouring.nodes.common import WARN
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    ex, probe = graph
    node = SpectrogramNode()
    ex.add_node(node)
    wait_matched(ex, probe.audio)
    chunk = pack_audio(np.zeros(2000, np.float32), 44100)

    def streaming():
        # Audio keeps coming until /diagnostics says OK: one chunk alone may be lost (best
        # effort), or go quiet before the 1 Hz diagnostics tick that would have said OK.
        probe.audio.publish(chunk)
        return probe.status.get('spectrogram_node', (None,))[0] == OK

    spin_until(ex, streaming, timeout=5)
    # a microphone that died: said in /diagnostics, not first by an aborted pour
    spin_until(ex, lambda: probe.status['spectrogram_node'][0] == WARN, timeout=5)
    assert probe.status['spectrogram_node'][1].startswith('no audio for')
    assert probe.hardware['spectrogram_node'] == 'none'  # it drives no device
    node.destroy_node()


def test_joint_states_reach_a_reliable_reader_as_ros2_controls_do(graph):
    # robot_state_publisher and MoveIt read joint_states reliably: a best-effort writer
    # would match none of them
    from audio_pouring.nodes.fake_arm_node import FakeArmNode
    from sensor_msgs.msg import JointState

    ex, probe = graph
    got = []
    probe.create_subscription(JointState, 'joint_states', got.append, RELIABLE_QOS)
    node = FakeArmNode()
    ex.add_node(node)
    spin_until(ex, lambda: len(got) >= 3, timeout=5)
    assert list(got[-1].name) == list(UR5)
    ex.remove_node(node)
    node.destroy_node()


def test_the_simulated_devices_say_so_in_their_diagnostics(graph):
    from audio_pouring.nodes.fake_arm_node import FakeArmNode
    from audio_pouring.nodes.fake_mic_node import FakeMicNode

    ex, probe = graph
    nodes = [FakeArmNode(), FakeMicNode()]
    for node in nodes:
        ex.add_node(node)
    spin_until(ex, lambda: {'fake_arm_node', 'fake_mic_node'} <= set(probe.hardware), timeout=5)
    assert probe.hardware['fake_arm_node'] == 'simulated UR5'
    assert probe.hardware['fake_mic_node'] == 'simulated microphone'
    for node in nodes:
        ex.remove_node(node)
        node.destroy_node()


def test_pour_recorder_node_under_a_namespace_still_hears_the_absolute_diagnostics(graph):
    from audio_pouring.nodes.pour_recorder_node import PourRecorderNode

    node = PourRecorderNode(namespace='/cell1')
    topics = {s.topic_name for s in node.subscriptions}
    # (report --summary reads the container and target from the controller's diagnostics)
    assert '/diagnostics' in topics and '/cell1/audio' in topics and '/cell1/pour_state' in topics
    node.destroy_node()


UR5 = ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
       'wrist_2_joint', 'wrist_3_joint')


def _controller(tiny_model):
    from audio_pouring.nodes.pour_controller_node import PourControllerNode

    return PourControllerNode(parameter_overrides=[Parameter('model_path', value=str(tiny_model))])


def test_with_the_ur_driver_the_controller_starts_only_while_its_program_runs(graph, tiny_model):
    from audio_pouring.core.control import PourError
    from audio_pouring.nodes.common import LATCHED_QOS
    from audio_pouring.nodes.pour_controller_node import PourControllerNode
    from std_msgs.msg import Bool

    ex, probe = graph
    node = PourControllerNode(parameter_overrides=[
        Parameter('model_path', value=str(tiny_model)),
        Parameter('arm_driver', value='ur_driver'),
    ])
    ex.add_node(node)

    def refusal():
        try:
            node.ctl.start(node.now())
        except PourError as exc:
            return str(exc)

    assert 'no robot_program_running' in refusal()  # the driver not heard: not ready
    pub = probe.create_publisher(Bool, 'robot_program_running', LATCHED_QOS)
    pub.publish(Bool(data=False))  # a protective stop ended External Control
    spin_until(ex, lambda: 'External Control' in refusal(), timeout=10)
    pub.publish(Bool(data=True))
    spin_until(ex, lambda: 'joint_states' in refusal(), timeout=10)  # the next check on
    ex.remove_node(node)
    node.destroy_node()


def test_pour_controller_node_reads_joint_states_by_name_and_drops_malformed_ones(
    graph, tiny_model
):
    from sensor_msgs.msg import JointState

    node = _controller(tiny_model)
    home = node.ctl.cfg.start_pose
    # another driver's order: each joint is taken by its name
    node.on_joint_states(JointState(name=UR5[::-1], position=home[::-1]))
    assert node.ctl.positions == home
    tilted = home[:5] + (home[5] + 0.3,)
    node.on_joint_states(JointState(name=UR5, position=tilted))
    assert node.ctl.positions == tilted
    for bad in (
        JointState(name=UR5, velocity=[0.0] * 6),  # no positions: allowed by the message
        JointState(name=UR5[:5], position=home[:5]),  # a joint missing
        JointState(name=UR5, position=home[:5] + (math.nan,)),
    ):
        node.on_joint_states(bad)  # (must not raise: it would kill the node mid-pour)
    assert node.ctl.positions == tilted
    assert node.bad_joint_states + node.ctl.bad_joint_states == 3
    assert node.diagnostics()[2]['bad_joint_states'] == 3
    node.destroy_node()


def test_pour_controller_node_takes_the_start_pose_tolerance_as_a_parameter(graph, tiny_model):
    node = _controller(tiny_model)
    assert node.set_parameters([Parameter('position_tolerance', value=0.02)])[0].successful
    assert node.ctl.cfg.position_tolerance == 0.02
    # (0.5 rad off start_pose, the tilt would swing the other joints while it pours)
    assert not node.set_parameters([Parameter('position_tolerance', value=0.5)])[0].successful
    assert node.ctl.cfg.position_tolerance == 0.02
    node.destroy_node()


def test_pour_controller_node_tells_its_controller_the_container_for_the_flow_cap(
    graph, tiny_model
):
    node = _controller(tiny_model)
    assert node.ctl.cfg.container is None  # (no container: only the rate cap)
    assert node.set_parameters([Parameter('container', value='wide_jar')])[0].successful
    assert node.ctl.cfg.container == node.containers['wide_jar']
    assert node.set_parameters([Parameter('container', value='')])[0].successful
    assert node.ctl.cfg.container is None
    node.destroy_node()


def test_pour_controller_node_refuses_a_target_air_column_that_a_volume_overrides(
    graph, tiny_model
):
    node = _controller(tiny_model)
    node.set_parameters([Parameter('container', value='glass')])
    assert node.set_parameters([Parameter('target_volume', value=100.0)])[0].successful
    by_volume = node.ctl.cfg.target_air_column
    result = node.set_parameters([Parameter('target_air_column', value=0.09)])[0]
    # (it used to be accepted, and the pour went on to the volume)
    assert not result.successful and 'target_volume is set' in result.reason
    assert node.ctl.cfg.target_air_column == by_volume and node.p['target_air_column'] == 0.05
    # a parameter dump loaded back, one parameter at a time: the unchanged value passes
    assert node.set_parameters([Parameter('target_air_column', value=0.05)])[0].successful
    both = [Parameter('target_volume', value=0.0), Parameter('target_air_column', value=0.09)]
    assert node.set_parameters_atomically(both).successful
    assert node.ctl.cfg.target_air_column == 0.09
    node.destroy_node()


def test_a_pour_goal_sets_the_target_through_the_parameters_and_their_checks(graph, tiny_model):
    from action_msgs.msg import GoalStatus
    from audio_pouring_interfaces.action import Pour
    from rclpy.action import ActionClient

    ex, probe = graph
    node = _controller(tiny_model)
    ex.add_node(node)
    node.set_parameters([Parameter('container', value='glass')])
    assert node.set_parameters([Parameter('target_volume', value=100.0)])[0].successful
    client = ActionClient(probe, Pour, 'pour_controller_node/pour')
    spin_until(ex, client.server_is_ready, timeout=10.0)

    def send(goal):
        sent = client.send_goal_async(goal)
        spin_until(ex, sent.done, timeout=10.0)
        return sent.result()

    assert not send(Pour.Goal(target_volume=10000.0)).accepted  # beyond the glass
    assert not send(Pour.Goal(container='no_such_cup')).accepted
    assert node.p['target_volume'] == 100.0  # a refused goal changes nothing
    # an H_a target while a volume is set: both change at once, as the goal means
    handle = send(Pour.Goal(target_air_column=0.09))
    assert handle.accepted
    done = handle.get_result_async()
    spin_until(ex, done.done, timeout=10.0)
    # no inference_node here: the pour cannot start, and says why
    assert done.result().status == GoalStatus.STATUS_ABORTED
    assert 'inference reset service' in done.result().result.reason
    assert (node.p['target_volume'], node.p['target_air_column']) == (0.0, 0.09)
    assert node.ctl.cfg.target_air_column == 0.09
    client.destroy()
    node.destroy_node()


def _send_pour_goal(ex, probe, target_air_column=0.09):
    """Send pour_controller_node a Pour goal it accepts: (client, goal handle, result future)."""
    from audio_pouring_interfaces.action import Pour
    from rclpy.action import ActionClient

    client = ActionClient(probe, Pour, 'pour_controller_node/pour')
    spin_until(ex, client.server_is_ready, timeout=10.0)
    sent = client.send_goal_async(Pour.Goal(target_air_column=target_air_column))
    spin_until(ex, sent.done, timeout=10.0)
    assert sent.result().accepted
    return client, sent.result(), sent.result().get_result_async()


def test_a_pour_goal_sent_before_the_reset_service_is_found_waits_for_it(graph, tiny_model):
    from audio_pouring_interfaces.action import Pour
    from std_srvs.srv import Trigger

    ex, probe = graph
    node = _controller(tiny_model)
    ex.add_node(node)
    client, _, done = _send_pour_goal(ex, probe)
    t0 = time.monotonic()  # inference_node comes up half a second after the goal
    spin_until(ex, lambda: time.monotonic() > t0 + 0.5, timeout=10.0)
    assert not done.done()  # still waiting for the reset service, not aborted
    # a second goal meanwhile is refused: its target would be the first pour's
    second = client.send_goal_async(Pour.Goal(target_air_column=0.12))
    spin_until(ex, second.done, timeout=10.0)
    assert not second.result().accepted
    assert node.p['target_air_column'] == 0.09
    probe.create_service(Trigger, 'inference_node/reset', lambda request, response: response)
    spin_until(ex, done.done, timeout=20.0)
    # found: the pour's own checks answer (no arm here), not the missing service
    reason = done.result().result.reason
    assert reason and 'inference reset service' not in reason
    client.destroy()
    node.destroy_node()


def test_a_pour_goal_sent_before_the_first_readings_waits_for_them(graph, tiny_model):
    from action_msgs.msg import GoalStatus
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    ex, probe = graph
    node = _controller(tiny_model)
    ex.add_node(node)
    probe.create_service(Trigger, 'inference_node/reset', lambda request, response: response)
    spin_until(ex, node.reset_client.service_is_ready, timeout=10.0)
    client, handle, done = _send_pour_goal(ex, probe)
    t0 = time.monotonic()  # no joint_states nor air_column yet: the arm and the mic come up
    spin_until(ex, lambda: time.monotonic() > t0 + 0.5, timeout=10.0)
    assert not done.done()  # (it used to abort: 'no fresh air_column')

    def inputs():
        node.on_arm_state(String(data='READY'))
        node.on_joint_states(JointState(name=UR5, position=node.ctl.cfg.start_pose))
        silence = Range(range=math.nan)  # heard, no pour yet
        silence.header.stamp = node.get_clock().now().to_msg()
        node.on_air_column(silence)
        return node.ctl.state.value == 'POURING'

    spin_until(ex, inputs, timeout=10.0)
    handle.cancel_goal_async()
    spin_until(ex, done.done, timeout=10.0)
    assert done.result().status == GoalStatus.STATUS_CANCELED
    client.destroy()
    node.destroy_node()


def test_a_pour_goal_waiting_for_the_reset_service_is_ended_by_abort_and_holds_off_start(
    graph, tiny_model
):
    from action_msgs.msg import GoalStatus
    from std_srvs.srv import Trigger

    ex, probe = graph
    node = _controller(tiny_model)
    ex.add_node(node)
    client, _, done = _send_pour_goal(ex, probe)
    assert node.claimed == 'a Pour goal'

    def call(name):
        cli = probe.create_client(Trigger, f'pour_controller_node/{name}')
        spin_until(ex, cli.service_is_ready, timeout=10.0)
        fut = cli.call_async(Trigger.Request())
        spin_until(ex, fut.done, timeout=10.0)
        return fut.result()

    # the goal has set the pour's target: start would pour to it, outside the goal
    started = call('start')
    assert not started.success and 'Pour goal' in started.message
    assert not done.done()
    assert call('abort').success  # (it used to say so, and the goal began after it)
    probe.create_service(Trigger, 'inference_node/reset', lambda request, response: response)
    spin_until(ex, done.done, timeout=20.0)
    assert done.result().status == GoalStatus.STATUS_ABORTED
    assert done.result().result.reason == 'abort requested'
    assert node.ctl.state.value == 'IDLE' and node.claimed is None
    client.destroy()
    node.destroy_node()


def _ready_inputs(node):
    """Tell the controller the arm is READY at start_pose and the mic hears no pour yet."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    node.on_arm_state(String(data='READY'))
    node.on_joint_states(JointState(name=UR5, position=node.ctl.cfg.start_pose))
    silence = Range(range=math.nan)
    silence.header.stamp = node.get_clock().now().to_msg()
    node.on_air_column(silence)


def test_a_pour_goal_naming_a_container_has_inference_node_read_for_it(graph, tiny_model):
    from audio_pouring.nodes.inference_node import InferenceNode
    from audio_pouring_interfaces.action import Pour
    from rclpy.action import ActionClient

    ex, probe = graph
    inference = InferenceNode(parameter_overrides=[
        Parameter('model_path', value=str(tiny_model)), Parameter('container', value='glass'),
    ])
    node = _controller(tiny_model)
    node.set_parameters([Parameter('container', value='glass')])
    ex.add_node(inference)
    ex.add_node(node)
    client = ActionClient(probe, Pour, 'pour_controller_node/pour')
    spin_until(ex, client.server_is_ready, timeout=10.0)
    _ready_inputs(node)
    sent = client.send_goal_async(Pour.Goal(target_air_column=0.06, container='mug'))
    spin_until(ex, lambda: node.ctl.state.value == 'POURING', timeout=10.0)
    # (it read on with the glass's mouth: the goal's mug was the controller's alone)
    assert inference.p['container'] == 'mug'
    # nor does the pour's container change while it runs: inference_node reads for the mug
    changed = node.set_parameters([Parameter('container', value='glass')])[0]
    assert not changed.successful and 'while a pour runs' in changed.reason
    sent.result().cancel_goal_async()
    spin_until(ex, lambda: node.claimed is None, timeout=10.0)
    client.destroy()
    for n in (node, inference):
        ex.remove_node(n)
        n.destroy_node()


def test_a_container_inference_node_refuses_or_cannot_be_told_is_no_start(
    graph, tiny_model, tmp_path
):
    from audio_pouring.nodes.inference_node import InferenceNode
    from std_srvs.srv import Trigger

    ex, probe = graph
    node = _controller(tiny_model)
    node.set_parameters([Parameter('container', value='wide_jar')])
    ex.add_node(node)
    start = probe.create_client(Trigger, 'pour_controller_node/start')
    spin_until(ex, start.service_is_ready, timeout=10.0)

    def call_start():
        _ready_inputs(node)
        fut = start.call_async(Trigger.Request())
        spin_until(ex, fut.done, timeout=10.0)
        return fut.result()

    # a reset service, but no inference_node to tell the container
    reset = probe.create_service(Trigger, 'inference_node/reset', lambda req, resp: resp)
    spin_until(ex, node.reset_client.service_is_ready, timeout=10.0)
    answer = call_start()
    assert not answer.success and 'set_parameters not available' in answer.message
    probe.destroy_service(reset)
    # an inference_node whose containers have no wide_jar
    mine = tmp_path / 'containers.yaml'
    mine.write_text('containers:\n  glass:\n    profile: [[0.0, 0.03], [0.12, 0.03]]\n')
    inference = InferenceNode(parameter_overrides=[
        Parameter('model_path', value=str(tiny_model)),
        Parameter('containers_file', value=str(mine)),
    ])
    ex.add_node(inference)
    spin_until(ex, lambda: node.inference_params.service_is_ready()
               and node.reset_client.service_is_ready(), timeout=10.0)
    answer = call_start()
    assert not answer.success and "refused container 'wide_jar'" in answer.message
    assert node.ctl.state.value == 'IDLE' and inference.p['container'] == ''
    node.set_parameters([Parameter('container', value='glass')])
    assert call_start().success  # one it knows: told, and the pour starts
    assert inference.p['container'] == 'glass' and node.ctl.state.value == 'POURING'
    node.ctl.abort(node.now(), 'test over')
    for n in (node, inference):
        ex.remove_node(n)
        n.destroy_node()


def test_a_cancel_or_an_abort_while_inference_node_is_told_the_container_pours_nothing(
    graph, tiny_model
):
    import threading

    from action_msgs.msg import GoalStatus
    from audio_pouring_interfaces.action import Pour
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.action import ActionClient
    from std_srvs.srv import Trigger

    told, answer = threading.Event(), threading.Event()

    class BusyInference(Node):  # answers the container set only when the test says so
        def __init__(self):
            super().__init__('inference_node')
            self.declare_parameter('container', '')
            self.add_on_set_parameters_callback(self.check)
            self.create_service(Trigger, '~/reset', lambda request, response: response)

        def check(self, params):
            told.set()
            answer.wait(10.0)
            return SetParametersResult(successful=True)

    busy = BusyInference()
    own = SingleThreadedExecutor()
    own.add_node(busy)
    threading.Thread(target=own.spin, daemon=True).start()
    ex, probe = graph
    node = _controller(tiny_model)
    node.set_parameters([Parameter('container', value='glass')])
    ex.add_node(node)
    spin_until(ex, lambda: node.inference_params.service_is_ready()
               and node.reset_client.service_is_ready(), timeout=10.0)
    client = ActionClient(probe, Pour, 'pour_controller_node/pour')
    spin_until(ex, client.server_is_ready, timeout=10.0)
    _ready_inputs(node)
    sent = client.send_goal_async(Pour.Goal(target_air_column=0.06))
    spin_until(ex, told.is_set, timeout=10.0)
    cancel = sent.result().cancel_goal_async()
    spin_until(ex, cancel.done, timeout=10.0)
    answer.set()  # (then the pour began, and ran to its target)
    done = sent.result().get_result_async()
    spin_until(ex, done.done, timeout=10.0)
    assert done.result().status == GoalStatus.STATUS_CANCELED
    assert node.ctl.state.value == 'IDLE'
    # the same for `start` and `abort`: the start says why (it said inference_node was late)
    told.clear()
    answer.clear()
    start = probe.create_client(Trigger, 'pour_controller_node/start')
    abort = probe.create_client(Trigger, 'pour_controller_node/abort')
    spin_until(ex, lambda: start.service_is_ready() and abort.service_is_ready(), timeout=10.0)
    _ready_inputs(node)
    started = start.call_async(Trigger.Request())
    spin_until(ex, told.is_set, timeout=10.0)
    aborted = abort.call_async(Trigger.Request())
    spin_until(ex, aborted.done, timeout=10.0)
    answer.set()
    spin_until(ex, started.done, timeout=10.0)
    assert not started.result().success and started.result().message == 'abort requested'
    assert node.ctl.state.value == 'IDLE'
    client.destroy()
    ex.remove_node(node)
    node.destroy_node()
    own.shutdown()
    busy.destroy_node()


@pytest.mark.parametrize('target', [0.0, 0.004, 0.0099])
def test_pour_controller_node_refuses_targets_at_the_brim(graph, tiny_model, target):
    node = _controller(tiny_model)  # (its span starts at 5 mm: min_air_column refuses first)
    result = node.set_parameters([Parameter('target_air_column', value=target)])[0]
    assert not result.successful and 'min_air_column' in result.reason
    assert node.ctl.cfg.target_air_column == 0.05
    node.set_parameters([Parameter('container', value='glass')])
    brim_ml = node.containers['glass'].capacity * 1e6 - 1.0  # 1 mL short of the brim
    result = node.set_parameters([Parameter('target_volume', value=brim_ml)])[0]
    assert not result.successful and 'min_air_column' in result.reason
    assert node.set_parameters([Parameter('min_air_column', value=0.005)])[0].successful
    assert not node.set_parameters([Parameter('target_air_column', value=0.004)])[0].successful
    assert node.set_parameters([Parameter('target_air_column', value=0.006)])[0].successful
    node.destroy_node()


@pytest.mark.parametrize('pose, why', [
    ([0.0, -1.571, 1.571, -1.571, -1.571, math.nan], 'finite'),
    ([0.0, -1.571, 1.571, -1.571, 7.0, 0.8], 'within'),
    ([0.0, -1.571, 1.571, -1.571, -1.571, 6.0], 'max_tilt'),  # the tilt would pass 6.28
])
def test_pour_controller_node_refuses_a_start_pose_the_arm_cannot_take(
    graph, tiny_model, pose, why
):
    from audio_pouring.nodes.pour_controller_node import PourControllerNode

    node = _controller(tiny_model)
    result = node.set_parameters([Parameter('start_pose', value=pose)])[0]
    assert not result.successful and why in result.reason
    assert list(node.ctl.cfg.start_pose) == list(node.p['start_pose']) == list(ur5.HOME)
    node.destroy_node()
    with pytest.raises(ValueError, match=why):
        PourControllerNode(
            parameter_overrides=[
                Parameter('model_path', value=str(tiny_model)), Parameter('start_pose', value=pose)
            ]
        )


def test_pour_recorder_node_needs_pour_state_and_closes_a_bag_left_open(graph, tmp_path):
    from audio_pouring.nodes.pour_recorder_node import PourRecorderNode
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with pytest.raises(ValueError, match='must include pour_state'):
        PourRecorderNode(parameter_overrides=[Parameter('topics', value=['audio'])])
    node = PourRecorderNode(
        parameter_overrides=[
            Parameter('folder', value=str(tmp_path)),
            Parameter('max_bag_s', value=5.0),
        ]
    )
    node.on_message('pour_state', String, serialize_message(String(data='POURING')))
    node.on_timer()  # (and then the controller died: no DONE comes)
    assert node.bag is not None
    node.opened_at -= 5.1  # (monotonic s)
    node.on_timer()
    assert node.bag is None and node.pours == 1
    assert (next(tmp_path.glob('pour_*')) / 'metadata.yaml').exists()
    node.destroy_node()


def test_pour_recorder_node_keeps_a_pouring_status_that_came_ahead_of_its_bag(graph, tmp_path):
    from audio_pouring.bags.reader import deserialize
    from audio_pouring.bags.reader import read_messages
    from audio_pouring.nodes.pour_recorder_node import PourRecorderNode
    from audio_pouring_interfaces.msg import PourState
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    node = PourRecorderNode(
        parameter_overrides=[Parameter('folder', value=str(tmp_path)),
                             Parameter('tail_s', value=0.0)]
    )

    def hear(topic, cls, msg):
        node.on_message(topic, cls, serialize_message(msg))

    hear('pour_status', PourState, PourState(state='DONE'))  # the last pour's: not kept
    for state in ('POURING', 'DONE'):  # each status just ahead of its pour_state
        hear('pour_status', PourState, PourState(state=state, target_air_column=0.05))
        hear('pour_state', String, String(data=state))
    node.on_timer()  # the tail is over: the bag closes
    assert node.bag is None and node.pours == 1
    msgs = read_messages(next(tmp_path.glob('pour_*')))
    status = [deserialize(raw, t).state for topic, t, _, raw in msgs if topic == '/pour_status']
    assert status == ['POURING', 'DONE']
    node.destroy_node()


def test_pour_recorder_node_refuses_a_topic_whose_message_definition_is_missing(
    graph, monkeypatch
):
    from audio_pouring.nodes import pour_recorder_node

    # as on a broken install: PourState's .msg not where its package should have put it
    monkeypatch.setattr(pour_recorder_node, 'UNREGISTERED_TYPES',
                        {'audio_pouring_interfaces/msg/PourState': '/nowhere/PourState.msg'})
    with pytest.raises(ValueError, match=r"cannot record \['pour_status'\].*/nowhere"):
        pour_recorder_node.PourRecorderNode()
    node = pour_recorder_node.PourRecorderNode(
        parameter_overrides=[Parameter('topics', value=['audio', 'pour_state'])]
    )
    node.destroy_node()


def test_fake_mic_node_follows_the_tilt_joint_by_name(graph):
    from audio_pouring.nodes.fake_mic_node import FakeMicNode
    from sensor_msgs.msg import JointState

    node = FakeMicNode(parameter_overrides=[Parameter('upright_angle', value=0.2)])
    home = (0.0, -1.5, 1.5, -1.5, -1.5, 0.2)
    node.on_joint_states(JointState(name=UR5[::-1], position=(0.7,) + home[-2::-1]))
    assert node.tilt == pytest.approx(0.5)  # wrist_3_joint, first in this driver's order
    for bad in (
        JointState(name=UR5[:5], position=home[:5]),  # no tilt joint
        JointState(name=UR5, position=home[:5]),  # a position short
        JointState(name=UR5, position=home[:5] + (math.nan,)),
    ):
        node.on_joint_states(bad)
    assert node.tilt == pytest.approx(0.5) and node.bad_joint_states == 3
    assert node.diagnostics()[2]['bad_joint_states'] == 3
    node.destroy_node()


def test_a_lossless_spectrogram_node_hears_a_lossless_fake_mic(graph):
    from audio_pouring.nodes.fake_mic_node import FakeMicNode
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    ex, probe = graph
    lossless = [Parameter('lossless', value=True)]
    nodes = [FakeMicNode(parameter_overrides=lossless),
             SpectrogramNode(parameter_overrides=lossless)]
    for n in nodes:
        ex.add_node(n)
    # a reliable subscriber matches no best-effort publisher: no frame would come
    spin_until(ex, lambda: len(probe.frames) >= 3, timeout=20)
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


@pytest.mark.parametrize('limits, why', [
    ({'lower_limits': [-6.28] * 5}, 'needs 6 values'),
    ({'lower_limits': [math.nan] * 6}, 'finite'),  # NaN passes every comparison
    ({'upper_limits': [-7.0] * 6}, 'below its upper_limits'),
    ({'upper_limits': [6.28] * 5 + [0.5]}, 'outside'),  # the start pose, and upright
])
def test_fake_arm_node_refuses_unusable_joint_limits(graph, limits, why):
    from audio_pouring.nodes.fake_arm_node import FakeArmNode

    with pytest.raises(ValueError, match=why):
        FakeArmNode(parameter_overrides=[Parameter(k, value=v) for k, v in limits.items()])


ARM_LIMITS_AT_RUN_TIME = (
    ('upper_limits', [9.0] * 6),
    ('lower_limits', [-9.0] * 6),
    ('max_speed', 3.0),
    ('acceleration', 30.0),
    ('stop_deceleration', 0.2),
    ('deadman_timeout', 5.0),
)


def test_fake_arm_node_limits_and_speed_caps_cannot_be_set_at_run_time(graph):
    from audio_pouring.nodes.fake_arm_node import FakeArmNode

    node = FakeArmNode()
    limits = node.arm.limits
    for name, value in ARM_LIMITS_AT_RUN_TIME:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and 'read-only' in result.reason, name
    assert node.arm.limits == limits
    node.destroy_node()


@pytest.mark.parametrize('positions, why', [
    ([0.0, 0.0], 'needs 6 values'),
    ([0.0] * 5 + [7.0], 'outside these joint limits'),
])
def test_fake_arm_node_refuses_initial_positions_it_cannot_take(graph, positions, why):
    from audio_pouring.nodes.fake_arm_node import FakeArmNode

    with pytest.raises(ValueError, match=why):
        FakeArmNode(parameter_overrides=[Parameter('initial_positions', value=positions)])


NAMES_7 = [f'j{i}' for i in range(7)]


@pytest.mark.parametrize('node_name, overrides, why', [
    # (7 names and limits for 7 joints: the first move raised inside the arm's timer)
    ('fake_arm_node', {'joint_names': NAMES_7, 'lower_limits': [-6.0] * 7,
                       'upper_limits': [6.0] * 7, 'initial_positions': [0.0] * 7},
     'joint_names needs 6 different names'),
    ('fake_arm_node', {'joint_names': ['a'] * 6}, 'different names'),
    ('ur5_arm_node', {'joint_names': ['a', 'b', 'c'], 'lower_limits': [-6.0] * 3,
                      'upper_limits': [6.0] * 3, 'robot_ip': '127.0.0.1'}, 'different names'),
    ('fake_mic_node', {'joint_names': NAMES_7}, 'different names'),
    ('fake_mic_node', {'scale_rate': 1e-12}, 'scale_rate'),  # (1 / rate overflowed a timer)
    ('fake_mic_node', {'upright_angle': math.nan}, 'upright_angle'),  # (it never poured)
    # (a block every 0.8 s, judged stalled after 0.1 s: reopened for ever)
    ('mic_node', {'block_size': 8192, 'sample_rate': 10000, 'stall_timeout': 0.1},
     'stall_timeout 0.1 s is under 3 blocks'),
    ('pour_recorder_node', {'folder': ''}, 'folder is empty'),
    ('spectrogram_node', {'expected_sample_rate': 1}, 'expected_sample_rate 1 Hz'),
    ('pour_controller_node', {'lock_on_time': 2.0, 'hear_timeout': 1.0},
     'lock_on_time 2 s must be under hear_timeout'),  # (every pour aborted unheard)
    ('pour_controller_node', {'arm_driver': 'ur_driver', 'control_rate': 10.0,
                              'goal_horizon': 0.1}, 'goal_horizon 0.1 s must be at least'),
])
def test_nodes_refuse_parameters_that_would_fail_later_at_start_up(
    graph, tiny_model, node_name, overrides, why
):
    import importlib

    from audio_pouring.nodes.common import START_ERRORS

    module = importlib.import_module(f'audio_pouring.nodes.{node_name}')
    cls = next(v for k, v in vars(module).items() if k.endswith('Node') and k != 'Node')
    if node_name == 'pour_controller_node':
        overrides = {'model_path': str(tiny_model), **overrides}
    with pytest.raises(START_ERRORS, match=why):
        cls(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_pour_recorder_node_refuses_a_file_for_a_folder_and_records_a_topic_named_twice_once(
    graph, tmp_path
):
    from audio_pouring.nodes.pour_recorder_node import PourRecorderNode

    a_file = tmp_path / 'pours'
    a_file.write_text('')
    with pytest.raises(ValueError, match='is a file'):
        PourRecorderNode(parameter_overrides=[Parameter('folder', value=str(a_file))])
    node = PourRecorderNode(parameter_overrides=[
        Parameter('folder', value=str(tmp_path / 'bags')),
        Parameter('topics', value=['pour_state', 'audio', '/audio']),
    ])
    assert node.topics == ['pour_state', 'audio']  # (each message was written twice)
    node.destroy_node()


def test_the_tilt_joint_and_its_start_angle_stay_what_the_arm_returns_upright_to(
    graph, tiny_model
):
    node = _controller(tiny_model)
    tilt = node.p['tilt_joint']
    result = node.set_parameters([Parameter('tilt_joint', value=3)])[0]
    # (accepted, the arm's deadman went on turning joint 5 upright while joint 3 poured)
    assert not result.successful and 'read-only' in result.reason
    pose = list(node.p['start_pose'])
    pose[tilt] += 0.1
    result = node.set_parameters([Parameter('start_pose', value=pose)])[0]
    assert not result.successful and 'upright_position' in result.reason
    pose = list(node.p['start_pose'])
    pose[0] += 0.1  # another joint: the pour happens elsewhere, upright is the same
    assert node.set_parameters([Parameter('start_pose', value=pose)])[0].successful
    assert node.ctl.cfg.start_pose == tuple(pose)
    node.destroy_node()


def test_spectrogram_node_refuses_an_expected_rate_no_audio_has_at_run_time(graph):
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    node = SpectrogramNode()
    result = node.set_parameters([Parameter('expected_sample_rate', value=100)])[0]
    assert not result.successful and 'expected_sample_rate 100 Hz' in result.reason
    assert node.p['expected_sample_rate'] == 0
    assert node.set_parameters([Parameter('expected_sample_rate', value=48000)])[0].successful
    node.destroy_node()


def test_pour_controller_node_keeps_the_tilt_geometry_while_the_arm_moves(graph, tiny_model):
    node = _controller(tiny_model)
    t = node.now()
    node.ctl.on_joints(t, node.ctl.cfg.start_pose, [0.0] * 6)
    node.ctl.on_air_column(t, None)
    node.ctl.start(t)  # (the start service also needs inference's reset service)
    for name, value in (
        ('max_tilt', 0.5),
        ('tilt_joint', 1),
        ('start_pose', [0.0] * 6),
    ):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason
        assert node.get_parameter(name).value != value
    assert node.ctl.cfg.max_tilt == 1.0 and node.ctl.cfg.tilt_joint == 5
    assert node.set_parameters([Parameter('target_air_column', value=0.06)])[0].successful
    assert node.ctl.cfg.target_air_column == 0.06
    node.destroy_node()


def test_setting_stop_lead_time_to_its_value_restarts_what_was_learned(graph, tiny_model):
    node = _controller(tiny_model)
    configured = node.get_parameter('stop_lead_time').value
    node.ctl.stop_lead.observe(0.02, 0.6)  # as pours that said 0.6 s would teach it
    assert node.ctl.stop_lead_time > configured + 0.1
    assert node.set_parameters([Parameter('stop_lead_time', value=configured)])[0].successful
    assert node.ctl.stop_lead_time == pytest.approx(configured)
    node.destroy_node()


def test_a_spectrogram_with_nan_or_inf_is_refused_not_fed_to_the_network():
    from audio_pouring.nodes.messages import pack_spectrogram
    from builtin_interfaces.msg import Time

    frame = np.full((1, 257), -60.0, np.float32)
    for bad in (np.nan, np.inf):
        frame[0, 100] = bad
        with pytest.raises(ValueError, match='NaN or inf'):
            unpack_spectrogram(pack_spectrogram(frame, Time()), 257)


def test_a_count_of_trouble_warns_for_a_while_after_it_last_grew(monkeypatch):
    # one clipped knock on the table kept mic_node at WARN until it was restarted
    from audio_pouring.nodes import common

    now = [100.0]
    monkeypatch.setattr(common.time, 'monotonic', lambda: now[0])
    clipped = common.Growth()
    assert not clipped.recent(0)
    assert clipped.recent(1)
    now[0] += common.TROUBLE_WARNS_S - 1
    assert clipped.recent(1)
    now[0] += 2
    assert not clipped.recent(1)
    assert clipped.recent(4)


class _RecordingLink:
    """Stands in for URLink (the ur_rtde child): records what the node sends it."""

    def __init__(self, host, rate, hz):
        self.sent, self.inbox, self.alive = [], [], True
        self.started_at = time.monotonic()
        _RecordingLink.last = self

    def send(self, *cmd):
        self.sent.append(cmd)
        return True

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def close(self, wait=False):
        self.alive = False


def _robot_state(timestamp, qd=0.0):
    from audio_pouring.arm.ur_rtde import RobotState

    q = (0.0, -1.5, 1.5, -1.5, -1.5, 0.0)
    return RobotState(time.monotonic(), timestamp, q, (0.0,) * 5 + (qd,), False, False, True, True)


def _trajectory(q=None):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory
    from trajectory_msgs.msg import JointTrajectoryPoint

    msg = JointTrajectory(joint_names=list(UR5))
    if q is not None:
        msg.points = [JointTrajectoryPoint(positions=list(q), time_from_start=Duration(sec=5))]
    return msg


@pytest.fixture
def ur5_node(graph, monkeypatch):
    from audio_pouring.nodes import ur5_arm_node

    monkeypatch.setattr(ur5_arm_node, 'URLink', _RecordingLink)
    node = ur5_arm_node.UR5ArmNode(parameter_overrides=[Parameter('robot_ip', value='10.0.0.9')])
    node.on_timer()  # starts the link
    link = _RecordingLink.last
    link.inbox += [('connected', '10.0.0.9'), ('state', _robot_state(1.0))]
    node.on_timer()
    assert node.status == 'READY'
    yield node, link, graph[0]
    node.destroy_node()


def test_ur5_arm_node_sends_a_stop_after_a_late_deadman_report(ur5_node):
    node, link, _ = ur5_node
    node.on_trajectory(_trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 0.5)))
    # the child's deadman stopped that move; a new one starts before its report is read
    node.on_trajectory(_trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 0.6)))
    link.inbox += [('deadman', 0.21), ('state', _robot_state(1.004, qd=0.1))]
    node.on_timer()
    link.sent.clear()
    node.on_trajectory(_trajectory())  # the pour's stop
    assert [c[0] for c in link.sent] == ['stop']
    node.on_trajectory(_trajectory())  # the stop the controller repeats: said once
    assert [c[0] for c in link.sent] == ['stop']


def test_ur5_arm_node_publishes_each_robot_sample_once(ur5_node):
    from sensor_msgs.msg import JointState

    node, link, ex = ur5_node
    got = []
    listener = Node('joint_listener')
    listener.create_subscription(JointState, 'joint_states', got.append, SENSOR_QOS)
    ex.add_node(listener)
    spin_until(ex, lambda: node.pub.get_subscription_count() > 0)
    for stamp in (1.004, 1.008, 1.008, 1.008, 1.012):  # the robot clock stood still twice
        link.inbox.append(('state', _robot_state(stamp)))
        node.on_timer()
    spin_until(ex, lambda: len(got) >= 3)
    ex.spin_once(timeout_sec=0.2)
    assert len(got) == 3
    ex.remove_node(listener)
    listener.destroy_node()


def _bad_trajectory(kind):
    from trajectory_msgs.msg import JointTrajectoryPoint

    if kind == 'several points':
        path = _trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 0.3))
        path.points = [JointTrajectoryPoint(positions=[0.0] * 6)] + list(path.points)
        return path
    if kind == 'not finite':
        return _trajectory((0.0, -1.5, 1.5, -1.5, -1.5, math.nan))
    return _trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 7.0))  # beyond the 6.28 rad limits


@pytest.mark.parametrize('kind, why', [
    ('several points', '2 points'),
    ('not finite', 'not finite'),
    ('outside the limits', 'is outside the joint limits'),  # (SimArm: 'goal outside')
])
def test_a_trajectory_the_arm_cannot_follow_is_refused_and_the_arm_stops(ur5_node, kind, why):
    from audio_pouring.nodes.fake_arm_node import FakeArmNode

    node, link, _ = ur5_node
    node.on_trajectory(_trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 0.5)))
    link.sent.clear()
    node.on_trajectory(_bad_trajectory(kind))
    # a stop, and no heartbeat for the refused command
    assert [c[0] for c in link.sent] == ['stop'] and node.goal is None
    assert node.counts['rejected_commands'] == 1
    arm = FakeArmNode()
    arm.on_trajectory(_trajectory((0.0, -1.5, 1.5, -1.5, -1.5, 0.5)))
    arm.on_trajectory(_bad_trajectory(kind))
    assert arm.rejected == 1 and arm.arm._goal is None and why in arm.last_error
    arm.destroy_node()


def test_ur5_arm_node_limits_and_speed_caps_cannot_be_set_at_run_time(ur5_node):
    node, _, _ = ur5_node
    config = node.arm.config
    for name, value in ARM_LIMITS_AT_RUN_TIME:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and 'read-only' in result.reason, name
    assert node.arm.config == config and node.p['upper_limits'] == [6.28] * 6


def test_a_namespaced_node_reads_its_shipped_params_file(graph, tiny_model, tmp_path):
    # keyed by the bare node name, a params file is ignored under a namespace
    import yaml

    from audio_pouring.nodes.pour_controller_node import PourControllerNode
    from tools.params_docs import params_yaml

    values = yaml.safe_load(params_yaml('pour_controller_node'))
    (key, body), = values.items()
    body['ros__parameters'].update(tilt_speed=0.04, model_path=str(tiny_model))
    path = tmp_path / 'pour_controller_node.yaml'
    path.write_text(yaml.safe_dump(values))
    args = ['--ros-args', '--params-file', str(path)]
    node = PourControllerNode(namespace='cell_2', cli_args=args)
    assert node.get_namespace() == '/cell_2' and node.p['tilt_speed'] == 0.04
    node.destroy_node()


def test_a_fake_arm_as_a_trajectory_controller_ignores_an_empty_trajectory(graph):
    # the UR ROS 2 driver's controller does: "Empty trajectory received."; no deadman either
    from audio_pouring.nodes.fake_arm_node import FakeArmNode
    from trajectory_msgs.msg import JointTrajectory
    from trajectory_msgs.msg import JointTrajectoryPoint

    node = FakeArmNode(parameter_overrides=[Parameter('trajectory_controller', value=True)])
    goal = list(ur5.HOME[:5]) + [ur5.HOME[5] + 0.5]
    move = JointTrajectory(joint_names=list(ur5.JOINTS))
    move.points = [JointTrajectoryPoint(positions=goal)]
    move.points[0].time_from_start.sec = 5
    t0 = node.now()  # (the node's clock dates the commands)
    node.on_trajectory(move)
    for k in range(100):
        node.arm.step(t0 + k * 0.004, 0.004)
    node.on_trajectory(JointTrajectory(joint_names=list(ur5.JOINTS)))  # the stop
    for k in range(100, 400):  # and 1.2 s without a command
        node.arm.step(t0 + k * 0.004, 0.004)
    assert node.rejected == 1 and node.arm.moving and node.arm.deadman_stops == 0
    node.destroy_node()


def test_a_tilt_faster_than_the_stop_can_catch_is_refused(graph, tiny_model):
    # set at rest, a tilt faster than the stop can catch ends DONE past its target
    node = _controller(tiny_model)
    result = node.set_parameters([Parameter('tilt_speed', value=0.2)])[0]
    assert not result.successful and node.ctl.cfg.tilt_speed == 0.05
    assert node.set_parameters([Parameter('tilt_speed', value=0.1)])[0].successful
    node.destroy_node()


def test_spectrogram_node_refuses_a_stream_that_comes_at_twice_its_rate(graph):
    # interleaved stereo sent as mono: every sound an octave low, H_a read twice as long
    from audio_pouring.nodes.spectrogram_node import SpectrogramNode

    node = SpectrogramNode()
    chunk = 0.01 * np.random.default_rng(0).standard_normal(882).astype(np.float32)
    for k in range(250):  # 5 s of 20 ms chunks, by their publisher's send times
        node.on_audio(pack_audio(chunk, 44100), sent_s=100.0 + 0.02 * k)
    assert node.counts['rejected'] == 0
    for k in range(250):
        node.on_audio(pack_audio(np.repeat(chunk, 2), 44100), sent_s=105.0 + 0.02 * k)
    assert node.counts['rejected'] > 100 and 'interleaved' in node.last_error
    node.destroy_node()


def test_the_monitor_keeps_the_diagnostics_of_its_own_namespace(ros):
    from audio_pouring.graph.monitor import Monitor
    from diagnostic_msgs.msg import DiagnosticStatus

    monitor = Monitor(namespace='robot_a')
    try:
        arr = DiagnosticArray(status=[
            DiagnosticStatus(name='/robot_a/mic_node', message='ours', hardware_id='hw:1'),
            DiagnosticStatus(name='/robot_b/mic_node', message='theirs', hardware_id='hw:2'),
            DiagnosticStatus(name='/mic_node', message='the root', hardware_id='hw:3'),
        ])
        monitor.on_diagnostics(arr)
        assert monitor.diagnostics['mic_node'][1] == 'ours'
        assert monitor.hardware == {'mic_node': 'hw:1'}
        assert monitor.diagnostics_count == {'mic_node': 1}
    finally:
        monitor.destroy_node()
