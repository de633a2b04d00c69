# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Spike filtering of the network's H_a readings, frame by frame."""

from collections import deque
import statistics
from typing import Optional

# mm: the level cannot move this far in one 16 ms frame (190 mm/s): a spike of the network
SPIKE_THRESHOLD_MM = 3.0


class SpikeFilter:
    """
    Replace each reading that is a spike by the median of its neighbourhood.

    A reading further than `threshold_mm` from the median of itself and the two before
    it reads as that median, so a trend passes untouched (a plain median lags it); None
    (no reading) starts afresh; a threshold of 0 passes every reading.
    """

    def __init__(self, threshold_mm: float = SPIKE_THRESHOLD_MM):
        self.threshold_mm = threshold_mm
        self._recent = deque(maxlen=3)

    def reset(self) -> None:
        self._recent.clear()

    def __call__(self, ha_mm: Optional[float]) -> Optional[float]:
        if ha_mm is None:
            self._recent.clear()
            return None
        self._recent.append(ha_mm)
        median = statistics.median(self._recent)
        if self.threshold_mm > 0 and abs(ha_mm - median) > self.threshold_mm:
            return median
        return ha_mm
