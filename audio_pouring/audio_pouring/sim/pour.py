# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Liquid flow and level dynamics of one pour into a target container.

The stream leaves the source at Q_out(t); it lands in the target a transport
delay later (the fall time), so the level, and the sound, follow Q_in(t).
Flow rises while the tilt passes the spill angle, wavers (glugging, a hand or
an arm that is not perfectly steady) and falls when the pour is stopped; the
level never passes the brim. Where a profile says so, the stream's end breaks
into drops that fall at a decaying rate (a dribbling end: the lip drains).
"""

from dataclasses import dataclass

import numpy as np

from ..core.containers import Container

ML = 1e-6  # m^3
AUDIBLE_FLOW = 0.05  # of full flow: below it the stream is no pour to read


@dataclass(frozen=True)
class PourProfile:
    """Parameters of one pour's flow history (SI units)."""

    start_s: float  # stream reaches the target at this time
    duration_s: float  # of the flowing phase at full rate
    rate_m3s: float  # mean flow at full rate
    ramp_up_s: float
    ramp_down_s: float
    waver: float  # relative std of slow flow fluctuations
    initial_volume_m3: float = 0.0
    drip_rate_hz: float = 0.0  # drops per second as the stream breaks up (0: a clean end)
    drip_decay_s: float = 0.5  # e-folding time of that rate


def flow_series(profile: PourProfile, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Q_in(t) in m^3/s on the time grid t (uniform)."""
    up = np.clip((t - profile.start_s) / profile.ramp_up_s, 0, 1)
    t_end = profile.start_s + profile.ramp_up_s + profile.duration_s
    down = np.clip(1 - (t - t_end) / profile.ramp_down_s, 0, 1)
    env = np.minimum(up, down) ** 1.5
    # Slow fluctuation: low-passed noise, a few Hz wide, drawn at 100 Hz.
    coarse_t = np.arange(t[0] - 0.5, t[-1] + 0.5, 0.01)
    kernel = np.hanning(51)
    slow = np.convolve(
        rng.standard_normal(len(coarse_t)), kernel / np.sqrt(np.sum(kernel**2)), 'same'
    )
    slow = np.interp(t, coarse_t, slow)
    return profile.rate_m3s * env * np.clip(1 + profile.waver * slow, 0.2, 2.0)


def level_series(container: Container, profile: PourProfile, flow: np.ndarray, dt: float):
    """(volume, air column) over time; the pour is cut at the brim (it spills)."""
    volume = profile.initial_volume_m3 + np.cumsum(flow) * dt
    volume = np.minimum(volume, container.capacity)
    return volume, container.air_column_for_volume(volume)


def drip_rate(rate_hz, decay_s, after_s):
    """Return drops per second `after_s` past the last audible flow (none before it)."""
    after = np.asarray(after_s, dtype=float)
    return np.where(after > 0, rate_hz * np.exp(-np.maximum(after, 0.0) / decay_s), 0.0)


def drip_series(profile: PourProfile, t: np.ndarray, rel_flow: np.ndarray) -> np.ndarray:
    """Return drops per second on the grid t: from the last audible flow on, decaying."""
    flowing = np.nonzero(rel_flow > AUDIBLE_FLOW)[0]
    if profile.drip_rate_hz <= 0 or not len(flowing):
        return np.zeros(len(t))
    return drip_rate(profile.drip_rate_hz, profile.drip_decay_s, t - t[flowing[-1]])
