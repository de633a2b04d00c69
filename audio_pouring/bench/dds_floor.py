# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The floor under the latency bench: the pipeline's two DDS hops with no work in them.

Two relay processes, started beside the pour graph by `bench latency`, forward
each audio chunk as the messages the pipeline publishes, through the same
message functions and QoS: the chunk is unpacked and answered with a
spectrogram frame of zeros (the `spectrogram` hop), which is unpacked and
answered with a Range (the `air_column` hop). The header stamp carries the
chunk's DDS publication time, so the bench times the last publication against
it with no pairing. What spectrogram_node and inference_node take above this
is their own work (the DSP, the model and their bookkeeping); the rest is
rclpy and DDS on this machine.
"""

from audio_pouring.core.contracts import AudioMessageError
from audio_pouring.core.contracts import NO_READING
from audio_pouring.core.contracts import unpack_audio
from audio_pouring.core.dsp import DspConfig
from audio_pouring.nodes.common import run
from audio_pouring.nodes.common import STREAM_QOS
from audio_pouring.nodes.messages import air_column_range
from audio_pouring.nodes.messages import pack_spectrogram
from audio_pouring.nodes.messages import unpack_spectrogram
import numpy as np
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Image
from sensor_msgs.msg import Range
from std_msgs.msg import Float32MultiArray

TOPIC = 'dds_floor/{}'
HOPS = ('spectrogram', 'air_column')
OUT_TOPIC = TOPIC.format(HOPS[-1])  # what the bench's monitor times
MODULE = 'bench.dds_floor'  # for NodeProcesses.start(module=): not an installed node


class Relay(Node):
    def __init__(self):
        super().__init__('dds_floor')
        hop = self.declare_parameter('hop', HOPS[0]).value
        if hop not in HOPS:
            raise ValueError(f'hop must be one of {HOPS}, got {hop!r}')
        self.n_bins = DspConfig().n_bins
        if hop == 'spectrogram':
            self.pub = self.create_publisher(Image, TOPIC.format(hop), STREAM_QOS)
            self.create_subscription(Float32MultiArray, 'audio', self.on_audio, STREAM_QOS)
        else:
            self.pub = self.create_publisher(Range, TOPIC.format(hop), STREAM_QOS)
            self.create_subscription(Image, TOPIC.format(HOPS[0]), self.on_frame, STREAM_QOS)

    def on_audio(self, msg, info):
        try:
            unpack_audio(msg)
        except AudioMessageError:
            return  # spectrogram_node frames nothing of it either
        stamp = Time(nanoseconds=info['source_timestamp']).to_msg()
        self.pub.publish(pack_spectrogram(np.zeros((1, self.n_bins), np.float32), stamp))

    def on_frame(self, msg):
        unpack_spectrogram(msg, self.n_bins)
        self.pub.publish(air_column_range(msg.header.stamp, NO_READING, (0.0, 0.25)))


def start_relays(procs):
    """Start the two relays, dds_floor_spectrogram and dds_floor_air_column, on procs' graph."""
    for hop in HOPS:
        procs.start(f'dds_floor_{hop}', {'hop': hop}, module=MODULE)


def main(args=None):
    run(Relay, args)


if __name__ == '__main__':
    main()
