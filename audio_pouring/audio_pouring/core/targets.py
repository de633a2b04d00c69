# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The pour's target: H_a in metres, or a volume in mL that a container profile turns into H_a."""

from typing import Optional

import numpy as np

# m: targets closer to the brim are refused: at 60 mm/s, the fastest level fall the
# tracker follows, the default 0.18 s stop lead lands 10.8 mm (docs/decisions.md)
MIN_AIR_COLUMN_M = 0.01


def validate_target(
    target_m, span_m, container_height_m=None, min_air_column_m=MIN_AIR_COLUMN_M
) -> Optional[str]:
    """None if the target is usable, else the reason it is not."""
    if not isinstance(target_m, float) or not np.isfinite(target_m):
        return f'target_air_column must be a finite number of metres, got {target_m!r}'
    if target_m < min_air_column_m:
        return (
            f'target_air_column {target_m:.4f} m is closer to the brim than min_air_column '
            f'{min_air_column_m:.4f} m: what still lands after the stop could spill'
        )
    lo, hi = span_m
    if not lo <= target_m <= hi:
        return (
            f'target_air_column {target_m:.4f} m is outside the model span [{lo:.3f}, {hi:.3f}] m'
        )
    if container_height_m is not None and target_m >= container_height_m:
        return (
            f'target_air_column {target_m:.4f} m is not below the container height '
            f'{container_height_m:.3f} m'
        )
    return None


def resolve_target(
    target_air_column, target_volume_ml, container, span_m, min_air_column_m=MIN_AIR_COLUMN_M
):
    """
    Return (the H_a target in m, None) or (None, the reason it is unusable).

    A target volume (mL, when > 0) wins over target_air_column and needs the
    container profile, which turns it into H_a.
    """
    if target_volume_ml > 0:
        if container is None:
            return None, 'target_volume needs `container`: its profile turns mL into H_a'
        capacity_ml = container.capacity * 1e6
        if target_volume_ml >= capacity_ml:
            return None, (
                f'target_volume {target_volume_ml:.1f} mL is not below the capacity of '
                f'{container.name} ({capacity_ml:.1f} mL)'
            )
        target_air_column = float(container.air_column_for_volume(target_volume_ml * 1e-6))
    height = container.height if container else None
    reason = validate_target(target_air_column, span_m, height, min_air_column_m)
    if reason and target_volume_ml > 0:
        reason = (
            f'target_volume {target_volume_ml:.1f} mL is H_a {target_air_column:.4f} m: {reason}'
        )
    return (None, reason) if reason else (target_air_column, None)
