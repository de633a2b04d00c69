# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
bag_replay_node: replays topics of a Jazzy bag, in real time or faster.

The recorded CDR bytes are published as they are (no decode/encode), on the
recorded topic names (remap to publish elsewhere), read from the bag as they
fall due: a long recording neither waits to load nor fills memory. Timing
follows the bag's timestamps scaled by `rate`, driven by a 1 ms timer on the
steady clock. When the bag is done (and its subscribers have acknowledged it)
the node shuts down. Only the message types of this graph are played
(core.contracts.RECORDED_TOPICS): a bag names the module its types come from,
and a foreign one would be imported.
"""

from pathlib import Path
import time

import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.node import Node

from .common import declare
from .common import Diagnostics
from .common import LOSSLESS_STREAM_QOS
from .common import OK
from .common import run
from .common import WARN
from .messages import message_class
from .param_specs import REPLAY
from ..bags.reader import BagMessages
from ..core.contracts import RECORDED_TOPICS

SETTLE_S = 0.5
ACK_TIMEOUT_S = 10.0  # at the end, for the subscribers to acknowledge the last messages
# no more are published while this many are unacknowledged: far under the writer's depth,
# which would overwrite what a slow subscriber has not had yet (a slow consumer slows the
# replay)
UNACKED_MAX = 100


class BagReplayNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('bag_replay_node', **node_kwargs)
        self.p = declare(self, REPLAY)
        if not self.p['bag']:
            raise ValueError('parameter "bag" is required: the path of a Jazzy bag')
        if self.p['rate'] <= 0:
            raise ValueError('parameter "rate" must be > 0')
        topics = ['/' + t.lstrip('/') for t in self.p['topics']]  # ('audio' is '/audio')
        # read while it plays, not loaded whole
        self.bag = BagMessages(Path(self.p['bag']).expanduser(), topics)
        self.pending = next(self.bag, None)  # the next message due
        if self.pending is None:
            self.bag.close()
            raise ValueError(f'{self.p["bag"]}: nothing to replay on {topics}')
        known = set(RECORDED_TOPICS.values())
        foreign = {t: ty for t, ty in self.bag.types.items() if ty not in known}
        if foreign:
            self.bag.close()
            raise ValueError(
                f'{self.p["bag"]}: {foreign} not replayed: only the message types of this '
                f'graph are ({", ".join(sorted(known))})'
            )
        # reliable serves best-effort and reliable subscribers alike
        self.pubs = {
            topic: self.create_publisher(
                message_class(msgtype), topic.lstrip('/'), LOSSLESS_STREAM_QOS
            )
            for topic, msgtype in self.bag.types.items()
        }
        # waited for: the topics the metadata says have messages (every one, if it says none)
        self.awaited = [self.pubs[t] for t, n in self.bag.counts.items() if n] or list(
            self.pubs.values())
        self.t0_bag = self.pending[2]
        self.t0 = None
        self.published = 0
        self.acked = 0  # of the published, how many were acknowledged, as last checked
        self.held = False  # by a subscriber that has not acknowledged UNACKED_MAX
        self.ack_deadline = None  # once the bag is done: until when to wait for the acks
        # the steady clock: under use_sim_time, the ROS clock stands still until
        # something publishes /clock, and a system clock step would stall or burst it
        self.create_timer(0.001, self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        Diagnostics(self, self.diagnostics)
        self.get_logger().info(
            f'replaying {self.bag.count} messages from {self.p["bag"]} at x{self.p["rate"]}'
        )

    def diagnostics(self):
        waiting = self.t0 is None
        state = 'waiting for subscribers' if waiting else (
            'waiting for the last acknowledgements' if self.ack_deadline is not None else
            'held by a subscriber behind' if self.held else 'replaying'
        )
        return WARN if waiting or self.held else OK, state, {
            'published': self.published, 'total': self.bag.count}

    def destroy_node(self):
        self.bag.close()
        super().destroy_node()

    def wait_for_subscribers(self) -> bool:
        n = self.p['min_subscribers']
        return all(p.get_subscription_count() >= n for p in self.awaited)

    def acknowledged(self) -> bool:
        """Whether fewer than UNACKED_MAX published messages wait for an acknowledgement."""
        if self.published - self.acked < UNACKED_MAX:
            return True
        self.held = not all(p.wait_for_all_acked(Duration()) for p in self.pubs.values())
        if not self.held:
            self.acked = self.published
        return not self.held

    def on_timer(self):
        now = time.monotonic_ns()
        if self.t0 is None:
            if self.p['wait_for_subscribers'] and not self.wait_for_subscribers():
                return  # replay to an empty graph would lose the start of the bag
            # Best-effort samples sent in the first moments after a match can
            # be dropped while the new reader settles: start a little later.
            self.t0 = now + int(SETTLE_S * 1e9)
        if now < self.t0:
            return
        elapsed = (now - self.t0) * self.p['rate']
        while self.pending is not None and self.pending[2] - self.t0_bag <= elapsed:
            if not self.acknowledged():
                return  # (the next tick tries again, and the replay catches up)
            topic, _, _, raw = self.pending
            self.pubs[topic].publish(raw)
            self.published += 1
            self.pending = next(self.bag, None)
        if self.pending is None:
            self.finish(now)

    def finish(self, now):
        """Shut down once the subscribers have acknowledged the bag, or ACK_TIMEOUT_S passed."""
        if self.ack_deadline is None:
            self.bag.close()
            self.ack_deadline = now + int(ACK_TIMEOUT_S * 1e9)
        # Reliable samples not yet acknowledged die with this process: a loaded
        # subscriber can be a second behind (seen: 42 of 343 chunks). Polled, not
        # waited for: the node answers (diagnostics, Ctrl-C) meanwhile.
        if all(p.wait_for_all_acked(Duration()) for p in self.pubs.values()):
            self.get_logger().info('replay finished')
        elif now > self.ack_deadline:
            self.get_logger().warn(
                f'replay finished; not every message was acknowledged within '
                f'{ACK_TIMEOUT_S:.0f} s'
            )
        else:
            return
        rclpy.try_shutdown()


def main(args=None):
    run(BagReplayNode, args)


if __name__ == '__main__':
    main()
