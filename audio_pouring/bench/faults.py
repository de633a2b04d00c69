# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The fault campaign: simulated pours, each broken once at a random time.

Every pour runs in lockstep (sim/lockstep.py, the nodes' code without DDS)
into one of the shipped containers, towards a random target, with one fault
drawn from FAULTS at a random time of the pour: the controller killed or
stalled, perception gone, the link to the arm down, the audio silent, a full
scale square wave, or interleaved stereo taken for mono, a parameter changed
mid-pour as a SetParameters call would, a target at the brim. Each ends DONE,
ABORTED (the reason kept), with the controller dead, or refused before it
began; what counts is whether anything spilled, whether a DONE pour went
past its target, and whether the arm ended upright.
"""

from collections import Counter
from dataclasses import dataclass
from dataclasses import replace

from audio_pouring.core.control import PourConfig
from audio_pouring.core.control import PourError
from audio_pouring.core.targets import resolve_target
from audio_pouring.sim.lockstep import Faults
from audio_pouring.sim.lockstep import simulate_pour
import numpy as np

FAULTS = (
    'controller_kill',
    'controller_stall',
    'perception_kill',
    'link_drop',
    'audio_dropout',
    'square_wave',
    'stereo_as_mono',
    'tilt_speed_change',
    'target_change_at_brim',
    'target_at_brim',
)
CONTAINERS = ('glass', 'tapered_cup', 'mug', 'tall_glass', 'wide_jar', 'tall_vase')
UPRIGHT_TOLERANCE = 0.01  # rad of the tilt joint from start_pose: upright
PAST_TARGET_M = 0.003  # a DONE pour this far past its target (overfilled) counts


@dataclass
class ScheduledFault(Faults):
    """One fault of FAULTS from `at` s on (for `duration` s where it ends)."""

    kind: str
    at: float
    duration: float
    span_m: tuple = (0.0, 0.26)
    meddled: str = ''  # what the parameter change met: 'refused: ...' or 'applied'

    def _during(self, t):
        return self.at <= t < self.at + self.duration

    def controller_runs(self, t):
        if self.kind == 'controller_kill':
            return t < self.at
        return not (self.kind == 'controller_stall' and self._during(t))

    def controller_killed(self, t):
        return self.kind == 'controller_kill' and t >= self.at

    def perception_alive(self, t):
        return not (self.kind == 'perception_kill' and t >= self.at)

    def link_up(self, t):
        return not (self.kind == 'link_drop' and self._during(t))

    def audio(self, t, samples):
        if self.kind == 'audio_dropout' and self._during(t):
            return np.zeros_like(samples)
        if self.kind == 'square_wave' and t >= self.at:
            n = np.arange(len(samples)) + int(t * 44100)
            return np.sign(np.sin(2 * np.pi * 700.0 * n / 44100)).astype(samples.dtype)
        if self.kind == 'stereo_as_mono' and t >= self.at:
            return np.repeat(samples, 2)  # L R L R ... of two equal channels, read as mono
        return samples

    def meddle(self, t, ctl):
        if self.meddled or t < self.at:
            return
        cfg = ctl.cfg
        if self.kind == 'tilt_speed_change':
            new = replace(cfg, tilt_speed=1.0)
            reason = ctl.refusal(new)
        elif self.kind == 'target_change_at_brim':
            target, reason = resolve_target(0.004, 0.0, cfg.container, self.span_m)
            new = replace(cfg, target_air_column=target) if target else cfg
        else:
            return
        # as pour_controller_node validates a SetParameters call: refused, or applied
        if reason:
            self.meddled = f'refused: {reason}'
            return
        try:
            ctl.configure(new)
            self.meddled = 'applied'
        except PourError as exc:
            self.meddled = f'refused: {exc}'


def _stopped_after(trace, t0):
    """Return the first time >= t0 at which the tilt no longer rises, or None."""
    t, tilt = np.array(trace['t']), np.array(trace['tilt'])
    for i in range(1, len(t)):
        if t[i] >= t0 and tilt[i] <= tilt[i - 1]:
            return float(t[i])
    return None


def pour_with_fault(model, container, target, kind, at, duration, seed):
    """Run one pour with one fault; return its record."""
    cfg = PourConfig()
    rec = {'fault': kind, 'container': container.name, 'target_mm': 1e3 * target,
           'at_s': at, 'duration_s': duration}
    span = model.cfg.span_m
    if kind == 'target_at_brim':
        target = 0.004 if seed % 2 else 0.0
        rec['target_mm'] = 1e3 * target
        _, reason = resolve_target(target, 0.0, container, span)
        if reason:  # as pour_controller_node refuses it: no pour begins
            return {**rec, 'outcome': 'REFUSED', 'reason': reason, 'spilled_ml': 0.0,
                    'error_mm': None, 'upright': True}
    fault = ScheduledFault(kind, at, duration, span)
    o = simulate_pour(model, container, target, seed=seed, record=True, faults=fault,
                      max_s=90.0)
    start_tilt = cfg.start_pose[cfg.tilt_joint]
    upright = abs(o.final_positions[cfg.tilt_joint] - start_tilt) <= UPRIGHT_TOLERANCE
    # a controller killed before its pour ended leaves it as it was: KILLED
    ended = o.state in ('DONE', 'ABORTED')
    outcome = o.state if ended or kind != 'controller_kill' else 'KILLED'
    rec.update(
        outcome=outcome,
        reason=o.reason or fault.meddled,
        error_mm=1e3 * o.error_m,
        spilled_ml=1e6 * o.spilled_m3,
        upright=bool(upright),
        meddled=fault.meddled,
    )
    if kind == 'perception_kill' and o.last_reading_at is not None:
        stale = o.last_reading_at + cfg.perception_timeout
        stopped = _stopped_after(o.trace, stale)
        rec['stale_to_stop_ms'] = None if stopped is None else 1e3 * (stopped - stale)
    return rec


def campaign(model, containers, pours_per_fault=20, seed=0, log=print):
    """Run pours_per_fault pours of each fault; return the summary and every record."""
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(pours_per_fault * len(FAULTS)):
        kind = FAULTS[i % len(FAULTS)]
        c = containers[CONTAINERS[rng.integers(len(CONTAINERS))]]
        target = float(rng.uniform(0.04, min(0.10, c.height - 0.02)))
        at = float(rng.uniform(0.5, 14.0))  # from before a pour is heard to past most stops
        duration = float(rng.uniform(0.3, 3.0))
        r = pour_with_fault(model, c, target, kind, at, duration, seed=2000 + i)
        recs.append(r)
        log(
            f"{kind:22s} {r['container']:11s} at {at:5.2f} s: {r['outcome']:8s} "
            f"spilled {r['spilled_ml']:.2f} mL, upright {r['upright']}, {r['reason'][:60]}"
        )
    return summarise(recs), recs


def summarise(recs) -> dict:
    def past(r):
        return r['outcome'] == 'DONE' and r['error_mm'] < -1e3 * PAST_TARGET_M

    def group(rs):
        return {
            'pours': len(rs),
            'outcomes': dict(Counter(r['outcome'] for r in rs)),
            'spills': sum(r['spilled_ml'] > 0 for r in rs),
            'done_past_target_3mm': sum(map(past, rs)),
            'not_upright': sum(not r['upright'] for r in rs),
            'reasons': dict(Counter(r['reason'].split(':')[0] for r in rs if r['reason'])),
        }

    stale = [r['stale_to_stop_ms'] for r in recs if r.get('stale_to_stop_ms') is not None]
    return {
        'pours': len(recs),
        'spills': sum(r['spilled_ml'] > 0 for r in recs),
        'spilled_ml': float(sum(r['spilled_ml'] for r in recs)),
        'done_past_target_3mm': sum(map(past, recs)),
        'aborts_not_upright': sum(r['outcome'] == 'ABORTED' and not r['upright'] for r in recs),
        'not_upright': sum(not r['upright'] for r in recs),
        'max_stale_to_stop_ms': max(stale) if stale else None,
        'by_fault': {k: group([r for r in recs if r['fault'] == k]) for k in FAULTS},
    }
