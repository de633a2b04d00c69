# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The latency benchmark's bookkeeping: which audio chunk completed each spectrogram frame.

LatencyMonitor, the graph monitor with publication times, pairs them in a run
(Session(procs, monitor_class=LatencyMonitor)); chunk_publication does the pairing.

spectrogram_node frames its audio stream from the first chunk it gets, so its
n-th frame (sequence number n of its publisher) was completed by a chunk that
the framing arithmetic names exactly, counted from that first chunk. What is
fitted here is which of fake_mic's chunks (numbered by its publisher) was that
first one. A chunk that spectrogram_node lost would shift the frames after it
by a chunk (16 ms); the monitor, a subscriber like it, lost none in the runs
measured. Each frame votes with its own publication time (the chunk that
completed it was published before it). A frame's stamp cannot name its chunk:
it dates the frame's last sample, so a frame that ends within a millisecond or
two of a chunk boundary points at the chunk beside its own, 16 ms off (1 frame
in 12 of a bench run, which made the p99 of the latency 20-23 ms); and since
spectrogram_node dates samples by a count (core/sample_clock.py), a stamp is
not when it handled the chunk either (votes by stamp agreed 0.56, not 1.00).
"""

from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.dsp import Resampler
from audio_pouring.graph.monitor import Monitor
from audio_pouring.nodes.common import STREAM_QOS
from audio_pouring.nodes.messages import seconds
from bench.dds_floor import OUT_TOPIC as FLOOR_TOPIC
import numpy as np
from sensor_msgs.msg import Image
from sensor_msgs.msg import Range


def completing_chunk(frame_no, chunk_samples: int, rate_in: int, dsp: DspConfig = DspConfig()):
    """
    For frames numbered 1, 2, ... of a stream of equal chunks, counted as core.dsp does.

    Returns the number (1, 2, ...) of the chunk that completed each frame, and how
    many 16 kHz samples that chunk brought after the frame's last one.
    """
    res = Resampler(rate_in, dsp.sample_rate)
    need = dsp.n_fft + (np.asarray(frame_no, np.int64) - 1) * dsp.hop  # samples out
    # samples out after k chunks: ceil(k * chunk * up / down), as Resampler.push gives
    k = (need - 1) * res.down // (chunk_samples * res.up) + 1
    behind = -(-k * chunk_samples * res.up // res.down) - need
    return k, behind


def chunk_publication(
    frame_no, frame_src, chunk_seq, chunk_src, chunk_samples, rate_in, dsp=DspConfig()
):
    """
    Publication time (s) of the audio chunk that completed each frame; nan if not received.

    frame_no, frame_src: the frames' publication sequence numbers and times (s);
    chunk_seq, chunk_src: the audio chunks' publication sequence numbers and times (s),
    for the chunks received, in order. Also returns the share of the frames that voted
    for the first chunk fitted: near 1 unless spectrogram_node lost a chunk.
    """
    k, _ = completing_chunk(frame_no, chunk_samples, rate_in, dsp)
    seq, src = np.asarray(chunk_seq, np.int64), np.asarray(chunk_src, float)
    # each frame votes for the chunk published last before the frame was: wrong only
    # where spectrogram_node fell a whole chunk behind, so the majority names the first
    last = np.searchsorted(src, np.asarray(frame_src, float), side='right') - 1
    votes = seq[last[last >= 0]] - k[last >= 0] + 1
    if not len(votes):
        return np.full(len(k), np.nan), 0.0
    values, counts = np.unique(votes, return_counts=True)
    first = values[np.argmax(counts)]
    published = dict(zip(seq.tolist(), src.tolist()))
    times = np.array([published.get(int(s), np.nan) for s in first + k - 1])
    return times, float(counts.max() / len(votes))


def _within(t, windows) -> np.ndarray:
    """Which of the times t fall in one of the (since, until) windows."""
    t = np.asarray(t, float)
    inside = np.zeros(len(t), bool)
    for since, until in windows:
        inside |= (t >= since) & (t <= until)
    return inside


class LatencyMonitor(Monitor):
    """
    The graph monitor, plus when each message it times was published.

    Latency, from publication to publication (DDS source timestamps, the same wall
    clock in every process): the audio chunk that completed a frame
    (chunk_publication) -> the frame's air_column -> a stop; and dds_floor's relays.
    """

    def __init__(self, context=None, namespace=''):
        super().__init__(context=context, namespace=namespace)
        self.chunk_seq, self.chunk_src = [], []  # each audio chunk's publication: number, time
        self.chunk_shape = set()  # (samples, rate) of the chunks
        self.frame_no = {}  # spectrogram stamp -> its publication: (number, time)
        self.reading_src = []  # per air_column message: publication time
        self.stop_latency = []  # audio chunk -> stop command (s), pours that ended DONE
        # (receipt time, audio chunk -> dds_floor's last hop (s), the chunk's publication)
        self.floor = []
        self.create_subscription(Range, FLOOR_TOPIC, self.on_floor, STREAM_QOS)
        self.create_subscription(Image, 'spectrogram', self.on_spectrogram, STREAM_QOS)

    def on_audio(self, msg, info):
        chunk = super().on_audio(msg)
        if chunk is not None:
            # (one audio publisher: sequence numbers are per publisher)
            self.chunk_seq.append(info['publication_sequence_number'])
            self.chunk_src.append(1e-9 * info['source_timestamp'])
            self.chunk_shape.add((len(chunk[0]), chunk[1]))

    def on_spectrogram(self, msg, info):
        self.frame_no[seconds(msg.header.stamp)] = (
            info['publication_sequence_number'],
            1e-9 * info['source_timestamp'],
        )

    def on_reading(self, msg, info):
        self.reading_src.append(1e-9 * info['source_timestamp'])
        super().on_reading(msg)

    def on_floor(self, msg, info):
        chunk_src = seconds(msg.header.stamp)
        self.floor.append((self.t(), 1e-9 * info['source_timestamp'] - chunk_src, chunk_src))

    def on_pour_end(self, rec):
        rec.stop_latency = self.stop_latency_of(rec)
        if rec.final_state == 'DONE' and rec.stop_latency is not None:
            self.stop_latency.append(rec.stop_latency)

    def completing_chunks(self):
        """
        Pair each reading with the publication of the chunk that completed its frame.

        Returns those times (nan: not known) and the share of the frames that voted
        for the pairing (chunk_publication); None where the chunks differ in size or
        rate (mic_node's blocks): the framing arithmetic needs one of each.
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
