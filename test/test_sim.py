from audio_pouring.core import containers as cont
from audio_pouring.core import physics
from audio_pouring.core.dsp import spectrogram_db
from audio_pouring.sim.acoustics import air_column_response
from audio_pouring.sim.dataset import held_out_containers
from audio_pouring.sim.dataset import make_example
from audio_pouring.sim.pour import PourProfile
from audio_pouring.sim.synth import Acoustics
from audio_pouring.sim.synth import render_pour
from audio_pouring.sim.synth import Room
import numpy as np
import pytest


def test_transmission_line_matches_the_quarter_wave_relation_for_a_cylinder():
    c = cont.cylinder('c', 0.12, 0.03)
    f = np.arange(100.0, 3000.0, 0.5)
    for level in (0.0, 0.05):
        mag = np.abs(air_column_response(f, c.air_column_segments(level)))
        expected = physics.resonance_hz(0.12 - level, 0.03)
        assert f[np.argmax(mag)] == pytest.approx(expected, rel=0.01)


def test_pour_fills_and_its_resonance_rises():
    c = cont.cylinder('glass', 0.14, 0.03)
    profile = PourProfile(0.5, 4.0, 40e-6, 0.3, 0.3, 0.0)
    clip = render_pour(
        c,
        profile,
        Acoustics(),
        Room(noise={'broadband': -40.0}),
        6.0,
        16000,
        np.random.default_rng(0),
    )
    assert clip.air_column[0] == pytest.approx(0.14)
    assert clip.air_column[-1] < 0.14 - 0.04 * 4.0 / (np.pi * 0.03**2) * 1e-6 * 0.8
    assert np.all(np.diff(clip.air_column) <= 1e-7)
    spec = spectrogram_db(clip.audio)
    band = slice(10, 120)  # 310 Hz - 3.7 kHz
    early, late = spec[int(1.2 * 62.5), band], spec[int(4.5 * 62.5), band]
    assert np.argmax(late) > np.argmax(early)
    assert np.abs(clip.audio).max() <= 1.0


def test_examples_are_deterministic_by_seed():
    a, b = make_example(11), make_example(11)
    np.testing.assert_array_equal(a.frames_db, b.frames_db)
    np.testing.assert_array_equal(a.air_mm, b.air_mm)
    assert not np.array_equal(make_example(12).frames_db[:50], a.frames_db[:50])


def test_a_gain_override_changes_only_the_level():
    c = held_out_containers()[5]
    a = make_example(3, container=c, gain_db=-30.0)
    b = make_example(3, container=c, gain_db=-40.0)
    np.testing.assert_array_equal(a.air_mm, b.air_mm)
    loud = a.pouring
    assert np.median(a.frames_db[loud] - b.frames_db[loud]) == pytest.approx(10.0, abs=0.5)


def test_no_pour_clips_are_labelled_silent():
    ex = make_example(5, no_pour=True)
    assert not ex.pouring.any()
    assert np.isnan(ex.air_mm).all()


def test_a_given_container_is_always_poured_into():
    c = held_out_containers()[0]
    assert all(make_example(seed, container=c).pouring.any() for seed in range(12))
