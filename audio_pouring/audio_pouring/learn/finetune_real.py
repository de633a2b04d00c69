# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Fine-tune PouringNet on real SoW pours (weak label) mixed with simulated ones.

The real label is weak: a person pours (flow only roughly constant), "full"
is by eye, the geometry is approximate. So on real windows the H_a loss is a
Huber loss (quadratic to 10 mm, linear beyond: a label off by 15 mm pulls no
harder than one off by 10) whose weight falls from 1 in the middle of the
pour to END_WEIGHT at its two ends, where the label is least sure; frames in
the lead digital silence carry no H_a loss and a presence target of 0 (there
is no sound), every other frame a presence target of 1 (the clip is trimmed
to the pour). The monotone-fall penalty (train.py's) holds on both.
Simulated windows keep train.py's loss (MSE, presence BCE, monotone term),
so the synthetic task is not forgotten. Each member of an ensemble is tuned
on the same batches.

Real windows are longer than train.py's 4 s (REAL_WINDOW frames, 8 s), and
half of them start at the clip's start: the shipped model's error grows late
in a pour, which 4 s windows from a fresh state never show it.
"""

import argparse
from dataclasses import replace
import datetime
import json
from pathlib import Path
import time

import numpy as np
import torch
from torch import nn

from . import real_score
from . import sow
from .datacache import cached
from .datacache import concatenate
from .train import MONO_WEIGHT
from .train import RADIUS_KNOWN
from ..core.dsp import DspConfig
from ..core.dsp import frame_end_s
from ..core.help_format import HelpFormatter
from ..core.model import ensemble
from ..core.model import load_model
from ..core.model import members_of
from ..core.model import save_model

REAL_WINDOW = 500
SIM_WINDOW = 251
REAL_MONO_WEIGHT = 0.05
END_WEIGHT = 0.3
END_SPAN = 0.15  # of the pour, over which the weight ramps from END_WEIGHT to 1
HUBER_DELTA = 1.0  # normalised units (ha_scale_mm = 10 mm)
# dB added to each window, real and simulated: to +20 where training's +10 left a real
# pour heard 6-10 dB louder than the clips with fewer readings (docs/decisions.md)
GAIN_DB = (-24.0, 20.0)


def train_mix():
    """Return the simulated pours mixed in: train.py's training, tilting and dribble seeds."""
    return concatenate(
        [
            cached('train', range(0, 500)),
            cached('tilting', range(700000, 700080), tilting=True),
            cached('dribble', range(800000, 800080), dribble=True),
        ]
    )


def fold_split(clips, n_folds=3) -> dict:
    """
    {container: fold}, balanced by clip count and by glass / plastic.

    Glass containers (most of the hard ones) are dealt first, largest first,
    to the fold with fewest glass clips; then the others to the fold with
    fewest clips. Without the first pass one fold held all the glass.
    """
    counts, glass = {}, {}
    for c in clips:
        counts[c.container] = counts.get(c.container, 0) + 1
        glass[c.container] = c.material == 'glass'
    load, gload, out = [0] * n_folds, [0] * n_folds, {}
    for is_glass in (True, False):
        names = [k for k in counts if glass[k] == is_glass]
        for name in sorted(names, key=lambda k: (-counts[k], k)):
            key = (lambda i: (gload[i], load[i], i)) if is_glass else (lambda i: (load[i], i))
            f = min(range(n_folds), key=key)
            out[name] = f
            load[f] += counts[name]
            gload[f] += counts[name] if is_glass else 0
    return out


def _start(rng, n, window):
    """Pick a window's first frame: the clip's start half the time, else anywhere."""
    return 0 if (rng.random() < 0.5 or n <= window) else rng.integers(0, n - window)


class RealWindows:
    """Windows of real clips: frames, label, H_a weight, presence target."""

    def __init__(self, clips, frames: dict, rng):
        self.rng = rng
        self.items = []
        for c in clips:
            f = frames[c.item]
            t = frame_end_s(np.arange(len(f)), DspConfig())
            frac = np.clip(t / c.label_duration_s, 0.0, 1.0)
            label = c.air_column_m(t) * 1000.0
            present = t >= c.lead_silence_s
            edge = np.minimum(frac, 1.0 - frac)
            w = END_WEIGHT + (1 - END_WEIGHT) * np.clip(edge / END_SPAN, 0.0, 1.0)
            w = np.where(present, w, 0.0)
            self.items.append(
                (f, label.astype(np.float32), w.astype(np.float32), present, c.mouth_radius_m)
            )

    def batch(self, size, window=REAL_WINDOW, floor_db=-120.0):
        bins = self.items[0][0].shape[1]
        x = np.full((size, window, bins), floor_db, np.float32)
        ha = np.zeros((size, window), np.float32)
        w = np.zeros((size, window), np.float32)
        pres = np.zeros((size, window), np.float32)
        valid = np.zeros((size, window), np.float32)
        radius = np.zeros(size, np.float32)
        for j in range(size):
            f, label, wt, present, r = self.items[self.rng.integers(len(self.items))]
            n = len(f)
            start = _start(self.rng, n, window)
            m = min(window, n - start)
            sl = slice(start, start + m)
            gain = self.rng.uniform(*GAIN_DB)
            x[j, :m] = np.maximum(f[sl] + gain, floor_db)
            ha[j, :m], w[j, :m], pres[j, :m], valid[j, :m] = label[sl], wt[sl], present[sl], 1.0
            radius[j] = r
        return tuple(map(torch.from_numpy, (x, ha, w, pres, valid, radius)))


class SimWindows:
    """train.py's WindowSampler, on a SimSet."""

    def __init__(self, ss, rng, radius_known=RADIUS_KNOWN):
        self.ss, self.rng, self.radius_known = ss, rng, radius_known

    def batch(self, size, window=SIM_WINDOW, floor_db=-120.0):
        ss = self.ss
        bins = ss.frames.shape[1]
        x = np.full((size, window, bins), floor_db, np.float32)
        ha = np.zeros((size, window), np.float32)
        pour = np.zeros((size, window), np.float32)
        radius = np.full(size, np.nan, np.float32)
        for j in range(size):
            i = self.rng.integers(len(ss))
            if self.rng.random() < self.radius_known:
                r = ss.radii[i]
                radius[j] = r if np.isfinite(r) else self.rng.uniform(0.012, 0.05)
            a, b = ss.offsets[i], ss.offsets[i + 1]
            n = b - a
            start = _start(self.rng, n, window)
            m = min(window, n - start)
            sl = slice(a + start, a + start + m)
            gain = self.rng.uniform(*GAIN_DB)
            x[j, :m] = np.maximum(ss.frames[sl].astype(np.float32) + gain, floor_db)
            ha[j, :m] = np.nan_to_num(ss.air_mm[sl])
            pour[j, :m] = ss.pouring[sl]
        return tuple(map(torch.from_numpy, (x, ha, pour, radius)))


def _mono(y0, mask):
    """Penalise H_a rising: the level only falls while pouring."""
    both = mask[:, 1:] * mask[:, :-1]
    d = y0[:, 1:] - y0[:, :-1]
    return (torch.relu(d) * both).sum(1).mean()


def _target(net, ha_mm):
    return (ha_mm - net.cfg.ha_offset_mm) / net.cfg.ha_scale_mm


def sim_loss(net, x, ha_mm, pour, radius):
    y = net(x, radius)
    target = torch.nan_to_num(_target(net, ha_mm))
    mse = ((y[..., 0] - target) ** 2 * pour).sum() / pour.sum().clamp(min=1)
    bce = nn.functional.binary_cross_entropy_with_logits(y[..., 1], pour)
    return mse + MONO_WEIGHT * _mono(y[..., 0], pour) + bce, mse.item()


def real_loss(net, x, ha_mm, w, pres, valid, radius):
    y = net(x, radius)
    cfg = net.cfg
    target = _target(net, ha_mm)
    hub = nn.functional.huber_loss(y[..., 0], target, reduction='none', delta=HUBER_DELTA)
    ha_loss = (hub * w).sum() / w.sum().clamp(min=1)
    bce = (
        nn.functional.binary_cross_entropy_with_logits(y[..., 1], pres, reduction='none') * valid
    ).sum() / valid.sum().clamp(min=1)
    mono = _mono(y[..., 0], pres * valid)
    mae = ((y[..., 0] - target).abs() * w).sum() / w.sum().clamp(min=1)
    return ha_loss + REAL_MONO_WEIGHT * mono + bce, mae.item() * cfg.ha_scale_mm


def _train_mode(net):
    """
    Train mode with BatchNorm frozen at its running statistics.

    In train mode the head's BatchNorm normalises by the batch's own
    statistics, and on a 12-window batch that alone moved the shipped model's
    simulated RMSE from 3.0 to 28.6 mm (and real windows' from 52 to 67 mm):
    fine-tuning through it would fit a model that eval mode never runs.
    """
    net.train()
    net.bn.eval()


def finetune(init, clips, frames, sim, steps, out=None, lr=2e-4, real_batch=8, sim_batch=16,
             seed=0, log=print, ckpt_every=200, note='', sim_weight=1.0):
    """Tune init on the clips' windows and sim's; sim_weight: the simulated loss's weight."""
    torch.manual_seed(seed)
    torch.set_flush_denormal(True)
    model = load_model(init)
    init_trained = dict(model.cfg.trained or {})
    nets = members_of(model)
    for n in nets:
        _train_mode(n)
    rng = np.random.default_rng(seed)
    real = RealWindows(clips, frames, rng)
    simw = SimWindows(sim, rng, radius_known=RADIUS_KNOWN)
    opts = [torch.optim.AdamW(n.parameters(), lr=lr, weight_decay=1e-5) for n in nets]
    scheds = [
        torch.optim.lr_scheduler.OneCycleLR(o, max_lr=lr, total_steps=steps, pct_start=0.1)
        for o in opts
    ]
    t0 = time.time()
    hist = []
    for step in range(steps):
        rb, sb = real.batch(real_batch), simw.batch(sim_batch)
        stats = []
        for n, o, s in zip(nets, opts, scheds):
            lr_, r_mae = real_loss(n, *rb)
            ls_, s_mse = sim_loss(n, *sb)
            loss = lr_ + sim_weight * ls_
            o.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(n.parameters(), 1.0)
            o.step()
            s.step()
            stats.append((r_mae, np.sqrt(s_mse) * n.cfg.ha_scale_mm))
        hist.append(np.mean(stats, 0))
        if (step + 1) % 50 == 0:
            h = np.mean(hist[-50:], 0)
            log(f'step {step + 1}/{steps} real wMAE {h[0]:.1f} mm sim rmse {h[1]:.2f} mm '
                f'({time.time() - t0:.0f} s)')
        if out and ((step + 1) % ckpt_every == 0 or step + 1 == steps):
            _save(model, nets, out, init, init_trained, clips, steps, step + 1, t0, lr, note)
    for n in nets:
        n.eval()
    return model


def _save(model, nets, out, init, init_trained, clips, steps, at_step, t0, lr, note):
    for n in nets:
        n.eval()
    trained = {
        'command': f'python -m audio_pouring.learn.finetune_real --init {Path(init).name} '
                   f'--steps {steps} --lr {lr:g} {note}'.strip(),
        'at_step': at_step,
        'date': datetime.date.today().isoformat(),
        'real_clips': len(clips),
        'real_containers': sorted({c.container for c in clips}),
        'real_data': 'Sound of Water (Bagad et al. 2024), train split, weak label',
        'minutes': round((time.time() - t0) / 60, 1),
    }
    trained['init'] = init_trained
    if len(nets) > 1:
        # each member's own provenance is the run's; reset it, or every checkpoint
        # would nest the last one's
        for i, n in enumerate(nets):
            n.cfg = replace(n.cfg, trained={'member': i})
        m = ensemble(nets, trained)
    else:
        m = nets[0]
        m.cfg = replace(m.cfg, trained=trained)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(str(out) + '.tmp')
    save_model(m, tmp)
    tmp.rename(out)
    for n in nets:
        _train_mode(n)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split('\n\n')[0], formatter_class=HelpFormatter
    )
    ap.add_argument('--init', default='models/pouringnet_lstm.pt')
    ap.add_argument('--data', required=True, help='the clips, as ../shared/data/sow_train')
    ap.add_argument('--steps', type=int, default=1200)
    ap.add_argument('--lr', type=float, default=2e-4)
    ap.add_argument('--real-batch', type=int, default=8)
    ap.add_argument('--sim-batch', type=int, default=16)
    ap.add_argument('--folds', type=int, default=3)
    ap.add_argument('--fold', help="comma-separated folds to train ('all': every container)")
    ap.add_argument('--out-dir', default='build/real_folds')
    ap.add_argument('--out', help='model file for --fold all')
    ap.add_argument('--sim-weight', type=float, default=1.0)
    ap.add_argument('--threads', type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    clips = sow.load_clips(args.data)
    frames = real_score.clip_frames(clips)
    sim = train_mix()
    split = fold_split(clips, args.folds)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'folds.json').write_text(json.dumps(
        {'containers': {c: f'fold{f}.pt' for c, f in split.items()}}, indent=1))
    todo = args.fold.split(',') if args.fold else [str(f) for f in range(args.folds)]
    for f in todo:
        if f == 'all':
            train, out = clips, Path(args.out or 'build/pouringnet_real.pt')
        else:
            train = [c for c in clips if split[c.container] != int(f)]
            out = out_dir / f'fold{f}.pt'
        print(f'fold {f}: {len(train)} clips, {len({c.container for c in train})} containers '
              f'-> {out}', flush=True)
        finetune(args.init, train, frames, sim, args.steps, out, lr=args.lr,
                 real_batch=args.real_batch, sim_batch=args.sim_batch,
                 sim_weight=args.sim_weight, log=lambda s: print(s, flush=True),
                 note=f'--fold {f} --real-batch {args.real_batch} --sim-batch {args.sim_batch}'
                 + (f' --sim-weight {args.sim_weight:g}' if args.sim_weight != 1 else ''))


if __name__ == '__main__':
    main()
