# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""What the verbs share: thread counts, argparse types, options given."""

import argparse
import json
import math
import os
from pathlib import Path


def set_threads(n: int) -> None:
    # torch and OpenBLAS each default to all cores and fight over two.
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    import torch

    torch.set_num_threads(n)


def mouth_radius_m(text) -> float:
    from ..core.containers import MAX_RADIUS_M

    r = float(text)
    if not 0.0 < r <= MAX_RADIUS_M:
        raise argparse.ArgumentTypeError(
            f'{text}: a mouth radius in metres, 0 .. {MAX_RADIUS_M:g} (is this millimetres?)'
        )
    return r


def count(text) -> int:
    """Return a whole number >= 1 (steps, clips, threads): 0 would run and save nothing."""
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f'{text}: must be 1 or more')
    return n


def given(args, names) -> dict:
    """Return the options given on the command line, for a function with its own defaults."""
    return {n: getattr(args, n) for n in names if getattr(args, n) is not None}


def share(text) -> float:
    """Return a fraction 0..1 (the tracker's share in the reading)."""
    v = float(text)
    if not 0.0 <= v <= 1.0:  # (NaN too)
        raise argparse.ArgumentTypeError(f'{text}: a share, 0 .. 1')
    return v


def output_file(text) -> str:
    """
    Return a path a verb may write its output to, checked before it works for minutes.

    Into a folder that exists, not a folder itself.
    """
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f'{text} is a folder: name a file in it')
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: its folder {str(path.parent)!r} does not exist')
    return text


def same_file(a, b) -> bool:
    """Whether paths a and b name one file (b need not exist)."""
    return Path(a).resolve() == Path(b).resolve()


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(path, obj) -> None:
    """Write obj as strict JSON: a NaN (no figure) is null, which every parser reads."""
    Path(path).write_text(json.dumps(_finite(obj), indent=1, allow_nan=False))


def figures_line(row: dict) -> str:
    """Return a row of figures as one line: 'name value, ...', floats to two places."""
    return ', '.join(f'{k} {v:.2f}' if isinstance(v, float) else f'{k} {v}'
                     for k, v in row.items())
