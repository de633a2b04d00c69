# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
mic_node: a microphone (sounddevice/PortAudio) publishing `audio` like fake_mic_node.

The PortAudio callback only queues the block and triggers a guard condition;
the executor drains the queue and publishes, one message per block, with the
sample rate in the layout label; or, with `audio_output` audio_chunk, as an
AudioChunk on `audio_chunk` stamped with the capture time of its first
sample. A missing or vanished device is an error that lists the devices that
exist; the node stays up and retries with a doubling back-off. Lost time
(late or missing audio, counted against the clock) is in /diagnostics with
the level, clipping and the capture-to-publish latency.
"""

import time

from audio_pouring_interfaces.msg import AudioChunk
from rclpy.node import Node
from rclpy.time import Time
from std_msgs.msg import Float32MultiArray

from .common import declare
from .common import Diagnostics
from .common import ERROR
from .common import Growth
from .common import OK
from .common import run
from .common import stream_qos
from .common import TROUBLE_WARNS_S
from .common import WARN
from .messages import pack_audio
from .messages import pack_audio_chunk
from .param_specs import MIC
from ..audio.capture import Capture
from ..audio.capture import DeviceError
from ..core.backoff import Backoff
from ..core.contracts import AUDIO_FORMATS
from ..core.contracts import STALL_BLOCKS
from ..core.sample_clock import SampleClock


class MicNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('mic_node', **node_kwargs)
        p = self.p = declare(self, MIC)
        block_s = p['block_size'] / p['sample_rate']
        if p['stall_timeout'] < STALL_BLOCKS * block_s:
            raise ValueError(
                f'stall_timeout {p["stall_timeout"]:g} s is under {STALL_BLOCKS} blocks of '
                f'block_size {p["block_size"]} at {p["sample_rate"]} Hz '
                f'({STALL_BLOCKS * block_s:.2f} s): a stream delivering would be reopened'
            )
        self.capture = Capture(
            device=p['device'],
            sample_rate=p['sample_rate'],
            channels=p['channels'],
            channel=p['channel'],
            block_size=p['block_size'],
            max_latency=p['max_latency'],
            on_block=lambda: self.wake.trigger(),
        )
        if p['audio_output'] not in AUDIO_FORMATS:
            raise ValueError(f'audio_output {p["audio_output"]!r} is none of {AUDIO_FORMATS}')
        self.stamped = p['audio_output'] == AUDIO_FORMATS[1]
        self.heard = None  # when the blocks' samples were heard (audio_chunk's stamps)
        self.pub = self.create_publisher(
            AudioChunk if self.stamped else Float32MultiArray,
            'audio_chunk' if self.stamped else 'audio',
            stream_qos(p['lossless']),
        )
        self.wake = self.create_guard_condition(self.publish_blocks)
        self.error = ''
        self.retry = Backoff(p['retry_max_interval'])  # on time.monotonic()
        self.create_timer(0.1, self.watch)
        # the first tick opens the device: blocks queued before the executor
        # spins would count as lost
        self.trouble = Growth()  # of clipped samples + lost time
        Diagnostics(self, self.diagnostics, hardware_fn=self.hardware_id)

    def publish_blocks(self):
        rate = self.capture.rate
        for block in self.capture.read():
            if not self.stamped:
                self.pub.publish(pack_audio(block.samples, rate))
                continue
            # its last sample was captured `latency` before this read (never after it: the
            # stream clock's estimate can run ahead); counted on from the blocks before
            # (SampleClock), a burst of blocks keeps the spacing of their sound
            if self.heard is None or self.heard.rate != rate:
                self.heard = SampleClock(rate)
            self.heard.skip(block.lost_before)  # (counted on, it would date them early)
            now = self.get_clock().now()
            heard = now.nanoseconds * 1e-9 - max(block.latency, 0.0)
            last = self.heard.push(heard, len(block.samples))
            first = Time(nanoseconds=int((last - (len(block.samples) - 1) / rate) * 1e9),
                         clock_type=now.clock_type)
            self.pub.publish(
                pack_audio_chunk(block.samples, rate, first.to_msg(), self.p['frame_id'])
            )

    def watch(self):
        """Open the device when it is not open; reopen a stream that went silent."""
        cap, now = self.capture, time.monotonic()
        if cap.is_open:
            if not cap.stream.active or now - cap.last_block_at > self.p['stall_timeout']:
                self.fail(f'input {cap.device_name!r} stopped delivering audio; reopening')
            return
        if not self.retry.due(now):
            return
        try:
            cap.start()
        except DeviceError as exc:
            self.fail(str(exc))
            return
        self.error = ''
        self.retry.succeeded()
        self.get_logger().info(
            f'capturing from {cap.device_name!r} at {cap.rate} Hz, '
            f'{cap.channels} ch, blocks of {cap.block_size}'
        )

    def fail(self, reason: str):
        self.capture.stop()
        self.error = reason
        wait = self.retry.failed(time.monotonic())
        self.get_logger().error(f'{reason} (next try in {wait:.1f} s)')

    def hardware_id(self) -> str:
        """Name the input device: PortAudio's name once open, else the one asked for."""
        name = self.capture.device_name
        return f'PortAudio input {name!r}' if name else f'PortAudio input {self.p["device"]!r}'

    def diagnostics(self):
        cap = self.capture
        p50, p99 = cap.latency_percentiles_ms()
        if self.error:
            level, message = ERROR, self.error
        elif self.trouble.recent(cap.clipped + cap.lost_s):
            level = WARN
            message = f'capturing; audio clipped or lost in the last {TROUBLE_WARNS_S:g} s'
        else:
            level, message = OK, 'capturing'
        return (
            level,
            message,
            {
                'device': cap.device_name,
                'sample_rate': cap.rate,
                'level_dbfs': cap.level_dbfs,
                'clipped_samples': cap.clipped,
                'lost_time_s': cap.lost_s,
                'overflows': cap.overflows,
                'blocks': cap.blocks,
                'latency_p50_ms': p50,
                'latency_p99_ms': p99,
            },
        )

    def destroy_node(self):
        self.capture.stop()
        super().destroy_node()


def main(args=None):
    run(MicNode, args)


if __name__ == '__main__':
    main()
