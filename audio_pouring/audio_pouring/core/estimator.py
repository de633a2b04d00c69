# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The streaming perception path in one object: audio chunks in, readings out.

Resampler -> StftFramer -> ModelReadout (+ optional ResonanceTracker). The
ROS graph splits the same objects across spectrogram_node and inference_node;
the CLI, the evaluation and the benchmark use this one.

Told the container, the readout can pull the network's reading toward the
resonance tracker's (`tracker_weight`): on real pours that is the better
reading, on the simulator's the network alone is (docs/decisions.md).
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .dsp import frame_end_s
from .dsp import Resampler
from .dsp import StftFramer
from .fusion import fuse
from .model import PouringNet
from .model import StreamingModel
from .physics import ResonanceTracker
from .presence import PresenceGate
from .spikes import SPIKE_THRESHOLD_MM
from .spikes import SpikeFilter


class ModelReadout:
    """
    StreamingModel, read out as inference_node publishes it.

    Per frame: H_a in mm, or None for "no reading" (no pour heard: PresenceGate),
    with spikes filtered, fused with the tracker's (if one is given) by
    tracker_weight; and P(pour audible). The tracker steps on every frame, so
    that it follows the audio whether or not it is fused; `physics_mm` holds its
    last reading.
    """

    def __init__(
        self,
        model: PouringNet,
        mouth_radius_m=None,
        spike_mm=SPIKE_THRESHOLD_MM,
        tracker: ResonanceTracker = None,
        tracker_weight: float = 0.0,
    ):
        if not 0.0 <= tracker_weight <= 1.0:
            raise ValueError(f'tracker_weight {tracker_weight} is outside 0..1')
        self.cfg = model.cfg
        self.net = StreamingModel(model, mouth_radius_m)
        self.heard = PresenceGate(model.cfg.presence_threshold)
        self.spikes = SpikeFilter(spike_mm)
        self.tracker = tracker
        self.tracker_weight = tracker_weight
        self.physics_mm = None

    def set_mouth_radius(self, mouth_radius_m=None) -> None:
        self.net.set_mouth_radius(mouth_radius_m)

    def set_tracker(self, tracker: ResonanceTracker = None) -> None:
        """Track with this tracker from now on (None: none); its state starts afresh."""
        self.tracker = tracker
        self.physics_mm = None

    def reset(self) -> None:
        self.net.reset()
        self.heard.reset()
        self.spikes.reset()
        if self.tracker is not None:
            self.tracker.reset()
        self.physics_mm = None

    def step(self, frame_db: np.ndarray):
        ha, presence = self.net.step(frame_db)
        reading = self.spikes(ha if self.heard(presence) else None)
        if self.tracker is not None:
            self.physics_mm = self.tracker.step(frame_db)
            reading = fuse(
                reading, self.physics_mm, self.tracker_weight, self.tracker.ceiling_mm
            )
        return reading, presence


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
        tracker_weight: float = 0.0,
    ):
        """
        container: a core.containers.Container; its mouth, height and taper steer both.

        tracker_weight: the tracker's share in the reading (ModelReadout).
        """
        self.cfg = model.cfg
        dsp = self.cfg.dsp
        if container is not None:
            mouth_radius_m = container.mouth_radius
        self.resampler = Resampler(sample_rate, dsp.sample_rate)
        self.framer = StftFramer(dsp)
        if container is not None:
            tracker = ResonanceTracker.fusable_for(container, dsp)
        else:
            tracker = ResonanceTracker(mouth_radius_m, dsp) if mouth_radius_m else None
        self.readout = ModelReadout(model, mouth_radius_m, spike_mm, tracker, tracker_weight)
        self._frames_out = 0

    def reset(self) -> None:
        """Forget the state (a new pour); the audio clock keeps running."""
        self.readout.reset()

    def frame_time(self, k: int) -> float:
        return float(frame_end_s(k, self.cfg.dsp, self.resampler.delay_s))

    def step_frame(self, frame_db: np.ndarray) -> Reading:
        ha, presence = self.readout.step(frame_db)
        t = self.frame_time(self._frames_out)
        self._frames_out += 1
        return Reading(t, ha, presence, self.readout.physics_mm if ha is not None else None)

    def push(self, samples: np.ndarray) -> list:
        frames = self.framer.push(self.resampler.push(samples))
        return [self.step_frame(f) for f in frames]
