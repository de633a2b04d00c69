# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Retry with a doubling back-off: after each failure wait twice as long, up to a cap."""

FIRST_RETRY_S = 0.5


class Backoff:
    """When to try again: at once first, then after first, 2 * first, ... up to longest (s)."""

    def __init__(self, longest: float, first: float = FIRST_RETRY_S):
        self.first, self.longest = first, longest
        self.wait = first  # s before the try after the next failure
        self.next_try = 0.0  # on the caller's clock

    def due(self, now: float) -> bool:
        return now >= self.next_try

    def failed(self, now: float) -> float:
        """Schedule the next try after a failure at `now`; return the wait (s) until it."""
        wait = self.wait
        self.next_try = now + wait
        self.wait = min(2 * wait, self.longest)
        return wait

    def succeeded(self) -> None:
        self.wait = self.first
