# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Domain-randomised training and test sets, deterministic by seed.

Ranges (the model card repeats them; `RANGES` is the one source):
- containers: cylinder, tapered cup, mug (bulged), bottle with a neck;
  height 60-260 mm, mouth radius 20-45 mm (bottles: neck 12-20 mm);
- pour: 8-60 mL/s, 0.15-0.8 s ramps, 0-25 % initial fill, wavering flow;
- sound: stream turbulence (tilt -1.5..0), bubbles 30-400 /s of radius
  0.5-4 mm, wall loss x1-4, extra damping 0-0.03, wall mode 1.2-5 kHz,
  direct stream sound -25..-5 dB, splash clicks;
- room: RT60 0.1-0.8 s, wet -25..-6 dB, background noises (fan, mains hum,
  broadband, speech-like) each at -55..-12 dB re the pour (speech up to -6 dB),
  pour level -55..-10 dBFS, 16-bit quantisation half the time, digital
  silence before the pour a fifth of the time;
- sample rates 16, 44.1 and 48 kHz, streamed through core.dsp.Resampler;
- one clip in five is a no-pour clip (silence, room noise, speech, hum);
- tilting pours (`tilting=True`, a set of their own): the flow rises all the
  way to the stop, as a source tilted at a steady speed pours (t^1.5, as a
  weir), to 40-200 mL/s, over 1.5-8 s;
- dribbling ends (`dribble=True`, a set of their own): the pour's end breaks
  into drops, 4-30 /s at first, decaying over 0.15-1.2 s, each an impact
  -15..+10 dB re a splash click and, half the time, an entrained bubble of
  1-3 mm; 0.5-2 s more clip after the pour. The drops ring the air column at
  the true level but are no pour: their frames are labelled "no reading".
The held-out test set (`held_out_containers`) uses containers that are not drawn
from these ranges: taller (to 250 mm) and wider or narrower mouths.
"""

from dataclasses import dataclass
from dataclasses import replace

import numpy as np

from .pour import ML
from .pour import PourProfile
from .synth import Acoustics
from .synth import render_background
from .synth import render_pour
from .synth import Room
from ..core import containers as cont
from ..core.dsp import DspConfig
from ..core.dsp import Resampler
from ..core.dsp import spectrogram_db

RANGES = {
    'height_m': (0.06, 0.26),
    'mouth_radius_m': (0.020, 0.045),
    'neck_radius_m': (0.012, 0.020),
    'rate_ml_s': (8.0, 60.0),
    'gain_dbfs': (-55.0, -10.0),
    'noise_db': (-55.0, -12.0),
    'speech_db': (-45.0, -6.0),
    'rt60_s': (0.1, 0.8),
    'sample_rates': (16000, 44100, 48000),
    'no_pour_fraction': 0.2,
    'tilting_peak_ml_s': (40.0, 200.0),
    'tilting_ramp_s': (1.5, 8.0),
    'drip_rate_hz': (4.0, 30.0),
    'drip_decay_s': (0.15, 1.2),
    'drip_db': (-15.0, 10.0),
    'dribble_tail_s': (0.5, 2.0),
}
DRIBBLE_STREAM = 7  # a dribble's draws come from their own generator: [seed, this]


def random_container(rng) -> cont.Container:
    h = rng.uniform(*RANGES['height_m'])
    r = rng.uniform(*RANGES['mouth_radius_m'])
    kind = rng.choice(['cylinder', 'tapered', 'mug', 'bottle'], p=[0.35, 0.3, 0.15, 0.2])
    if kind == 'cylinder':
        return cont.cylinder('cylinder', h, r)
    if kind == 'tapered':
        return cont.tapered('tapered', h, r * rng.uniform(0.55, 0.95), r)
    if kind == 'mug':
        return cont.Container(
            'mug', ((0.0, r * 0.97), (h * 0.5, r * rng.uniform(1.0, 1.12)), (h, r))
        )
    rn = rng.uniform(*RANGES['neck_radius_m'])
    rb = rng.uniform(max(r, rn * 1.6), 0.05)
    neck_start = h * rng.uniform(0.6, 0.85)
    return cont.bottle('bottle', h, rb, rn, neck_start - h * rng.uniform(0.05, 0.15), neck_start)


def held_out_containers() -> list:
    """Held-out geometries: none is drawn by random_container's ranges."""
    return [
        cont.cylinder('tall_cylinder_r18', 0.24, 0.018),  # taller, narrow mouth
        cont.cylinder('wide_jar_r50', 0.13, 0.050),  # mouth wider than trained
        cont.tapered('tall_cup_r52', 0.20, 0.034, 0.052),  # tapered, wide, tall
        cont.Container('beaker_r28', ((0.0, 0.028), (0.15, 0.028), (0.155, 0.030))),  # lip flare
        cont.bottle('carafe_neck22', 0.25, 0.048, 0.022, 0.15, 0.19),
        cont.tapered('glass_r33', 0.12, 0.026, 0.033),
    ]


def random_acoustics(rng) -> Acoustics:
    lo, hi = sorted(np.exp(rng.uniform(np.log(0.5), np.log(4.0), 2)))
    return Acoustics(
        turbulence_db=rng.uniform(-6, 6),
        turbulence_tilt=rng.uniform(-1.5, 0.0),
        bubble_rate=rng.uniform(30, 400),
        bubble_radius_mm=(lo, max(hi, lo * 1.2)),
        bubble_db=rng.uniform(-10, 6),
        wall_loss=rng.uniform(1.0, 4.0),
        extra_damping=rng.uniform(0.0, 0.03),
        wall_mode_hz=rng.uniform(1200, 5000),
        wall_mode_q=rng.uniform(10, 80),
        wall_mode_db=rng.uniform(-30, -8),
        wall_mode_drop=rng.uniform(0.1, 0.4),
        direct_db=rng.uniform(-25, -5),
        direct_tilt=rng.uniform(-2.0, 0.0),
        splash_rate_hz=rng.uniform(2, 15),
        splash_depth=rng.uniform(0, 0.8),
        click_db=rng.uniform(-20, 10),
    )


def random_noise(rng, speech_max=None) -> dict:
    noise = {}
    for kind in ('fan', 'hum', 'broadband'):
        if rng.random() < 0.6:
            noise[kind] = rng.uniform(*RANGES['noise_db'])
    if rng.random() < 0.3:
        lo, hi = RANGES['speech_db']
        noise['speech'] = rng.uniform(lo, hi if speech_max is None else speech_max)
    return noise


def random_room(rng, noise=None, gain_db=None) -> Room:
    # Every value is drawn even when overridden, so an override changes that
    # value only and the rest of the clip stays the same for the same seed.
    drawn_noise, drawn_gain = random_noise(rng), rng.uniform(*RANGES['gain_dbfs'])
    return Room(
        rt60_s=rng.uniform(*RANGES['rt60_s']),
        wet_db=rng.uniform(-25, -6),
        noise=drawn_noise if noise is None else noise,
        gain_db=drawn_gain if gain_db is None else gain_db,
        quantise_bits=16 if rng.random() < 0.5 else 0,
    )


def random_profile(container, rng, max_len_s=11.0) -> tuple:
    """Draw a pour that starts somewhere in the container and stops short of the brim."""
    cap = container.capacity
    rate = rng.uniform(*RANGES['rate_ml_s']) * ML
    v0 = cap * rng.uniform(0.0, 0.25) ** 1.5
    v_end = cap * rng.uniform(0.6, 0.97) if rng.random() < 0.8 else cap * rng.uniform(0.3, 0.6)
    v_end = min(v_end, container.volume_for_air_column(0.004))
    start = rng.uniform(0.2, 2.0)
    up, down = rng.uniform(0.15, 0.8), rng.uniform(0.15, 0.5)
    dur = float(
        np.clip((v_end - v0) / rate - 0.5 * (up + down), 1.0, max_len_s - start - up - down - 0.3)
    )
    profile = PourProfile(start, dur, rate, up, down, rng.uniform(0.0, 0.25), v0)
    length = min(max_len_s + 1.5, start + up + dur + down + rng.uniform(0.3, 1.5))
    return profile, length


def tilting_profile(container, rng, max_len_s=11.0) -> tuple:
    """Draw a pour whose flow keeps rising until it is stopped short of the brim."""
    cap = container.capacity
    v0 = cap * rng.uniform(0.0, 0.25) ** 1.5
    v_end = min(cap * rng.uniform(0.4, 0.97), container.volume_for_air_column(0.004))
    start = rng.uniform(0.2, 1.5)
    down = rng.uniform(0.1, 0.4)
    lo, hi = RANGES['tilting_ramp_s']
    ramp_max = min(hi, max_len_s - start - down - 0.3)
    # The envelope (t / ramp)^1.5 pours peak * ramp / 2.5 by the stop.
    peak = rng.uniform(*RANGES['tilting_peak_ml_s']) * ML
    ramp = float(np.clip(2.5 * (v_end - v0) / peak, lo, ramp_max))
    peak = max(2.5 * (v_end - v0) / ramp, 1.0 * ML)
    profile = PourProfile(start, 0.0, peak, ramp, down, rng.uniform(0.0, 0.15), v0)
    length = min(max_len_s + 1.5, start + ramp + down + rng.uniform(0.3, 1.5))
    return profile, length


@dataclass
class Example:
    frames_db: np.ndarray  # (T, 257) float32
    air_mm: np.ndarray  # (T,) H_a at each frame's last sample (nan: no container)
    pouring: np.ndarray  # (T,) bool: the pour is audible in this frame
    container: str
    sample_rate: int
    mouth_radius: float = float('nan')  # m; nan: no container (a no-pour clip)


def to_frames(clip, dsp: DspConfig = DspConfig()) -> Example:
    """Stream a clip through the resampler and framer; label each frame."""
    x16 = Resampler(clip.sample_rate, dsp.sample_rate).push(clip.audio)
    frames = spectrogram_db(x16, dsp)
    end_t = (np.arange(len(frames)) * dsp.hop + dsp.n_fft - 1) / dsp.sample_rate
    idx = np.minimum((end_t * clip.sample_rate).astype(int), len(clip.audio) - 1)
    pouring = np.convolve(clip.pouring.astype(float), np.ones(1), 'same')[idx] > 0.5
    return Example(frames, clip.air_column[idx] * 1000.0, pouring, '', clip.sample_rate)


def make_example(
    seed: int,
    container=None,
    noise=None,
    gain_db=None,
    no_pour=None,
    sr=None,
    tilting=False,
    dribble=False,
) -> Example:
    rng = np.random.default_rng(seed)
    sr = sr or int(rng.choice(RANGES['sample_rates'], p=[0.8, 0.15, 0.05]))
    drawn_no_pour = rng.random() < RANGES['no_pour_fraction']  # drawn always: same stream
    if no_pour is None:
        # a given container, a tilting pour or a dribbling end means a pour
        no_pour = drawn_no_pour and container is None and not (tilting or dribble)
    if no_pour:
        kind = rng.choice(['silence', 'room', 'speech', 'hum'])
        if kind == 'silence':
            noise_spec = {}
        elif kind == 'speech':
            noise_spec = {'speech': 0.0, **({'broadband': -30.0} if rng.random() < 0.5 else {})}
        elif kind == 'hum':
            noise_spec = {'hum': 0.0, 'fan': rng.uniform(-20, 0)}
        else:
            noise_spec = random_noise(rng) or {'broadband': 0.0}
        room = random_room(rng, noise_spec, rng.uniform(-75, -20))
        ex = to_frames(render_background(room, rng.uniform(3, 8), sr, rng))
        ex.container = f'no_pour_{kind}'
        return ex
    container = container or random_container(rng)
    profile, length = (tilting_profile if tilting else random_profile)(container, rng)
    room = random_room(rng, noise, gain_db)
    acoustics = random_acoustics(rng)
    if dribble:
        drng = np.random.default_rng([seed, DRIBBLE_STREAM])
        profile = replace(
            profile,
            drip_rate_hz=drng.uniform(*RANGES['drip_rate_hz']),
            drip_decay_s=drng.uniform(*RANGES['drip_decay_s']),
        )
        acoustics = replace(acoustics, drip_db=drng.uniform(*RANGES['drip_db']))
        length += drng.uniform(*RANGES['dribble_tail_s'])
    clip = render_pour(container, profile, acoustics, room, length, sr, rng)
    if rng.random() < 0.2:  # a recorder that starts in digital silence
        clip.audio[: int(rng.uniform(0, profile.start_s) * sr)] = 0.0
    ex = to_frames(clip)
    ex.container = container.name
    ex.mouth_radius = container.mouth_radius
    return ex


def build(seeds, workers=2, desc='clips', **kwargs) -> list:
    """Render examples in worker processes; order follows seeds."""
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial

    from tqdm import tqdm

    fn = partial(make_example, **kwargs)
    if workers <= 1:
        return [fn(s) for s in tqdm(seeds, desc=desc)]
    with ProcessPoolExecutor(workers) as pool:
        return list(tqdm(pool.map(fn, seeds, chunksize=8), total=len(seeds), desc=desc))
