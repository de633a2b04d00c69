# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The lockstep closed loop (sim/lockstep.py), which the closed-loop bench runs."""

from audio_pouring.core.containers import load_containers
from audio_pouring.core.control import PourConfig
from audio_pouring.core.model import load_model
from audio_pouring.resources import default_containers_file
from audio_pouring.resources import default_model_path
from audio_pouring.sim.lockstep import Faults
from audio_pouring.sim.lockstep import simulate_pour
import numpy as np
import pytest
import torch


@pytest.fixture(scope='module')
def model():
    torch.set_num_threads(1)
    return load_model(default_model_path())


def test_a_pour_stops_near_its_target_and_reports_the_reading_error_at_its_stop(model):
    glass = load_containers(default_containers_file())['glass']
    o = simulate_pour(model, glass, 0.07, seed=1004, record=True)
    assert o.state == 'DONE' and o.spilled_m3 == 0.0
    assert abs(o.error_m) < 0.005
    # the outcome's reading error is the stop level against the truth at the stop tick
    t, true = np.array(o.trace['t']), np.array(o.trace['true'])
    at_stop = true[np.searchsorted(t, o.stop_time_s - 1e-9)]
    pred = np.array(o.trace['pred'])
    last = pred[np.isfinite(pred[:, 1]) & (pred[:, 0] <= o.stop_time_s + 1e-9)][-1]
    assert o.reading_error_at_stop is not None
    # the stop level is the last reading carried on to the stop: within a frame's fill
    assert abs((last[1] - at_stop) - o.reading_error_at_stop) < 0.0005
    assert o.final_m < at_stop  # it went on filling after the stop
    # and the controller learned its lead from this pour, for the bench's next one
    assert o.stop_lead_after != PourConfig().stop_lead_time


class _KilledAt(Faults):
    def __init__(self, at):
        self.at = at

    def controller_runs(self, t):
        return t < self.at

    def controller_killed(self, t):
        return t >= self.at


class _StereoAsMono(Faults):
    def audio(self, t, samples):
        return np.repeat(samples, 2) if t >= 3.0 else samples  # L R L R, read as mono


def _upright(o):
    cfg = PourConfig()
    return abs(o.final_positions[cfg.tilt_joint] - cfg.start_pose[cfg.tilt_joint]) < 0.01


def test_a_controller_killed_mid_pour_leaves_the_arm_upright_and_nothing_spilled(model):
    # an arm stopped while tilted keeps pouring until the container spills
    glass = load_containers(default_containers_file())['glass']
    o = simulate_pour(model, glass, 0.03, seed=1004, faults=_KilledAt(8.0))
    assert o.state == 'POURING'  # (as the dead controller left it)
    assert _upright(o) and o.spilled_m3 == 0.0 and o.final_m > 0.03


def test_stereo_taken_for_mono_aborts_upright_and_never_ends_done_past_its_target(model):
    # heard at twice its rate, the air column reads long: above the glass, and DONE past target
    glass = load_containers(default_containers_file())['glass']
    o = simulate_pour(model, glass, 0.05, seed=1004, faults=_StereoAsMono())
    assert o.state == 'ABORTED' and 'implausible readings' in o.reason
    assert _upright(o) and o.spilled_m3 == 0.0 and o.final_m > 0.05 - 0.003
