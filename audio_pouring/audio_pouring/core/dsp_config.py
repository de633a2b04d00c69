# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The DSP's configuration, apart from the DSP.

A model file stores it, and what reads only a model's config
(pour_controller_node, for the span) need not load scipy.signal for it.
"""

from dataclasses import asdict
from dataclasses import dataclass


@dataclass(frozen=True)
class DspConfig:
    """Everything that shapes a spectrogram frame; saved with every model."""

    sample_rate: int = 16000
    n_fft: int = 512
    hop: int = 256
    # dB of a bin's magnitude is clipped here, so digital silence is a fixed,
    # finite value instead of -inf; -120 dB is below a 24-bit ADC's floor.
    db_floor: float = -120.0

    @property
    def n_bins(self) -> int:
        return self.n_fft // 2 + 1

    @property
    def hop_s(self) -> float:
        return self.hop / self.sample_rate

    def to_dict(self) -> dict:
        return asdict(self)
