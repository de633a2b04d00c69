# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Could a reading be the level? A pour's readings judged as they are counted.

A reading above the container's height (+ ABOVE_MARGIN_M), or one while the
readings rise faster than RISE_M_S (the level only falls during a pour), is
no level: audio that is not what the spectrogram takes it for (interleaved
stereo sent as mono), or a network that lost the resonance. Each is counted;
when at least SHARE of the readings of the last WINDOW_S are, the pour is
aborted (the controller then tilts back): a stop decided on them could land
anywhere.
"""

from collections import deque
from typing import Optional

ABOVE_MARGIN_M = 0.01  # m above the container's height
# m/s, the rate over the controller's rate window (real pours' readings rise at up to
# ~35 mm/s for a second where the network mishears: docs/decisions.md)
RISE_M_S = 0.05
WINDOW_S = 1.0  # s of readings judged together
SHARE = 0.5


class Plausibility:
    def __init__(self):
        self.implausible = 0  # readings judged implausible, all pours
        self.reset()

    def reset(self) -> None:
        """Forget the last pour's readings (the count stays)."""
        self._verdicts = deque()  # (heard_at, why or '') over the last WINDOW_S
        self._since = None  # the first reading judged this pour

    def judge(self, heard_at, air_column, rate=None, container=None) -> None:
        """Judge a reading (m) heard at heard_at (s); rate: dH_a/dt (m/s) now, if known."""
        why = ''
        if container is not None and air_column > container.height + ABOVE_MARGIN_M:
            why = (
                f'above the container height {container.height:.3f} m + '
                f'{ABOVE_MARGIN_M:.3f} m'
            )
        elif rate is not None and rate > RISE_M_S:
            why = f'rising {rate * 1e3:.0f} mm/s (the level only falls)'
        self.implausible += bool(why)
        if self._since is None:
            self._since = heard_at
        self._verdicts.append((heard_at, why))
        while self._verdicts[0][0] < heard_at - WINDOW_S:
            self._verdicts.popleft()

    def fault(self) -> Optional[str]:
        """Say why the pour must abort, if the readings of the last WINDOW_S are no level."""
        if not self._verdicts or self._verdicts[-1][0] - self._since < WINDOW_S:
            return None
        bad = [why for _, why in self._verdicts if why]
        if len(bad) < SHARE * len(self._verdicts):
            return None
        return (
            f'implausible readings: {len(bad)} of {len(self._verdicts)} in the last '
            f'{WINDOW_S:g} s, the last {bad[-1]}: is the audio what spectrogram_node takes '
            'it for (rate, channels, sample format)?'
        )
