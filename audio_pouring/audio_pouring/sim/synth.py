# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Pouring-sound synthesis realistic enough to train on.

The sound of a pour, as heard by a microphone, is built from:
- excitation at the liquid surface: stream turbulence (shaped noise, modulated
  by the flow and by splashing) and bubble events (Minnaert: f = 3.26 kHz mm / r,
  damped, with the slight upward chirp of a rising bubble); at a dribbling end,
  single drops: an impact and, half the time, the bubble it entrains;
- the air column's response (sim.acoustics: odd harmonics, damping, the mouth's
  end correction, tapers and necks) plus the container's wall mode, which falls
  as the container fills, applied block by block as the level changes;
- the stream's direct sound, which the air column does not filter;
- room reverberation, background noise (fans, a control box's mains hum,
  broadband hiss, speech-like babble), microphone distance and gain, clipping.
Every random draw comes from the generator passed in, so a seed fixes a clip.
Long because every source feeds the one block loop that applies the changing
response of the column.
"""

from dataclasses import dataclass
from dataclasses import field

import numpy as np
from scipy import fft
from scipy import signal

from .acoustics import air_column_response
from .acoustics import wall_mode_response
from .pour import AUDIBLE_FLOW
from .pour import drip_series
from .pour import flow_series
from .pour import level_series
from .pour import PourProfile
from ..core.containers import Container

BLOCK_S = 0.016  # the level is held constant over one synthesis block


@dataclass(frozen=True)
class Acoustics:
    """How the pour sounds (domain-randomised per clip)."""

    turbulence_db: float = 0.0  # level of the stream noise at the surface
    turbulence_tilt: float = -0.5  # spectral slope exponent of that noise
    bubble_rate: float = 150.0  # bubbles per second at full flow
    bubble_radius_mm: tuple = (0.6, 3.0)
    bubble_db: float = 0.0
    wall_loss: float = 1.0  # x Kirchhoff boundary-layer loss
    extra_damping: float = 0.01  # frequency-proportional loss (foam, rough surface)
    wall_mode_hz: float = 2500.0
    wall_mode_q: float = 40.0
    wall_mode_db: float = -20.0
    wall_mode_drop: float = 0.3  # relative drop of the wall mode when full
    direct_db: float = -15.0  # stream sound that bypasses the air column
    splash_rate_hz: float = 8.0
    splash_depth: float = 0.5
    click_db: float = 0.0  # impulsive splashes (the vertical streaks of a real pour)
    drip_db: float = 0.0  # a drop's impact at a dribbling end, re a splash click
    direct_tilt: float = -1.0


@dataclass(frozen=True)
class Room:
    rt60_s: float = 0.3
    wet_db: float = -12.0
    noise: dict = field(default_factory=dict)  # kind -> level dB relative to the pour
    gain_db: float = -30.0  # pour level at the ADC, dBFS rms
    quantise_bits: int = 0  # 0 = float


def _blocks(n_samples, sr):
    hop = int(round(BLOCK_S * sr))
    return hop, int(np.ceil(n_samples / hop)) + 1


def time_varying_filter(x, responses, hop, nfft):
    """
    Filter x with one frequency response per block (overlap-add, linear conv).

    responses: (n_blocks, nfft // 2 + 1); block b is centred on sample b * hop.
    """
    win_len = 4 * hop
    w = np.hanning(win_len + 1)[:-1] * 0.5  # periodic Hann at 1/4 overlap sums to 2
    n_blocks = responses.shape[0]
    pad = np.concatenate([np.zeros(win_len // 2), x, np.zeros(win_len + nfft)])
    idx = np.arange(win_len)[None, :] + hop * np.arange(n_blocks)[:, None]
    frames = pad[idx] * w
    y_blocks = np.fft.irfft(np.fft.rfft(frames, nfft, axis=1) * responses, nfft, axis=1)
    out = np.zeros(len(pad) + nfft)
    for b in range(n_blocks):
        out[b * hop:b * hop + nfft] += y_blocks[b]
    return out[win_len // 2:win_len // 2 + len(x)]


def _colored_noise(n, exponent, rng, sr):
    m = fft.next_fast_len(n, real=True)
    spec = fft.rfft(rng.standard_normal(m))
    spec *= np.maximum(fft.rfftfreq(m, 1 / sr), 20.0) ** (exponent / 2)
    y = fft.irfft(spec, m)[:n]
    return y / (np.std(y) + 1e-12)


class BlockConvolver:
    """
    Uniformly partitioned FFT convolution: a long IR applied block by block.

    The FFT is the next fast length >= 2 blocks, not 2 blocks: at 44.1 kHz a
    16 ms block is 706 = 2 x 353 samples, and a prime factor that large made
    each transform 8x slower.
    """

    def __init__(self, ir: np.ndarray, block: int):
        self.block = block
        self.n = n = fft.next_fast_len(2 * block, real=True)
        parts = -(-len(ir) // block)
        padded = np.zeros(parts * block)
        padded[: len(ir)] = ir
        self._h = fft.rfft(padded.reshape(parts, block), n, axis=1)
        self._x = np.zeros_like(self._h)  # spectra of the last `parts` input windows
        self._buf = np.zeros(n)  # the last n input samples

    def push(self, x: np.ndarray) -> np.ndarray:
        self._buf[: -self.block] = self._buf[self.block:]
        self._buf[-self.block:] = x
        self._x = np.roll(self._x, 1, axis=0)
        self._x[0] = fft.rfft(self._buf)
        y = fft.irfft(np.einsum('pf,pf->f', self._x, self._h), self.n)
        return y[-self.block:]


def _reverb_ir(sr, rt60, rng):
    n = int(min(1.2, rt60) * sr)
    t = np.arange(n) / sr
    ir = rng.standard_normal(n) * np.exp(-6.91 * t / rt60)
    ir = signal.lfilter([1.0], [1.0, -0.6], ir)  # air and walls absorb highs
    ir[: int(0.003 * sr)] = 0
    return ir / np.sqrt(np.sum(ir**2) + 1e-12)


def _speech_like(n, sr, rng):
    """Babble: a pitch-jittered pulse train through moving formants, syllable AM."""
    t = np.arange(n) / sr
    f0 = rng.uniform(90, 240) * (1 + 0.1 * np.sin(2 * np.pi * rng.uniform(0.5, 3) * t))
    phase = np.cumsum(f0 / sr)
    pulses = np.diff(np.floor(phase), prepend=0.0) + 0.05 * rng.standard_normal(n)
    hop, n_blocks = _blocks(n, sr)
    nfft = 4 * hop * 2
    freqs = np.fft.rfftfreq(nfft, 1 / sr)
    resp = np.zeros((n_blocks, len(freqs)), complex)
    syll = max(1, int(rng.uniform(0.12, 0.25) / BLOCK_S))
    for s in range(0, n_blocks, syll):
        formants = (rng.uniform(300, 900), rng.uniform(900, 2500), rng.uniform(2400, 3500))
        shape = sum(
            wall_mode_response(freqs, fm, rng.uniform(5, 12)) / (i + 1)
            for i, fm in enumerate(formants)
        )
        resp[s:s + syll] = shape * (rng.uniform(0.0, 1.0) > 0.25)
    y = time_varying_filter(pulses, resp, hop, nfft)
    return y / (np.std(y) + 1e-12)


def _fan(n, sr, rng):
    t = np.arange(n) / sr
    blade = rng.uniform(60, 300)
    y = _colored_noise(n, -1.5, rng, sr)
    y += sum(
        rng.uniform(0.2, 1.0) * np.sin(2 * np.pi * blade * k * t + rng.uniform(0, 6.3))
        for k in (1, 2, 3)
    )
    return y / np.std(y)


def _hum(n, sr, rng):
    t = np.arange(n) / sr
    mains = rng.choice([50.0, 60.0])
    y = sum(
        rng.uniform(0.1, 1.0) / k * np.sin(2 * np.pi * mains * k * t + rng.uniform(0, 6.3))
        for k in range(1, 12)
    )
    return y / np.std(y)


NOISE_KINDS = {
    'fan': _fan,
    'hum': _hum,
    'broadband': lambda n, sr, rng: _colored_noise(n, rng.uniform(-1.0, 0.0), rng, sr),
    'speech': _speech_like,
}


def background(n, sr, noise: dict, rng):
    """Sum of background noises, each at its dB level (0 dB = unit rms)."""
    y = np.zeros(n)
    for kind, level_db in noise.items():
        y += 10 ** (level_db / 20) * NOISE_KINDS[kind](n, sr, rng)
    return y


@dataclass
class Clip:
    """A rendered clip and its truth on the audio sample grid."""

    audio: np.ndarray  # float32 mono in [-1, 1]
    sample_rate: int
    air_column: np.ndarray  # m, per sample (nan where there is no container)
    flow: np.ndarray  # m^3/s into the target, per sample
    pouring: np.ndarray  # bool per sample: the stream is landing (a dribble's drops are not)


class PourSynth:
    """
    The sound of a pour, one 16 ms block at a time, from the flow and level.

    This is the one synthesizer: `render_pour` drives it over a precomputed
    pour for training data, fake_mic_node drives it live from the simulated
    world. Each block's windowed excitation (around the block's centre) is
    filtered by the air-column response at that block's level and overlap-added,
    so the output follows the level without clicks. The samples returned by a
    call start LATENCY_BLOCKS blocks before the state passed in (the window's
    look-ahead).
    """

    LATENCY_BLOCKS = 2

    def __init__(
        self,
        container: Container,
        acoustics: Acoustics,
        room: Room,
        sr: int,
        rng: np.random.Generator,
        background_s: float = 20.0,
    ):
        self.container, self.ac, self.room, self.sr, self.rng = container, acoustics, room, sr, rng
        self.hop = hop = int(round(BLOCK_S * sr))
        self.win = 4 * hop
        self.nfft = 1 << int(np.ceil(np.log2(self.win + 0.064 * sr)))
        self._w = np.hanning(self.win + 1)[:-1] * 0.5  # periodic Hann at 1/4 overlap sums to 2
        freqs = np.fft.rfftfreq(self.nfft, 1 / sr)
        self._freqs = freqs
        f = np.maximum(freqs, 20.0)
        self._turb_shape = f ** (acoustics.turbulence_tilt / 2)
        self._turb_shape /= np.sqrt(np.mean(self._turb_shape**2))
        self._direct_shape = f ** (acoustics.direct_tilt / 2)
        self._direct_shape /= np.sqrt(np.mean(self._direct_shape**2))
        # Above 8 kHz (gone after resampling to 16 kHz) the air column is held
        # flat at its 8 kHz value: resonances there cost the most and matter least.
        # (below 16 kHz sampling every bin is below 8 kHz)
        self._n_low = min(int(np.searchsorted(freqs, 8000.0)) + 1, len(freqs))
        self._responses = {}
        self._ir = _reverb_ir(sr, room.rt60_s, rng)
        self._bg = background(int(background_s * sr), sr, room.noise, rng)
        self._splash_phase = rng.uniform(0, 2 * np.pi)
        self._splash_amount = rng.uniform(0.3, 1.0)
        self._bubble_scale = 1.0
        self._reset_streams()
        # Calibrate: the pour at full flow, half full, is the 0 dB reference that
        # the background levels and the gain refer to.
        probe = [self.block(1.0, 0.5 * container.height, raw=True) for _ in range(40)]
        self._pour_ref = np.sqrt(np.mean(np.concatenate(probe[8:]) ** 2)) + 1e-12
        self._reset_streams()

    def _reset_streams(self):
        self._exc = np.zeros((3, self.win))  # turbulence (white), surface events, direct (white)
        self._acc = np.zeros(self.nfft + self.win)
        self._events = np.zeros(self.hop + int(0.04 * self.sr))
        self._click_zi = np.zeros(1)
        self._reverb = BlockConvolver(self._ir, self.hop)
        self._n = 0  # blocks produced
        self._bg_pos = 0

    def _response(self, level):
        key = round(level / 5e-5)
        r = self._responses.get(key)
        if r is None:
            if len(self._responses) > 512:
                self._responses.clear()
            ac, c = self.ac, self.container
            low = self._freqs[: self._n_low]
            segs = c.air_column_segments(min(key * 5e-5, c.height - 1e-3))
            pipe = air_column_response(
                low, segs, wall_loss=ac.wall_loss, extra_damping=ac.extra_damping
            )
            fill = np.clip(level / c.height, 0, 1)
            wall = wall_mode_response(
                low, ac.wall_mode_hz * (1 - ac.wall_mode_drop * fill**2), ac.wall_mode_q
            )
            r = np.empty(len(self._freqs), complex)
            r[: self._n_low] = (
                pipe / (np.abs(pipe).max() + 1e-12) + 10 ** (ac.wall_mode_db / 20) * wall
            )
            r[self._n_low:] = abs(r[self._n_low - 1])
            self._responses[key] = r
        return r

    def _bubbles(self, starts, radii, amps):
        """Add ringing bubbles (Minnaert) that start at the given samples of the next hop."""
        out, sr, rng = self._events, self.sr, self.rng
        tt = np.arange(len(out) - self.hop) / sr
        for t0, r, a in zip(starts, radii, amps):
            f0 = 3260.0 / r  # Minnaert
            if f0 > 0.45 * sr:
                continue
            damping = 0.043 * f0 + 0.0014 * f0**1.5
            chirp = 1 + 0.1 * damping * tt * rng.uniform(0, 1)  # a rising bubble sharpens
            out[t0:t0 + len(tt)] += (
                a * np.sin(2 * np.pi * f0 * np.cumsum(chirp) / sr) * np.exp(-damping * tt)
            )

    def _new_events(self, rel_flow, drops=0.0):
        """Bubbles, splash clicks and drops (`drops` expected) that start in the next hop."""
        ac, sr, hop, rng = self.ac, self.sr, self.hop, self.rng
        out = self._events
        count = rng.poisson(ac.bubble_rate * rel_flow * hop / sr) if rel_flow > 0 else 0
        if count:
            starts = rng.integers(0, hop, count)
            lo, hi = np.log(ac.bubble_radius_mm[0]), np.log(ac.bubble_radius_mm[1])
            radii = np.exp(rng.uniform(lo, hi, count))
            amps = radii**1.5 * rng.lognormal(0, 0.5, count)  # bigger bubbles are louder
            self._bubbles(starts, radii, amps)
        clicks = np.zeros(hop)
        hits = rng.random(hop) < ac.splash_rate_hz * 4 * rel_flow / sr
        clicks[hits] = rng.standard_normal(int(hits.sum())) * 30 * 10 ** (ac.click_db / 20)
        # (drawn only when drops are due, so a clean pour's clip is what it always was)
        n_drops = rng.poisson(drops) if drops > 0 else 0
        if n_drops:
            level = 30 * 10 ** ((ac.click_db + ac.drip_db) / 20)
            at = rng.integers(0, hop, n_drops)
            sign = rng.choice([-1.0, 1.0], n_drops)
            np.add.at(clicks, at, sign * level * rng.lognormal(0, 0.5, n_drops))
            entrained = rng.random(n_drops) < 0.5
            radii = rng.uniform(1.0, 3.0, int(entrained.sum()))
            self._bubbles(at[entrained], radii, 3 * radii**1.5 * 10 ** (ac.drip_db / 20))
        clicks, self._click_zi = signal.lfilter([1.0], [1.0, -0.7], clicks, zi=self._click_zi)
        head = out[:hop] * 10 ** (ac.bubble_db / 20) * 0.05 + clicks * 0.02
        self._events = np.concatenate([out[hop:], np.zeros(hop)])
        return head

    def block(self, rel_flow: float, level: float, raw: bool = False, drops=0.0) -> np.ndarray:
        """
        One block: flow relative to full (0..~2) and liquid level (m) -> hop samples.

        drops: how many drops are expected to land in this block (a dribbling end).
        """
        ac, hop, rng = self.ac, self.hop, self.rng
        rel_flow = max(0.0, float(rel_flow))
        t = self._n * hop / self.sr
        splash = 1 + ac.splash_depth * self._splash_amount * np.sin(
            2 * np.pi * ac.splash_rate_hz * t + self._splash_phase
        )
        amp = np.sqrt(rel_flow)
        self._exc = np.roll(self._exc, -hop, axis=1)
        self._exc[0, -hop:] = (
            rng.standard_normal(hop) * amp * splash * 10 ** (ac.turbulence_db / 20)
        )
        self._exc[1, -hop:] = self._new_events(rel_flow, drops)
        self._exc[2, -hop:] = rng.standard_normal(hop) * amp
        spec = fft.rfft(self._exc * self._w, self.nfft, axis=1)
        y = (spec[0] * self._turb_shape + spec[1]) * self._response(level) + 10 ** (
            ac.direct_db / 20
        ) * 0.3 * spec[2] * self._direct_shape
        self._acc[: self.nfft] += fft.irfft(y, self.nfft)
        out = self._acc[:hop].copy()
        self._acc = np.concatenate([self._acc[hop:], np.zeros(hop)])
        self._n += 1
        if raw:
            return out
        # Room: reverberation of the pour, then background, gain, ADC.
        out = out + 10 ** (self.room.wet_db / 20) * self._reverb.push(out)
        bg = np.take(self._bg, np.arange(self._bg_pos, self._bg_pos + hop), mode='wrap')
        self._bg_pos = (self._bg_pos + hop) % len(self._bg)
        audio = (out / self._pour_ref + bg) * 10 ** (self.room.gain_db / 20)
        if self.room.quantise_bits:
            q = 2.0 ** (self.room.quantise_bits - 1)
            audio = np.round(audio * q) / q
        return np.clip(audio, -1.0, 1.0)


def render_pour(
    container: Container,
    profile: PourProfile,
    acoustics: Acoustics,
    room: Room,
    length_s: float,
    sr: int,
    rng: np.random.Generator,
) -> Clip:
    """Render a whole pour block by block with PourSynth, aligned with its truth."""
    synth = PourSynth(container, acoustics, room, sr, rng, background_s=length_s + 0.5)
    hop = synth.hop
    n = int(length_s * sr)
    n_blocks = -(-n // hop) + synth.LATENCY_BLOCKS
    t = np.arange(n_blocks * hop) / sr
    flow = flow_series(profile, t, rng)
    _, air = level_series(container, profile, flow, 1 / sr)
    rel_flow = flow / max(profile.rate_m3s, 1e-12)
    centre = np.minimum(np.arange(n_blocks) * hop, len(t) - 1)
    levels = container.height - air[centre]
    drops = drip_series(profile, t[centre], rel_flow[centre]) * hop / sr
    audio = np.concatenate(
        [synth.block(rel_flow[c], lv, drops=d) for c, lv, d in zip(centre, levels, drops)]
    )
    # Block b is centred on sample b * hop but comes out LATENCY_BLOCKS later.
    audio = audio[synth.LATENCY_BLOCKS * hop:][:n]
    audio = np.pad(audio, (0, n - len(audio)))
    return Clip(
        audio.astype(np.float32),
        sr,
        air[:n].astype(np.float32),
        flow[:n].astype(np.float32),
        rel_flow[:n] > AUDIBLE_FLOW,
    )


def render_background(room: Room, length_s: float, sr: int, rng) -> Clip:
    """Render a clip with no pour: room noise, speech, hum, or digital silence."""
    n = int(length_s * sr)
    audio = background(n, sr, room.noise, rng) * 10 ** (room.gain_db / 20)
    if room.quantise_bits:
        q = 2.0 ** (room.quantise_bits - 1)
        audio = np.round(audio * q) / q
    audio = np.clip(audio, -1.0, 1.0).astype(np.float32)
    return Clip(
        audio, sr, np.full(n, np.nan, np.float32), np.zeros(n, np.float32), np.zeros(n, bool)
    )
