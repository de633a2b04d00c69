# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A recorded pour (a pour_recorder_node bag), read back for labels, reports and fine-tuning.

Frames are recomputed from the recorded audio with the same streaming
pipeline the nodes run; every frame gets the time its last sample was heard
(receipt times of the audio chunks, on the recorder's clock). Labels come
from the scale (scale/weight in grams, or scale/wrench force.z in N, as the
paper's setup) through the container's calibration or profile, interpolated
to the frames; a simulated pour also carries its truth (sim/air_column).
"""

from dataclasses import dataclass
from dataclasses import field
from pathlib import Path
from typing import Optional

import numpy as np

from .reader import deserialize
from .reader import read_messages
from ..core.contracts import AudioMessageError
from ..core.contracts import RECORDED_TOPICS
from ..core.contracts import unpack_audio
from ..core.dsp import DspConfig
from ..core.dsp import frame_end_s
from ..core.dsp import Resampler
from ..core.dsp import StftFramer
from ..core.physics import G

# what a recorded pour is read from, with the types the graph gives them; the bag's
# other topics are left alone
TOPIC_TYPES = {
    '/' + topic: RECORDED_TOPICS[topic]
    for topic in (
        'audio',
        'air_column',
        'sim/air_column',
        'scale/weight',
        'scale/wrench',
        'pour_state',
        'diagnostics',
    )
}


@dataclass
class RecordedPour:
    path: Path
    frames: np.ndarray  # (n, bins) dB, as spectrogram_node computes them
    frame_t: np.ndarray  # s, when each frame's last sample was heard
    readings: tuple  # (t, H_a m or nan): what inference_node published
    truth: tuple  # (t, H_a m): sim/air_column, empty for a real pour
    scale: tuple  # (t, grams of liquid)
    states: list  # (t, pour_state text)
    container: str = ''
    target_m: Optional[float] = None
    meta: dict = field(default_factory=dict)

    def at_frames(self, series) -> np.ndarray:
        """Interpolate a (t, value) series to the frame times (nan outside it)."""
        t, v = series
        if len(t) == 0:
            return np.full(len(self.frame_t), np.nan)
        return np.interp(self.frame_t, t, v, left=np.nan, right=np.nan)

    def state_time(self, prefix) -> Optional[float]:
        return next((t for t, s in self.states if s.startswith(prefix)), None)


def _series(rows):
    if not rows:
        return np.zeros(0), np.zeros(0)
    t, v = np.array(rows, float).T
    return t, v


def load_pour(path, dsp: DspConfig = DspConfig()) -> RecordedPour:
    path = Path(path)
    chunks, readings, truth, scale, states, meta = [], [], [], [], [], {}
    for topic, msgtype, t_ns, raw in read_messages(path):
        if topic not in TOPIC_TYPES:
            continue
        if msgtype != TOPIC_TYPES[topic]:
            raise ValueError(f'{path}: {topic} is {msgtype}, not {TOPIC_TYPES[topic]}')
        try:
            t, msg = t_ns * 1e-9, deserialize(raw, msgtype)
        except ValueError as exc:
            raise ValueError(f'{path}: a {topic} message at {t_ns * 1e-9:.3f} s: {exc}') from None
        if topic == '/audio':
            try:
                samples, rate = unpack_audio(msg)
            except AudioMessageError as exc:
                raise ValueError(f'{path}: /audio message {len(chunks)}: {exc}') from exc
            if chunks and rate != chunks[0][2]:
                raise ValueError(
                    f'{path}: the audio rate changes from {chunks[0][2]} to {rate} Hz at '
                    f'message {len(chunks)}: one bag, one rate'
                )
            chunks.append((t, samples, rate))
        elif topic == '/air_column':
            readings.append((t, msg.range if np.isfinite(msg.range) else np.nan))
        elif topic == '/sim/air_column':
            truth.append((t, msg.range))
        elif topic == '/scale/weight':
            scale.append((t, float(msg.data)))
        elif topic == '/scale/wrench':
            scale.append((t, float(msg.wrench.force.z) / G * 1e3))
        elif topic == '/pour_state':
            states.append((t, msg.data))
        elif topic == '/diagnostics':
            for st in msg.status:
                if st.name.rsplit('/', 1)[-1] == 'pour_controller_node':
                    meta.update({kv.key: kv.value for kv in st.values})
    if not chunks:
        raise ValueError(f'{path}: no /audio in the bag')
    rate = chunks[0][2]
    audio = np.concatenate([c[1] for c in chunks])
    ends = np.cumsum([len(c[1]) for c in chunks])
    resampler = Resampler(rate, dsp.sample_rate)
    frames = StftFramer(dsp).push(resampler.push(audio))
    # a chunk is received just after its last sample; mapping samples to time
    # chunk by chunk follows a source whose clock is not the recorder's (the
    # simulator runs a little slower than real time under load)
    end_sample = frame_end_s(np.arange(len(frames)), dsp, resampler.delay_s) * rate
    frame_t = np.interp(end_sample, ends, [c[0] for c in chunks])
    target = meta.get('target_air_column')
    return RecordedPour(
        path,
        np.asarray(frames),
        frame_t,
        _series(readings),
        _series(truth),
        _series(scale),
        states,
        meta.get('container', ''),
        float(target) if target is not None else None,
        meta,
    )


def scale_labels(pour: RecordedPour, container) -> np.ndarray:
    """H_a (m) per frame from the scale; nan where the scale has no reading yet."""
    grams = pour.at_frames(pour.scale)
    return np.where(np.isfinite(grams), container.air_column_for_weight(grams), np.nan)


SCALE_NOISE_G = 3.0  # g: a scale's step that is noise, not liquid landing


def pouring_frames(pour: RecordedPour, noise_g=SCALE_NOISE_G) -> np.ndarray:
    """Frames while liquid lands: the scale rising from its start to its end level."""
    t, w = pour.scale
    if len(t) < 2:
        return np.zeros(len(pour.frame_t), bool)
    start = t[np.argmax(w > w[0] + noise_g)] if np.any(w > w[0] + noise_g) else np.inf
    end = t[np.argmax(w > w[-1] - noise_g)]
    # the 1 Hz scale: the pour began up to a reading before it showed
    period = float(np.median(np.diff(t)))
    return (pour.frame_t >= start - period) & (pour.frame_t <= end)
