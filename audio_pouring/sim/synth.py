"""Pouring-sound synthesis realistic enough to train on.

The sound of a pour, as heard by a microphone, is built from:
- excitation at the liquid surface: stream turbulence (shaped noise, modulated
  by the flow and by splashing) and bubble events (Minnaert: f = 3.26 kHz mm / r,
  damped, with the slight upward chirp of a rising bubble);
- the air column's response (sim.acoustics: odd harmonics, damping, the mouth's
  end correction, tapers and necks) plus the container's wall mode, which falls
  as the container fills, applied block by block as the level changes;
- the stream's direct sound, which the air column does not filter;
- room reverberation, background noise (fans, a control box's mains hum,
  broadband hiss, speech-like babble), microphone distance and gain, clipping.
Every random draw comes from the generator passed in, so a seed fixes a clip.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy import fft, signal

from ..core.containers import Container
from .acoustics import air_column_response, wall_mode_response
from .pour import PourProfile, flow_series, level_series

BLOCK_S = 0.016  # the level is held constant over one synthesis block


@dataclass(frozen=True)
class Acoustics:
    """How the pour sounds (domain-randomised per clip)."""

    turbulence_db: float = 0.0      # level of the stream noise at the surface
    turbulence_tilt: float = -0.5   # spectral slope exponent of that noise
    bubble_rate: float = 150.0      # bubbles per second at full flow
    bubble_radius_mm: tuple = (0.6, 3.0)
    bubble_db: float = 0.0
    wall_loss: float = 1.0          # x Kirchhoff boundary-layer loss
    extra_damping: float = 0.01     # frequency-proportional loss (foam, rough surface)
    wall_mode_hz: float = 2500.0
    wall_mode_q: float = 40.0
    wall_mode_db: float = -20.0
    wall_mode_drop: float = 0.3     # relative drop of the wall mode when full
    direct_db: float = -15.0        # stream sound that bypasses the air column
    splash_rate_hz: float = 8.0
    splash_depth: float = 0.5
    click_db: float = 0.0           # impulsive splashes (the vertical streaks of a real pour)
    direct_tilt: float = -1.0


@dataclass(frozen=True)
class Room:
    rt60_s: float = 0.3
    wet_db: float = -12.0
    noise: dict = field(default_factory=dict)   # kind -> level dB relative to the pour
    gain_db: float = -30.0                      # pour level at the ADC, dBFS rms
    quantise_bits: int = 0                      # 0 = float


def _blocks(n_samples, sr):
    hop = int(round(BLOCK_S * sr))
    return hop, int(np.ceil(n_samples / hop)) + 1


def time_varying_filter(x, responses, hop, nfft):
    """Filter x with one frequency response per block (overlap-add, linear conv).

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


def _bubbles(n, sr, rate_fn, radius_mm, rng):
    """Sum of damped, chirping sinusoids at Poisson times with rate rate_fn(t)."""
    out = np.zeros(n)
    expected = rate_fn.sum() / sr
    count = rng.poisson(expected)
    if count == 0:
        return out
    p = rate_fn / rate_fn.sum()
    times = rng.choice(n, size=count, p=p)
    radii = np.exp(rng.uniform(np.log(radius_mm[0]), np.log(radius_mm[1]), count))
    amps = radii ** 1.5 * rng.lognormal(0, 0.5, count)  # bigger bubbles are louder
    dur = int(0.03 * sr)
    tt = np.arange(dur) / sr
    for t0, r, a in zip(times, radii, amps):
        f0 = 3260.0 / r
        if f0 > 0.45 * sr:
            continue
        damping = 0.043 * f0 + 0.0014 * f0 ** 1.5
        chirp = 1 + 0.1 * damping * tt * rng.uniform(0, 1)
        burst = a * np.sin(2 * np.pi * f0 * np.cumsum(chirp) / sr) * np.exp(-damping * tt)
        end = min(n, t0 + dur)
        out[t0:end] += burst[:end - t0]
    return out


def _splash_clicks(n, sr, rate_fn, rng):
    """Short broadband impulses (drops and splashes hitting the surface)."""
    times = np.flatnonzero(rng.random(n) < rate_fn / sr)
    out = np.zeros(n)
    out[times] = rng.standard_normal(len(times)) * 30
    return signal.lfilter([1.0], [1.0, -0.7], out)


def _reverb_ir(sr, rt60, rng):
    n = int(min(1.2, rt60) * sr)
    t = np.arange(n) / sr
    ir = rng.standard_normal(n) * np.exp(-6.91 * t / rt60)
    ir = signal.lfilter([1.0], [1.0, -0.6], ir)  # air and walls absorb highs
    ir[: int(0.003 * sr)] = 0
    return ir / np.sqrt(np.sum(ir ** 2) + 1e-12)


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
        shape = sum(wall_mode_response(freqs, fm, rng.uniform(5, 12)) / (i + 1)
                    for i, fm in enumerate(formants))
        resp[s:s + syll] = shape * (rng.uniform(0.0, 1.0) > 0.25)
    y = time_varying_filter(pulses, resp, hop, nfft)
    return y / (np.std(y) + 1e-12)


def _fan(n, sr, rng):
    t = np.arange(n) / sr
    blade = rng.uniform(60, 300)
    y = _colored_noise(n, -1.5, rng, sr)
    y += sum(rng.uniform(0.2, 1.0) * np.sin(2 * np.pi * blade * k * t + rng.uniform(0, 6.3))
             for k in (1, 2, 3))
    return y / np.std(y)


def _hum(n, sr, rng):
    t = np.arange(n) / sr
    mains = rng.choice([50.0, 60.0])
    y = sum(rng.uniform(0.1, 1.0) / k * np.sin(2 * np.pi * mains * k * t + rng.uniform(0, 6.3))
            for k in range(1, 12))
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

    audio: np.ndarray        # float32 mono in [-1, 1]
    sample_rate: int
    air_column: np.ndarray   # m, per sample (nan where there is no container)
    flow: np.ndarray         # m^3/s into the target, per sample
    pouring: np.ndarray      # bool per sample: liquid is landing, the pour is audible


def render_pour(container: Container, profile: PourProfile, acoustics: Acoustics,
                room: Room, length_s: float, sr: int, rng: np.random.Generator) -> Clip:
    n = int(length_s * sr)
    t = np.arange(n) / sr
    flow = flow_series(profile, t, rng)
    _, air = level_series(container, profile, flow, 1 / sr)
    rel_flow = flow / max(profile.rate_m3s, 1e-12)

    # Excitation at the surface.
    splash = 1 + acoustics.splash_depth * np.sin(
        2 * np.pi * acoustics.splash_rate_hz * t + rng.uniform(0, 6.3)) * rng.uniform(0.3, 1, n).mean()
    turb = _colored_noise(n, acoustics.turbulence_tilt, rng, sr) * np.sqrt(rel_flow) * splash
    turb *= 10 ** (acoustics.turbulence_db / 20)
    bub = _bubbles(n, sr, acoustics.bubble_rate * rel_flow + 1e-9, acoustics.bubble_radius_mm, rng)
    bub *= 10 ** (acoustics.bubble_db / 20) / (np.std(bub) + 1e-12) * np.sqrt(np.mean(rel_flow > 0.05))
    clicks = _splash_clicks(n, sr, acoustics.splash_rate_hz * 4 * rel_flow + 1e-9, rng)
    excitation = turb + bub + 10 ** (acoustics.click_db / 20) * clicks * np.std(turb)

    # Air column + wall mode, block by block.
    hop, n_blocks = _blocks(n, sr)
    nfft = 1 << int(np.ceil(np.log2(4 * hop + 0.064 * sr)))
    freqs = np.fft.rfftfreq(nfft, 1 / sr)
    block_idx = np.minimum(np.arange(n_blocks) * hop, n - 1)
    levels = container.height - air[block_idx]
    fill = levels / container.height
    resp = np.empty((n_blocks, len(freqs)), complex)
    # Blocks at (nearly) the same level share a response: most of a clip is
    # before or after the pour, and the level moves < 0.1 mm in many blocks.
    q_levels = np.round(levels / 5e-5) * 5e-5
    # Above 8 kHz (gone after resampling to 16 kHz) the response is held flat
    # at its 8 kHz value: the resonances there do not matter and cost the most.
    n_low = int(np.searchsorted(freqs, 8000.0)) + 1
    cache = {}
    for b, lvl in enumerate(q_levels):
        if lvl not in cache:
            segs = container.air_column_segments(min(lvl, container.height - 1e-3))
            pipe = air_column_response(freqs[:n_low], segs, wall_loss=acoustics.wall_loss,
                                       extra_damping=acoustics.extra_damping)
            f_wall = acoustics.wall_mode_hz * (1 - acoustics.wall_mode_drop * fill[b] ** 2)
            wall = wall_mode_response(freqs[:n_low], f_wall, acoustics.wall_mode_q)
            cache[lvl] = pipe / (np.abs(pipe).max() + 1e-12) + 10 ** (acoustics.wall_mode_db / 20) * wall
        resp[b, :n_low] = cache[lvl]
        resp[b, n_low:] = abs(cache[lvl][-1])
    pour = time_varying_filter(excitation, resp, hop, nfft)
    direct = _colored_noise(n, acoustics.direct_tilt, rng, sr) * np.sqrt(rel_flow)
    pour += 10 ** (acoustics.direct_db / 20) * direct * np.std(pour) / (np.std(direct) + 1e-12)

    # Room: reverberation of the pour, then the background, at the mic.
    wet = signal.fftconvolve(pour, _reverb_ir(sr, room.rt60_s, rng))[:n]
    pour = pour + 10 ** (room.wet_db / 20) * wet
    active = rel_flow > 0.3
    pour_rms = np.sqrt(np.mean(pour[active] ** 2)) if active.any() else 1.0
    mix = pour / pour_rms + background(n, sr, room.noise, rng)
    audio = mix * 10 ** (room.gain_db / 20)
    if room.quantise_bits:
        q = 2.0 ** (room.quantise_bits - 1)
        audio = np.round(audio * q) / q
    audio = np.clip(audio, -1.0, 1.0).astype(np.float32)
    return Clip(audio, sr, air.astype(np.float32), flow.astype(np.float32),
                rel_flow > 0.05)


def render_background(room: Room, length_s: float, sr: int, rng) -> Clip:
    """A clip with no pour: room noise, speech, hum, or digital silence."""
    n = int(length_s * sr)
    audio = background(n, sr, room.noise, rng) * 10 ** (room.gain_db / 20)
    if room.quantise_bits:
        q = 2.0 ** (room.quantise_bits - 1)
        audio = np.round(audio * q) / q
    audio = np.clip(audio, -1.0, 1.0).astype(np.float32)
    return Clip(audio, sr, np.full(n, np.nan, np.float32), np.zeros(n, np.float32),
                np.zeros(n, bool))
