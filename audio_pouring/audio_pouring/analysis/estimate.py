# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
`audio-pouring estimate REC.wav`: run the streaming pipeline over a recording.

It is how a user checks a recording of their own setup before trusting the
robot with it: the CSV has one row per 16 ms frame (time, H_a or empty for no
reading, the physics estimate when a mouth radius is given), and the plot puts
the H_a track under the spectrogram it came from. The file is read and the CSV
written as it streams, BLOCK_S at a time: hours of audio take the memory of
seconds (a plot holds every frame, though). Audio that spectrogram_node would
refuse is refused, saying where; the rows before it are kept.
"""

import csv
from pathlib import Path

import numpy as np
import soundfile as sf

from ..core.contracts import CLIPPED_SAMPLE
from ..core.contracts import MAX_SAMPLE
from ..core.contracts import sample_refusal
from ..core.dsp import DspConfig
from ..core.estimator import StreamingEstimator
from ..core.model import load_model
from ..core.model_config import read_model_config
from ..core.spikes import SPIKE_THRESHOLD_MM

CHUNK_S = 0.02  # fed in chunks like a microphone would deliver them
BLOCK_S = 10.0  # read from the file this much at a time: memory stays bounded


def recording_info(path):
    """Return soundfile's info on a recording, with errors that name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'recording not found: {path}')
    try:
        info = sf.info(str(path))
    except RuntimeError as exc:
        raise ValueError(f'{path}: not a readable audio file ({exc})') from exc
    if info.frames == 0:
        raise ValueError(f'{path}: the recording is empty')
    return info


def mono_blocks(path, block_s=BLOCK_S):
    """
    Yield (start s, float64 mono samples) blocks of a recording, channels averaged.

    Refused as spectrogram_node refuses audio (core.contracts.sample_refusal), chunk
    by chunk of CHUNK_S as it comes to the node: a ValueError that says where, once
    the audio before that chunk is out.
    """
    info = recording_info(path)
    rate, at = info.samplerate, 0
    blocksize = max(1, int(block_s * rate))
    chunk = max(1, int(CHUNK_S * rate))
    for block in sf.blocks(str(path), blocksize=blocksize, dtype='float64', always_2d=True):
        for i in range(0, len(block), chunk):
            part = block[i:i + chunk]
            reason = sample_refusal(part)
            if reason:
                if i:
                    yield at / rate, block[:i].mean(axis=1)
                magnitude = np.abs(part)
                bad = ~np.isfinite(part) | (magnitude > MAX_SAMPLE) | (magnitude >= CLIPPED_SAMPLE)
                first = at + i + int(bad.any(axis=1).argmax())
                raise ValueError(f'{path}: {reason}, the first at {first / rate:.3f} s')
        yield at / rate, block.mean(axis=1)
        at += len(block)


def stream_readings(
    recording, model_path, mouth_radius_m=None, spike_mm=SPIKE_THRESHOLD_MM, container=None,
    tracker_weight=0.0,
):
    """Yield (Reading, dB frame) per frame of a recording, streamed as a microphone gives it."""
    rate = recording_info(recording).samplerate
    model = load_model(model_path, DspConfig())
    est = StreamingEstimator(
        model, rate, mouth_radius_m, spike_mm, container=container, tracker_weight=tracker_weight
    )
    chunk = max(1, int(CHUNK_S * rate))
    for _, x in mono_blocks(recording):
        for i in range(0, len(x), chunk):
            for f in est.framer.push(est.resampler.push(x[i:i + chunk])):
                yield est.step_frame(f), f


def estimate(recording, model_path, mouth_radius_m=None, spike_mm=SPIKE_THRESHOLD_MM):
    """Return (readings, frames, model config) of a whole recording, held in memory."""
    readings, frames = [], []
    for r, f in stream_readings(recording, model_path, mouth_radius_m, spike_mm):
        readings.append(r)
        frames.append(f)
    return readings, np.array(frames), read_model_config(model_path)  # (no second load)


def write_csv(readings, path) -> tuple:
    """Write readings as they come; return (frames, frames with a reading)."""
    n = n_read = 0
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['time_s', 'air_column_mm', 'pour_probability', 'physics_mm'])
        for r in readings:
            n += 1
            n_read += r.air_column_mm is not None
            w.writerow(
                [
                    f'{r.time_s:.4f}',
                    '' if r.air_column_mm is None else f'{r.air_column_mm:.2f}',
                    f'{r.presence:.3f}',
                    '' if r.physics_mm is None else f'{r.physics_mm:.2f}',
                ]
            )
    return n, n_read


def show_spectrogram(ax, frames, dsp, t0, t1, top_khz=5.0):
    """Draw (n_frames, bins) dB frames from t0 to t1 s, 70 dB of range, up to top_khz."""
    top = int(top_khz * 1e3 / (dsp.sample_rate / dsp.n_fft))
    vmax = frames.max()
    ax.imshow(
        frames[:, :top].T,
        origin='lower',
        aspect='auto',
        cmap='magma',
        extent=[t0, t1, 0, top_khz],
        vmin=vmax - 70,
        vmax=vmax,
    )
    ax.set_ylabel('frequency (kHz)')


def plot(readings, frames, cfg, path, title=''):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = np.array([r.time_s for r in readings])
    ha = np.array([np.nan if r.air_column_mm is None else r.air_column_mm for r in readings])
    phys = np.array([np.nan if r.physics_mm is None else r.physics_mm for r in readings])
    fig, (ax0, ax1) = plt.subplots(
        2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={'height_ratios': [3, 2]}
    )
    if len(frames):
        show_spectrogram(ax0, frames, cfg.dsp, t[0], t[-1])
    ax0.set_title(title or 'spectrogram and air column')
    ax1.plot(t, ha, lw=1.5, label='PouringNet H_a')
    if np.isfinite(phys).any():
        ax1.plot(t, phys, lw=1, alpha=0.7, label='resonance tracker')
    ax1.set_ylabel('air column H_a (mm)')
    ax1.set_xlabel('time (s)')
    ax1.grid(alpha=0.3)
    ax1.legend(loc='upper right')
    fig.tight_layout()
    fig.savefig(path, dpi=90, format='png')  # (to path itself: no '.png' added)
    plt.close(fig)


LOCK_S = 0.5  # a known pour is judged from this long after its first reading


def score_known_pour(path, pour_s, model_path, mouth_radius_m=0.03):
    """
    Score a recording with one pour at a known time pour_s (start, end), in s.

    What counts: a steady fall during the pour, no reading outside it.

    The jumps are counted as published (spikes filtered) and as the network gives them.
    """
    from audio_pouring.analysis.estimate import estimate

    def air_column(spike_mm):
        readings, _, _ = estimate(path, model_path, mouth_radius_m, spike_mm)
        ha = [np.nan if r.air_column_mm is None else r.air_column_mm for r in readings]
        return np.array([r.time_s for r in readings]), np.array(ha)

    t, ha = air_column(SPIKE_THRESHOLD_MM)
    inside = (t >= pour_s[0]) & (t <= pour_s[1])
    read = np.isfinite(ha)
    first = t[inside & read].min() if (inside & read).any() else np.inf
    locked = inside & (t >= first + LOCK_S)
    seq = ha[locked]

    def frame_jumps(seq):  # between consecutive 16 ms frames that both have a reading
        j = np.abs(np.diff(seq))
        return j[np.isfinite(j)]

    jumps, raw = frame_jumps(seq), frame_jumps(air_column(0.0)[1][locked])
    slope = (
        np.polyfit(t[locked & read], ha[locked & read], 1)[0]
        if (locked & read).sum() > 2
        else np.nan
    )
    # a margin of 0.5 s at each end: the README's times are "about"
    outside = (t < pour_s[0] - 0.5) | (t > pour_s[1] + 0.5)
    return {
        'mouth_radius_m': mouth_radius_m,
        'lock_on_s': float(first - pour_s[0]),
        'judged_after_s': LOCK_S,
        'reading_fraction_during_pour': float(read[locked].mean()) if locked.any() else 0.0,
        'max_jump_mm': float(jumps.max()) if len(jumps) else None,
        'jumps_over_10mm': int((jumps > 10).sum()),
        'jumps_over_5mm': int((jumps > 5).sum()),
        'raw_max_jump_mm': float(raw.max()) if len(raw) else None,
        'raw_jumps_over_5mm': int((raw > 5).sum()),
        'trend_mm_per_s': float(slope),
        'start_mm': float(np.nanmedian(seq[:30])) if len(seq) else None,
        'end_mm': float(np.nanmedian(seq[-30:])) if len(seq) else None,
        'reading_fraction_outside_pour': float(read[outside].mean()),
    }
