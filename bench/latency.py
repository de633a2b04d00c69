"""
Which audio chunk completed each spectrogram frame: the latency benchmark's bookkeeping.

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
import numpy as np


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
