# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Resonance relations and a resonance-tracking estimator.

The relations are DESIGN.md section 1; the estimator reads H_a from the
spectrogram, given the mouth radius (better: and the height and wall taper).

The estimator is a second opinion beside the network: it needs no training,
only the mouth radius, and it is exactly as good as the quarter-wave model of
the container (cylinders: good; necks and strong tapers: biased).
"""

import numpy as np
from scipy import sparse
from scipy.ndimage import median_filter

from .dsp import DspConfig
from .plausibility import ABOVE_MARGIN_M

END_CORRECTION = 0.62  # x mouth radius (open, unflanged end)
SPEED_OF_SOUND = 343.0  # m/s at 20 C
# Told the container, the tracker looks for its first reading this far below the top (mm):
# a pour starts in an empty container (docs/decisions.md, real pours)
START_WINDOW_MM = 40.0
# A container this many times wider below its mouth has a neck: its resonance is a
# Helmholtz-like mode the tracker's tube and cone do not have (a simulated carafe: 158 mm off)
NECK_RATIO = 1.4
# Below this rms a frame is (near-)digital silence, no evidence (a phone's recorder not on
# yet, its noise gate shut: about -100 dBFS); -80 also cut a real pour heard 20 dB quieter
SILENCE_DBFS = -90.0
G = 9.81  # m/s^2 (local gravity is 9.78-9.83; a scale read with it is off < 0.3 %)
_DB_TO_LN_POWER = np.log(10.0) / 10.0


def speed_of_sound(temp_c: float) -> float:
    return 331.3 * np.sqrt(1.0 + temp_c / 273.15)


def resonance_hz(air_column_m, mouth_radius_m, k=1, c=SPEED_OF_SOUND):
    """f_k = (2k - 1) c / (4 (H_a + 0.62 R))."""
    return (2 * k - 1) * c / (4.0 * (np.asarray(air_column_m) + END_CORRECTION * mouth_radius_m))


def air_column_m(freq_hz, mouth_radius_m, k=1, c=SPEED_OF_SOUND):
    """Inverse of resonance_hz: H_a from the k-th resonance."""
    return (2 * k - 1) * c / (4.0 * np.asarray(freq_hz)) - END_CORRECTION * mouth_radius_m


def _cone_roots(a, k):
    """theta_k of sin(theta) + a theta cos(theta) = 0 (tan theta = -a theta), per a."""
    a = np.asarray(a, float)
    lo = np.where(a >= 0, (2 * k - 1) * np.pi / 2, (k - 1) * np.pi + 1e-9)
    hi = np.where(a >= 0, k * np.pi, (2 * k - 1) * np.pi / 2)

    def g(th):
        return np.sin(th) + a * th * np.cos(th)

    g_lo = g(lo)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        g_mid = g(mid)
        same = np.sign(g_mid) == np.sign(g_lo)
        lo, g_lo = np.where(same, mid, lo), np.where(same, g_mid, g_lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)


def frustum_resonance_hz(air_column_m, mouth_radius_m, taper=0.0, k=1, c=SPEED_OF_SOUND):
    """
    k-th resonance of a conical air column closed at the liquid, open at the mouth.

    taper: d(radius)/d(height) of the container wall (> 0: wider at the mouth, a
    tapered cup; 0: a cylinder, where this is resonance_hz). The mouth's end
    correction lengthens the cone; the spherical-wave condition at the closed
    end is tan(k L) = -k x1, x1 the distance from the cone's apex to the liquid.
    """
    h = np.asarray(air_column_m, float)
    length = h + END_CORRECTION * mouth_radius_m
    if abs(taper) < 1e-6:
        return resonance_hz(h, mouth_radius_m, k, c)
    r_surface = np.maximum(mouth_radius_m - taper * h, 1e-4)
    x1 = r_surface / taper  # signed: < 0 when the mouth is the narrow end
    theta = _cone_roots(x1 / length, k)
    return c * theta / (2 * np.pi * length)


# The tracker runs on every 16 ms frame beside the network: these two are numpy's
# std and median without the per-call overhead that dominated its frame's cost.
def _sd(dev):
    """Root mean square of deviations from the mean (numpy's std, ddof 0)."""
    return float(np.sqrt(np.dot(dev, dev) / len(dev)))


def _median(x):
    n = len(x)
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    p = np.partition(x, (k - 1, k))
    return 0.5 * float(p[k - 1] + p[k])


class ResonanceTracker:
    """
    Harmonic-comb search for the air column, tracked along a falling level.

    An online Viterbi pass over the candidates, read out by an alpha-beta
    filter. Streaming: one frame in, one reading out, state bounded (a few
    vectors over the candidate grid).

    Per frame: the dB spectrum is whitened twice, across frequency (minus its
    median over `freq_whiten_hz`: wide, for the real resonance has Q ~ 3-4, so a
    2 kHz peak is ~0.6 kHz wide) and across time (minus each bin's slow running
    mean, so steady lines, a hum, a wall mode or a phone's response, do not
    count); the score of a candidate H_a is the weighted sum of the soft-clipped
    whitened level at its resonances (the odd harmonics of a cylinder, the
    shifted ones of a cone when `taper` is given) between `min_hz` and `max_hz`,
    z-scored across candidates. The evidence is accumulated along paths on
    which H_a only falls (at most `fall_mm` a frame, rising at most `rise_mm`),
    with a leak, so the state is one vector over the grid.

    The reading follows the best candidate near the last reading (within
    `window_mm` below it and `rise_tol_mm` above), through an alpha-beta
    filter whose rate is kept <= 0 (the level only rises); a candidate far from
    it must win by `jump_margin` for `jump_frames` frames to be taken, upwards
    `jump_up_frames` once `settle_s` have passed. Frames whose evidence is weak
    (confidence below `min_confidence`, a frame `quiet_db` quieter than the pour
    so far, or near-digital silence below `silence_dbfs` rms: a phone's noise
    gate) do not update it: the reading coasts along the fill rate. It returns
    None before any sound (frames below `min_level_db` or `silence_dbfs`),
    during the first `warmup` frames, and after coasting for more than
    `max_coast_s`. `span_mm` (the container's height, where known) and `taper`
    (dr/dz of its wall, > 0 wider at the mouth) make it markedly better on
    real pours (docs/real_vs_sim.md). `start_window_mm`, given with the height:
    the first reading is the best candidate within that far below the span's
    top unless one lower wins by `start_margin` (in sd of the evidence): a pour
    starts in an empty container, and a first pick on a harmonic reads short.
    """

    def __init__(
        self,
        mouth_radius_m: float,
        dsp: DspConfig = DspConfig(),
        span_mm=(0.0, 300.0),
        step_mm=0.5,
        min_hz=300.0,
        max_hz=6000.0,
        weights=(0.5, 0.3, 0.2),
        fall_mm=1.0,
        rise_mm=0.25,
        leak=0.97,
        time_whiten_s=2.0,
        freq_whiten_hz=1000.0,
        clip_db=15.0,
        window_mm=6.0,
        rise_tol_mm=4.0,
        jump_margin=1.0,
        jump_frames=15,
        jump_up_frames=240,
        max_rate_mm_s=60.0,
        settle_s=3.0,
        rate_cap=1.5,
        alpha=0.1,
        beta=0.0005,
        min_confidence=1.5,
        quiet_db=20.0,
        max_coast_s=5.0,
        warmup=10,
        start_window_mm=None,
        start_margin=2.0,
        min_level_db=SILENCE_DBFS,
        silence_dbfs=SILENCE_DBFS,
        taper=0.0,
        c=SPEED_OF_SOUND,
    ):
        if not 0.001 <= mouth_radius_m <= 0.5:
            raise ValueError(f'mouth radius {mouth_radius_m} m is outside 1 mm..0.5 m')
        grid = np.arange(span_mm[0], span_mm[1] + step_mm / 2, step_mm)
        f1 = frustum_resonance_hz(grid / 1000.0, mouth_radius_m, taper, 1, c)
        grid = grid[f1 >= min_hz]  # a fundamental below min_hz is not searched for
        self.grid_mm = grid
        self.step_mm, self.min_level_db = step_mm, min_level_db
        # frame power (dB of the sum over bins) of white noise at silence_dbfs rms:
        # sum |X|^2 = n_fft / 2 * sum(w^2) * sigma^2 for the periodic Hann window
        w2 = 0.375 * dsp.n_fft
        self._silence_db = silence_dbfs + 10.0 * np.log10(dsp.n_fft / 2 * w2)
        self.leak, self.min_confidence, self.warmup = leak, min_confidence, int(warmup)
        self._start_lo = (
            0 if start_window_mm is None
            else int(np.searchsorted(grid, grid[-1] - start_window_mm))
        )
        self.start_margin = start_margin
        self.clip_db, self.quiet_db = clip_db, quiet_db
        self.window_mm, self.rise_tol_mm = window_mm, rise_tol_mm
        self.jump_margin, self.jump_frames = jump_margin, int(jump_frames)
        self.jump_up_frames = int(jump_up_frames)
        self.max_rate = max_rate_mm_s * dsp.hop_s
        self.settle = settle_s / dsp.hop_s
        self.rate_cap = rate_cap
        self.alpha, self.beta = alpha, beta
        self.max_coast = max_coast_s / dsp.hop_s
        bin_hz = dsp.sample_rate / dsp.n_fft
        n_bins = dsp.n_bins
        comb = np.zeros((len(grid), n_bins))
        # A missing harmonic (above max_hz) scores zero, so a short candidate
        # column cannot win on one stray peak.
        for k, weight in enumerate(weights, start=1):
            f = frustum_resonance_hz(grid / 1000.0, mouth_radius_m, taper, k, c)
            rows = np.flatnonzero((f >= min_hz) & (f <= max_hz))
            pos = f[rows] / bin_hz
            lo = np.floor(pos).astype(int)
            frac = pos - lo
            np.add.at(comb, (rows, lo), weight * (1 - frac))
            np.add.at(comb, (rows, np.minimum(lo + 1, n_bins - 1)), weight * frac)
        self._comb = sparse.csr_matrix(comb)  # <= 2 bins per harmonic per candidate
        self._width = max(3, int(round(freq_whiten_hz / bin_hz)) | 1)
        self._alpha_t = 1.0 - np.exp(-dsp.hop_s / time_whiten_s) if time_whiten_s else 0.0
        self._alpha_lv = 1.0 - np.exp(-dsp.hop_s / 3.0)
        # Path moves per frame, in grid cells: H_a may fall up to fall_mm, rise up to rise_mm
        self._fall = max(0, int(round(fall_mm / step_mm)))
        self._rise = max(0, int(round(rise_mm / step_mm)))
        self._floor_mm = float(grid[0])
        self.reset()

    @classmethod
    def for_container(cls, container, dsp: DspConfig = DspConfig(), **kwargs):
        """Build a tracker for a core.containers.Container: its mouth, height and mean taper."""
        height = container.height
        r_mouth, r_bottom = container.mouth_radius, float(container.profile[0][1])
        kwargs.setdefault('span_mm', (0.0, 1000.0 * (height + ABOVE_MARGIN_M)))
        kwargs.setdefault('taper', (r_mouth - r_bottom) / height)
        kwargs.setdefault('start_window_mm', START_WINDOW_MM)
        return cls(r_mouth, dsp, **kwargs)

    @classmethod
    def unmodelled(cls, container):
        """Return why the tracker cannot read this container (a neck), or None."""
        widest = max(r for _, r in container.profile)
        if widest > NECK_RATIO * container.mouth_radius:
            return (
                f'{container.name} narrows to a neck ({1000 * widest:.0f} mm wide inside, '
                f'{1000 * container.mouth_radius:.0f} mm at the mouth): the resonance tracker '
                'models tubes and cones, not a neck'
            )
        return None

    @classmethod
    def fusable_for(cls, container, dsp: DspConfig = DspConfig(), **kwargs):
        """Return for_container's tracker, or None where it cannot read the container."""
        if cls.unmodelled(container):
            return None
        return cls.for_container(container, dsp, **kwargs)

    @property
    def ceiling_mm(self) -> float:
        """The longest air column it reads (its span's top)."""
        return float(self.grid_mm[-1])

    def reset(self) -> None:
        self._acc = None  # accumulated path score per candidate
        self._mean = None  # slow per-bin mean of the frequency-whitened spectrum
        self._level = None  # slow running level of the pour (dB)
        self._frames = 0
        self._h = None  # reading (mm) and its rate (mm per frame)
        self._h0, self._n = None, 0  # first reading, frames since it
        self._v = 0.0
        self._away = 0  # frames in a row that a far candidate has won
        self._coast = 0
        self.confidence = 0.0

    def _moves(self, acc):
        # best predecessor of each candidate i among i - rise .. i + fall
        # (i + j: a longer column a frame ago, the level has risen since)
        best = acc.copy()
        n = len(acc)
        for j in range(1, self._fall + 1):
            np.maximum(best[: n - j], acc[j:], out=best[: n - j])
        for j in range(1, self._rise + 1):
            np.maximum(best[j:], acc[: n - j], out=best[j:])
        return best

    def _peak(self, acc, lo, hi):
        i = lo + int(acc[lo:hi].argmax())
        if 0 < i < len(acc) - 1:
            d = acc[i - 1] - 2 * acc[i] + acc[i + 1]
            shift = 0.5 * (acc[i - 1] - acc[i + 1]) / d if d < 0 else 0.0
        else:
            shift = 0.0
        return i, float(self.grid_mm[i] + min(0.5, max(-0.5, shift)) * self.step_mm)

    def step(self, frame_db: np.ndarray):
        frame_db = np.asarray(frame_db, float)
        if frame_db.max() < self.min_level_db:
            return None
        level = 10.0 * np.log10(np.exp(frame_db * _DB_TO_LN_POWER).sum() + 1e-30)
        if level < self._silence_db:
            # (near-)digital silence: a recorder not on yet, or a phone's noise gate shut
            # mid-pour; no evidence: coast, once tracking
            if self._h is None:
                return None
            self._coast += 1
            self._h = max(self._h + self._v, self._floor_mm)
            return None if self._coast > self.max_coast else self._h
        if self._level is None:
            self._level = level
        quiet = level < self._level - self.quiet_db
        if not quiet:
            self._level += self._alpha_lv * (level - self._level)
        white = frame_db - median_filter(frame_db, self._width, mode='nearest')
        if self._alpha_t:
            if self._mean is None:
                self._mean = np.zeros_like(white)
            if not quiet:
                self._mean += self._alpha_t * (white - self._mean)
            white = white - self._mean
        if quiet:
            score = np.zeros(len(self.grid_mm))
        else:
            # soft clip: a loud transient counts little more than clip_db, a peak's top stays round
            score = self._comb @ (self.clip_db * np.tanh(np.maximum(white, 0.0) / self.clip_db))
            dev = score - score.sum() / len(score)
            sd = _sd(dev)
            score = dev / (sd if sd > 1e-9 else 1.0)
        acc = score if self._acc is None else self.leak * self._moves(self._acc) + score
        self._acc = acc
        self._frames += 1
        sd = _sd(acc - acc.sum() / len(acc))
        sd = sd if sd > 1e-9 else 1.0
        med = _median(acc)
        g, h_glob = self._peak(acc, 0, len(acc))
        if self._h is None:
            if self._frames < self.warmup:
                return None
            j, h_top = self._peak(acc, self._start_lo, len(acc))
            if (acc[g] - acc[j]) / sd < self.start_margin:
                h_glob = h_top
            self._h, self._v = h_glob, 0.0
            self._h0, self._n = h_glob, 0
            return self._h
        self._n += 1
        if self.rate_cap and self._n > 1:
            # coast no faster than rate_cap x the mean rate since the first reading
            self._v = max(self._v, self.rate_cap * min(0.0, (self._h - self._h0) / self._n))
        pred = max(self._h + self._v, self._floor_mm)
        lo = int(self.grid_mm.searchsorted(pred - self.window_mm))
        hi = max(lo + 1, int(self.grid_mm.searchsorted(pred + self.rise_tol_mm, 'right')))
        i, z = self._peak(acc, lo, hi)
        self.confidence = float((acc[i] - med) / sd)
        far = not lo <= g < hi
        self._away = self._away + 1 if far and (acc[g] - acc[i]) / sd > self.jump_margin else 0
        need = self.jump_up_frames if g >= hi and self._n > self.settle else self.jump_frames
        if self._away >= need:  # lost: take the far candidate
            if g >= hi and self._n <= self.settle:
                self._h0, self._n = h_glob, 0  # still settling: start afresh up there
            self._h, self._v, self._away, self._coast = h_glob, 0.0, 0, 0
            return self._h
        if quiet or self.confidence < self.min_confidence:
            self._coast += 1
            self._h = pred
        else:
            self._coast = 0
            r = z - pred
            self._h = pred + self.alpha * r
            self._v = min(0.0, max(-self.max_rate, self._v + self.beta * r))
        self._h = max(self._h, self._floor_mm)
        return None if self._coast > self.max_coast else self._h
