# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
pour_recorder_node and the bag writer under it.

Nothing published is lost, and a killed recorder loses at most a segment.
"""

from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from audio_pouring.analysis.report import report
from audio_pouring.bags.reader import deserialize
from audio_pouring.bags.reader import read_messages
from audio_pouring.bags.reader import TYPESTORE
from audio_pouring.bags.recorded_pour import load_pour
from audio_pouring.bags.recorded_pour import scale_labels
from audio_pouring.bags.writer import RecordError
from audio_pouring.bags.writer import SegmentedBagWriter
from audio_pouring.core.containers import load_containers
from audio_pouring.core.model import load_model
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
from audio_pouring.graph.processes import pour_graph
from audio_pouring.learn.finetune import finetune
from audio_pouring.resources import default_containers_file
from audio_pouring.resources import default_model_path
import numpy as np
import pytest

TEST_DATA = Path(__file__).resolve().parents[1] / 'data'
WRITER = """
import sys, time
from audio_pouring.bags.reader import TYPESTORE
from audio_pouring.bags.writer import SegmentedBagWriter
T = TYPESTORE.types['std_msgs/msg/Float64']
w = SegmentedBagWriter(sys.argv[1], float(sys.argv[2]))
w.add_topic('/t', 'std_msgs/msg/Float64')
print('ready', flush=True)
while True:  # one message per ms, its data = its wall time
    now = time.time()
    w.write('/t', int(now * 1e9), TYPESTORE.serialize_cdr(T(data=now), 'std_msgs/msg/Float64'))
    time.sleep(0.001)
"""


def test_a_killed_writer_leaves_a_bag_that_opens_with_all_but_the_last_segment(tmp_path):
    segment_s = 0.25
    bag = tmp_path / 'pour'
    p = subprocess.Popen(
        [sys.executable, '-c', WRITER, str(bag), str(segment_s)], stdout=subprocess.PIPE, text=True
    )
    assert p.stdout.readline().strip() == 'ready'
    started = time.time()
    time.sleep(2.0)  # the writer runs on its own; this is how long it records
    killed = time.time()
    p.send_signal(signal.SIGKILL)
    p.wait()
    values = np.array([deserialize(raw, t).data for _, t, _, raw in read_messages(bag)])
    lost_s = killed - values[-1]
    print(
        f'SIGKILL after {killed - started:.2f} s: {len(values)} messages kept, '
        f'the last {lost_s:.3f} s lost'
    )
    assert values[0] - started < 0.1  # from the first message on
    # (the writer's own loop pauses while it writes a segment, no longer)
    assert np.diff(values).max() < segment_s
    # the open segment, plus the write of the one before it at most
    assert lost_s <= 2 * segment_s + 0.1


FULL_DISK_WRITER = """
import resource, signal, sys
from audio_pouring.bags.reader import TYPESTORE
from audio_pouring.bags.writer import RecordError, SegmentedBagWriter
# a full disk, as the kernel reports a file size limit: writes fail, nothing dies
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (8000, 8000))
T = TYPESTORE.types['std_msgs/msg/Float64']
w = SegmentedBagWriter(sys.argv[1], 0.01)
w.add_topic('/t', 'std_msgs/msg/Float64')
try:
    for i in range(10**6):
        w.write('/t', i * 10**6, TYPESTORE.serialize_cdr(T(data=float(i)), 'std_msgs/msg/Float64'))
except RecordError as exc:
    print(exc)
"""


def test_a_full_disk_is_a_clear_error_and_what_was_written_still_opens(tmp_path):
    bag = tmp_path / 'pour'
    out = subprocess.run(
        [sys.executable, '-c', FULL_DISK_WRITER, str(bag)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stdout.startswith(f'cannot write {bag}'), out.stdout + out.stderr
    values = [deserialize(raw, t).data for _, t, _, raw in read_messages(bag)]
    print(f'{out.stdout.strip()}; the bag opens with {len(values)} messages')
    assert values == [float(i) for i in range(len(values))] and len(values) > 100


MANY_FILES_READER = """
import resource, sys
from audio_pouring.bags.reader import read_messages
# a soft limit under the bag's files, as systemd's 1024 is under a long recording's
hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
resource.setrlimit(resource.RLIMIT_NOFILE, (int(sys.argv[2]), hard))
print(len(read_messages(sys.argv[1])))
"""


def test_a_bag_of_more_segments_than_the_open_file_limit_still_opens(tmp_path):
    bag, raw = tmp_path / 'pour', TYPESTORE.serialize_cdr(
        TYPESTORE.types['std_msgs/msg/Float64'](data=1.0), 'std_msgs/msg/Float64'
    )
    w = SegmentedBagWriter(bag, 0.5)
    w.add_topic('/t', 'std_msgs/msg/Float64')
    for i in range(150):
        w.write('/t', i * 10**8, raw)
        w.flush()  # a segment each, as the recorder's segment_s makes them
    w.close()
    out = subprocess.run([sys.executable, '-c', MANY_FILES_READER, str(bag), '100'],
                         capture_output=True, text=True, timeout=120)
    # (rosbags opens every segment at once: 'Too many open files')
    assert out.stdout.strip() == '150', out.stdout + out.stderr


def test_a_latched_topic_is_stored_latched_so_that_it_replays_latched(tmp_path):
    from audio_pouring.bags.writer import LATCHED_OFFER
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader

    w = SegmentedBagWriter(tmp_path / 'pour')
    w.add_topic('/pour_state', 'std_msgs/msg/String', [LATCHED_OFFER])
    w.add_topic('/audio', 'std_msgs/msg/Float32MultiArray')
    state = TYPESTORE.serialize_cdr(TYPESTORE.types['std_msgs/msg/String'](data='DONE'),
                                    'std_msgs/msg/String')
    w.write('/pour_state', 1, state)
    w.write('/audio', 2, TYPESTORE.serialize_cdr(
        TYPESTORE.types['std_msgs/msg/Float32MultiArray'](
            layout=TYPESTORE.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
            data=np.zeros(2, np.float32),
        ),
        'std_msgs/msg/Float32MultiArray',
    ))
    w.close()
    # (without offered QoS, `ros2 bag play` publishes volatile: latched readers miss it)
    with Reader(tmp_path / 'pour') as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert [q.durability for q in qos['/pour_state']] == [QosDurability.TRANSIENT_LOCAL]
    assert qos['/audio'] == []


def test_report_says_what_a_bag_of_audio_alone_lacks():
    # (a replay's input: it printed nan and blank cells, and said nothing of why)
    table = report([TEST_DATA / 'pour_glass'], summary=True)
    assert table.endswith(
        "pour_glass has no /air_column, /pour_state, the controller's /diagnostics (target)"
    )


def test_an_unwritable_folder_is_a_clear_error():
    with pytest.raises(RecordError, match='cannot record to /proc/pour'):
        SegmentedBagWriter('/proc/pour')  # not writable, not even for root


def test_a_bag_is_hidden_until_its_first_segment_and_leaves_nothing_when_given_up_before(
    tmp_path,
):
    T = TYPESTORE.types['std_msgs/msg/Float64']
    raw = TYPESTORE.serialize_cdr(T(data=1.0), 'std_msgs/msg/Float64')
    for end in ('close', 'abandon'):
        w = SegmentedBagWriter(tmp_path / f'pour_{end}')
        w.add_topic('/t', 'std_msgs/msg/Float64')
        assert list(tmp_path.glob('pour_*')) == []  # (a kill now leaves no pour_* folder)
        getattr(w, end)()
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing left
    w = SegmentedBagWriter(tmp_path / 'pour_1')
    w.add_topic('/t', 'std_msgs/msg/Float64')
    w.write('/t', 10**9, raw)
    w.flush()
    w.abandon()  # (a later write failed): what was written stays a bag
    assert [p.name for p in tmp_path.iterdir()] == ['pour_1']
    assert len(read_messages(tmp_path / 'pour_1')) == 1


def _audio_bag(path, chunks, msgtype='std_msgs/msg/Float32MultiArray'):
    """Write /audio as another tool might: chunks of (samples, layout label)."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer

    T = TYPESTORE.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/audio', msgtype, typestore=TYPESTORE)
        for k, (samples, label) in enumerate(chunks):
            if msgtype == 'std_msgs/msg/String':
                msg = T[msgtype](data='hello')
            elif msgtype == 'std_msgs/msg/Int32':
                msg = T[msgtype](data=7)
            else:
                dim = T['std_msgs/msg/MultiArrayDimension']
                dims = [] if label is None else [dim(label, len(samples), len(samples))]
                msg = T[msgtype](
                    layout=T['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0),
                    data=np.asarray(samples, np.float32),
                )
            w.write(conn, 10**9 + k * 10**7, TYPESTORE.serialize_cdr(msg, msgtype))
    return path


def test_a_bag_that_is_not_a_whole_recorded_pour_is_one_clear_error(tmp_path):
    # what report, score-bags and finetune say, not a traceback
    ok = np.zeros(441, np.float32)
    cases = {
        'no rate label': ([(ok, None)], 'expected one layout dimension'),
        'a NaN chunk': ([(ok, 'mono@44100Hz'), (ok + np.nan, 'mono@44100Hz')],
                        'message 1: 441 samples are NaN or inf'),
        'two rates': ([(ok, 'mono@44100Hz'), (ok, 'mono@48000Hz')],
                      'rate changes from 44100 to 48000 Hz at message 1'),
    }
    for name, (chunks, why) in cases.items():
        bag = _audio_bag(tmp_path / name.replace(' ', '_'), chunks)
        with pytest.raises(ValueError, match=why):
            load_pour(bag)
    strings = _audio_bag(tmp_path / 'strings', [(ok, None)], 'std_msgs/msg/String')
    with pytest.raises(ValueError, match='/audio is std_msgs/msg/String'):
        load_pour(strings)
    # a recording cut short, as a killed `ros2 bag record` leaves it
    cut = tmp_path / 'cut'
    shutil.copytree(TEST_DATA / 'pour_glass', cut)
    mcap = cut / 'pour_glass.mcap'
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(ValueError, match='cannot read the bag'):
        load_pour(cut)
    # a message whose bytes are not CDR (it raised rosbags' SerdeError: a traceback)
    garbage = tmp_path / 'garbage'
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer

    with Writer(garbage, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/audio', 'std_msgs/msg/Float32MultiArray', typestore=TYPESTORE)
        w.write(conn, 10**9, b'\x00\x01\x00\x00' + b'\xff' * 12)  # a CDR header, then junk
    with pytest.raises(ValueError, match='/audio message at 1.000 s: not a std_msgs'):
        load_pour(garbage)


def test_a_scale_that_falls_is_refused_as_labels_and_a_flat_one_is_a_pour_of_nothing(tmp_path):
    import dataclasses

    from audio_pouring.learn.finetune import bag_example

    glass = load_containers(default_containers_file())['glass']
    pour = load_pour(TEST_DATA / 'pour_glass')
    t = np.linspace(pour.frame_t[0], pour.frame_t[-1], 20)
    rising = dataclasses.replace(pour, scale=(t, np.linspace(0.0, 150.0, 20)))
    assert bag_example(rising, glass)[2].any()
    # a force sensor that reads the load as negative: every frame "not pouring"
    falling = dataclasses.replace(pour, scale=(t, np.linspace(0.0, -150.0, 20)))
    with pytest.raises(ValueError, match='the scale falls from 0 to -150 g'):
        bag_example(falling, glass)
    # a pour that poured nothing (an early abort): a true example of no pour
    flat = dataclasses.replace(pour, scale=(t, np.zeros(20)))
    assert not bag_example(flat, glass)[2].any()
    # scored, it is a row that says so (it was dropped without a word)
    from audio_pouring.learn.finetune import score

    mean, rows = score(load_model(default_model_path()), [flat, rising],
                       load_containers(default_containers_file()), 'glass')
    assert 'skipped' in rows[0] and 'vs_scale_mm' not in rows[0]
    assert 'vs_scale_mm' in rows[1] and mean['vs_scale_mm'] == rows[1]['vs_scale_mm']


def test_report_names_a_container_it_does_not_know_and_will_not_plot_a_bag_without_audio(
    tmp_path,
):
    import dataclasses

    from audio_pouring.analysis.report import plot_pour
    from audio_pouring.analysis.report import pour_summary

    containers = load_containers(default_containers_file())
    pour = load_pour(TEST_DATA / 'pour_glass')
    t = np.linspace(pour.frame_t[0], pour.frame_t[-1], 20)
    unknown = dataclasses.replace(pour, container='nosuch', scale=(t, np.linspace(0, 99, 20)))
    # (its row was blank, and nothing said why)
    assert "container 'nosuch' is not in the containers file" in pour_summary(
        unknown, containers)['note']
    silent = dataclasses.replace(pour, frame_t=pour.frame_t[:0], frames=pour.frames[:0])
    with pytest.raises(ValueError, match='no audio in the bag'):  # (an IndexError)
        plot_pour(silent, containers, tmp_path / 'r.png')


@pytest.mark.parametrize('every', [-1, 0, 1, 4])
def test_hold_out_every_must_leave_bags_both_to_score_and_to_train_on(tmp_path, every):
    bags = [TEST_DATA / 'pour_glass'] * 3
    # with 3 bags, every 4th held out none: it scored nothing and reported success
    # (and 0 was taken for "not given": the last quarter)
    with pytest.raises(ValueError, match='n must be 2 to 3'):
        finetune(default_model_path(), bags, tmp_path / 'ft.pt', hold_out_every=every)


def test_a_held_out_bag_is_not_trained_on(tmp_path):
    bag = TEST_DATA / 'pour_glass'
    # (it was: the scores after fine-tuning were on a pour it had learnt)
    with pytest.raises(ValueError, match='no bags left to train on'):
        finetune(default_model_path(), [bag], tmp_path / 'ft.pt', held_out=[bag / '..' / bag.name])


@pytest.mark.parametrize('kw, match', [
    ({'held_out': [TEST_DATA / 'pour_glass'], 'hold_out_every': 2}, 'give one of them'),
    ({'held_out': []}, 'held_out is empty'),
    ({'hold_out_every': 2}, 'n must be 2 to 1'),  # (before loading a bag: there is none)
    ({'steps': 0}, 'steps 0, batch 16: each must be at least 1'),
    ({'batch': 0}, 'each must be at least 1'),
    ({'synthetic': 1.5}, 'synthetic 1.5: the share of each batch'),
    ({'synthetic': -0.1}, 'synthetic -0.1'),
    ({'synthetic': 0.97, 'batch': 16}, 'leaving at least one of the batch of 16'),
])
def test_fine_tuning_settings_that_cannot_work_are_refused_before_any_work(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        finetune(tmp_path / 'no_model.pt', [tmp_path / 'no_bag'], tmp_path / 'ft.pt', **kw)


def _publishers(node):
    from audio_pouring.nodes.common import LATCHED_QOS
    from audio_pouring.nodes.common import RELIABLE_QOS
    from audio_pouring.nodes.common import SENSOR_QOS
    from audio_pouring.nodes.common import STREAM_QOS
    from sensor_msgs.msg import JointState
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float32
    from std_msgs.msg import Float32MultiArray
    from std_msgs.msg import String

    # each with the QoS its real publisher has
    return {
        'audio': (
            node.create_publisher(Float32MultiArray, 'audio', STREAM_QOS),
            Float32MultiArray,
        ),
        'air_column': (node.create_publisher(Range, 'air_column', RELIABLE_QOS), Range),
        'joint_states': (
            node.create_publisher(JointState, 'joint_states', SENSOR_QOS),
            JointState,
        ),
        'scale/weight': (node.create_publisher(Float32, 'scale/weight', RELIABLE_QOS), Float32),
    }, node.create_publisher(String, 'pour_state', LATCHED_QOS)


def test_every_message_published_during_20_pours_is_recorded(tmp_path):
    from std_msgs.msg import String

    per_pour = {'audio': 60, 'air_column': 60, 'joint_states': 150, 'scale/weight': 3}
    with NodeProcesses() as procs:
        # (a tail long enough for what is still queued at DONE: the recorder takes
        # pour_state on its own reader, maybe ahead of 150 joint_states)
        procs.start('pour_recorder_node', {'folder': str(tmp_path), 'tail_s': 1.0})
        # a second recorder that cannot write: an error, and nothing else changes
        procs.start('pour_recorder_node', {'folder': '/proc/pours'}, name='bad_recorder')
        with Session(procs) as s:
            n = s.node
            pubs, state = _publishers(n)
            bags = []
            n.create_subscription(String, 'recorder/bag', lambda m: bags.append(m.data), 10)
            s.spin_until(
                # both recorders (and this monitor, on pour_state)
                lambda: all(p.get_subscription_count() >= 2 for p, _ in pubs.values())
                and state.get_subscription_count() >= 3,
                30.0,
                'the recorders',
            )
            for pour in range(20):
                state.publish(String(data='POURING'))
                # (a pour's messages are those after the recorder heard it start)
                s.spin_until(
                    lambda: procs.log('pour_recorder_node').count('recording the pour') > pour,
                    10.0,
                    'the recorder to start',
                )
                for i in range(max(per_pour.values())):
                    for topic, (pub, cls) in pubs.items():
                        if i < per_pour[topic]:
                            pub.publish(cls())
                    s.spin_for(0.002)
                state.publish(String(data='DONE'))
                s.spin_until(lambda: len(bags) > pour, 10.0, f'bag {pour + 1}')
            level, message, _ = n.diagnostics['bad_recorder']
            assert level == 2 and 'cannot record to /proc/pours' in message, message
            procs.check_alive()
    for bag in bags:
        got = {}
        for topic, _, _, _ in read_messages(bag):
            got[topic.lstrip('/')] = got.get(topic.lstrip('/'), 0) + 1
        assert got.pop('pour_state') == 2  # POURING, DONE
        got.pop('diagnostics', None)  # the recorder's own, at 1 Hz
        assert got == per_pour, bag
    print(f'{len(bags)} pours, each recorded complete: {per_pour}')


def test_a_recorder_started_mid_pour_records_the_rest_of_it(tmp_path):
    from std_msgs.msg import String

    with NodeProcesses() as procs:
        with Session(procs) as s:
            _, state = _publishers(s.node)
            state.publish(String(data='POURING'))  # before the recorder is there to hear it
            procs.start('pour_recorder_node', {'folder': str(tmp_path), 'tail_s': 0.2})
            bags = []
            s.node.create_subscription(String, 'recorder/bag', lambda m: bags.append(m.data), 10)
            s.spin_until(
                lambda: 'recording the pour' in procs.log('pour_recorder_node'),
                30.0,
                'the recorder to hear the latched POURING',
            )
            state.publish(String(data='DONE'))
            s.spin_until(lambda: bags, 10.0, 'the bag')
    states = [deserialize(raw, t).data for topic, t, _, raw in read_messages(bags[0])
              if topic == '/pour_state']
    assert states == ['POURING', 'DONE']


def test_a_simulated_pour_is_recorded_from_start_to_done(tmp_path):
    from std_msgs.msg import String

    with NodeProcesses() as procs:
        pour_graph(procs, 'glass')
        procs.start('pour_recorder_node', {'folder': str(tmp_path)})
        with Session(procs) as s:
            bags = []
            s.node.create_subscription(String, 'recorder/bag', lambda m: bags.append(m.data), 10)
            s.wait_connected()
            s.reset_world()
            rec = s.pour(0.06)
            s.spin_until(lambda: bags, 10.0, 'the bag')
    msgs = read_messages(bags[0])
    topics = {t for t, _, _, _ in msgs}
    assert {'/audio', '/air_column', '/joint_states', '/pour_state', '/sim/air_column'} <= topics
    states = [deserialize(raw, t).data for topic, t, _, raw in msgs if topic == '/pour_state']
    assert states[0] == 'POURING' and states[-1] == 'DONE', states
    # the typed status beside it, read back by rosbags from the interfaces' own .msg
    status = [deserialize(raw, t) for topic, t, _, raw in msgs if topic == '/pour_status']
    assert [m.state for m in status] == states
    assert status[-1].target_air_column == pytest.approx(0.06)
    truth = [deserialize(raw, t).range for topic, t, _, raw in msgs if topic == '/sim/air_column']
    assert truth[-1] == pytest.approx(rec.final_m, abs=1e-3)

    # the simulated 1 Hz scale labels the pour; the report reads it all back
    pour = load_pour(bags[0])
    glass = load_containers(default_containers_file())['glass']
    labels, true = scale_labels(pour, glass), pour.at_frames(pour.truth)
    settled = pour.frame_t > pour.state_time('DONE')
    assert np.nanmax(np.abs(labels - true)[settled]) < 0.002  # 1 g noise ~ 0.35 mm
    png = tmp_path / 'pour.png'
    s = report([bags[0]], png)
    assert png.stat().st_size > 10000
    assert s['container'] == 'glass' and s['state'] == 'DONE' and s['reference'] == 'truth'
    assert s['final_error_mm'] == pytest.approx((rec.final_m - 0.06) * 1e3, abs=0.5)
    print(f'report: {s}')

    same_pour = shutil.copytree(bags[0], tmp_path / 'same_pour')

    def tune(out, **kw):  # trained and scored on this one pour (a held-out bag is not trained on)
        return finetune(
            default_model_path(), [bags[0]], tmp_path / out, held_out=[same_pour], batch=4, **kw
        )

    # fine-tuning learns the pour it is trained on: within 1 mm of the scale (~0.35 mm
    # noise). Four recorded pours x three seeds: 0.47-0.70 mm from 1.28-6.00 mm; with
    # BatchNorm's statistics taken from the bag's tiny batches, 1.0-3.5 mm, worse than
    # before on a pour already read at 1.28 mm.
    res = tune('ft.pt', steps=60)
    assert res['after']['vs_scale_mm'] < min(1.0, res['before']['vs_scale_mm'])
    assert load_model(tmp_path / 'ft.pt').cfg.trained['fine_tuned']['bags'] == 1
    # and with simulated clips mixed into every batch (two, built into a private cache)
    tune('ft_syn.pt', steps=20, synthetic=0.5, synthetic_clips=2, cache_dir=tmp_path / 'cache')
    tuned = load_model(tmp_path / 'ft_syn.pt').cfg.trained['fine_tuned']
    assert (tuned['synthetic_share'], tuned['synthetic_clips']) == (0.5, 2)
    assert len(list((tmp_path / 'cache').glob('train-*.npz'))) == 1


def test_bag_replay_node_plays_only_the_message_types_of_this_graph(tmp_path, ros):
    # a bag names the module of each type, and replaying imported it
    from audio_pouring.nodes.bag_replay_node import BagReplayNode
    from rclpy.parameter import Parameter

    bag = _audio_bag(tmp_path / 'foreign', [(None, None)], msgtype='std_msgs/msg/Int32')
    with pytest.raises(ValueError, match="'/audio': 'std_msgs/msg/Int32'.* not replayed"):
        BagReplayNode(parameter_overrides=[Parameter('bag', value=str(bag))])


def test_bag_replay_node_waits_for_min_subscribers_and_replays_a_bag_whose_counts_are_wrong(
    tmp_path, ros, monkeypatch
):
    from audio_pouring.graph.monitor import spin_until
    from audio_pouring.nodes.bag_replay_node import BagReplayNode
    from audio_pouring.nodes.common import LOSSLESS_READER_QOS
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float32MultiArray
    import yaml

    ok = np.zeros(441, np.float32)
    bag = _audio_bag(tmp_path / 'pour', [(ok, 'mono@44100Hz')] * 8)
    meta = tmp_path / 'pour' / 'metadata.yaml'  # (counts edited to 0: a KeyError mid-replay)
    info = yaml.safe_load(meta.read_text())
    for t in info['rosbag2_bagfile_information']['topics_with_message_count']:
        t['message_count'] = 0
    meta.write_text(yaml.safe_dump(info))
    ex = SingleThreadedExecutor()
    # (in this process: its shutdown at the end would end the test's context too)
    monkeypatch.setattr(ros, 'try_shutdown', lambda *a, **k: None)
    node = BagReplayNode(parameter_overrides=[
        Parameter('bag', value=str(bag)), Parameter('min_subscribers', value=2),
    ])
    listeners = [Node(f'listener_{i}') for i in range(2)]
    heard = [[], []]
    for i, n in enumerate(listeners):
        ex.add_node(n)
    ex.add_node(node)
    listeners[0].create_subscription(Float32MultiArray, 'audio', heard[0].append,
                                     LOSSLESS_READER_QOS)
    spin_until(ex, lambda: node.pubs['/audio'].get_subscription_count() == 1, timeout=10.0)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    # (with one, it started: a second subscriber found later lost the start of the bag)
    assert node.t0 is None and node.published == 0
    listeners[1].create_subscription(Float32MultiArray, 'audio', heard[1].append,
                                     LOSSLESS_READER_QOS)
    spin_until(ex, lambda: all(len(h) == 8 for h in heard), timeout=10.0)
    assert node.published == 8
    for n in (node, *listeners):
        ex.remove_node(n)
        n.destroy_node()


def test_a_containers_mean_final_error_is_of_its_done_pours():
    from audio_pouring.analysis.report import summary_table

    def row(bag, state, err):
        return {'bag': bag, 'container': 'glass', 'state': state, 'target_mm': 50.0,
                'final_error_mm': err, 'mean_abs_error_mm': 1.0, 'reference': 'scale'}

    table = summary_table([row('a', 'DONE', 2.0), row('b', 'ABORTED: arm fault', -20.7)])
    # (the aborted pour, stopped where it failed, made it 11.35)
    assert '| glass | 2 | 2.00 | 1.00 |' in table
