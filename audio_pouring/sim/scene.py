"""
A pouring scene: the liquid world and its sound, one audio block per step.

What fake_mic_node publishes and what the lockstep closed loop hears: the
tilt in, LiquidWorld advanced by one block, PourSynth's block out.
"""

import numpy as np

from .dataset import random_acoustics
from .synth import NOISE_KINDS
from .synth import PourSynth
from .synth import Room
from .world import LiquidWorld
from .world import SourceConfig
from ..core.containers import Container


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
        self.reset()

    def reset(self) -> None:
        """Empty the target and fill the source, for the next pour."""
        self.world = LiquidWorld(self.source, self.container, self.initial_volume)

    def step(self, tilt: float) -> np.ndarray:
        """Advance one block at this tilt (rad from upright); its audio samples."""
        self.world.advance(self.block_s, tilt)
        return self.synth.block(self.world.relative_flow, self.world.level)
