# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
One reading from two: the network's, pulled toward the resonance tracker's.

On real pours the tracker told the container reads closer to the level than
the network does; on the simulator's, the network does (docs/decisions.md).
"""

import math

# The share of the tracker's reading in a real robot's (`tracker_weight`): chosen on
# Sound of Water's real pours, leave-container-out (docs/decisions.md)
REAL_TRACKER_WEIGHT = 0.75


def fuse(network_mm, physics_mm, tracker_weight: float, ceiling_mm=math.inf):
    """
    Return the network's reading pulled toward the tracker's by tracker_weight.

    None where the network has none: its presence says whether a pour is heard,
    and the tracker coasts through silence. Where the network reads above
    ceiling_mm (the container's height + a margin: no level is up there), the
    tracker's alone, or none. Elsewhere the network's alone where the tracker
    has none.
    """
    if network_mm is None or not tracker_weight:
        return network_mm
    if network_mm > ceiling_mm:
        return physics_mm
    if physics_mm is None:
        return network_mm
    return tracker_weight * physics_mm + (1.0 - tracker_weight) * network_mm
