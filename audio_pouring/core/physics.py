"""
Resonance relations and a resonance-tracking estimator.

The relations are DESIGN.md section 1; the estimator reads H_a from the
spectrogram, given the mouth radius.

The estimator is a second opinion beside the network: it needs no training,
only the mouth radius, and it is exactly as good as the quarter-wave model of
the container (cylinders: good; necks and strong tapers: biased).
"""

import numpy as np
from scipy.ndimage import median_filter

from .dsp import DspConfig

END_CORRECTION = 0.62  # x mouth radius (open, unflanged end)
SPEED_OF_SOUND = 343.0  # m/s at 20 C


def speed_of_sound(temp_c: float) -> float:
    return 331.3 * np.sqrt(1.0 + temp_c / 273.15)


def resonance_hz(air_column_m, mouth_radius_m, k=1, c=SPEED_OF_SOUND):
    """f_k = (2k - 1) c / (4 (H_a + 0.62 R))."""
    return (2 * k - 1) * c / (4.0 * (np.asarray(air_column_m) + END_CORRECTION * mouth_radius_m))


def air_column_m(freq_hz, mouth_radius_m, k=1, c=SPEED_OF_SOUND):
    """Inverse of resonance_hz: H_a from the k-th resonance."""
    return (2 * k - 1) * c / (4.0 * np.asarray(freq_hz)) - END_CORRECTION * mouth_radius_m


class ResonanceTracker:
    """
    Harmonic-comb search for the air column, evidence smoothed over time.

    Each frame's dB spectrum is whitened (minus its median over ~0.5 kHz), so
    only peaks count; the score of a candidate H_a is the mean whitened level
    at its odd harmonics below `max_hz`. Scores are averaged exponentially over
    frames (the column moves < 1 mm per frame) and the best candidate is refined
    by a parabola. It returns None only for frames too quiet to hold anything;
    whether a pour is audible at all is the network's pour detector's call
    (a comb always finds some best candidate in room noise or speech).
    """

    def __init__(
        self,
        mouth_radius_m: float,
        dsp: DspConfig = DspConfig(),
        span_mm=(3.0, 300.0),
        step_mm=0.25,
        max_hz=7000.0,
        memory=0.7,
        min_level_db=-80.0,
        c=SPEED_OF_SOUND,
    ):
        if not 0.001 <= mouth_radius_m <= 0.5:
            raise ValueError(f'mouth radius {mouth_radius_m} m is outside 1 mm..0.5 m')
        self.grid_mm = np.arange(span_mm[0], span_mm[1] + step_mm, step_mm)
        self.step_mm, self.memory, self.min_level_db = step_mm, memory, min_level_db
        bin_hz = dsp.sample_rate / dsp.n_fft
        n_bins = dsp.n_bins
        comb = np.zeros((len(self.grid_mm), n_bins))
        # The first three odd harmonics, the fundamental weighted most. A missing
        # harmonic (above max_hz) scores zero, so a short candidate column cannot
        # win on one stray peak.
        for k, weight in ((1, 0.5), (2, 0.3), (3, 0.2)):
            f = resonance_hz(self.grid_mm / 1000.0, mouth_radius_m, k, c)
            rows = np.flatnonzero((f >= 150.0) & (f <= max_hz))
            pos = f[rows] / bin_hz
            lo = np.floor(pos).astype(int)
            frac = pos - lo
            np.add.at(comb, (rows, lo), weight * (1 - frac))
            np.add.at(comb, (rows, np.minimum(lo + 1, n_bins - 1)), weight * frac)
        self._comb = comb
        self._width = max(3, int(round(500.0 / bin_hz)) | 1)
        self.reset()

    def reset(self) -> None:
        self._score = None

    def step(self, frame_db: np.ndarray):
        frame_db = np.asarray(frame_db, float)
        white = frame_db - median_filter(frame_db, self._width, mode='nearest')
        if np.max(frame_db) < self.min_level_db:
            return None
        score = self._comb @ np.maximum(white, 0.0)
        self._score = (
            score if self._score is None else self.memory * self._score + (1 - self.memory) * score
        )
        s = self._score
        i = int(np.argmax(s))
        if 0 < i < len(s) - 1:
            d = s[i - 1] - 2 * s[i] + s[i + 1]
            shift = 0.5 * (s[i - 1] - s[i + 1]) / d if d < 0 else 0.0
        else:
            shift = 0.0
        return float(self.grid_mm[i] + shift * self.step_mm)
