"""
The streaming perception path in one object: audio chunks in, readings out.

Resampler -> StftFramer -> ModelReadout (+ optional ResonanceTracker). The
ROS graph splits the same objects across spectrogram_node and inference_node;
the CLI, the evaluation and the benchmark use this one.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .dsp import frame_end_s
from .dsp import Resampler
from .dsp import StftFramer
from .model import PouringNet
from .model import StreamingModel
from .physics import ResonanceTracker
from .spikes import SPIKE_THRESHOLD_MM
from .spikes import SpikeFilter


class ModelReadout:
    """
    StreamingModel, read out as inference_node publishes it.

    Per frame: H_a in mm, or None for "no reading" (the presence threshold),
    with spikes filtered; and P(pour audible).
    """

    def __init__(self, model: PouringNet, mouth_radius_m=None, spike_mm=SPIKE_THRESHOLD_MM):
        self.cfg = model.cfg
        self.net = StreamingModel(model, mouth_radius_m)
        self.spikes = SpikeFilter(spike_mm)

    def set_mouth_radius(self, mouth_radius_m=None) -> None:
        self.net.set_mouth_radius(mouth_radius_m)

    def reset(self) -> None:
        self.net.reset()
        self.spikes.reset()

    def step(self, frame_db: np.ndarray):
        ha, presence = self.net.step(frame_db)
        return self.spikes(ha if presence >= self.cfg.presence_threshold else None), presence


@dataclass(frozen=True)
class Reading:
    time_s: float  # end of the frame's last sample, in input time
    air_column_mm: Optional[float]  # None: no reading (no pour audible)
    presence: float  # probability that a pour is audible
    physics_mm: Optional[float] = None


class StreamingEstimator:
    def __init__(
        self,
        model: PouringNet,
        sample_rate: int,
        mouth_radius_m: float = None,
        spike_mm: float = SPIKE_THRESHOLD_MM,
        container=None,
    ):
        """container: a core.containers.Container; its mouth, height and taper steer both."""
        self.cfg = model.cfg
        dsp = self.cfg.dsp
        if container is not None:
            mouth_radius_m = container.mouth_radius
        self.resampler = Resampler(sample_rate, dsp.sample_rate)
        self.framer = StftFramer(dsp)
        self.readout = ModelReadout(model, mouth_radius_m, spike_mm)
        if container is not None:
            self.physics = ResonanceTracker.for_container(container, dsp)
        else:
            self.physics = ResonanceTracker(mouth_radius_m, dsp) if mouth_radius_m else None
        self._frames_out = 0

    def reset(self) -> None:
        """Forget the state (a new pour); the audio clock keeps running."""
        self.readout.reset()
        if self.physics:
            self.physics.reset()

    def frame_time(self, k: int) -> float:
        return float(frame_end_s(k, self.cfg.dsp, self.resampler.delay_s))

    def step_frame(self, frame_db: np.ndarray) -> Reading:
        ha, presence = self.readout.step(frame_db)
        phys = self.physics.step(frame_db) if self.physics else None
        t = self.frame_time(self._frames_out)
        self._frames_out += 1
        return Reading(t, ha, presence, phys if ha is not None else None)

    def push(self, samples: np.ndarray) -> list:
        frames = self.framer.push(self.resampler.push(samples))
        return [self.step_frame(f) for f in frames]
