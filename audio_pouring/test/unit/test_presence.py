# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Whether a pour is heard: a pour heard a while holds through a dip, a blip does not."""

from audio_pouring.core.model import ModelConfig
from audio_pouring.core.model import PouringNet
from audio_pouring.core.presence import PRESENCE_HOLD
from audio_pouring.core.presence import PresenceGate
from audio_pouring.learn import real_score
import numpy as np
import pytest


def heard(presences):
    gate = PresenceGate(0.5, hold=0.3, hold_after=3)
    return [gate(p) for p in presences]


def test_a_pour_heard_a_while_holds_through_a_dip_down_to_the_hold():
    assert heard([0.9, 0.8, 0.7, 0.4, 0.35, 0.6, 0.29, 0.4]) == [
        True, True, True, True, True, True, False, False]


def test_a_short_blip_is_not_held():
    assert heard([0.6, 0.6, 0.4, 0.6, 0.4]) == [True, True, False, True, False]


def test_a_reset_forgets_the_pour():
    gate = PresenceGate(0.5, hold=0.3, hold_after=2)
    assert [gate(p) for p in (0.9, 0.9, 0.4)] == [True, True, True]
    gate.reset()
    assert gate(0.4) is False


def test_a_hold_of_the_threshold_is_a_plain_threshold():
    gate = PresenceGate(0.5, hold=0.5, hold_after=0)
    assert [gate(p) for p in (0.9, 0.49, 0.5)] == [True, False, True]


def test_a_hold_above_the_threshold_is_refused_and_a_low_threshold_is_its_own_hold():
    with pytest.raises(ValueError, match='hold'):
        PresenceGate(0.5, hold=0.6)
    assert PresenceGate(0.0).hold == 0.0  # a model that always hears a pour
    assert PresenceGate(0.5).hold == PRESENCE_HOLD


def test_the_readout_keeps_a_heard_pours_reading_through_a_dip():
    model = PouringNet(ModelConfig(hidden=16, head_hidden=8))
    presence = np.r_[np.full(20, 0.9), np.full(5, 0.4), np.full(5, 0.1)]
    out = real_score.readout(model, np.full(30, 80.0), presence)
    assert np.all(out[:25] == 80.0) and np.all(np.isnan(out[25:]))
