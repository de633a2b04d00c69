# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Streaming resampler and STFT framer, with batch twins that they must equal.

The model was trained on 16 kHz audio framed by a 512-sample Hann window with
a 256-sample hop (the paper's 32 ms / half overlap). Streaming and batch code
share the same filter taps, window and dB conversion, so the only difference
between them is where the chunk boundaries fall.
"""

from fractions import Fraction
from functools import lru_cache
from typing import Optional

import numpy as np
from scipy import signal

from .dsp_config import DspConfig


@lru_cache(maxsize=8)
def window(cfg: DspConfig) -> np.ndarray:
    # Periodic Hann, as scipy.signal.stft and torch.stft use. Cached: the
    # framer asks for it every hop. Read-only so the cached array stays intact.
    w = signal.get_window('hann', cfg.n_fft).astype(np.float64)
    w.flags.writeable = False
    return w


def frames_to_db(frames: np.ndarray, cfg: DspConfig) -> np.ndarray:
    """Windowed frames (..., n_fft) -> magnitude in dB (..., n_bins), float32."""
    mag = np.abs(np.fft.rfft(frames * window(cfg), axis=-1))
    floor = 10.0 ** (cfg.db_floor / 20.0)
    return (20.0 * np.log10(np.maximum(mag, floor))).astype(np.float32)


def spectrogram_db(samples: np.ndarray, cfg: DspConfig = DspConfig()) -> np.ndarray:
    """
    Batch spectrogram of 16 kHz samples: (n_frames, n_bins) dB, float32.

    Frame i covers samples [i * hop, i * hop + n_fft); no padding, so a frame
    exists only once all its samples do (as in streaming).
    """
    samples = np.asarray(samples, dtype=np.float64)
    n = 0 if len(samples) < cfg.n_fft else 1 + (len(samples) - cfg.n_fft) // cfg.hop
    if n == 0:
        return np.zeros((0, cfg.n_bins), np.float32)
    idx = np.arange(cfg.n_fft)[None, :] + cfg.hop * np.arange(n)[:, None]
    return frames_to_db(samples[idx], cfg)


def frame_end_s(k, cfg: DspConfig, delay_s: float = 0.0):
    """
    Input time of frame k's last sample, s after the stream's first sample.

    delay_s: the resampler's group delay (`Resampler.delay_s`); its output lags the sound.
    """
    return (np.asarray(k) * cfg.hop + cfg.n_fft) / cfg.sample_rate - delay_s


class StftFramer:
    """Chunks of 16 kHz samples in, dB frames out as soon as each is complete."""

    def __init__(self, cfg: DspConfig = DspConfig()):
        self.cfg = cfg
        self._buf = np.zeros(0, np.float64)

    def reset(self) -> None:
        self._buf = np.zeros(0, np.float64)

    @property
    def samples_since_last_frame(self) -> int:
        """How many samples arrived after the last sample of the newest frame."""
        return len(self._buf) - (self.cfg.n_fft - self.cfg.hop)

    def push(self, samples: np.ndarray) -> np.ndarray:
        self._buf = np.concatenate([self._buf, np.asarray(samples, np.float64)])
        frames = spectrogram_db(self._buf, self.cfg)
        consumed = len(frames) * self.cfg.hop
        self._buf = self._buf[consumed:]
        return frames


def _rate_ratio(rate_in: int, rate_out: int) -> tuple:
    ratio = Fraction(rate_out, rate_in)
    return ratio.numerator, ratio.denominator


# A rate whose ratio to the output rate has a term above this is refused: the filter is
# 20 x max(up, down) taps long. Device rates stay within it (44.1 kHz: 160/441).
MAX_RATIO_TERM = 16000
# Output samples x taps per phase that one slice of Resampler.push gathers (16 bytes each)
GATHER_BUDGET = 1_000_000


def resampling_refusal(rate_in: int, rate_out: int) -> Optional[str]:
    """Why rate_in cannot be resampled to rate_out, or None."""
    if rate_in <= 0 or rate_out <= 0:
        return f'sample rates must be positive, got {rate_in} -> {rate_out}'
    up, down = _rate_ratio(rate_in, rate_out)
    if max(up, down) > MAX_RATIO_TERM:
        return (
            f'{rate_in} Hz is {up}/{down} of {rate_out} Hz: no audio device runs at such a '
            'rate (a mislabelled stream?)'
        )
    return None


def band_limit_warning(rate_in: int, rate_out: int) -> Optional[str]:
    """Say what audio at rate_in lacks for a model that hears up to rate_out / 2, or None."""
    if rate_in >= rate_out:
        return None
    # PouringNet was trained on 16 kHz and up (sim/dataset.py RANGES): below it the top
    # of the band it listens to is empty
    return (
        f'audio at {rate_in} Hz holds nothing above {rate_in / 2:.0f} Hz, and PouringNet '
        f'(trained at 16 kHz and up) listens up to {rate_out / 2:.0f} Hz: expect fewer or '
        'wrong readings, or none'
    )


@lru_cache(maxsize=8)  # a stream that changes rate back and forth designs each once
def resampler_taps(rate_in: int, rate_out: int) -> np.ndarray:
    """Design the anti-aliasing FIR that scipy.signal.resample_poly would use."""
    up, down = _rate_ratio(rate_in, rate_out)
    max_rate = max(up, down)
    half_len = 10 * max_rate
    taps = signal.firwin(2 * half_len + 1, 1.0 / max_rate, window=('kaiser', 5.0)) * up
    taps.setflags(write=False)  # (shared by the cache)
    return taps


def resample_batch(samples: np.ndarray, rate_in: int, rate_out: int = 16000) -> np.ndarray:
    """
    Causal polyphase resampling of a whole signal (the streaming twin's reference).

    Output sample n is sum_k h[k] * x_up[n * down - k]: the filter is causal, so
    the output lags the input by the filter's group delay (`Resampler.delay_s`).
    """
    up, down = _rate_ratio(rate_in, rate_out)
    samples = np.asarray(samples, np.float64)
    if up == down:
        return samples.copy()
    taps = resampler_taps(rate_in, rate_out)
    n_out = -(-len(samples) * up // down)
    return signal.upfirdn(taps, samples, up, down)[:n_out]


class Resampler:
    """Stateful polyphase resampler: any chunk sizes, same output as one batch call."""

    def __init__(self, rate_in: int, rate_out: int = 16000):
        reason = resampling_refusal(rate_in, rate_out)
        if reason:
            raise ValueError(reason)
        self.rate_in, self.rate_out = int(rate_in), int(rate_out)
        self.up, self.down = _rate_ratio(self.rate_in, self.rate_out)
        self._identity = self.up == self.down
        if not self._identity:
            taps = resampler_taps(rate_in, rate_out)
            self._n_taps_per_phase = -(-len(taps) // self.up)
            padded = np.zeros(self._n_taps_per_phase * self.up)
            padded[: len(taps)] = taps
            # phase p uses taps p, p + up, p + 2 up, ... against x[i0], x[i0 - 1], ...
            self._phases = padded.reshape(self._n_taps_per_phase, self.up).T.copy()
            self.delay_s = (len(taps) - 1) / 2 / (self.up * self.rate_in)
            # in slices of GATHER_BUDGET: the gather takes 16 bytes per tap per output sample
            self._slice = (
                max(1, GATHER_BUDGET // self._n_taps_per_phase) * self.down // self.up + 1
            )
        else:
            self.delay_s = 0.0
        self.reset()

    def reset(self) -> None:
        hist = 0 if self._identity else self._n_taps_per_phase - 1
        self._hist = np.zeros(hist, np.float64)  # last inputs, zeros before the start
        self._n_in = 0
        self._n_out = 0

    def push(self, samples: np.ndarray) -> np.ndarray:
        samples = np.asarray(samples, np.float64)
        if self._identity:
            return samples.copy()
        step = self._slice
        if len(samples) <= step:
            return self._push(samples)
        pieces = [self._push(samples[i:i + step]) for i in range(0, len(samples), step)]
        return np.concatenate(pieces)

    def _push(self, samples: np.ndarray) -> np.ndarray:
        k = self._n_taps_per_phase
        buf = np.concatenate([self._hist, samples])
        start_in = self._n_in - len(self._hist)  # absolute index of buf[0]
        self._n_in += len(samples)
        # Output n needs input index floor(n * down / up) to exist.
        n_end = -(-self._n_in * self.up // self.down)
        n = np.arange(self._n_out, n_end)
        self._n_out = n_end
        pos = n * self.down
        i0 = pos // self.up - start_in
        phase = pos % self.up
        idx = i0[:, None] - np.arange(k)[None, :]
        out = np.einsum('ij,ij->i', buf[idx], self._phases[phase])
        self._hist = buf[len(buf) - (k - 1):]
        return out
