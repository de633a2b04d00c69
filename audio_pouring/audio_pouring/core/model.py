# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
PouringNet (Liang et al. 2019) and the paper's baselines, plus streaming.

Network: input normalisation (the training set's per-bin dB mean/std, stored
in the model) -> encoder (1-layer LSTM or GRU 257 -> 256, or for AudioFC a
per-frame FC+BN+ReLU) -> height predictor (FC + BatchNorm + ReLU, linear out).
The output layer has two units: H_a, and a "pour audible" logit. The second is
our addition: it is how the estimator says "no reading" on silence, room noise,
speech or a pour that has ended, instead of inventing a number (the paper's
model says -5 mm on silence).

Our second addition: the encoder also gets the container's mouth radius when
it is known (the scaled radius and a "known" flag): the sound measures the
effective column H_a + 0.62 R. With the flag at 0 the model guesses R itself.

The batch forward (torch) is for training and evaluation; `StreamingModel` is
the per-hop path in numpy, BatchNorm folded in (torch's per-op dispatch would
cost more than one step's maths). Tests hold the two equal.
`PouringEnsemble` averages several PouringNets trained from different seeds.
"""

from dataclasses import replace

import numpy as np
from scipy.special import expit
import torch
from torch import nn

from .dsp import DspConfig
from .model_config import model_file
from .model_config import ModelConfig
from .model_config import ModelConfigError


class PouringNet(nn.Module):
    """AudioLSTM (PouringNet), AudioGRU or AudioFC, by config.kind."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        n_bins = cfg.dsp.n_bins
        n_in = n_bins + 2
        mean = torch.tensor(cfg.norm_mean or [0.0] * n_bins, dtype=torch.float32)
        std = torch.tensor(cfg.norm_std or [1.0] * n_bins, dtype=torch.float32)
        self.register_buffer('norm_mean', mean)
        self.register_buffer('norm_std', std)
        if cfg.kind == 'lstm':
            self.encoder = nn.LSTM(n_in, cfg.hidden, batch_first=True)
        elif cfg.kind == 'gru':
            self.encoder = nn.GRU(n_in, cfg.hidden, batch_first=True)
        else:
            self.encoder = nn.Sequential(
                nn.Linear(n_in, cfg.hidden), nn.BatchNorm1d(cfg.hidden), nn.ReLU()
            )
        self.fc = nn.Linear(cfg.hidden, cfg.head_hidden)
        self.bn = nn.BatchNorm1d(cfg.head_hidden)
        self.out = nn.Linear(cfg.head_hidden, 2)

    def forward(self, frames_db: torch.Tensor, mouth_radius=None) -> torch.Tensor:
        """
        (batch, time, bins) dB -> (batch, time, 2): normalised H_a, presence logit.

        mouth_radius: (batch,) metres, nan where unknown; None: unknown for all.
        """
        b, t, _ = frames_db.shape
        x = (frames_db - self.norm_mean) / self.norm_std
        cond = radius_features(
            self.cfg, mouth_radius if mouth_radius is not None else torch.full((b,), float('nan'))
        )
        x = torch.cat([x, cond[:, None, :].expand(b, t, 2).to(x.dtype)], dim=2)
        if self.cfg.kind == 'fc':
            enc = self.encoder[2](self.encoder[1](self.encoder[0](x).reshape(b * t, -1)))
        else:
            enc, _ = self.encoder(x)
            enc = enc.reshape(b * t, -1)
        y = self.out(torch.relu(self.bn(self.fc(enc))))
        return y.reshape(b, t, 2)

    def to_mm(self, y: torch.Tensor) -> torch.Tensor:
        return y[..., 0] * self.cfg.ha_scale_mm + self.cfg.ha_offset_mm


def radius_features(cfg: ModelConfig, mouth_radius):
    """(batch,) radii (nan = unknown) -> (batch, 2): scaled radius, known flag."""
    r = torch.as_tensor(mouth_radius, dtype=torch.float32).reshape(-1)
    known = torch.isfinite(r)
    scaled = torch.where(known, (r - cfg.radius_ref_m) / cfg.radius_scale_m, torch.zeros_like(r))
    return torch.stack([scaled, known.float()], dim=1)


class PouringEnsemble(nn.Module):
    """
    PouringNets of one config trained from different seeds, read as their mean.

    Each member's error is partly its own, so their mean is more accurate than any one.
    The output is the mean H_a and the mean P(pour audible), as a logit: an ensemble drops
    in wherever a PouringNet goes.
    """

    def __init__(self, members):
        super().__init__()
        if not members:
            raise ModelConfigError('an ensemble needs at least one member')
        self.members = nn.ModuleList(members)
        self.cfg = members[0].cfg

    def forward(self, frames_db: torch.Tensor, mouth_radius=None) -> torch.Tensor:
        ys = torch.stack([m(frames_db, mouth_radius) for m in self.members])
        presence = torch.sigmoid(ys[..., 1]).mean(0)
        return torch.stack([ys[..., 0].mean(0), torch.logit(presence, eps=1e-7)], dim=-1)

    to_mm = PouringNet.to_mm


def members_of(model) -> list:
    """Return the PouringNets in a model: itself, or an ensemble's members."""
    return list(model.members) if isinstance(model, PouringEnsemble) else [model]


def ensemble(models, trained: dict = None) -> PouringEnsemble:
    """Combine models of one config (all but their provenance); members take its config."""
    nets = [net for m in models for net in members_of(m)]
    provenance = [
        t
        for m in models
        for t in (m.cfg.trained['members'] if isinstance(m, PouringEnsemble) else [m.cfg.trained])
    ]
    first = {**nets[0].cfg.to_dict(), 'trained': {}}
    for net in nets[1:]:
        other = {**net.cfg.to_dict(), 'trained': {}}
        diff = sorted(k for k in first if first[k] != other[k])
        if diff:
            raise ModelConfigError(
                f'ensemble members must share their config; they differ in {diff}'
            )
    cfg = replace(nets[0].cfg, trained={**(trained or {}), 'members': provenance})
    for net in nets:
        net.cfg = cfg
    return PouringEnsemble(nets).eval()


def save_model(model, path) -> None:
    blob = {'config': model.cfg.to_dict(), 'state_dict': model.state_dict()}
    if isinstance(model, PouringEnsemble):
        blob['members'] = len(model.members)
    torch.save(blob, str(path))


def load_model(path, dsp: DspConfig = None):
    """
    Load a model file (a PouringNet or a PouringEnsemble).

    A model trained for a different DSP than `dsp` is refused.
    """
    path = model_file(path)
    try:
        blob = torch.load(str(path), map_location='cpu', weights_only=True)
        cfg = ModelConfig.from_dict(blob['config'])
        n_members = int(blob.get('members', 0))
    except ModelConfigError:
        raise
    except Exception as exc:  # a truncated file, a pickled module, a foreign format
        raise ModelConfigError(f'{path} is not an audio_pouring model file: {exc}') from exc
    if dsp is not None and dsp != cfg.dsp:
        raise ModelConfigError(
            f'{path} was trained on spectrograms {cfg.dsp}, but the running DSP is {dsp}; '
            'retrain the model or configure the DSP to match'
        )
    if n_members:
        model = PouringEnsemble([PouringNet(cfg) for _ in range(n_members)])
    else:
        model = PouringNet(cfg)
    model.load_state_dict(blob['state_dict'])
    model.eval()
    return model


def _fold_bn(linear: nn.Linear, bn: nn.BatchNorm1d):
    scale = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach().double().numpy()
    w = linear.weight.detach().double().numpy() * scale[:, None]
    b = (
        linear.bias.detach().double().numpy() - bn.running_mean.detach().double().numpy()
    ) * scale + bn.bias.detach().double().numpy()
    return w.astype(np.float32), b.astype(np.float32)


_sigmoid = expit  # overflow-free for large |x|


class _NetStream:
    """One PouringNet's streaming step: (output unit 0, presence logit) per frame."""

    def __init__(self, model: PouringNet):
        cfg = self.cfg = model.cfg
        model = model.eval()
        self._mean = model.norm_mean.numpy().astype(np.float32)
        self._inv_std = (1.0 / model.norm_std.numpy()).astype(np.float32)
        enc = model.encoder
        if cfg.kind == 'fc':
            self._w_enc, self._b_enc = _fold_bn(enc[0], enc[1])
        else:
            w_ih = enc.weight_ih_l0.detach().numpy()
            w_hh = enc.weight_hh_l0.detach().numpy()
            self._b_ih = enc.bias_ih_l0.detach().numpy().astype(np.float32)
            self._b_hh = enc.bias_hh_l0.detach().numpy().astype(np.float32)
            self._w_ih = np.ascontiguousarray(w_ih, np.float32)
            self._w_hh = np.ascontiguousarray(w_hh, np.float32)
            if cfg.kind == 'lstm':
                # One matrix on [x, h]: a single BLAS call per step.
                self._w_cat = np.ascontiguousarray(np.hstack([w_ih, w_hh]), np.float32)
                self._b_cat = self._b_ih + self._b_hh
        self._w_fc, self._b_fc = _fold_bn(model.fc, model.bn)
        self._w_out = model.out.weight.detach().numpy().astype(np.float32)
        self._b_out = model.out.bias.detach().numpy().astype(np.float32)
        self.cond = None  # the radius features; StreamingModel.set_mouth_radius sets them
        self.reset()

    def reset(self) -> None:
        n = self.cfg.hidden
        self._h = np.zeros(n, np.float32)
        self._c = np.zeros(n, np.float32)
        self._xh = np.zeros(self.cfg.dsp.n_bins + 2 + n, np.float32)

    def step(self, frame_db: np.ndarray):
        n_bins = self.cfg.dsp.n_bins
        x = np.empty(n_bins + 2, np.float32)
        x[:n_bins] = (np.asarray(frame_db, np.float32) - self._mean) * self._inv_std
        x[n_bins:] = self.cond
        n = self.cfg.hidden
        if self.cfg.kind == 'lstm':
            self._xh[:-n] = x
            self._xh[-n:] = self._h
            g = self._w_cat @ self._xh + self._b_cat
            i, f, gg, o = (
                _sigmoid(g[:n]),
                _sigmoid(g[n:2 * n]),
                np.tanh(g[2 * n:3 * n]),
                _sigmoid(g[3 * n:]),
            )
            self._c = f * self._c + i * gg
            self._h = o * np.tanh(self._c)
            enc = self._h
        elif self.cfg.kind == 'gru':
            gi = self._w_ih @ x + self._b_ih
            gh = self._w_hh @ self._h + self._b_hh
            r = _sigmoid(gi[:n] + gh[:n])
            z = _sigmoid(gi[n:2 * n] + gh[n:2 * n])
            cand = np.tanh(gi[2 * n:] + r * gh[2 * n:])
            self._h = (1 - z) * cand + z * self._h
            enc = self._h
        else:
            enc = np.maximum(self._w_enc @ x + self._b_enc, 0)
        hid = np.maximum(self._w_fc @ enc + self._b_fc, 0)
        return self._w_out @ hid + self._b_out


class StreamingModel:
    """
    One spectrogram frame in, (H_a mm, presence probability) out; state kept.

    For an ensemble, each member steps on its own (faster here than one batched product)
    and the outputs are averaged as PouringEnsemble.forward does.
    """

    def __init__(self, model, mouth_radius_m=None):
        self.cfg = model.cfg
        self._nets = [_NetStream(net) for net in members_of(model)]
        self.variance_mm2 = 0.0
        self.set_mouth_radius(mouth_radius_m)

    @property
    def n_members(self) -> int:
        return len(self._nets)

    def set_mouth_radius(self, mouth_radius_m=None) -> None:
        """Set the target container's mouth radius (m), or None when unknown."""
        r = float('nan') if mouth_radius_m is None else float(mouth_radius_m)
        cond = radius_features(self.cfg, [r]).numpy()[0]
        for net in self._nets:
            net.cond = cond

    def reset(self) -> None:
        for net in self._nets:
            net.reset()

    def step(self, frame_db: np.ndarray):
        """
        Return (H_a mm, presence) of one frame; `variance_mm2` holds the members' spread.

        variance_mm2: the sample variance of the members' H_a (mm^2); 0.0 for one
        model, which has no spread to give (a Range's 0 variance: unknown).
        """
        frame_db = np.asarray(frame_db, np.float32)
        ys = [net.step(frame_db) for net in self._nets]
        y0 = sum(y[0] for y in ys) / len(ys)
        presence = sum(_sigmoid(y[1]) for y in ys) / len(ys)
        if len(ys) > 1:
            spread = sum((float(y[0]) - y0) ** 2 for y in ys) / (len(ys) - 1)
            self.variance_mm2 = spread * self.cfg.ha_scale_mm ** 2
        return float(y0 * self.cfg.ha_scale_mm + self.cfg.ha_offset_mm), float(presence)
