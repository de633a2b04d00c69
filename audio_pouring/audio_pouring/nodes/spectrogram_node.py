# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
spectrogram_node: audio (any rate) -> 16 kHz -> one dB STFT frame per hop.

Its audio (`audio_input`): this package's Float32MultiArray on `audio`, or its
AudioChunk on `audio_chunk` (frames stamped from the chunk's capture time), or
audio_common's AudioDataStamped on `audio_stamped`, read as its AudioInfo on
`audio_info` says (raw PCM). Several channels are heard as their mean.

Bad chunks (NaN/inf, empty, no or a wrong sample rate) are dropped, counted
in /diagnostics and logged (throttled); they never reach the framer, so they
produce no frame and therefore no reading downstream.
"""

import time

from audio_pouring_interfaces.msg import AudioChunk
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray

from .common import declare
from .common import Diagnostics
from .common import ERROR
from .common import Growth
from .common import OK
from .common import on_set
from .common import RELIABLE_QOS
from .common import run
from .common import silence
from .common import stream_qos
from .common import stream_reader_qos
from .common import WARN
from .messages import pack_spectrogram
from .messages import seconds
from .param_specs import SPECTROGRAM
from ..core.contracts import AUDIO_INPUTS
from ..core.contracts import AUDIO_RATES
from ..core.contracts import AudioMessageError
from ..core.contracts import clipped_count
from ..core.contracts import unpack_audio
from ..core.contracts import unpack_audio_chunk
from ..core.contracts import unpack_audio_common
from ..core.dsp import band_limit_warning
from ..core.dsp import DspConfig
from ..core.dsp import Resampler
from ..core.dsp import resampling_refusal
from ..core.dsp import StftFramer
from ..core.sample_clock import RateCheck
from ..core.sample_clock import SampleClock


class SpectrogramNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('spectrogram_node', **node_kwargs)
        self.p = declare(self, SPECTROGRAM)
        reason = self.validate(self.p)
        if reason:
            raise ValueError(reason)
        on_set(self, self.validate, self.p.update)
        self.dsp = DspConfig()
        self.framer = StftFramer(self.dsp)
        self.resampler = None
        self.sample_clock = None  # when the samples were heard, per stream rate
        self.rate_check = None  # whether they come as fast as their label says
        self.band_limit = None  # what the stream's rate lacks for the model
        self.counts = {
            'chunks': 0, 'frames': 0, 'rejected': 0, 'rate_changes': 0, 'clipped_samples': 0
        }
        self.last_chunk_at = None  # time.monotonic() of the last chunk taken
        self.last_error = ''
        self.proc_ms = 0.0
        self.pub = self.create_publisher(Image, 'spectrogram', stream_qos(self.p['lossless']))
        qos = stream_reader_qos(self.p['lossless'])
        if self.p['audio_input'] == AUDIO_INPUTS[2]:
            self.subscribe_audio_common(qos)
        elif self.p['audio_input'] == AUDIO_INPUTS[1]:
            self.create_subscription(AudioChunk, 'audio_chunk', self.on_audio_chunk, qos)
        elif self.p['audio_input'] == AUDIO_INPUTS[0]:
            self.create_subscription(Float32MultiArray, 'audio', self.on_audio_message, qos)
        else:
            raise ValueError(f'audio_input {self.p["audio_input"]!r} is none of {AUDIO_INPUTS}')
        self.rejects = Growth()
        self.clips = Growth()
        # Two publishers at different rates on `audio` restart the spectrogram at each
        # chunk: no frame ever completes, and diagnostics must say why.
        self.rate_flaps = Growth()
        self.last_rate_change = ''
        Diagnostics(self, self.diagnostics)

    def validate(self, changes):
        rate = {**self.p, **changes}['expected_sample_rate']
        if 0 < rate < AUDIO_RATES[0]:  # (no audio message has such a rate: all would drop)
            return (
                f'expected_sample_rate {rate} Hz: 0 (any rate) or '
                f'{AUDIO_RATES[0]}-{AUDIO_RATES[1]} Hz'
            )
        return None

    def subscribe_audio_common(self, qos):
        try:
            from audio_common_msgs.msg import AudioDataStamped
            from audio_common_msgs.msg import AudioInfo
        except ImportError as exc:
            raise ValueError(
                'audio_input audio_common needs audio_common_msgs: '
                'sudo apt install ros-jazzy-audio-common-msgs'
            ) from exc
        self.audio_info = None  # what the bytes are: none taken before it comes
        self.create_subscription(AudioInfo, 'audio_info', self.on_audio_info, RELIABLE_QOS)
        self.create_subscription(AudioDataStamped, 'audio_stamped', self.on_audio_common, qos)

    def on_audio_info(self, msg):
        self.audio_info = msg

    def on_audio_common(self, msg, info):
        self.on_audio(
            msg, 1e-9 * info['source_timestamp'],
            unpack=lambda m: unpack_audio_common(m.audio.data, self.audio_info),
        )

    def on_audio_chunk(self, msg, info):
        self.on_audio(msg, 1e-9 * info['source_timestamp'], unpack_audio_chunk,
                      heard_s=seconds(msg.header.stamp))

    def on_audio_message(self, msg, info):
        self.on_audio(msg, 1e-9 * info['source_timestamp'])

    def on_audio(self, msg, sent_s=None, unpack=unpack_audio, heard_s=None):
        """
        Take a chunk; sent_s: when its publisher sent it (DDS), by default now.

        heard_s: when its first sample was heard, where the message says (AudioChunk);
        else its samples are dated from when they came (SampleClock).
        """
        t0 = time.perf_counter()
        now = self.get_clock().now()
        try:
            samples, rate = unpack(msg)
            expected = self.p['expected_sample_rate']
            if expected and rate != expected:
                raise AudioMessageError(
                    f'audio at {rate} Hz, expected_sample_rate is {expected} Hz'
                )
            new_rate = self.resampler is None or self.resampler.rate_in != rate
            refusal = new_rate and resampling_refusal(rate, self.dsp.sample_rate)
            if refusal:
                raise AudioMessageError(refusal)
            if self.p['check_rate']:
                if self.rate_check is None or self.rate_check.rate != rate:
                    self.rate_check = RateCheck(rate)
                # by the publisher's send times: a consumer that stalled and catches up
                # on a reliable queue takes chunks faster than they came, and is no rate
                sent = now.nanoseconds * 1e-9 if sent_s is None else sent_s
                refusal = self.rate_check.push(sent, len(samples))
                if refusal:
                    raise AudioMessageError(refusal)
        except AudioMessageError as exc:
            self.counts['rejected'] += 1
            self.last_error = str(exc)
            self.get_logger().warn(f'dropped an audio chunk: {exc}', throttle_duration_sec=2.0)
            return
        if new_rate:
            if self.resampler is not None:
                # A new stream: what is buffered belongs to the old rate.
                self.counts['rate_changes'] += 1
                self.last_rate_change = f'{self.resampler.rate_in} -> {rate} Hz'
                self.get_logger().warn(
                    f'audio rate changed {self.last_rate_change}; restarting the spectrogram',
                    throttle_duration_sec=2.0,
                )
                self.framer.reset()
            self.resampler = Resampler(rate, self.dsp.sample_rate)
            self.sample_clock = SampleClock(rate)
            self.band_limit = band_limit_warning(rate, self.dsp.sample_rate)
            if self.band_limit:
                self.get_logger().warn(self.band_limit, throttle_duration_sec=2.0)
        self.counts['chunks'] += 1
        self.last_chunk_at = time.monotonic()
        clipped = clipped_count(samples)
        if clipped:
            self.counts['clipped_samples'] += clipped
            self.get_logger().warn(
                f'{clipped} of {len(samples)} samples clipped: lower the input gain',
                throttle_duration_sec=2.0,
            )
        frames = self.framer.push(self.resampler.push(samples))
        # The newest sample was heard at `newest` (the chunk's stamp, else SampleClock);
        # frame k ends `behind` 16 kHz samples earlier. (Sim time starts at 0: no stamp
        # before it.)
        newest = (
            self.sample_clock.push(now.nanoseconds * 1e-9, len(samples)) if heard_s is None
            else heard_s + (len(samples) - 1) / rate
        )
        pending = self.framer.samples_since_last_frame
        for k, frame in enumerate(frames):
            behind = pending + (len(frames) - 1 - k) * self.dsp.hop
            t = newest - behind / self.dsp.sample_rate - self.resampler.delay_s
            stamp = Time(nanoseconds=max(int(t * 1e9), 0), clock_type=now.clock_type)
            self.pub.publish(pack_spectrogram(frame[None], stamp.to_msg(), self.p['frame_id']))
        self.counts['frames'] += len(frames)
        self.proc_ms = 1e3 * (time.perf_counter() - t0)

    def diagnostics(self):
        if self.counts['chunks'] == 0:
            level, msg = (
                (ERROR, self.last_error) if self.counts['rejected'] else (WARN, 'no audio yet')
            )
        elif self.rejects.recent(self.counts['rejected']):
            level, msg = (
                WARN,
                f'{self.counts["rejected"]} chunks rejected; last: {self.last_error}',
            )
        elif self.rate_flaps.recent(self.counts['rate_changes']):
            level, msg = (
                WARN,
                f'{self.counts["rate_changes"]} audio rate changes (last '
                f'{self.last_rate_change}); each restarts the spectrogram',
            )
        elif self.clips.recent(self.counts['clipped_samples']):
            level, msg = (
                WARN,
                f'{self.counts["clipped_samples"]} samples clipped: lower the input gain',
            )
        elif self.band_limit:
            level, msg = WARN, self.band_limit
        else:
            level, msg = OK, 'streaming'
        quiet = self.counts['chunks'] and silence(self.last_chunk_at, 'audio')
        if quiet:
            level, msg = WARN, f'{quiet}; {msg}'
        rate = self.resampler.rate_in if self.resampler else 0
        return level, msg, {
            **self.counts,
            'input_rate_hz': rate,
            'last_chunk_ms': self.proc_ms,
            'subscribers': self.pub.get_subscription_count(),
        }


def main(args=None):
    run(SpectrogramNode, args)


if __name__ == '__main__':
    main()
