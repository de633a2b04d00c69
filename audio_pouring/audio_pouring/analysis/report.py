# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
`audio-pouring report`: one recorded pour as a picture, or many as a table.

The picture: the spectrogram heard, PouringNet's H_a as published during the
pour, the truth (sim/air_column) or the scale's label, the target, the stop
moment and the final error. The summary: per bag and per container, the
final error and the mean H_a error over the pour.
"""

import numpy as np

from .estimate import show_spectrogram
from ..bags.recorded_pour import load_pour
from ..bags.recorded_pour import pouring_frames
from ..bags.recorded_pour import scale_labels
from ..core.containers import load_containers
from ..core.dsp import DspConfig
from ..resources import default_containers_file


def pour_summary(pour, containers) -> dict:
    """Sum up one pour: final level and error, mean |H_a error| while pouring."""
    c = containers.get(pour.container)
    truth = pour.at_frames(pour.truth) if len(pour.truth[0]) else None
    label = scale_labels(pour, c) if c is not None and len(pour.scale[0]) else None
    ref = truth if truth is not None else label
    pred = pour.at_frames(pour.readings)
    out = {
        'bag': pour.path.name,
        'container': pour.container or '?',
        'state': pour.states[-1][1] if pour.states else '',
        'target_mm': pour.target_m * 1e3 if pour.target_m is not None else np.nan,
        'reference': 'truth' if truth is not None else ('scale' if label is not None else ''),
    }
    # a bag of audio alone (a replay's input, as test/data's) has none of the controller's
    missing = [
        what
        for what, present in (
            ('/air_column', len(pour.readings[0])),
            ('/pour_state', pour.states),
            ("the controller's /diagnostics (target)", pour.target_m is not None),
        )
        if not present
    ]
    if missing:
        out['note'] = 'has no ' + ', '.join(missing)
    if pour.container and c is None:  # (its scale cannot be read as a level)
        unknown = f'container {pour.container!r} is not in the containers file'
        out['note'] = f'{out["note"]}; {unknown}' if missing else unknown
    if ref is None or not np.isfinite(ref).any():
        return out
    final = ref[np.isfinite(ref)][-1]
    out['final_mm'] = final * 1e3
    out['final_error_mm'] = (final - pour.target_m) * 1e3 if pour.target_m else np.nan
    if c is not None and pour.target_m:
        out['final_error_ml'] = (
            float(c.volume_for_air_column(final) - c.volume_for_air_column(pour.target_m)) * 1e6
        )
    scored = pouring_frames(pour) & np.isfinite(ref) & np.isfinite(pred)
    out['mean_abs_error_mm'] = (
        float(np.mean(np.abs(pred - ref)[scored]) * 1e3) if scored.any() else np.nan
    )
    return out


def plot_pour(pour, containers, path):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if not len(pour.frame_t):
        raise ValueError(f'{pour.path}: no audio in the bag, nothing to plot')
    s = pour_summary(pour, containers)
    t0 = pour.state_time('POURING') or pour.frame_t[0]
    t = pour.frame_t - t0
    fig, (ax0, ax1) = plt.subplots(
        2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={'height_ratios': [3, 2]}
    )
    show_spectrogram(ax0, pour.frames, DspConfig(), t[0], t[-1])
    ax0.set_title(f'{pour.path.name}: {s["container"]}, {s["state"]}')
    rt, rv = pour.readings
    ax1.plot(rt - t0, rv * 1e3, lw=1.5, label='PouringNet H_a (as published)')
    if s['reference'] == 'truth':
        ax1.plot(pour.truth[0] - t0, pour.truth[1] * 1e3, 'k', lw=1, label='truth (sim)')
    elif s['reference'] == 'scale':
        c = containers[pour.container]
        st, sw = pour.scale
        ax1.plot(st - t0, c.air_column_for_weight(sw) * 1e3, 'ko-', ms=3, lw=1, label='scale')
    if pour.target_m:
        ax1.axhline(pour.target_m * 1e3, color='g', ls='--', label='target')
    stop = pour.state_time('STOPPING')
    if stop is not None:
        ax1.axvline(stop - t0, color='r', lw=1, label='stop command')
    if 'final_error_mm' in s:
        ml = f', {s["final_error_ml"]:+.1f} mL' if 'final_error_ml' in s else ''
        ax1.set_title(f'final H_a {s["final_mm"]:.1f} mm: {s["final_error_mm"]:+.1f} mm{ml}')
    ax1.set_ylabel('air column H_a (mm)')
    ax1.set_xlabel('time since the start (s)')
    ax1.grid(alpha=0.3)
    ax1.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90, format='png')  # (to path itself: no '.png' added)
    plt.close(fig)
    return s


def summary_table(rows) -> str:
    def f(x, fmt='+.1f'):
        return '' if x is None or not np.isfinite(x) else format(x, fmt)

    out = [
        '| bag | container | state | target mm | final error mm | final error mL | '
        'mean H_a error mm | vs |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        out.append(
            f'| {r["bag"]} | {r["container"]} | {r["state"]} | {f(r["target_mm"], ".0f")} | '
            f'{f(r.get("final_error_mm"))} | {f(r.get("final_error_ml"))} | '
            f'{f(r.get("mean_abs_error_mm"), ".2f")} | {r["reference"]} |'
        )
    out += [
        '',
        '| container | pours | mean abs final error mm (DONE pours) | mean H_a error mm |',
        '|---|---|---|---|',
    ]
    for name in sorted({r['container'] for r in rows}):
        rs = [r for r in rows if r['container'] == name]
        # (an aborted pour stopped where it failed, not at its target)
        fe = [abs(r['final_error_mm']) for r in rs
              if r['state'] == 'DONE' and np.isfinite(r.get('final_error_mm', np.nan))]
        he = [
            r['mean_abs_error_mm'] for r in rs if np.isfinite(r.get('mean_abs_error_mm', np.nan))
        ]
        out.append(
            f'| {name} | {len(rs)} | {f(np.mean(fe) if fe else np.nan, ".2f")} | '
            f'{f(np.mean(he) if he else np.nan, ".2f")} |'
        )
    notes = [f'{r["bag"]} {r["note"]}' for r in rows if 'note' in r]
    return '\n'.join(out + ([''] + notes if notes else []))


def report(bags, out=None, summary=False, containers_file=None):
    containers = load_containers(containers_file or default_containers_file())
    if not summary:
        s = plot_pour(load_pour(bags[0]), containers, out)
        return s
    return summary_table([pour_summary(load_pour(b), containers) for b in bags])
