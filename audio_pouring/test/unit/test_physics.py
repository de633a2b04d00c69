# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from audio_pouring.core import physics
from audio_pouring.core.dsp import DspConfig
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


@pytest.mark.parametrize('dbfs, reads', [(-85.0, True), (-100.0, False)])
def test_tracker_hears_a_quiet_pour_but_not_near_digital_silence(dbfs, reads):
    sr, r, h_a = 16000, 0.03, 0.06
    t = np.arange(sr) / sr
    x = sum(np.sin(2 * np.pi * physics.resonance_hz(h_a, r, k) * t) / k for k in (1, 2, 3))
    x = x + np.random.default_rng(0).standard_normal(sr)
    x *= 10 ** (dbfs / 20) / np.sqrt(np.mean(x ** 2))  # rms at dbfs
    tracker = ResonanceTracker(r)
    readings = [tracker.step(f) for f in spectrogram_db(x)]
    assert any(v is not None for v in readings) == reads


def test_tracker_refuses_an_absurd_radius():
    with pytest.raises(ValueError):
        ResonanceTracker(3.0)


@pytest.mark.parametrize(
    'bottom_m, mouth_m, height_m', [(0.025, 0.0375, 0.08), (0.03, 0.0475, 0.115)]
)
def test_a_tapered_column_resonates_where_the_transmission_line_says(bottom_m, mouth_m, height_m):
    # the simulator's line model is the reference; the cylinder formula is off on a cup
    from audio_pouring.core.containers import Container
    from audio_pouring.sim.acoustics import air_column_response

    cup = Container('cup', ((0.0, bottom_m), (height_m, mouth_m)))
    taper = (mouth_m - bottom_m) / height_m
    f = np.arange(100.0, 5000.0, 0.5)
    for h_a in (0.02, 0.05, 0.9 * height_m):
        line = f[np.argmax(np.abs(air_column_response(f, cup.air_column_segments(height_m - h_a),
                                                      wall_loss=0.0)))]
        cone = float(physics.frustum_resonance_hz(h_a, mouth_m, taper))
        cylinder = float(physics.resonance_hz(h_a, mouth_m))
        assert abs(cone / line - 1) < 0.03 < 0.07 < abs(cylinder / line - 1), (h_a, line, cone)
    assert physics.frustum_resonance_hz(0.05, 0.03, 0.0) == physics.resonance_hz(0.05, 0.03)


def test_the_tracker_follows_a_falling_resonance_in_a_cup_it_was_told_of():
    # a 115 mm cup filling in 8 s; told its height and taper, the reading falls with it
    from audio_pouring.core.containers import Container

    cup = Container('cup', ((0.0, 0.03), (0.115, 0.0475)))
    sr, seconds = 16000, 8.0
    t = np.arange(int(sr * seconds)) / sr
    h_a = 0.115 - 0.1 * t / seconds
    taper = (0.0475 - 0.03) / 0.115
    rng = np.random.default_rng(1)
    x = 0.01 * rng.standard_normal(len(t))
    for k in (1, 2):
        f = physics.frustum_resonance_hz(h_a, 0.0475, taper, k)
        x += np.sin(2 * np.pi * np.cumsum(f) / sr) / k
    tracker = ResonanceTracker.for_container(cup)
    frames = spectrogram_db(x)
    readings = np.array([np.nan if (r := tracker.step(fr)) is None else r for fr in frames])
    truth = 1e3 * np.interp((np.arange(len(frames)) * 256 + 512) / sr, t, h_a)
    late = slice(len(frames) // 4, None)
    assert np.nanmedian(np.abs(readings[late] - truth[late])) < 3.0
    assert np.isfinite(readings[late]).mean() > 0.95


def test_an_estimator_told_the_container_tracks_within_it(tiny_model):
    from audio_pouring.core.containers import Container
    from audio_pouring.core.estimator import ModelReadout
    from audio_pouring.core.estimator import StreamingEstimator
    from audio_pouring.core.model import load_model

    model = load_model(tiny_model)
    cup = Container('cup', ((0.0, 0.03), (0.115, 0.0475)))
    est = StreamingEstimator(model, 16000, container=cup)
    assert est.readout.tracker.grid_mm[-1] == pytest.approx(125.0)  # the cup's height + 10 mm
    frame = np.random.default_rng(0).normal(-60.0, 10.0, 257)
    told, unknown = ModelReadout(model, 0.0475).step(frame), ModelReadout(model).step(frame)
    presence = est.readout.step(frame)[1]  # the network is told the cup's mouth too
    assert presence == pytest.approx(told[1]) and presence != pytest.approx(unknown[1])


def _two_columns(*columns_m, seconds=0.5, r=0.03, sr=16000):
    """Frames of a stream with each air column's three lowest resonances (cylinder)."""
    t = np.arange(int(sr * seconds)) / sr
    x = 0.01 * np.random.default_rng(0).standard_normal(len(t))
    for h in columns_m:
        for k in (1, 2, 3):
            x += np.sin(2 * np.pi * physics.resonance_hz(h, r, k) * t) / k
    return spectrogram_db(x)


def _first_reading(tracker, frames):
    return next(r for r in map(tracker.step, frames) if r is not None)


def test_told_the_container_the_tracker_starts_near_its_top_when_the_top_is_heard():
    # a resonance near the top and one lower, as a harmonic can be: a pour starts empty
    from audio_pouring.core.containers import Container

    glass = Container('glass', ((0.0, 0.03), (0.12, 0.03)))
    frames = _two_columns(0.115, 0.07)
    assert _first_reading(ResonanceTracker.for_container(glass), frames) == pytest.approx(
        115.0, abs=2.0
    )
    anywhere = ResonanceTracker.for_container(glass, start_window_mm=None)
    assert _first_reading(anywhere, frames) == pytest.approx(70.0, abs=2.0)


def test_a_container_that_starts_part_full_is_read_where_it_is():
    from audio_pouring.core.containers import Container

    glass = Container('glass', ((0.0, 0.03), (0.12, 0.03)))
    tracker = ResonanceTracker.for_container(glass)
    assert _first_reading(tracker, _two_columns(0.07)) == pytest.approx(70.0, abs=2.0)


def _falling(start_m, seconds, rate_m_s=0.002, r=0.03, sr=16000, seed=0):
    """Frames of a stream whose air column falls from start_m at rate_m_s (cylinder)."""
    t = np.arange(int(sr * seconds)) / sr
    x = 0.01 * np.random.default_rng(seed).standard_normal(len(t))
    for k in (1, 2, 3):
        f = physics.resonance_hz(start_m - rate_m_s * t, r, k)
        x += np.sin(2 * np.pi * np.cumsum(f) / sr) / k
    return spectrogram_db(x)


def test_once_settled_the_tracker_takes_a_longer_column_only_after_it_has_won_for_long():
    # a level never rises: late in a pour a longer column winning is more often a
    # misread than the level, but a tracker locked on a harmonic must still recover
    from audio_pouring.core.containers import Container

    glass = Container('glass', ((0.0, 0.03), (0.2, 0.03)))
    first = _falling(0.07, 5.0)
    frames = np.concatenate([first, _falling(0.16, 8.0, seed=1)])
    tracker = ResonanceTracker.for_container(glass)
    readings = np.array([np.nan if (r := tracker.step(f)) is None else r for f in frames])
    switch = len(first)
    assert readings[switch - 1] == pytest.approx(60.0, abs=3.0)
    held = readings[switch: switch + int(3.0 / DspConfig().hop_s)]  # the longer column, 3 s
    assert np.nanmax(held) < 70.0
    assert readings[-1] == pytest.approx(160.0 - 16.0, abs=5.0)  # taken in the end


def test_the_tracker_is_not_fused_for_a_container_with_a_neck():
    from audio_pouring.core import containers as cont

    carafe = cont.bottle('carafe', 0.25, 0.048, 0.022, 0.15, 0.19)
    assert 'neck' in ResonanceTracker.unmodelled(carafe)
    assert ResonanceTracker.fusable_for(carafe) is None
    narrowing = cont.tapered('narrowing_cup', 0.11, 0.030, 0.025)  # real container_39's 1.2
    for c in (cont.cylinder('glass', 0.12, 0.03), cont.tapered('cup', 0.11, 0.024, 0.036),
              narrowing):
        assert ResonanceTracker.unmodelled(c) is None
        assert ResonanceTracker.fusable_for(c).ceiling_mm == pytest.approx(
            ResonanceTracker.for_container(c).ceiling_mm)


@pytest.mark.parametrize('n', [1, 2, 260, 261])
def test_tracker_statistics_match_numpys(n):
    x = np.random.default_rng(n).standard_normal(n)
    assert physics._median(x) == pytest.approx(np.median(x), abs=1e-12)
    assert physics._sd(x - x.mean()) == pytest.approx(np.std(x), abs=1e-12)
