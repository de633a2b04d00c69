# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Whether a pour is heard, from the network's P(pour audible), frame by frame."""

# A pour heard this many frames in a row (0.24 s) stays heard down to PRESENCE_HOLD:
# on real pours P dips under the threshold mid-pour, while on non-pour sound P crosses
# it only in shorter blips (docs/decisions.md)
PRESENCE_HOLD = 0.4
HOLD_AFTER_FRAMES = 15


class PresenceGate:
    """
    A pour is heard from P >= threshold; once heard for `hold_after` frames, until P < hold.

    hold = threshold: a plain threshold; by default PRESENCE_HOLD, or the threshold
    where a model's is lower.
    """

    def __init__(self, threshold: float, hold: float = None,
                 hold_after: int = HOLD_AFTER_FRAMES):
        hold = min(PRESENCE_HOLD, threshold) if hold is None else hold
        if not 0.0 <= hold <= threshold:
            raise ValueError(f'the hold {hold} must be within 0 .. the threshold {threshold}')
        self.threshold, self.hold, self.hold_after = threshold, hold, int(hold_after)
        self._heard = 0  # frames in a row the pour has been heard

    def reset(self) -> None:
        self._heard = 0

    def __call__(self, presence: float) -> bool:
        held = self._heard >= self.hold_after and presence >= self.hold
        self._heard = self._heard + 1 if presence >= self.threshold or held else 0
        return self._heard > 0
