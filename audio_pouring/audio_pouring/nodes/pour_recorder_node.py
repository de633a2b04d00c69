# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
pour_recorder_node: every pour, from POURING to DONE or ABORTED, in its own bag.

It subscribes to the graph's topics as raw CDR (nothing is decoded but
pour_state) and writes them with their receipt times through
recording.SegmentedBagWriter: a multi-file Jazzy MCAP rosbag2 that stays
readable if this node is killed (at most the open segment and the one being
written are lost, `segment_s` each). A bag that cannot be written (folder,
disk full) is an error in the log and in /diagnostics; the pour itself never
waits on the recorder. The path of each
finished bag is published on `recorder/bag` (latched).
"""

from datetime import datetime
from pathlib import Path
import time

from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from .common import declare
from .common import Diagnostics
from .common import DIAGNOSTICS_TOPIC
from .common import ERROR
from .common import LATCHED_QOS
from .common import OK
from .common import run
from .messages import message_class
from .param_specs import RECORDER
from ..bags.reader import UNREGISTERED_TYPES
from ..bags.writer import LATCHED_OFFER
from ..bags.writer import RecordError
from ..bags.writer import SegmentedBagWriter
from ..core.contracts import RECORDED_TOPICS

# IDLE: a controller that started afresh (it died mid-pour) ends the bag too
END_STATES = ('DONE', 'ABORTED', 'IDLE')
# best effort matches every publisher (a reliable subscriber would not hear a
# best-effort stream); deep, so a slow write never drops a message
RECORD_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT
)
# The states open and close the bags: reliable, and transient local (their writers
# latch them: README, Topics) so that a recorder that matches the controller late,
# or starts while it pours, still hears the POURING it missed; deep, so that a slow
# write never drops one. The bag stores them as latched, so that they replay so.
STATE_TOPICS = ('pour_state', 'pour_status', 'arm_state')
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def bag_folder(name) -> Path:
    """
    Return the folder the bags go to; a name that can never be one is a ValueError.

    One missing or unwritable is not: it may be mounted or made later, and each pour
    that cannot be recorded says so (begin).
    """
    if not name:
        raise ValueError('folder is empty: name where the bags go')
    folder = Path(name).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ValueError(f'folder {str(folder)!r} is a file, not a folder')
    return folder


class PourRecorderNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('pour_recorder_node', **node_kwargs)
        self.p = declare(self, RECORDER)
        # ('/audio' is 'audio', and one named twice is recorded once)
        self.topics = list(dict.fromkeys(t.lstrip('/') for t in self.p['topics']))
        unknown = [t for t in self.topics if t not in RECORDED_TOPICS]
        if unknown:
            raise ValueError(
                f'no known type for topics {unknown}; known: {sorted(RECORDED_TOPICS)}'
            )
        unregistered = {
            t: UNREGISTERED_TYPES[RECORDED_TOPICS[t]]
            for t in self.topics if RECORDED_TOPICS[t] in UNREGISTERED_TYPES
        }
        if unregistered:
            raise ValueError(
                f'cannot record {sorted(unregistered)}: no message definition at '
                f'{sorted(set(unregistered.values()))} (audio_pouring_interfaces installed?)'
            )
        if 'pour_state' not in self.topics:
            raise ValueError('topics must include pour_state: it opens and closes each bag')
        self.folder = bag_folder(self.p['folder'])
        self.bag = None
        # time.monotonic() s: when the bag closes (the tail after DONE/ABORTED, or its
        # max_bag_s); on the steady clock, as the flush timer, so that a sim time that
        # stands still neither holds the tail open nor stops the flushes
        self.close_at = None
        self.opened_at = None
        self.error = ''
        self.pours = 0
        self.last_counts = {}
        self.held_status = None  # (receipt ns, raw): a POURING pour_status before its bag
        self.bag_pub = self.create_publisher(String, 'recorder/bag', LATCHED_QOS)
        for topic in self.topics:
            msgtype = RECORDED_TOPICS[topic]
            msg_cls = message_class(msgtype)
            self.create_subscription(
                msg_cls,
                DIAGNOSTICS_TOPIC if topic == 'diagnostics' else topic,
                lambda raw, topic=topic, msg_cls=msg_cls: self.on_message(topic, msg_cls, raw),
                STATE_QOS if topic in STATE_TOPICS else RECORD_QOS,
                raw=True,
            )
        self.create_timer(
            self.p['segment_s'], self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        Diagnostics(self, self.diagnostics)

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def on_message(self, topic, msg_cls, raw):
        if topic == 'pour_state':
            self.on_pour_state(deserialize_message(raw, msg_cls).data)
        elif topic == 'pour_status':
            # a pour's POURING status can come just ahead of the pour_state that opens
            # its bag: held for that bag
            between_pours = self.bag is None or self.close_at is not None
            pouring = deserialize_message(raw, msg_cls).state == 'POURING'
            self.held_status = (self.now_ns(), raw) if pouring and between_pours else None
        if self.bag is None:
            return
        try:
            self.bag.write('/' + topic, self.now_ns(), raw)
        except RecordError as exc:
            self.fail(exc)

    def on_pour_state(self, state):
        if state == 'POURING' and (self.bag is None or self.close_at is not None):
            self.finish()
            self.begin()
        elif state.startswith(END_STATES) and self.bag is not None and self.close_at is None:
            self.close_at = time.monotonic() + self.p['tail_s']

    def begin(self):
        stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
        path = self.folder / f'pour_{stamp}_{self.pours + 1:03d}'
        try:
            self.bag = SegmentedBagWriter(path, self.p['segment_s'])
        except RecordError as exc:
            self.fail(exc)
            return
        for topic in self.topics:
            offered = [LATCHED_OFFER] if topic in STATE_TOPICS else []
            self.bag.add_topic('/' + topic, RECORDED_TOPICS[topic], offered)
        if self.held_status is not None:
            try:
                self.bag.write('/pour_status', *self.held_status)
            except RecordError as exc:
                self.fail(exc)
                return
            self.held_status = None
        self.close_at = None
        self.opened_at = time.monotonic()
        self.get_logger().info(f'recording the pour to {path}')

    def on_timer(self):
        if self.bag is None:
            return
        try:
            self.bag.flush()  # bounds what a kill can lose
        except RecordError as exc:
            self.fail(exc)
            return
        now = time.monotonic()
        if self.close_at is None and now - self.opened_at > self.p['max_bag_s']:
            self.get_logger().warn(
                f'no DONE or ABORTED within max_bag_s ({self.p["max_bag_s"]:g} s): '
                'closing the bag'
            )
            self.close_at = now
        if self.close_at is not None and now >= self.close_at:
            self.finish()

    def finish(self):
        if self.bag is None:
            return
        bag, self.bag, self.close_at = self.bag, None, None
        try:
            bag.close()
        except RecordError as exc:
            self.fail(exc)
            return
        self.pours += 1
        self.error = ''  # this pour's bag is whole: an earlier failure is history
        self.last_counts = {t.lstrip('/'): n for t, n in bag.counts.items() if n}
        self.bag_pub.publish(String(data=str(bag.path)))
        self.get_logger().info(f'recorded {bag.path}: {self.last_counts}')

    def fail(self, exc):
        """Give up this pour's bag (what is on disk stays readable); the pour goes on."""
        self.error = str(exc)
        self.get_logger().error(f'{exc}; not recording this pour')
        if self.bag is not None:
            self.bag.abandon()
        self.bag, self.close_at = None, None

    def diagnostics(self):
        return (
            ERROR if self.error else OK,
            self.error or ('recording' if self.bag else 'waiting for a pour'),
            {
                'folder': str(self.folder),
                'recording': self.bag is not None,
                'pours_recorded': self.pours,
                **{f'last_{t}': n for t, n in self.last_counts.items()},
            },
        )

    def destroy_node(self):
        self.finish()  # SIGINT/SIGTERM: the pour so far is kept
        super().destroy_node()


def main(args=None):
    run(PourRecorderNode, args)


if __name__ == '__main__':
    main()
