"""
A pouring scene: the liquid world and its sound, one audio block per step.

What fake_mic_node publishes and what the lockstep closed loop hears: the
tilt in, LiquidWorld advanced by one block, PourSynth's block out.
"""

import math

import numpy as np

from .dataset import random_acoustics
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
    ):
        unknown = set(noise) - set(NOISE_KINDS)
        if unknown:
            raise ValueError(
                f'unknown noise kinds {sorted(unknown)}; known: {sorted(NOISE_KINDS)}'
            )
        self.container, self.source, self.initial_volume = container, source, initial_volume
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

    def step(self, tilt: float) -> np.ndarray:
        """Advance one block at this tilt (rad from upright); its audio samples."""
        self.world.advance(self.block_s, tilt)
        return self.synth.block(self.world.relative_flow, self.world.level)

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
