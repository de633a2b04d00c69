# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Simulated data sets cached on disk as one .npz each (frames as float16 dB).

The cache key names the simulator version, the seeds and the DSP, so a change
to any of them builds a new file instead of reusing a stale one.
"""

from dataclasses import dataclass
import hashlib
import json
from pathlib import Path

import numpy as np

from ..core.dsp import DspConfig
from ..sim import dataset as simdata

SIM_VERSION = 3
DEFAULT_CACHE = Path.home() / '.cache' / 'audio_pouring'
FIELDS = ('frames', 'air_mm', 'pouring', 'offsets', 'names', 'radii')


@dataclass
class FrameSet:
    """Many examples' frames concatenated; offsets[i]:offsets[i+1] is example i."""

    frames: np.ndarray  # (N, bins) float16 dB
    air_mm: np.ndarray  # (N,) float32
    pouring: np.ndarray  # (N,) bool
    offsets: np.ndarray  # (n_examples + 1,) int64
    names: np.ndarray  # (n_examples,) container names
    radii: np.ndarray  # (n_examples,) mouth radius, m (nan: no container)

    def __len__(self):
        return len(self.offsets) - 1

    def example(self, i):
        """(frames dB float32, H_a mm, pouring) of example i."""
        a, b = self.offsets[i], self.offsets[i + 1]
        return self.frames[a:b].astype(np.float32), self.air_mm[a:b], self.pouring[a:b]

    @classmethod
    def from_examples(cls, examples):
        lengths = [len(e.frames_db) for e in examples]
        return cls(
            np.concatenate([e.frames_db for e in examples]).astype(np.float16),
            np.concatenate([e.air_mm for e in examples]).astype(np.float32),
            np.concatenate([e.pouring for e in examples]),
            np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            np.array([e.container for e in examples]),
            np.array([e.mouth_radius for e in examples], np.float32),
        )


def concatenate(sets) -> FrameSet:
    """Several FrameSets as one: examples in order, offsets shifted."""
    starts = np.cumsum([0] + [len(fs.frames) for fs in sets[:-1]])
    return FrameSet(
        *(np.concatenate([getattr(fs, k) for fs in sets]) for k in FIELDS[:3]),
        np.concatenate(
            [[0]] + [fs.offsets[1:] + start for fs, start in zip(sets, starts)]
        ).astype(np.int64),
        *(np.concatenate([getattr(fs, k) for fs in sets]) for k in FIELDS[4:]),
    )


def cached(name, seeds, cache_dir=DEFAULT_CACHE, workers=2, dsp=DspConfig(), **kwargs) -> FrameSet:
    seeds = list(seeds)
    key = json.dumps(
        {
            'sim': SIM_VERSION,
            'seeds': [seeds[0], seeds[-1], len(seeds)],
            'dsp': dsp.to_dict(),
            'kw': sorted(kwargs.items()),
        },
        default=str,
    )
    path = Path(cache_dir) / f'{name}-{hashlib.sha1(key.encode()).hexdigest()[:10]}.npz'
    if path.is_file():
        with np.load(path) as z:
            return FrameSet(*(z[k] for k in FIELDS))
    fs = FrameSet.from_examples(simdata.build(seeds, workers=workers, desc=name, **kwargs))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp.npz')
    np.savez(tmp, **{k: getattr(fs, k) for k in FIELDS})
    tmp.rename(path)
    return fs
