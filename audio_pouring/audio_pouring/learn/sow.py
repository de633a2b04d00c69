# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The Sound of Water clips (as ../shared/data/sow_train lays them out) and weak labels.

Each clip is trimmed to one pour: the container is empty at t = 0 and full to
the brim at t = T (T = the annotation's duration), with the volume linear in
time. The container is taken as a frustum, so the label is H_a(t) = H - h(t)
with V(h(t)) = V(H) t / T. The label is weak (a hand pours, "full" is by eye,
the measurements are approximate): expect it to be off by several mm, most at
the two ends.
"""

import csv
from dataclasses import dataclass
from pathlib import Path
import warnings

import numpy as np
import soundfile as sf

from ..core.containers import Container


@dataclass(frozen=True)
class Clip:
    item: str
    container: str
    d_top_m: float
    d_bottom_m: float
    height_m: float
    shape: str
    material: str
    lead_silence_s: float  # the clip opens in digital silence this long (audio missing)
    duration_s: float  # of the audio file
    label_duration_s: float  # T of the label
    crude: bool  # bottleneck: the frustum is only a stand-in for the profile
    path: Path
    neck_height_m: float = float('nan')  # a bottle's (crude): where its neck starts
    d_neck_m: float = float('nan')

    @property
    def mouth_radius_m(self) -> float:
        return self.as_container().mouth_radius

    def as_container(self) -> Container:
        """
        Return the profile a controller, the network and the tracker are told.

        The label's frustum; for a bottle whose neck is given, the body up to the
        neck's start and the neck above it: its mouth is the neck's, and the tracker
        knows it cannot read it (ResonanceTracker.unmodelled).
        """
        r_bottom, r_top, r_neck = self.d_bottom_m / 2.0, self.d_top_m / 2.0, self.d_neck_m / 2.0
        if self.crude and 0.0 < self.neck_height_m < self.height_m and r_neck > 0.0:
            profile = ((0.0, r_bottom), (self.neck_height_m, r_top), (self.height_m, r_neck))
        else:
            profile = ((0.0, r_bottom), (self.height_m, r_top))
        return Container(self.container, profile)

    def audio(self) -> tuple:
        """Read the clip: (samples float64 in [-1, 1], sample rate)."""
        x, sr = sf.read(str(self.path), dtype='float64', always_2d=False)
        if x.ndim > 1:
            x = x.mean(axis=1)
        return x, int(sr)

    def air_column_m(self, t_s) -> np.ndarray:
        """Weak label H_a (m) at times t_s (s from the clip's start), clipped to [0, T]."""
        return frustum_air_column_m(
            t_s, self.label_duration_s, self.height_m, self.d_bottom_m / 2, self.d_top_m / 2
        )


def _float(v, default=float('nan')) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


GEOMETRY = ('d_top_mm', 'd_bottom_mm', 'net_height_mm', 'duration_s')  # each > 0


def load_clips(root) -> list:
    """
    Every row of root/clips.csv as a Clip, in file order.

    item_id, container_id and the geometry are required columns; shape,
    material, annot_duration_s, lead_silence_s, label_crude and a bottle's
    neck_height_mm and d_neck_mm optional. A row
    without its geometry has no label: it is left out with a warning that
    names it (a whole split is not lost to one row).
    """
    root = Path(root)
    clips, seen = [], set()
    # (utf-8-sig: a spreadsheet's byte-order mark would read as part of item_id's name)
    with open(root / 'clips.csv', newline='', encoding='utf-8-sig') as f:
        reader = csv.DictReader(f)
        missing = [k for k in ('item_id', 'container_id', *GEOMETRY)
                   if k not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f'{root / "clips.csv"} has no column {", ".join(missing)}')
        for line, row in enumerate(reader, start=2):
            if row['item_id'] in seen:  # (it would be scored twice)
                raise ValueError(
                    f'{root / "clips.csv"} line {line}: item_id {row["item_id"]!r} again'
                )
            seen.add(row['item_id'])
            bad = [k for k in GEOMETRY if not _float(row.get(k)) > 0]  # (nan > 0 is False)
            if bad:
                warnings.warn(
                    f'{root / "clips.csv"} line {line} ({row.get("item_id")}) left out: '
                    + ', '.join(f'{k} {row.get(k)!r}' for k in bad) + ' is not a positive number',
                    stacklevel=2,
                )
                continue
            annot = _float(row.get('annot_duration_s'))
            dur = _float(row['duration_s'])
            clips.append(
                Clip(
                    item=row['item_id'],
                    container=row['container_id'],
                    d_top_m=_float(row['d_top_mm']) / 1000.0,
                    d_bottom_m=_float(row['d_bottom_mm']) / 1000.0,
                    height_m=_float(row['net_height_mm']) / 1000.0,
                    shape=row.get('shape') or 'unknown',
                    material=row.get('material') or 'unknown',
                    lead_silence_s=_float(row.get('lead_silence_s'), 0.0),
                    duration_s=dur,
                    label_duration_s=annot if np.isfinite(annot) and annot > 0 else dur,
                    crude=(row.get('label_crude') or '0').strip() == '1',
                    path=root / 'audio' / f"{row['item_id']}.flac",
                    neck_height_m=_float(row.get('neck_height_mm')) / 1000.0,
                    d_neck_m=_float(row.get('d_neck_mm')) / 1000.0,
                )
            )
    if not clips:
        raise ValueError(
            f'{root / "clips.csv"}: '
            + (f'none of its {len(seen)} rows has its geometry' if seen else 'no rows')
        )
    return clips


def frustum_volume(h, height, r_bottom, r_top):
    """Volume (m^3) of a frustum filled to level h (m); vectorised in h."""
    h = np.asarray(h, float)
    k = (r_top - r_bottom) / height
    return np.pi * (r_bottom**2 * h + r_bottom * k * h**2 + k**2 * h**3 / 3.0)


def frustum_air_column_m(t_s, duration_s, height, r_bottom, r_top, n_table=4001):
    """
    H_a(t) = H - h(t), V(h(t)) = V(H) t / T, by inverting V on a dense table.

    V is monotone in h, so np.interp on (V, h) inverts it; 4001 points put the
    table's error far below a micrometre.
    """
    h_tab = np.linspace(0.0, height, n_table)
    v_tab = frustum_volume(h_tab, height, r_bottom, r_top)
    frac = np.clip(np.asarray(t_s, float) / duration_s, 0.0, 1.0)
    return height - np.interp(frac * v_tab[-1], v_tab, h_tab)
