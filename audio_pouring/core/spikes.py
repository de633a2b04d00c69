"""Spike filtering of the network's H_a readings, frame by frame."""

from collections import deque
import statistics
from typing import Optional

# The level cannot move this far in one 16 ms frame (190 mm/s; the fastest true
# change in the synthetic test set is 1.3 mm per frame), so a reading this far
# from its neighbours' median is a spike of the network, not of the pour.
SPIKE_THRESHOLD_MM = 3.0


class SpikeFilter:
    """
    Replace each reading that is a spike by the median of its neighbourhood.

    A reading further than `threshold_mm` from the median of itself and the two
    readings before it reads as that median; None (no reading) starts afresh.

    The network's output on the real recording in ../shared/data/real jumps by
    more than 5 mm between consecutive frames 10 times during the pour (once
    by 10.4 mm), where the synthetic test set's frame-to-frame steps have a p99
    of 1.3 mm; one such spike below the target would stop a pour early. Unlike
    a plain 3-frame median, which lags every trend by a frame (synthetic test
    set MAE 0.86 -> 0.90 mm), readings that follow the trend pass untouched.
    A threshold of 0 passes every reading.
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
