# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The synthetic bars on evaluate.py's held-out set, by the batch path.

evaluate.py streams each clip frame by frame through ModelReadout; the batch
torch forward plus real_score.readout gives the same readings (see
real_score.check_streaming) in a fraction of the time. Bars: held-out MAE
<= 1.0 mm and >= 95 % within 2 mm for H_a 10-150 mm (scored from 0.5 s after
the pour becomes audible), no reading on non-pour sound >= 99 %.
"""

import argparse
import json

import numpy as np
import torch

from . import real_score
from .evaluate import accuracy_stats
from .evaluate import PAPER_RANGE_MM
from .evaluate import scored_mask
from .evaluate import test_sets
from ..core.help_format import HelpFormatter
from ..core.model import load_model


def _readings(model, frames, radius):
    ha, p = real_score.network_outputs(model, frames, radius)
    return real_score.readout(model, ha, p)


def check(model, sets=None) -> dict:
    sets = sets or test_sets()
    err, truth, per = [], [], {}
    for name, ss in sets.items():
        if not name.startswith('acc/'):
            continue
        e_c, t_c = [], []
        for i in range(len(ss)):
            frames, air, pouring = ss.example(i)
            mask = scored_mask(pouring)
            r = _readings(model, frames, float(ss.radii[i]))
            e_c.append((r - air)[mask])
            t_c.append(air[mask])
        per[name.split('/', 1)[1]] = _stats(np.concatenate(e_c), np.concatenate(t_c))
        err += e_c
        truth += t_c
    out = _stats(np.concatenate(err), np.concatenate(truth))
    nop = sets['nopour']
    silent = np.concatenate(
        [_readings(model, nop.example(i)[0], float('nan')) for i in range(len(nop))]
    )
    out['no_reading_on_non_pour'] = float(np.isnan(silent).mean())
    out['per_container'] = per
    return out


def _stats(err, truth):
    """Return evaluate's figures, and how often a pour in its range got no reading."""
    in_range = (truth >= PAPER_RANGE_MM[0]) & (truth <= PAPER_RANGE_MM[1])
    out = accuracy_stats(err, truth)
    del out['frames']
    out['no_reading_during_pour'] = (
        float(np.isnan(err[in_range]).mean()) if in_range.any() else None
    )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split('\n\n')[0], formatter_class=HelpFormatter
    )
    ap.add_argument('models', nargs='+')
    ap.add_argument('--json')
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    sets = test_sets()
    res = {}
    for path in args.models:
        r = res[path] = check(load_model(path), sets)
        print(f"{path}: MAE {r['mae_mm']:.3f} mm, within 2 mm {100 * r['within_2mm']:.1f} %, "
              f"tall MAE {r['tall_mae_mm']:.2f} mm, no reading on non-pour "
              f"{100 * r['no_reading_on_non_pour']:.2f} %, no reading during pour "
              f"{100 * r['no_reading_during_pour']:.2f} %", flush=True)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(res, f, indent=1)


if __name__ == '__main__':
    main()
