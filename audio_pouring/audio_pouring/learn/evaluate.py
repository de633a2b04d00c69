# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
`audio-pouring evaluate`: the held-out synthetic test set, scored like the paper.

Every clip is run through the streaming path (one frame at a time, state from
the start of the clip, which begins before the pour) and scored from 0.5 s after
the pour becomes audible. The seeds (1_000_000+) and the container geometries
(sim.dataset.held_out_containers) are never used in training.
"""

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .datacache import cached
from ..core.dsp import DspConfig
from ..core.estimator import ModelReadout
from ..core.model import load_model
from ..core.model import members_of
from ..core.physics import ResonanceTracker
from ..sim.dataset import held_out_containers

TEST_SEED = 1_000_000
POURS_PER_CONTAINER = 8
SCORE_AFTER_S = 0.5
DRIP_GRACE_FRAMES = 2  # frames whose 32 ms window still holds the stream's last sound
WRONG_MM = 10.0  # a reading on a drip this far off the level is a wrong one
PAPER_RANGE_MM = (10.0, 150.0)
TALL_RANGE_MM = (150.0, 250.0)
GAIN_SHIFTS_DB = (-20.0, -10.0, 6.0)
SNR_DB = 10.0
ROBUSTNESS_CONTAINER = 'glass_r33'  # an ordinary glass for the gain sets


def _seeds(block, n):
    start = TEST_SEED + 10_000 * block
    return range(start, start + n)


def test_sets(cache_dir=None):
    """{name: (FrameSet, mouth radius per example or None)} for every test."""
    kw = {} if cache_dir is None else {'cache_dir': cache_dir}
    sets = {}
    for j, c in enumerate(held_out_containers()):
        sets[f'acc/{c.name}'] = cached(
            f'test-{c.name}', _seeds(j, POURS_PER_CONTAINER), container=c, **kw
        )
    base = next(c for c in held_out_containers() if c.name == ROBUSTNESS_CONTAINER)
    sets['gain/0'] = cached('test-gain0', _seeds(20, 16), container=base, gain_db=-30.0, **kw)
    for g in GAIN_SHIFTS_DB:
        sets[f'gain/{g:+.0f}'] = cached(
            f'test-gain{g:+.0f}', _seeds(20, 16), container=base, gain_db=-30.0 + g, **kw
        )
    each = SNR_DB + 10 * np.log10(3)  # three noises adding up to 10 dB below the pour
    noise = {'fan': -each, 'hum': -each, 'broadband': -each}
    for j, c in enumerate(held_out_containers()):
        sets[f'snr10/{c.name}'] = cached(
            f'test-snr10-{c.name}', _seeds(30 + j, 3), container=c, noise=noise, **kw
        )
    sets['nopour'] = cached('test-nopour', _seeds(40, 60), no_pour=True, **kw)
    for j, c in enumerate(held_out_containers()):
        sets[f'dribble/{c.name}'] = cached(
            f'test-dribble-{c.name}', _seeds(50 + j, 6), container=c, dribble=True, **kw
        )
    return sets


def drip_mask(pouring: np.ndarray) -> np.ndarray:
    """Mark the frames of a dribbling end: after the stream's last frame and its STFT window."""
    mask = np.zeros_like(pouring)
    idx = np.flatnonzero(pouring)
    if len(idx):
        mask[idx[-1] + DRIP_GRACE_FRAMES + 1:] = True
    return mask


def scored_mask(pouring: np.ndarray, dsp: DspConfig = DspConfig()) -> np.ndarray:
    """Pour frames from SCORE_AFTER_S after the pour first becomes audible."""
    idx = np.flatnonzero(pouring)
    mask = np.zeros_like(pouring)
    if len(idx):
        skip = int(round(SCORE_AFTER_S / dsp.hop_s))
        mask[idx[0] + skip:] = True
    return mask & pouring


def run_stream(estimator, frames):
    """
    (H_a mm or nan for no reading) per frame, from a fresh state.

    estimator.step(frame) -> (H_a mm or None, P(pour audible)), as ModelReadout's.
    """
    estimator.reset()
    out = np.full(len(frames), np.nan)
    for i, f in enumerate(frames):
        ha, _ = estimator.step(f)
        if ha is not None:
            out[i] = ha
    return out


def accuracy_stats(err, truth):
    e, t = np.abs(err), truth
    paper = (t >= PAPER_RANGE_MM[0]) & (t <= PAPER_RANGE_MM[1]) & np.isfinite(e)
    tall = (t > TALL_RANGE_MM[0]) & (t <= TALL_RANGE_MM[1]) & np.isfinite(e)
    return {
        'mae_mm': float(e[paper].mean()) if paper.any() else None,
        'within_2mm': float((e[paper] <= 2.0).mean()) if paper.any() else None,
        'tall_mae_mm': float(e[tall].mean()) if tall.any() else None,
        'frames': int(paper.sum() + tall.sum()),
    }


def streamed(make, fs, mask=scored_mask):
    """
    Stream every example of fs: [(prediction, truth)] on the frames mask(pouring) picks.

    make(mouth_radius_m, container_name) builds a fresh streaming estimator for one clip.
    """
    out = []
    for i in tqdm(range(len(fs)), desc='clips', leave=False, mininterval=2.0):
        frames, air, pouring = fs.example(i)
        m = mask(pouring)
        out.append((run_stream(make(float(fs.radii[i]), str(fs.names[i])), frames)[m], air[m]))
    return out


def evaluate_estimator(make, sets):
    """Accuracy over the acc/* sets, overall and per container."""
    per = {
        name.split('/', 1)[1]: streamed(make, fs)
        for name, fs in sets.items()
        if name.startswith('acc/')
    }

    def stats(pairs):
        return accuracy_stats(
            np.concatenate([p - a for p, a in pairs]), np.concatenate([a for _, a in pairs])
        )

    return stats([pa for pairs in per.values() for pa in pairs]), {
        c: stats(p) for c, p in per.items()
    }


def robustness(model, sets):
    def make(r, _name=None):
        return ModelReadout(model, r)

    base = streamed(make, sets['gain/0'])
    shifts = np.concatenate(
        [
            np.abs(p1 - p0)
            for g in GAIN_SHIFTS_DB
            for (p0, _), (p1, _) in zip(base, streamed(make, sets[f'gain/{g:+.0f}']))
        ]
    )
    snr = np.concatenate(
        [np.abs(p - a) for k in sets if k.startswith('snr10/') for p, a in streamed(make, sets[k])]
    )
    nopour = sets['nopour']
    silent = np.concatenate(
        [run_stream(make(None), nopour.example(i)[0]) for i in range(len(nopour))]
    )
    during = np.concatenate(
        [p for k in sets if k.startswith('acc/') for p, _ in streamed(make, sets[k])]
    )
    drips = [  # (reading, truth) on the frames of dribbling ends
        pa for k in sets if k.startswith('dribble/') for pa in streamed(make, sets[k], drip_mask)
    ]
    on_drips = np.concatenate([p for p, _ in drips])
    off = np.abs(np.concatenate([p - a for p, a in drips]))
    return {
        'gain_shift_mm': float(np.nanmedian(shifts)),
        'snr10_mae_mm': float(np.nanmean(snr)),
        'no_reading_on_non_pour': float(np.isnan(silent).mean()),
        'no_reading_during_pour': float(np.isnan(during).mean()),
        'no_reading_on_dribble': float(np.isnan(on_drips).mean()),
        'wrong_on_dribble': float(np.mean(off > WRONG_MM)),  # nan (no reading) is not wrong
        'wrong_mm': WRONG_MM,
    }


def evaluate(models: dict, out=None, cache_dir=None, log=print):
    """models: {'lstm': path, 'gru': path, 'fc': path}; writes accuracy.json."""
    sets = test_sets(cache_dir)
    result, tables, loaded = {}, {}, {}
    for kind, path in models.items():
        model = loaded[kind] = load_model(path, DspConfig())
        result[kind], tables[kind] = evaluate_estimator(
            lambda r, _name, m=model: ModelReadout(m, r), sets
        )
    if 'lstm' in loaded:
        lstm = loaded['lstm']
        nets = members_of(lstm)
        if len(nets) > 1:  # what the ensemble adds over one of its members
            result['lstm_member'], tables['lstm_member'] = evaluate_estimator(
                lambda r, _name: ModelReadout(nets[0], r), sets
            )
        # the same model, not told the mouth radius
        result['lstm_no_radius'], tables['lstm_no_radius'] = evaluate_estimator(
            lambda _r, _name: ModelReadout(lstm), sets
        )

        containers = {c.name: c for c in held_out_containers()}

        class GatedPhysics:
            """The tracker told the container, reporting only where the network hears a pour."""

            def __init__(self, r, name):
                self.net = ModelReadout(lstm, r)
                self.tracker = ResonanceTracker.for_container(containers[name])

            def reset(self):
                self.net.reset()
                self.tracker.reset()

            def step(self, f):
                phys = self.tracker.step(f)
                ha, presence = self.net.step(f)
                return (phys if ha is not None else None), presence

        result['physics'], tables['physics'] = evaluate_estimator(GatedPhysics, sets)
        result['robustness'] = robustness(lstm, sets)
    result['per_container'] = tables
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2))
    log(format_table(result))
    return result


def format_table(result) -> str:
    kinds = [
        k for k in ('fc', 'gru', 'lstm_member', 'lstm', 'lstm_no_radius', 'physics') if k in result
    ]
    lines = [
        '| container | ' + ' | '.join(f'{k} MAE mm (<=2 mm)' for k in kinds) + ' |',
        '|---|' + '---|' * len(kinds),
    ]
    names = list(result['per_container'][kinds[0]])

    def cell(s):
        if s['mae_mm'] is None:
            return f"tall {s['tall_mae_mm']:.2f}"
        tall = f", tall {s['tall_mae_mm']:.2f}" if s['tall_mae_mm'] is not None else ''
        return f"{s['mae_mm']:.2f} ({100 * s['within_2mm']:.0f} %){tall}"

    for n in names + ['all']:
        row = [cell(result[k] if n == 'all' else result['per_container'][k][n]) for k in kinds]
        lines.append(f'| {n} | ' + ' | '.join(row) + ' |')
    if 'robustness' in result:
        lines.append('')
        lines += [f'- {k}: {v:.4g}' for k, v in result['robustness'].items()]
    return '\n'.join(lines)
