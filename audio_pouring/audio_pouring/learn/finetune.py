# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Fine-tuning on a user's own recorded pours (`audio-pouring train --bags`).

Each pour_recorder_node bag becomes one training example: its frames
recomputed from the recorded audio, H_a labelled from the scale through the
container (bags.recorded_pour.scale_labels), "pour audible" where the scale rises. The
shipped model is trained further on windows of these (optionally mixed with
the synthetic set), with the same loss as train.py and a lower learning
rate; a held-out part of the bags scores it before and after. Scoring is
against the scale labels, and against the simulator's truth when the bag has
it (`evaluate --bags`).
"""

from dataclasses import replace
import datetime
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .train import GAIN_AUG_DB
from .train import loss_fn
from .train import WINDOW
from .train import WindowSampler
from ..bags.recorded_pour import load_pour
from ..bags.recorded_pour import pouring_frames
from ..bags.recorded_pour import scale_labels
from ..bags.recorded_pour import SCALE_NOISE_G
from ..core.containers import load_containers
from ..core.containers import unknown_container
from ..core.model import load_model
from ..core.model import members_of
from ..core.model import save_model
from ..resources import default_containers_file

BAG_WINDOW = 2 * WINDOW  # 8 s: a recording's silence before the pour, and the pour
# The synthetic clips mixed in (--synthetic): the first of the training seeds.
# Enough to keep the model from forgetting the simulator's other containers,
# and built in ~2 min where the full 3000-clip training set takes ~12.
SYNTHETIC_CLIPS = 400


def bag_example(pour, container):
    """Frames, H_a labels (mm), 'pour audible' mask and mouth radius of one recorded pour."""
    if len(pour.scale[0]) < 2:
        raise ValueError(f'{pour.path}: no scale readings (scale/weight or scale/wrench) to label')
    ha = scale_labels(pour, container) * 1e3
    pour_mask = pouring_frames(pour) & np.isfinite(ha)
    t, grams = pour.scale
    if not pour_mask.any() and grams[-1] < grams[0] - SCALE_NOISE_G:
        # read as a pour into a scale that never rose, it would teach that nothing
        # pours (a pour that poured nothing, an early abort, is such an example)
        raise ValueError(
            f'{pour.path}: the scale falls from {grams[0]:.0f} to {grams[-1]:.0f} g: a '
            'force sensor that reads the load as negative?'
        )
    return pour.frames.astype(np.float32), np.nan_to_num(ha), pour_mask, container.mouth_radius


def _container_of(pour, containers, name=None):
    given = name
    name = name or pour.container
    reason = unknown_container(containers, name) if name else f'{pour.path}: no container'
    if reason:
        raise ValueError(reason if given else f'{reason} (pass --container)')
    return containers[name]


@torch.no_grad()
def score(model, pours, containers, container=None):
    """
    Mean |H_a error| (mm) over the pouring frames, against the scale and the truth.

    A bag with nothing poured has a row that says it was skipped, and no figure.
    """
    model.eval()
    per_bag = []
    for pour in pours:
        c = _container_of(pour, containers, container)
        x, ha, mask, radius = bag_example(pour, c)
        if not mask.any():  # no level to score
            per_bag.append({'bag': pour.path.name, 'skipped': 'no pouring frame with a scale'})
            continue
        y = model(torch.from_numpy(x)[None], torch.tensor([radius]))[0]
        pred = model.to_mm(y).numpy()
        row = {'bag': pour.path.name, 'vs_scale_mm': float(np.mean(np.abs(pred - ha)[mask]))}
        if len(pour.truth[0]):
            truth = pour.at_frames(pour.truth) * 1e3
            ok = mask & np.isfinite(truth)
            row['vs_truth_mm'] = float(np.mean(np.abs(pred - truth)[ok]))
        per_bag.append(row)
    mean = {
        k: float(np.mean([r[k] for r in per_bag if k in r]))
        for k in ('vs_scale_mm', 'vs_truth_mm')
        if any(k in r for r in per_bag)
    }
    return mean, per_bag


class BagSampler:
    """
    Windows of recorded pours, with the gain shift of train.py.

    Half start at the beginning of the recording, as in train.py: the model
    runs from there in the node, and must lock on from silence.
    """

    def __init__(self, examples, db_floor, rng):
        self.examples, self.db_floor, self.rng = examples, db_floor, rng

    def batch(self, size, window=BAG_WINDOW):
        bins = self.examples[0][0].shape[1]
        x = np.full((size, window, bins), self.db_floor, np.float32)
        ha = np.zeros((size, window), np.float32)
        pour = np.zeros((size, window), bool)
        radius = np.zeros(size, np.float32)
        for j in range(size):
            fx, fha, fpour, r = self.examples[self.rng.integers(len(self.examples))]
            n = len(fx)
            from_start = n <= window or self.rng.random() < 0.5
            start = 0 if from_start else self.rng.integers(0, n - window)
            m = min(window, n - start)
            gain = self.rng.uniform(*GAIN_AUG_DB)
            x[j, :m] = np.maximum(fx[start:start + m] + gain, self.db_floor)
            ha[j, :m], pour[j, :m], radius[j] = fha[start:start + m], fpour[start:start + m], r
        return tuple(map(torch.from_numpy, (x, ha, pour, radius)))


def _resolved(bag) -> Path:
    return Path(bag).expanduser().resolve()


def _settings_refusal(n_bags, held_out, hold_out_every, steps, batch, synthetic):
    if held_out is not None and hold_out_every is not None:
        return 'held_out and hold_out_every: give one of them (each says what is scored)'
    if held_out is not None and not held_out:
        return 'held_out is empty: no bag to score on'
    if hold_out_every is not None and not 2 <= hold_out_every <= n_bags:
        return (
            f'hold_out_every {hold_out_every}: every n-th of the {n_bags} bags is held out, '
            f'so n must be 2 to {n_bags}'
        )
    if steps < 1 or batch < 1:
        return f'steps {steps}, batch {batch}: each must be at least 1'
    if not 0.0 <= synthetic < 1.0 or batch - int(round(batch * synthetic)) < 1:
        return (
            f'synthetic {synthetic:g}: the share of each batch from the simulator, 0 to '
            f'below 1, leaving at least one of the batch of {batch} to the bags'
        )
    return None


def finetune(
    init,
    bags,
    out,
    held_out=None,
    hold_out_every=None,
    steps=400,
    batch=16,
    lr=3e-4,
    synthetic=0.0,
    synthetic_clips=SYNTHETIC_CLIPS,
    cache_dir=None,
    container=None,
    seed=0,
    log=print,
):
    """
    Fine-tune the model at `init` on recorded bags; returns the before/after scores.

    held_out: bags to score on; hold_out_every: score on every n-th of `bags` instead
    (neither: the last quarter of `bags`); held-out bags are not trained on.
    synthetic: the share of each batch drawn from the first `synthetic_clips` clips
    of the synthetic training set.
    """
    reason = _settings_refusal(len(bags), held_out, hold_out_every, steps, batch, synthetic)
    if reason:
        raise ValueError(reason)  # before minutes of loading bags and simulating clips
    torch.manual_seed(seed)
    torch.set_flush_denormal(True)
    rng = np.random.default_rng(seed)
    containers = load_containers(default_containers_file())
    if held_out is not None:
        scored = {_resolved(b) for b in held_out}
        bags = [b for b in bags if _resolved(b) not in scored]
    pours = [load_pour(b) for b in bags]
    if held_out is not None:
        test = [load_pour(b) for b in held_out]
    elif hold_out_every is not None:
        n = hold_out_every
        test = pours[n - 1::n]
        pours = [p for i, p in enumerate(pours) if i % n != n - 1]
    else:
        k = max(1, len(pours) // 4)
        pours, test = pours[:-k], pours[-k:]
    if not pours:
        raise ValueError('no bags left to train on')
    model = load_model(init)
    before, _ = score(model, test, containers, container)
    log(f'before: {len(test)} held-out pours, mean |H_a error| {before}')
    examples = [bag_example(p, _container_of(p, containers, container)) for p in pours]
    db_floor = model.cfg.dsp.db_floor
    bag_sampler = BagSampler(examples, db_floor, rng)
    syn_sampler = None
    n_syn = int(round(batch * synthetic))
    if n_syn:
        from .datacache import cached
        from .train import TRAIN_SEEDS

        seeds = TRAIN_SEEDS[:synthetic_clips]
        kw = {} if cache_dir is None else {'cache_dir': cache_dir}
        syn_sampler = WindowSampler(cached('train', seeds, **kw), model.cfg.dsp, rng)
    model.train()
    for m in model.modules():
        if isinstance(m, nn.BatchNorm1d):
            # Keep the running statistics of the synthetic training set: batches of a few
            # windows of one user's bags (silence and padding included) replace them
            # within tens of steps, and 60 steps on one bag then scored 1.0-3.5 mm on
            # that very bag where frozen statistics give 0.5-0.7 mm.
            m.eval()
    nets = members_of(model)  # an ensemble's members each learn on their own loss, as trained
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-5)
    for _ in tqdm(range(steps), desc='fine-tune', mininterval=2.0):
        parts = [bag_sampler.batch(batch - n_syn)]
        if syn_sampler:
            parts.append(syn_sampler.batch(n_syn, BAG_WINDOW))
        x, ha, pour, radius = (torch.cat(t) for t in zip(*parts))
        loss = sum(loss_fn(net, x, ha, pour, radius)[0] for net in nets) / len(nets)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    after, per_bag = score(model, test, containers, container)
    log(f'after: mean |H_a error| {after}')
    model.cfg = replace(
        model.cfg,
        trained={
            **(model.cfg.trained or {}),
            'fine_tuned': {
                'from': str(init),
                'bags': len(pours),
                'held_out': len(test),
                'steps': steps,
                'synthetic_share': synthetic,
                'synthetic_clips': synthetic_clips if n_syn else 0,
                'date': datetime.date.today().isoformat(),
                'held_out_before': before,
                'held_out_after': after,
            },
        },
    )
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_model(model.eval(), out)
    log(f'saved {out}')
    return {'before': before, 'after': after, 'held_out': per_bag}
