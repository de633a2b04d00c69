# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The real-audio score: how the streaming readings track SoW's real pours.

Every clip goes through what the ROS nodes run: core.dsp spectrogram frames
(of 16 kHz audio: SoW's clips are, others are resampled zero-phase first),
the network's H_a and P(pour audible) with the presence gate ("no
reading") and the spike filter of core.estimator.ModelReadout, and the
physics ResonanceTracker. The network is run as one batch torch forward over
the clip, which equals the per-frame StreamingModel to float precision
(`check_streaming`), and is ~10x faster.

Scored frames: from 0.3 s after the audio starts to 0.3 s before it ends,
less the clip's lead digital silence (the pour's audio is missing there, not
quiet). Against the weak label (learn.sow) per clip: coverage (share of
scored frames with a reading), MAE and bias of the readings, start and end
error (mean residual in the first / last second scored), the share of 0.25 s
steps whose reading rises by > 2 mm, and the share of readings above the
container's height + 10 mm. Pooled: the same over all frames, the residual
median and coverage by tenth of the pour, and by container, material, shape
and label kind (a bottle's frustum label is crude).

With folds (a directory with folds.json: {container: model file}), each clip
is read by the model of the fold that held its container out. With a
tracker_weight, the reading scored is the network's fused with the tracker's
(core.estimator.fuse), as inference_node publishes it; the network's own is
scored beside it.
"""

import argparse
from fractions import Fraction
import hashlib
import json
from pathlib import Path
import time
import warnings

import numpy as np
from scipy import signal
import soundfile as sf
import torch
from tqdm import tqdm

from . import sow
from ..core.contracts import sample_refusal
from ..core.dsp import band_limit_warning
from ..core.dsp import DspConfig
from ..core.dsp import frame_end_s
from ..core.dsp import resampling_refusal
from ..core.dsp import spectrogram_db
from ..core.estimator import ModelReadout
from ..core.fusion import fuse
from ..core.fusion import REAL_TRACKER_WEIGHT
from ..core.help_format import HelpFormatter
from ..core.model import load_model
from ..core.physics import ResonanceTracker
from ..core.plausibility import ABOVE_MARGIN_M
from ..core.presence import PresenceGate
from ..core.spikes import SpikeFilter
from ..resources import real_model_path

EDGE_S = 0.3
STEP_S = 0.25
RISE_MM = 2.0
ABOVE_MM = 1e3 * ABOVE_MARGIN_M  # a reading above the container + this is no level
END_S = 1.0  # start / end error: mean residual over this long at each end
AGREE_MM = 5.0  # the network and the tracker within this of each other: they agree
CACHE = Path.home() / '.cache' / 'audio_pouring' / 'sow_frames.npz'


def heard_through(frames: dict, response_db, dsp: DspConfig = DspConfig()) -> dict:
    """Return the clips' dB frames as another microphone would give them: response_db(Hz) added."""
    freqs = np.arange(dsp.n_bins) * dsp.sample_rate / dsp.n_fft
    gain = np.asarray(response_db(freqs), np.float32)
    return {k: np.maximum(f + gain, np.float32(dsp.db_floor)) for k, f in frames.items()}


def _cache_key(clip, dsp: DspConfig) -> str:
    """
    Name a clip's frames by its audio file (path, size, mtime) and the DSP.

    Not by its item id alone: another folder's clip of the same name, a file
    re-encoded in place or another DSP must not be served stale frames.
    """
    try:
        st = clip.path.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f'{clip.item}: no audio at {clip.path}') from None
    text = f'{clip.path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{dsp}'
    return 'f' + hashlib.sha1(text.encode()).hexdigest()[:20]


def _at_rate(clip, x, sr, rate) -> np.ndarray:
    """
    Return the clip's samples at the model's rate.

    Zero-phase (resample_poly), as the SoW clips were made from their videos:
    an offline score keeps the label's time base, with no filter delay.
    """
    if sr == rate:
        return x
    reason = resampling_refusal(sr, rate)
    if reason:
        raise ValueError(f'{clip.item}: {reason}')
    warning = band_limit_warning(sr, rate)
    if warning:
        warnings.warn(f'{clip.item}: {warning}', stacklevel=3)
    ratio = Fraction(rate, sr)
    return signal.resample_poly(x, ratio.numerator, ratio.denominator)


def readable(clips) -> tuple:
    """
    Split clips into those whose audio opens, and {item: why} for the rest.

    A missing or unreadable file loses its clip, with a warning that names it,
    not the whole score (as a row without its geometry, sow.load_clips).
    """
    ok, unread = [], {}
    for c in clips:
        try:
            sf.info(str(c.path))
        except RuntimeError as exc:  # soundfile's: missing, unreadable, not audio
            unread[c.item] = str(exc)
            warnings.warn(f'{c.item} left out: its audio cannot be read ({exc})', stacklevel=2)
        else:
            ok.append(c)
    return ok, unread


def clip_frames(clips, dsp: DspConfig = DspConfig(), cache=CACHE, unread=None) -> dict:
    """
    {item: (T, bins) float32 dB} for every clip, cached (float16) outside the repo.

    A clip whose audio cannot be scored (it stops decoding, holds NaN or integer PCM
    read as float, is shorter than a frame) is left out with a warning that names
    it, and its reason put in `unread`, as readable() does.
    """
    cache = Path(cache) if cache else None
    keys = {c.item: _cache_key(c, dsp) for c in clips}
    have = {}
    if cache and cache.is_file():
        with np.load(cache) as z:
            have = {k: z[k] for k in z.files}
        if all(k in have for k in keys.values()):
            return {item: have[k].astype(np.float32) for item, k in keys.items()}
    out = {}
    for c in clips:
        try:
            frames = _frames_of(c, dsp)
        except ValueError as exc:
            warnings.warn(f'{c.item} left out: {exc}', stacklevel=2)
            if unread is not None:
                unread[c.item] = str(exc)
            continue
        # at the cache's precision, cached or not: a score must not move with a cache miss
        out[c.item] = frames.astype(np.float16).astype(np.float32)
    if cache:
        cache.parent.mkdir(parents=True, exist_ok=True)
        # keep the clips cached before: a subset must not replace the whole set
        fresh = {keys[item]: v.astype(np.float16) for item, v in out.items()}
        np.savez(cache, **{**have, **fresh})
    return out


def _frames_of(clip, dsp: DspConfig) -> np.ndarray:
    """Return a clip's dB frames, or raise a ValueError saying why it cannot be scored."""
    try:
        x, sr = clip.audio()
    except RuntimeError as exc:  # (soundfile's: it stops decoding)
        raise ValueError(f'its audio cannot be read: {exc}') from exc
    reason = sample_refusal(x)  # (as spectrogram_node and `estimate` refuse it)
    if reason:
        raise ValueError(f'its audio cannot be heard: {reason}')
    frames = spectrogram_db(_at_rate(clip, x, sr, dsp.sample_rate), dsp)
    if not len(frames):
        raise ValueError(f'its audio is {len(x) / sr:.3f} s, shorter than one frame')
    return frames


def scored_mask(clip, t: np.ndarray) -> np.ndarray:
    lo = max(EDGE_S, clip.lead_silence_s)
    return (t >= lo) & (t <= clip.duration_s - EDGE_S)


@torch.no_grad()
def network_outputs(model, frames_db: np.ndarray, mouth_radius_m: float):
    """Batch forward over a whole clip: (H_a mm, P(pour audible)) per frame."""
    x = torch.from_numpy(np.ascontiguousarray(frames_db))[None]
    y = model(x, torch.tensor([mouth_radius_m]))
    ha = (y[0, :, 0] * model.cfg.ha_scale_mm + model.cfg.ha_offset_mm).numpy().astype(np.float64)
    return ha, torch.sigmoid(y[0, :, 1]).numpy().astype(np.float64)


def readout(model, ha, presence, spike_mm=None) -> np.ndarray:
    """Gate on presence and spike-filter as ModelReadout does; nan = no reading."""
    filt = SpikeFilter() if spike_mm is None else SpikeFilter(spike_mm)
    heard = PresenceGate(model.cfg.presence_threshold)
    out = np.full(len(ha), np.nan)
    for i, (h, p) in enumerate(zip(ha, presence)):
        r = filt(float(h) if heard(float(p)) else None)
        if r is not None:
            out[i] = r
    return out


def physics_readings(frames_db: np.ndarray, container) -> np.ndarray:
    """Return the resonance tracker's readings (mm, nan: none; all nan for a neck)."""
    tracker = ResonanceTracker.fusable_for(container)
    out = np.full(len(frames_db), np.nan)
    if tracker is None:
        return out
    for i, f in enumerate(frames_db):
        r = tracker.step(f)
        if r is not None:
            out[i] = r
    return out


def fused_readings(network_mm, physics_mm, tracker_weight, container) -> np.ndarray:
    """Return core.fusion.fuse frame by frame over reading arrays (nan: none)."""
    def opt(v):
        return None if np.isnan(v) else float(v)

    ceiling = ResonanceTracker.for_container(container).ceiling_mm
    out = [
        fuse(opt(n), opt(p), tracker_weight, ceiling) for n, p in zip(network_mm, physics_mm)
    ]
    return np.array([np.nan if v is None else v for v in out])


def check_streaming(
    model, frames_db: np.ndarray, mouth_radius_m: float, container=None, tracker_weight=0.0
) -> float:
    """Largest |difference| (mm) of the batch path's readings from ModelReadout's."""
    tracker = ResonanceTracker.fusable_for(container) if tracker_weight else None
    ro = ModelReadout(model, mouth_radius_m, tracker=tracker, tracker_weight=tracker_weight)
    stream = np.array([np.nan if r is None else r for r, _ in map(ro.step, frames_db)])
    batch = readout(model, *network_outputs(model, frames_db, mouth_radius_m))
    if tracker_weight:
        phys = physics_readings(frames_db, container)
        batch = fused_readings(batch, phys, tracker_weight, container)
    if not np.array_equal(np.isnan(stream), np.isnan(batch)):
        return float('inf')
    ok = ~np.isnan(stream)
    return float(np.max(np.abs(stream[ok] - batch[ok]))) if ok.any() else 0.0


def clip_record(clip, frames_db, reading_mm, physics_mm=None, presence=None) -> dict:
    """Per-clip arrays (scored frames only) and figures."""
    t = frame_end_s(np.arange(len(frames_db)), DspConfig())
    m = scored_mask(clip, t)
    t = t[m]
    label = clip.air_column_m(t) * 1000.0
    r = reading_mm[m]
    rec = {
        'item': clip.item,
        'container': clip.container,
        'material': clip.material,
        'shape': clip.shape,
        # a bottle's label is a frustum standing in for a neck (label_crude): scored apart
        'label_kind': 'crude' if clip.crude else 'frustum',
        'height_mm': clip.height_m * 1000.0,
        't': t,
        'frac': np.clip(t / clip.label_duration_s, 0, 1 - 1e-9),
        'label': label,
        'reading': r,
        'physics': None if physics_mm is None else physics_mm[m],
        'presence': None if presence is None else presence[m],
    }
    rec.update(_figures(rec, r))
    return rec


def _rises(t, r):
    """(rising steps, steps) over 0.25 s steps with a reading at both ends."""
    if len(t) < 2:
        return 0, 0
    dt = t[1] - t[0]
    k = max(1, int(round(STEP_S / dt)))
    a, b = r[:-k], r[k:]
    ok = ~np.isnan(a) & ~np.isnan(b)
    return int(((b - a) > RISE_MM)[ok].sum()), int(ok.sum())


def _figures(rec, r) -> dict:
    ok = ~np.isnan(r)
    n = len(r)
    res = r[ok] - rec['label'][ok]
    t = rec['t'][ok]
    rise, steps = _rises(rec['t'], r)
    out = {
        'frames': n,
        'readings': int(ok.sum()),
        'coverage': float(ok.mean()) if n else float('nan'),
        'mae_mm': float(np.mean(np.abs(res))) if len(res) else float('nan'),
        'bias_mm': float(np.mean(res)) if len(res) else float('nan'),
        'above': int((r[ok] > rec['height_mm'] + ABOVE_MM).sum()),
        'rise': rise,
        'steps': steps,
    }
    out['start_err_mm'] = out['end_err_mm'] = float('nan')
    if n:
        t0, t1 = rec['t'][0], rec['t'][-1]
        s, e = t <= t0 + END_S, t >= t1 - END_S
        out['start_err_mm'] = float(np.mean(res[s])) if s.any() else float('nan')
        out['end_err_mm'] = float(np.mean(res[e])) if e.any() else float('nan')
    return out


def _nanmed(v):
    v = np.asarray(v, float)
    v = v[~np.isnan(v)]
    return float(np.median(v)) if len(v) else None


def _nanmean(v):
    v = np.asarray(v, float)
    v = v[~np.isnan(v)]
    return float(np.mean(v)) if len(v) else None


def balanced_median(values, groups):
    """
    Median of values with every group weighing the same, however many values it has.

    Halfway between the two middle values where the weight splits evenly between
    them (so, all groups alike, the plain median); a nan value is left out, the rest of
    its group sharing the group's weight.
    """
    v = np.asarray(values, float)
    g = np.asarray(groups, object)
    ok = ~np.isnan(v)
    if not ok.any():
        return None
    v, g = v[ok], g[ok]
    _, inverse, counts = np.unique(g, return_inverse=True, return_counts=True)
    w = 1.0 / counts[inverse]
    order = np.argsort(v, kind='stable')
    v, w = v[order], w[order]
    below = np.cumsum(w) / w.sum()
    i = int(np.argmax(below >= 0.5 - 1e-12))
    if abs(below[i] - 0.5) <= 1e-12 and i + 1 < len(v):
        return float(0.5 * (v[i] + v[i + 1]))
    return float(v[i])


def summarise(recs, key='reading') -> dict:
    """
    Pooled and per-clip figures of records (key: 'reading' or 'physics').

    balanced_median_mae_mm weighs every container the same: a split of other
    containers, each poured a few times, is scored more like that than like the
    plain median, where the containers poured most count most.
    """
    figs = recs if key == 'reading' else [{**r, **_figures(r, r[key])} for r in recs]
    frames = sum(f['frames'] for f in figs)
    readings = sum(f['readings'] for f in figs)
    steps = sum(f['steps'] for f in figs)
    maes = [f['mae_mm'] for f in figs]
    return {
        'clips': len(figs),
        'clips_without_reading': int(sum(f['readings'] == 0 for f in figs)),
        'coverage': readings / frames if frames else None,
        'mean_clip_coverage': _nanmean([f['coverage'] for f in figs]),
        'median_mae_mm': _nanmed(maes),
        'mean_mae_mm': _nanmean(maes),
        'balanced_median_mae_mm': balanced_median(maes, [f['container'] for f in figs]),
        'median_bias_mm': _nanmed([f['bias_mm'] for f in figs]),
        'median_start_err_mm': _nanmed([f.get('start_err_mm', np.nan) for f in figs]),
        'median_end_err_mm': _nanmed([f.get('end_err_mm', np.nan) for f in figs]),
        'above_container_share': sum(f['above'] for f in figs) / readings if readings else None,
        'rising_share': sum(f['rise'] for f in figs) / steps if steps else None,
    }


def by_tenth(recs, key='reading') -> list:
    frac = np.concatenate([r['frac'] for r in recs])
    val = np.concatenate([r[key] for r in recs])
    res = val - np.concatenate([r['label'] for r in recs])
    tenth = (frac * 10).astype(int)
    out = []
    for k in range(10):
        m = tenth == k
        ok = m & ~np.isnan(val)
        out.append(
            {
                'tenth': k,
                'frames': int(m.sum()),
                'coverage': float(ok.sum() / m.sum()) if m.any() else None,
                'median_residual_mm': float(np.median(res[ok])) if ok.any() else None,
                'mae_mm': float(np.mean(np.abs(res[ok]))) if ok.any() else None,
            }
        )
    return out


def label_floor(network_recs, tracker_recs, agree_mm=AGREE_MM) -> dict:
    """
    Measure how far the label is from the level where two readings built apart agree.

    The network (learnt) and the resonance tracker (physics, untrained) err in
    different ways; on frames where they agree within agree_mm, their mean is
    a level that the label's own error dominates the distance to.
    """
    dev, per_clip, frames = [], [], 0
    for n, p in zip(network_recs, tracker_recs):
        a, b = n['reading'], p['reading']
        frames += len(a)
        with np.errstate(invalid='ignore'):
            ok = np.abs(a - b) < agree_mm  # False where either is nan
        d = np.abs(0.5 * (a + b) - n['label'])[ok]
        dev.append(d)
        if len(d):
            per_clip.append(float(np.mean(d)))
    v = np.concatenate(dev) if dev else np.zeros(0)
    out = {
        'agree_mm': agree_mm,
        'share_of_frames': len(v) / frames if frames else None,
        'median_clip_mae_mm': _nanmed(per_clip),
        'mean_clip_mae_mm': float(np.mean(per_clip)) if per_clip else None,
    }
    for name, q in (('median_mm', 50), ('p90_mm', 90), ('p95_mm', 95)):
        out[name] = float(np.percentile(v, q)) if len(v) else None
    return out


def _groups(recs, field) -> dict:
    out = {}
    for name in sorted({r[field] for r in recs}):
        sub = [r for r in recs if r[field] == name]
        s = summarise(sub)
        out[name] = {
            k: s[k]
            for k in ('clips', 'coverage', 'median_mae_mm', 'mean_mae_mm', 'median_bias_mm',
                      'above_container_share', 'rising_share')
        }
    return out


PER_CLIP_KEYS = (
    'item', 'container', 'frames', 'coverage', 'mae_mm', 'bias_mm', 'start_err_mm', 'end_err_mm'
)


def score_records(recs) -> dict:
    """Return the JSON-able score of per-clip records."""
    out = summarise(recs)
    if recs and recs[0]['presence'] is not None:
        out['mean_presence'] = float(np.mean(np.concatenate([r['presence'] for r in recs])))
    out['by_tenth'] = by_tenth(recs)
    if recs and recs[0]['physics'] is not None:
        out['physics'] = {**summarise(recs, 'physics'), 'by_tenth': by_tenth(recs, 'physics')}
    out['by_container'] = _groups(recs, 'container')
    out['by_material'] = _groups(recs, 'material')
    out['by_shape'] = _groups(recs, 'shape')
    out['by_label_kind'] = _groups(recs, 'label_kind')
    out['per_clip'] = [
        {k: r[k] for k in PER_CLIP_KEYS}
        for r in recs
    ]
    return out


def model_for(models: dict, folds: dict, container: str):
    return models[folds[container]] if folds else models[None]


def load_folds(folds_dir) -> tuple:
    """({file: model}, {container: file}) from folds_dir/folds.json."""
    folds_dir = Path(folds_dir)
    spec = json.loads((folds_dir / 'folds.json').read_text())
    mapping = spec.get('containers', spec) if isinstance(spec, dict) else None
    if not isinstance(mapping, dict) or not all(
        isinstance(v, str) for v in mapping.values()
    ):
        raise ValueError(f'{folds_dir / "folds.json"}: expected {{container: model file}}')
    models = {f: load_model(folds_dir / f) for f in sorted(set(mapping.values()))}
    return models, mapping


def score(model=None, data=None, folds_dir=None, physics=True, clips=None,
          frames=None, physics_cache=None, tracker_weight=0.0, readings=None) -> dict:
    """
    Score a model (or per-fold models, folds_dir) on the SoW clips.

    Physics readings are gated by the network's presence, as Reading.physics_mm
    is; `physics_ungated` is the tracker on its own. physics_cache: a dict kept
    across calls (the tracker does not depend on the model). tracker_weight > 0:
    the reading is the fused one, `network` the network's own; a `readings` dict
    is filled with every frame's {network, tracker, fused} per clip.
    """
    if tracker_weight and not physics:
        raise ValueError('a tracker_weight needs the physics readings')
    clips = clips if clips is not None else sow.load_clips(data)
    unread = {}
    if folds_dir:
        models, folds = load_folds(folds_dir)
        unfolded = sorted({c.container for c in clips} - set(folds))
        if unfolded:  # (said before the audio is read, not at the clip)
            raise ValueError(f'{folds_dir}/folds.json names no model for {", ".join(unfolded)}')
    else:
        models, folds = {None: model}, None
    if frames is None:
        clips, unread = readable(clips)
        frames = clip_frames(clips, unread=unread)
        clips = [c for c in clips if c.item in frames]
        if not clips:
            raise ValueError(f'no clip of {data or "the list"} has audio that can be scored')
    recs, ungated, network = [], [], []
    for c in tqdm(clips, desc='real clips', leave=False, mininterval=2.0):
        m = model_for(models, folds, c.container)
        f = frames[c.item]
        if not scored_mask(c, frame_end_s(np.arange(len(f)), DspConfig())).any():
            unread[c.item] = 'no frame to score: its lead silence or its length'
            warnings.warn(f'{c.item} left out: {unread[c.item]}', stacklevel=2)
            continue
        ha, p = network_outputs(m, f, c.mouth_radius_m)
        r = readout(m, ha, p)
        phys = None
        if physics:
            if physics_cache is not None and c.item in physics_cache:
                raw = physics_cache[c.item]
            else:
                raw = physics_readings(f, c.as_container())
                if physics_cache is not None:
                    physics_cache[c.item] = raw
            phys = np.where(np.isnan(r), np.nan, raw)
            ungated.append(clip_record(c, f, raw))
        if tracker_weight:
            network.append(clip_record(c, f, r))
            fused = fused_readings(r, raw, tracker_weight, c.as_container())
            if readings is not None:
                readings[c.item] = {'network': r, 'tracker': raw, 'fused': fused}
            r = fused
        recs.append(clip_record(c, f, r, phys, p))
    out = score_records(recs)
    out['clips_unread'] = unread
    out['tracker_weight'] = tracker_weight
    if physics:
        out['physics_ungated'] = {**summarise(ungated), 'by_tenth': by_tenth(ungated)}
    if network:
        out['network'] = {**summarise(network), 'by_tenth': by_tenth(network)}
        out['label_floor'] = label_floor(network, ungated)
    return out


def _fmt(v, nd=1, pct=False):
    if v is None:
        return '-'
    return f'{100 * v:.{nd}f}%' if pct else f'{v:.{nd}f}'


def table(s: dict) -> str:
    w = s.get('tracker_weight') or 0.0
    unread = sorted(s.get('clips_unread') or ())
    left_out = f'; left out, audio unreadable: {", ".join(unread)}' if unread else ''
    lines = [
        f"clips {s['clips']} (no reading at all: {s['clips_without_reading']}{left_out}), "
        f"mean P(pour audible) {_fmt(s.get('mean_presence'), 2)}; the reading: "
        + (f"the network's pulled {w:g} toward the tracker's" if w else "the network's"),
        f"coverage {_fmt(s['coverage'], 1, True)} "
        f"(clip mean {_fmt(s['mean_clip_coverage'], 1, True)})"
        f"  MAE median {_fmt(s['median_mae_mm'])} mean {_fmt(s['mean_mae_mm'])} mm"
        f" (median, every container weighing the same: {_fmt(s['balanced_median_mae_mm'])})"
        f"  bias median {_fmt(s['median_bias_mm'])} mm",
        f"start err {_fmt(s['median_start_err_mm'])} mm, end err {_fmt(s['median_end_err_mm'])} mm"
        f"  above H+10 {_fmt(s['above_container_share'], 1, True)}"
        f"  rising steps {_fmt(s['rising_share'], 1, True)}",
    ]
    for name in ('network', 'physics', 'physics_ungated'):
        if name in s:
            p = s[name]
            lines.append(
                f"{name}: coverage {_fmt(p['coverage'], 1, True)} MAE median "
                f"{_fmt(p['median_mae_mm'])} mean {_fmt(p['mean_mae_mm'])} mm, above "
                f"{_fmt(p['above_container_share'], 1, True)}, "
                f"rising {_fmt(p['rising_share'], 1, True)}"
            )
    lines.append('tenth      ' + ' '.join(f'{t["tenth"]:>6d}' for t in s['by_tenth']))
    tenths = s['by_tenth']
    lines.append('coverage   ' + ' '.join(f'{_fmt(t["coverage"], 0, True):>6}' for t in tenths))
    lines.append('median res ' + ' '.join(f'{_fmt(t["median_residual_mm"]):>6}' for t in tenths))
    for group in ('by_container', 'by_material', 'by_shape', 'by_label_kind'):
        lines.append(f'{group}: clips coverage MAE(median/mean) bias above rising')
        for k, g in s[group].items():
            lines.append(
                f"  {k:14s} {g['clips']:3d} {_fmt(g['coverage'], 0, True):>5} "
                f"{_fmt(g['median_mae_mm']):>6}/{_fmt(g['mean_mae_mm']):<6} "
                f"{_fmt(g['median_bias_mm']):>6} "
                f"{_fmt(g['above_container_share'], 1, True):>6} "
                f"{_fmt(g['rising_share'], 1, True):>6}"
            )
    return '\n'.join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split('\n\n')[0], formatter_class=HelpFormatter
    )
    ap.add_argument('--model', default=str(real_model_path()))
    ap.add_argument('--data', required=True, help='the clips, as ../shared/data/sow_train')
    ap.add_argument('--folds', help='directory with folds.json and the fold models')
    ap.add_argument('--no-physics', action='store_true')
    ap.add_argument('--tracker-weight', type=float, default=REAL_TRACKER_WEIGHT)
    ap.add_argument('--json', help='write the score here')
    ap.add_argument('--threads', type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.time()
    model = None if args.folds else load_model(args.model)
    s = score(model, args.data, args.folds, physics=not args.no_physics,
              tracker_weight=0.0 if args.no_physics else args.tracker_weight)
    s['seconds'] = round(time.time() - t0, 1)
    s['model'] = args.folds or args.model
    print(table(s))
    print(f"({s['seconds']} s)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(s, indent=1))


if __name__ == '__main__':
    main()
