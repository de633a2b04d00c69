from audio_pouring.core import physics
from audio_pouring.core.dsp import spectrogram_db
from audio_pouring.core.physics import ResonanceTracker
import numpy as np
import pytest


def test_quarter_wave_relation_and_its_inverse():
    f1 = physics.resonance_hz(0.1, 0.03)
    assert f1 == pytest.approx(343 / (4 * (0.1 + 0.62 * 0.03)))
    assert physics.resonance_hz(0.1, 0.03, k=2) == pytest.approx(3 * f1)
    assert physics.air_column_m(f1, 0.03) == pytest.approx(0.1)
    assert physics.speed_of_sound(20.0) == pytest.approx(343.2, abs=0.2)


@pytest.mark.parametrize('h_a_mm', [25.0, 60.0, 120.0, 200.0])
def test_tracker_reads_a_synthetic_resonance(h_a_mm):
    rng = np.random.default_rng(0)
    sr, r = 16000, 0.03
    t = np.arange(sr) / sr
    x = 0.01 * rng.standard_normal(sr)
    for k in (1, 2, 3):
        x += np.sin(2 * np.pi * physics.resonance_hz(h_a_mm / 1000, r, k) * t) / k
    tracker = ResonanceTracker(r)
    readings = [tracker.step(f) for f in spectrogram_db(x)]
    assert np.median(readings[10:]) == pytest.approx(h_a_mm, abs=1.5)


def test_tracker_gives_no_reading_on_digital_silence():
    tracker = ResonanceTracker(0.03)
    assert all(tracker.step(f) is None for f in spectrogram_db(np.zeros(4096)))


def test_tracker_refuses_an_absurd_radius():
    with pytest.raises(ValueError):
        ResonanceTracker(3.0)
