# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The stop lead time: how long the container keeps filling after the stop command.

SettledLevel hears the level a pour settles at, plausible_lead rejects what can only be a
misheard level, and StopLead learns the lead from what the pours say. Why each rule, and
the runs behind it: docs/decisions.md.
"""

from collections import deque
import itertools
from typing import Optional

import numpy as np

LEAD_MEMORY = 0.5  # each pour's weight fades by this at the next: the newest weighs half
PRIOR_RATE = 0.03  # m/s: the configured lead weighs as a pour this fast that never fades
# Readings in the median of the settled level, taken at the stream's end: a pour stopped
# short can be topped up, an overfilled one cannot.
SETTLE_READINGS = 5
STREAM_END_FRAMES = 16  # judged for its end: a pour's flickers leave under half unread
MAX_STOP_LEAD_S = 2.0  # s: an observation beyond this is a misreading, not a lead


class StopLead:
    """
    The stop lead time, learned from finished pours.

    A pour that stops at rate r (m/s, > 0) and keeps filling by f (m) says lead = f / r.
    The error a lead makes is r x (the true lead - the lead), so the lead that minimises
    the squared error is the least-squares slope of f on r: a pour weighs r^2, and a slow
    pour's misheard level moves it little. Older pours fade by LEAD_MEMORY each. The
    configured lead weighs as a pour at PRIOR_RATE that never fades, so no single misheard
    pour sets the lead: pours that agree, at r, move it 2 r^2 / (2 r^2 + PRIOR_RATE^2) of
    the way.
    """

    def __init__(self, lead_s: float):
        self._configured = lead_s
        self._rr = self._rf = 0.0  # the pours' sums of r^2 and r^2 x lead, fading

    @property
    def time(self) -> float:
        w = PRIOR_RATE**2
        return (w * self._configured + self._rf) / (w + self._rr)

    def observe(self, rate: float, lead: float) -> None:
        """Learn from a pour that stopped at rate (m/s, > 0) and said lead (s)."""
        self._rr = LEAD_MEMORY * self._rr + rate**2
        self._rf = LEAD_MEMORY * self._rf + rate**2 * lead


class SettledLevel:
    """
    The level heard settling after the stop, from the air_column messages since it.

    The median of the last SETTLE_READINGS readings before the stream ended: at a break
    (a reading after one is a drop or a clatter), or at the first 'no reading' from which
    at least half of STREAM_END_FRAMES are 'no reading'. A 'no reading' waits for the
    frames after it to be judged, and the readings after it with it.
    """

    def __init__(self):
        self._pending = deque()  # messages not judged yet: (reading or None, after a break)
        self._heard = deque(maxlen=SETTLE_READINGS)
        self.ended = False  # the stream has ended: the level is final

    @property
    def level(self) -> Optional[float]:
        return float(np.median(self._heard)) if self._heard else None

    def push(self, reading: Optional[float], after_break: bool) -> None:
        if self.ended:
            return
        self._pending.append((reading, after_break))
        while self._pending:
            h, broken = self._pending[0]
            if self._heard and broken:
                self.ended = True
                return
            if h is None and self._heard:
                ahead = itertools.islice(self._pending, STREAM_END_FRAMES)
                if 2 * sum(x is None for x, _ in ahead) >= STREAM_END_FRAMES:
                    self.ended = True
                    return
                if len(self._pending) < STREAM_END_FRAMES:
                    return  # judged once the frames after it have come
            elif h is not None:
                self._heard.append(h)
            self._pending.popleft()


def plausible_lead(observed: float) -> bool:
    """Whether a pour's observed stop lead (s) can be one, not a misheard level."""
    # (a negative one: the level heard settling above the level at the stop)
    return 0.0 <= observed <= MAX_STOP_LEAD_S
