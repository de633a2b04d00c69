# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The liquid world of fake_mic_node.

A source container tilted by the arm pours into a target container.

Source: a cylinder of radius r and height h. Tilted by theta, it can hold
V_hold = pi r^2 (h - r tan theta); what is above that spills over the lip as a
weir, Q = Cd (2/3) sqrt(2 g) b head^1.5, so the flow starts past a tilt angle
that depends on what is left in the source and grows with the tilt. The stream
lands in the target a transport delay later (its fall time).
"""

from collections import deque
from dataclasses import dataclass
import math

from .pour import ML
from ..core.containers import Container
from ..core.physics import G

# The inflow that PourSynth renders as its "full" pour (relative flow 1.0).
REFERENCE_FLOW = 30e-6  # m^3/s


@dataclass(frozen=True)
class SourceConfig:
    radius: float = 0.03  # m
    height: float = 0.20  # m
    initial_volume: float = 450 * ML  # m^3
    lip_width: float = 0.01  # m, effective width of the stream over the lip
    discharge: float = 0.6  # weir discharge coefficient
    transport_delay: float = 0.12  # s from the lip to the target's surface


class LiquidWorld:
    def __init__(
        self,
        source: SourceConfig,
        target: Container,
        target_volume: float = 0.0,
        dt: float = 0.001,
    ):
        self.source, self.target, self.dt = source, target, dt
        self.source_volume = source.initial_volume
        self.target_volume = target_volume
        self.spilled = 0.0
        self.flow_out = 0.0
        self.flow_in = 0.0
        self._in_flight = deque([0.0] * max(1, int(round(source.transport_delay / dt))))
        self._capacity = target.capacity
        self.time = 0.0
        self._owed = 0.0  # s of advance() not yet stepped

    # Scalar math, not numpy: fake_mic_node steps this 1000 times per simulated
    # second, and numpy's per-call overhead made it half the cost of the sound.
    def outflow(self, tilt: float) -> float:
        s = self.source
        theta = min(max(float(tilt), 0.0), math.radians(85.0))
        area = math.pi * s.radius**2
        hold = max(0.0, area * (s.height - s.radius * math.tan(theta)))
        excess = self.source_volume - hold
        if excess <= 0:
            return 0.0
        head = excess / area
        q = s.discharge * (2 / 3) * math.sqrt(2 * G) * s.lip_width * head**1.5
        return min(q, self.source_volume / self.dt)

    def advance(self, duration: float, tilt: float) -> None:
        # Whole steps of dt, the rest carried to the next call: an audio block of
        # 706 samples at 44.1 kHz is 16.009 ms, and 16 steps a block ran the world
        # 0.06 % slow against the clock its sound and the arm keep.
        self._owed += duration
        steps = int(self._owed / self.dt + 1e-9)
        self._owed -= steps * self.dt
        for _ in range(steps):
            self.flow_out = self.outflow(tilt)
            self.source_volume -= self.flow_out * self.dt
            self._in_flight.append(self.flow_out)
            self.flow_in = self._in_flight.popleft()
            self.target_volume += self.flow_in * self.dt
            if self.target_volume > self._capacity:
                self.spilled += self.target_volume - self._capacity
                self.target_volume = self._capacity
            self.time += self.dt

    @property
    def relative_flow(self) -> float:
        """Inflow relative to REFERENCE_FLOW, as PourSynth.block takes it."""
        return self.flow_in / REFERENCE_FLOW

    @property
    def air_column(self) -> float:
        return float(self.target.air_column_for_volume(self.target_volume))

    @property
    def level(self) -> float:
        return self.target.height - self.air_column
