# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A pouring scene: the liquid world and its sound, one audio block per step.

What fake_mic_node publishes and what the lockstep closed loop hears: the
tilt in, LiquidWorld advanced by one block, PourSynth's block out. A scene
may end each pour in drops (a dribbling end, as sim.pour draws it for the
training clips): once the stream falls silent, the lip drains at drip_rate_hz,
decaying over drip_decay_s; the next audible stream starts the count over.
"""

import math

import numpy as np

from .dataset import random_acoustics
from .pour import AUDIBLE_FLOW
from .pour import drip_rate
from .synth import NOISE_KINDS
from .synth import PourSynth
from .synth import Room
from .world import LiquidWorld
from .world import SourceConfig
from ..core.containers import Container

# The most sound one late call renders: 4 blocks. It bounds what a starved
# process spends on catching up (rendering is ~10x the cost of the world
# alone), so the sim does not take the CPU that the arm's process needs.
MAX_BURST_S = 0.064


class PouringScene:
    def __init__(
        self,
        container: Container,
        *,
        source: SourceConfig = SourceConfig(),
        initial_volume=0.0,
        noise=('fan', 'hum'),
        snr_db=30.0,
        gain_db=-30.0,
        sample_rate=44100,
        seed=0,
        drip_rate_hz=0.0,
        drip_decay_s=0.5,
    ):
        unknown = set(noise) - set(NOISE_KINDS)
        if unknown:
            raise ValueError(
                f'unknown noise kinds {sorted(unknown)}; known: {sorted(NOISE_KINDS)}'
            )
        self.container, self.source, self.initial_volume = container, source, initial_volume
        self.drip_rate_hz, self.drip_decay_s = drip_rate_hz, drip_decay_s
        rng = np.random.default_rng(seed)
        each = -snr_db - 10 * np.log10(max(1, len(noise)))  # the noises add up to snr_db below
        room = Room(rt60_s=0.3, wet_db=-14.0, noise={k: each for k in noise}, gain_db=gain_db)
        self.sample_rate = sample_rate
        self.synth = PourSynth(container, random_acoustics(rng), room, sample_rate, rng)
        self.block_s = self.synth.hop / sample_rate
        self.next_block_t = None  # clock time the next block is due (run_until)
        self.late_blocks = 0  # blocks rendered after their time, in a catch-up burst
        self.lost_s = 0.0  # world time that passed without sound
        self.reset()

    def reset(self) -> None:
        """Empty the target and fill the source, for the next pour."""
        self.world = LiquidWorld(self.source, self.container, self.initial_volume)
        self.silent_for = None  # s since the stream was last audible; None: not yet

    def step(self, tilt: float) -> np.ndarray:
        """Advance one block at this tilt (rad from upright); its audio samples."""
        world = self.world
        world.advance(self.block_s, tilt)
        if world.relative_flow > AUDIBLE_FLOW:
            self.silent_for = 0.0
        elif self.silent_for is not None:
            self.silent_for += self.block_s
        drops = 0.0
        if self.drip_rate_hz > 0 and self.silent_for:
            drops = float(drip_rate(self.drip_rate_hz, self.drip_decay_s, self.silent_for))
        block = self.synth.block(world.relative_flow, world.level, drops=drops * self.block_s)
        return np.clip(block, -1.0, 1.0)  # the ADC's full scale (gain_db near 0 clips)

    def run_until(self, now: float, tilt: float, max_burst_s: float = MAX_BURST_S) -> list:
        """
        Keep the world on a clock: the audio blocks due by `now` (s), oldest first.

        The first call sets the clock's origin, half a block back so that a
        timer that fires a little early still gets its block. A caller woken
        late gets every block it owes, so the world does not slow down against
        an arm that moves on the wall clock. Beyond max_burst_s owed, the world
        advances without sound (counted in lost_s), as a microphone that falls
        behind loses buffers.
        """
        if self.next_block_t is None:
            self.next_block_t = now - self.block_s / 2
        owed = math.floor((now - self.next_block_t) / self.block_s) + 1
        if owed <= 0:
            return []
        self.next_block_t += owed * self.block_s
        silent = max(0, owed - max(1, round(max_burst_s / self.block_s)))
        for _ in range(silent):
            self.world.advance(self.block_s, tilt)
        self.lost_s += silent * self.block_s
        self.late_blocks += owed - silent - 1
        return [self.step(tilt) for _ in range(owed - silent)]
