# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
inference_node: one PouringNet step per spectrogram frame -> air_column.

The LSTM state is kept between frames and cleared by the `~/reset` service
(the controller calls it at each pour start). Spikes are filtered out
(core.spikes.SpikeFilter, `spike_threshold`). Told the container and a
`tracker_weight`, the reading is pulled toward the resonance tracker's
(core.fusion). A frame where the model hears
no pour is published as REP 117 "no detection" (+inf); a malformed image as
"invalid" (nan), so a subscriber always sees that the node is alive.
"""

from pathlib import Path
import time

from rclpy.node import Node
from sensor_msgs.msg import Image
from sensor_msgs.msg import Range
from std_msgs.msg import String
from std_srvs.srv import Trigger
import torch

from .common import declare
from .common import Diagnostics
from .common import Growth
from .common import LATCHED_QOS
from .common import LOSSLESS_STREAM_QOS
from .common import OK
from .common import on_set
from .common import RELIABLE_QOS
from .common import run
from .common import silence
from .common import stream_reader_qos
from .common import WARN
from .messages import air_column_range
from .messages import seconds
from .messages import unpack_spectrogram
from .param_specs import INFERENCE
from ..core.containers import load_containers
from ..core.containers import unknown_container
from ..core.contracts import INVALID
from ..core.contracts import NO_READING
from ..core.control import PourState
from ..core.dsp import DspConfig
from ..core.estimator import ModelReadout
from ..core.model import load_model
from ..core.physics import ResonanceTracker
from ..core.sample_clock import GAP_S
from ..resources import default_containers_file
from ..resources import default_model_path

# A stamp this many hops after the last frame's says frames were lost upstream (a
# best-effort queue that overflowed, a chunk dropped): the network did not hear them.
# Beyond sample_clock's GAP_S it is a new stream (its clock starts over), not a loss.
LOST_FRAMES_GAP_HOPS = 1.5


# pour_state while the level is still being read to a stop
POURING = (PourState.POURING.value, PourState.STOPPING.value)


class InferenceNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('inference_node', **node_kwargs)
        self.p = declare(self, INFERENCE)
        # the controller's, as pour_state says: a container or a tracker set mid-pour is refused
        self.pour_state = ''
        path = Path(self.p['model_path'] or default_model_path())
        model = load_model(path, DspConfig())  # a wrong file fails here, loudly
        self.cfg = model.cfg
        self.containers = load_containers(self.p['containers_file'] or default_containers_file())
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)
        self.readout = ModelReadout(
            model,
            self.mouth_radius(self.p['container']),
            1e3 * self.p['spike_threshold'],
            self.tracker(self.p),
            self.p['tracker_weight'],
        )
        on_set(self, self.validate, self.apply)
        self.span_m = self.cfg.span_m
        self.counts = {
            'frames': 0,
            'readings': 0,
            'no_reading': 0,
            'invalid': 0,
            'resets': 0,
            'lost_frames': 0,
        }
        self.last_stamp = None  # s, of the last frame stepped
        self.troubles = Growth()
        self.last_trouble = ''
        self.last_frame_at = None  # time.monotonic() of the last frame stepped
        self.step_ms = 0.0
        self.last_presence = 0.0
        self.pub = self.create_publisher(
            Range, 'air_column', LOSSLESS_STREAM_QOS if self.p['lossless'] else RELIABLE_QOS
        )
        self.create_subscription(
            Image, 'spectrogram', self.on_spectrogram, stream_reader_qos(self.p['lossless'])
        )
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_subscription(String, 'pour_state', self.on_pour_state, LATCHED_QOS)
        Diagnostics(self, self.diagnostics)
        self.get_logger().info(
            f'model {path} ({self.readout.net.n_members} x {self.cfg.kind}, '
            f'span {self.cfg.span_mm} mm), '
            f'container {self.p["container"] or "unknown"!r}'
        )

    def mouth_radius(self, name):
        return self.containers[name].mouth_radius if name else None

    def tracker(self, values):
        """Return the tracker for the readout to fuse, told the container (weight > 0)."""
        if not values['tracker_weight']:
            return None
        container = self.containers[values['container']]
        reason = ResonanceTracker.unmodelled(container)
        if reason:
            self.get_logger().warning(f'{reason}: tracker_weight ignored, the network alone')
            return None
        return ResonanceTracker.for_container(container, self.cfg.dsp)

    def on_pour_state(self, msg):
        self.pour_state = msg.data

    def validate(self, values):
        changed = {k for k, v in values.items() if v != self.p.get(k)}
        values = {**self.p, **values}
        fused = bool(values['tracker_weight']) != bool(self.p['tracker_weight'])
        # (a controller gone since leaves its last state here: no pour runs without it)
        pouring = self.pour_state in POURING and self.count_publishers('pour_state') > 0
        if pouring and ('container' in changed or fused):
            # a tracker started afresh reads near the top, as if the container were empty:
            # the air column long for a while, a late stop (the controller sets the container
            # at each start, before the pour)
            return (
                f'container and tracker_weight (to or from 0) cannot change while a pour runs '
                f'({self.pour_state})'
            )
        name = values['container']
        reason = unknown_container(self.containers, name) if name else None
        if reason:
            return reason
        if values['tracker_weight'] and not name:
            return 'tracker_weight needs `container`: the tracker is told its height and taper'
        return None

    def apply(self, changes):
        # a value set again (a parameter dump loaded mid-pour) changes nothing: a tracker
        # started afresh takes its first reading near the top, as if the container were empty
        changes = {k: v for k, v in changes.items() if v != self.p[k]}
        fused = bool(self.p['tracker_weight'])
        self.p.update(changes)
        if 'container' in changes:
            self.readout.set_mouth_radius(self.mouth_radius(self.p['container']))
            self.get_logger().info(f'container {self.p["container"]!r}')
        if 'tracker_weight' in changes:
            self.readout.tracker_weight = self.p['tracker_weight']
        if 'container' in changes or fused != bool(self.p['tracker_weight']):
            self.readout.set_tracker(self.tracker(self.p))
        if 'spike_threshold' in changes:
            self.readout.spikes.threshold_mm = 1e3 * self.p['spike_threshold']

    def on_spectrogram(self, msg):
        try:
            frames = unpack_spectrogram(msg, self.cfg.dsp.n_bins)
        except ValueError as exc:
            self.counts['invalid'] += 1
            self.last_trouble = f'invalid spectrogram: {exc}'
            self.get_logger().warn(f'dropped a spectrogram: {exc}', throttle_duration_sec=2.0)
            self.pub.publish(
                air_column_range(msg.header.stamp, INVALID, self.span_m, self.p['frame_id'])
            )
            return
        self.count_lost_frames(seconds(msg.header.stamp), len(frames))
        for frame in frames:
            t0 = time.perf_counter()
            ha_mm, presence = self.readout.step(frame)
            self.step_ms = 1e3 * (time.perf_counter() - t0)
            self.last_presence = presence
            self.counts['frames'] += 1
            self.last_frame_at = time.monotonic()
            variance = 0.0
            if ha_mm is not None:
                self.counts['readings'] += 1
                value = ha_mm / 1000.0
                variance = self.readout.net.variance_mm2 / 1e6
            else:
                self.counts['no_reading'] += 1
                value = NO_READING
            self.pub.publish(
                air_column_range(
                    msg.header.stamp, value, self.span_m, self.p['frame_id'], variance
                )
            )

    def count_lost_frames(self, stamp, n_frames):
        """Count the frames missing between the last message and this one (stamp: its last)."""
        hop_s = self.cfg.dsp.hop_s
        if self.last_stamp is not None:
            gap = stamp - (n_frames - 1) * hop_s - self.last_stamp
            if LOST_FRAMES_GAP_HOPS * hop_s < gap <= GAP_S:
                self.counts['lost_frames'] += round(gap / hop_s) - 1
                self.last_trouble = f'frames lost upstream: a gap of {1e3 * gap:.0f} ms'
        self.last_stamp = stamp

    def on_reset(self, request, response):
        self.readout.reset()
        self.counts['resets'] += 1
        response.success, response.message = True, 'PouringNet state cleared'
        return response

    def diagnostics(self):
        quiet = self.counts['frames'] and silence(self.last_frame_at, 'spectrogram')
        level = OK if self.counts['frames'] and not quiet else WARN
        msg = quiet or ('running' if self.counts['frames'] else 'no spectrogram yet')
        if self.troubles.recent(self.counts['invalid'] + self.counts['lost_frames']):
            level, msg = WARN, f'{msg}; {self.last_trouble}'
        return (
            level,
            msg,
            {
                **self.counts,
                'presence': self.last_presence,
                'physics_mm': (
                    float('nan') if self.readout.physics_mm is None else self.readout.physics_mm
                ),
                'step_ms': self.step_ms,
                'subscribers': self.pub.get_subscription_count(),
            },
        )


def main(args=None):
    # One LSTM step per 16 ms frame is too small to split across threads: torch's
    # default (a thread per core) only spins against the other nodes. The tests and
    # benchmarks run it on one thread (graph.env's OMP_NUM_THREADS), so does ros2 run.
    torch.set_num_threads(1)
    run(InferenceNode, args)


if __name__ == '__main__':
    main()
