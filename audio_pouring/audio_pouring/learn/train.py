# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
`audio-pouring train`: fit PouringNet (or a baseline) on simulated pours.

Loss = MSE(H_a) + 0.01 * sum_t max(0, H_a[t+1] - H_a[t]) (the paper's
monotonicity term, both on the normalised H_a and over frames where the pour
is audible) + BCE of the "pour audible" output on every frame. Windows of 4 s
(251 frames, as the paper's clips) are drawn half from a clip's start (so the
model learns to lock on from silence) and half from anywhere; each window gets
a random gain shift in dB, which is what makes the model gain-invariant, and
is told the container's mouth radius three times in four (core.model).
"""

from dataclasses import replace
import datetime
from pathlib import Path
import time

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .datacache import cached
from .datacache import concatenate
from .datacache import FrameSet
from ..core.dsp import DspConfig
from ..core.model import load_model
from ..core.model import ModelConfig
from ..core.model import PouringNet
from ..core.model import save_model

WINDOW = 251
MONO_WEIGHT = 0.01
GAIN_AUG_DB = (-24.0, 10.0)
RADIUS_KNOWN = 0.75  # fraction of windows that are told the mouth radius
TRAIN_SEEDS = range(0, 3000)
VAL_SEEDS = range(500000, 500200)
DEFAULT_LR = 2e-3
TILTING_SEED0 = 700000  # tilting pours (sim.dataset.tilting_profile) draw seeds from here
DRIBBLE_SEED0 = 800000  # pours with a dribbling end draw seeds from here
# The model's span is where its training pours were heard: outside the middle 99.8 % of
# their labels it heard too few frames to be trusted near the brim (docs/decisions.md)
SPAN_QUANTILES = (0.001, 0.999)


def label_span_mm(air_mm) -> tuple:
    """Return the H_a span (mm, whole) of the training labels between SPAN_QUANTILES."""
    lo, hi = np.quantile(np.asarray(air_mm, float), SPAN_QUANTILES)
    return float(np.floor(lo)), float(np.ceil(hi))


def norm_stats(fs: FrameSet, dsp: DspConfig = DspConfig()):
    """
    Return the per-bin dB mean and std over frames that hold sound.

    Digital silence, a constant at the floor, would only stretch the std.
    """
    x = fs.frames.astype(np.float32)
    x = x[x.max(axis=1) > dsp.db_floor + 10.0]
    return x.mean(0), np.maximum(x.std(0), 1.0)


class WindowSampler:
    def __init__(self, fs: FrameSet, dsp: DspConfig, rng: np.random.Generator):
        self.fs, self.dsp, self.rng = fs, dsp, rng

    def batch(self, size, window=WINDOW):
        bins = self.fs.frames.shape[1]
        x = np.full((size, window, bins), self.dsp.db_floor, np.float32)
        ha = np.zeros((size, window), np.float32)
        pour = np.zeros((size, window), bool)
        radius = np.full(size, np.nan, np.float32)
        for j in range(size):
            i = self.rng.integers(len(self.fs))
            if self.rng.random() < RADIUS_KNOWN:
                r = self.fs.radii[i]
                # no-pour clips get some radius too: "no pour" must not depend on it
                radius[j] = r if np.isfinite(r) else self.rng.uniform(0.012, 0.05)
            a, b = self.fs.offsets[i], self.fs.offsets[i + 1]
            n = b - a
            start = (
                0 if (self.rng.random() < 0.5 or n <= window) else self.rng.integers(0, n - window)
            )
            m = min(window, n - start)
            sl = slice(a + start, a + start + m)
            gain = self.rng.uniform(*GAIN_AUG_DB)
            x[j, :m] = np.maximum(self.fs.frames[sl].astype(np.float32) + gain, self.dsp.db_floor)
            ha[j, :m] = np.nan_to_num(self.fs.air_mm[sl])
            pour[j, :m] = self.fs.pouring[sl]
        return (
            torch.from_numpy(x),
            torch.from_numpy(ha),
            torch.from_numpy(pour),
            torch.from_numpy(radius),
        )


def loss_fn(model: PouringNet, x, ha_mm, pour, radius):
    y = model(x, radius)
    cfg = model.cfg
    target = (ha_mm - cfg.ha_offset_mm) / cfg.ha_scale_mm
    mask = pour.float()
    mse = ((y[..., 0] - target) ** 2 * mask).sum() / mask.sum().clamp(min=1)
    both = mask[:, 1:] * mask[:, :-1]
    mono = (torch.relu(y[:, 1:, 0] - y[:, :-1, 0]) * both).sum(1).mean()
    bce = nn.functional.binary_cross_entropy_with_logits(y[..., 1], mask)
    return mse + MONO_WEIGHT * mono + bce, (mse.item(), mono.item(), bce.item())


@torch.no_grad()
def validate(model: PouringNet, fs: FrameSet, max_examples=200):
    model.eval()
    errs, correct, total = [], 0, 0
    for i in range(min(len(fs), max_examples)):
        x, ha, pour = fs.example(i)
        y = model(torch.from_numpy(x)[None], torch.tensor([fs.radii[i]]))[0]
        pred = model.to_mm(y).numpy()
        present = torch.sigmoid(y[:, 1]).numpy() > model.cfg.presence_threshold
        errs.append(np.abs(pred - ha)[pour])
        correct += int((present == pour).sum())
        total += len(pour)
    model.train()
    e = np.concatenate(errs)
    return float(e.mean()), float((e <= 2.0).mean()), correct / total


def train(
    kind='lstm',
    steps=12000,
    batch=32,
    lr=DEFAULT_LR,
    seed=0,
    out=None,
    threads=2,
    cache_dir=None,
    train_seeds=TRAIN_SEEDS,
    val_seeds=VAL_SEEDS,
    init=None,
    tilting=0,
    dribble=0,
    log=print,
):
    """
    Train a model, or with `init` go on training that model file's network.

    tilting: this many tilting pours (sim.dataset.tilting_profile) join the
    training clips; dribble: this many pours with a dribbling end.
    """
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    # Denormal floats (Adam's tiny second moments, decaying LSTM state) made
    # CPU steps ~3x slower as training went on; flushing them costs nothing.
    torch.set_flush_denormal(True)
    dsp = DspConfig()
    kw = {} if cache_dir is None else {'cache_dir': cache_dir}
    fs = cached('train', train_seeds, **kw)
    val = cached('val', val_seeds, **kw)
    if init:
        model = load_model(init, dsp)
        if not isinstance(model, PouringNet):
            raise ValueError(f'{init} is an ensemble: go on training each member on its own')
        kind, cfg, init_trained = model.cfg.kind, model.cfg, model.cfg.trained
    else:
        mean, std = norm_stats(fs)
        cfg = ModelConfig(
            kind=kind,
            dsp=dsp,
            norm_mean=tuple(map(float, mean)),
            norm_std=tuple(map(float, std)),
            span_mm=label_span_mm(fs.air_mm[fs.pouring]),
        )
        model, init_trained = PouringNet(cfg), None
    if tilting:
        tilt = range(TILTING_SEED0, TILTING_SEED0 + tilting)
        fs = concatenate([fs, cached('train_tilting', tilt, tilting=True, **kw)])
    if dribble:
        drip = range(DRIBBLE_SEED0, DRIBBLE_SEED0 + dribble)
        fs = concatenate([fs, cached('train_dribble', drip, dribble=True, **kw)])
    command = (
        f'audio-pouring train --kind {kind} --steps {steps} --batch {batch} --seed {seed}'
        + (f' --lr {lr:g}' if lr != DEFAULT_LR else '')
        + (f' --tilting {tilting}' if tilting else '')
        + (f' --dribble {dribble}' if dribble else '')
        + (f' --init {Path(init).name}' if init else '')
    )
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=steps, pct_start=max(0.05, 2.0 / steps)
    )
    model.train()
    sampler = WindowSampler(fs, dsp, np.random.default_rng(seed))
    t0 = time.time()
    bar = tqdm(range(steps), desc=f'train {kind}', mininterval=2.0)
    for step in bar:
        loss, (mse, mono, bce) = loss_fn(model, *sampler.batch(batch))
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        if step % 50 == 0:
            bar.set_postfix(rmse_mm=f'{np.sqrt(mse) * cfg.ha_scale_mm:.2f}', bce=f'{bce:.3f}')
        if (step + 1) % 1000 == 0 or step + 1 == steps:
            mae, w2, acc = validate(model, val, 60)
            log(
                f'step {step + 1}: val mae {mae:.2f} mm, within 2 mm {w2:.3f}, '
                f'presence acc {acc:.4f}'
            )
            if out:  # a checkpoint: a long run can be used (and judged) before it ends
                _save(model, out, command, fs, train_seeds, t0, val, init_trained, step + 1)
    return _save(model, out, command, fs, train_seeds, t0, val, init_trained, steps, log)


def _save(model, out, command, fs, train_seeds, t0, val, init_trained, at_step, log=None):
    mae, w2, acc = validate(model, val)
    model.cfg = replace(
        model.cfg,
        trained={
            'command': command,
            **({'init': init_trained} if init_trained else {}),
            'at_step': at_step,
            'date': datetime.date.today().isoformat(),
            'train_clips': len(fs),
            'train_seeds': [train_seeds[0], train_seeds[-1]],
            'minutes': round((time.time() - t0) / 60, 1),
            'val_mae_mm': round(mae, 3),
            'val_within_2mm': round(w2, 4),
            'val_presence_acc': round(acc, 4),
        },
    )
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        save_model(model.eval(), out)
        model.train()
        if log:
            log(f'saved {out}: val mae {mae:.2f} mm, within 2 mm {w2:.3f}, presence acc {acc:.4f}')
    return model.eval()
