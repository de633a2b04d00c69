# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""What the verbs share: thread counts, argparse types, options given."""

import argparse
import os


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
