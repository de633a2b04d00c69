# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from audio_pouring.core import containers as cont
import numpy as np
import pytest


def test_cylinder_volume_and_inverse():
    c = cont.cylinder('c', 0.1, 0.03)
    assert c.capacity == pytest.approx(np.pi * 0.03**2 * 0.1)
    v = c.volume_for_air_column(0.04)
    assert v == pytest.approx(np.pi * 0.03**2 * 0.06)
    assert c.air_column_for_volume(v) == pytest.approx(0.04, abs=1e-5)


def test_frustum_volume_is_exact():
    c = cont.tapered('cup', 0.1, 0.02, 0.04)
    expected = np.pi * 0.1 * (0.02**2 + 0.02 * 0.04 + 0.04**2) / 3
    assert c.capacity == pytest.approx(expected)
    assert c.mouth_radius == 0.04


def test_the_liquid_surface_is_the_section_at_the_level_under_the_air_column():
    c = cont.tapered('cup', 0.1, 0.02, 0.04)
    assert c.cross_section(0.0) == pytest.approx(np.pi * 0.04**2)  # full: the mouth
    assert c.cross_section(0.05) == pytest.approx(np.pi * 0.03**2)
    assert c.cross_section(0.1) == pytest.approx(np.pi * 0.02**2)  # empty: the bottom
    # a reading past either end is the nearest end's
    assert c.cross_section(0.2) == c.cross_section(0.1)
    assert c.cross_section(-0.01) == c.cross_section(0.0)


def test_segments_follow_the_air_column():
    b = cont.bottle('b', 0.25, 0.04, 0.012, 0.17, 0.2)
    segs = b.air_column_segments(0.1)
    assert sum(length for length, _ in segs) == pytest.approx(0.15)
    assert segs[-1][1] == pytest.approx(0.012)
    assert b.air_column_segments(0.25) == []


@pytest.mark.parametrize(
    'profile',
    [
        ((0.0, 0.03),),
        ((0.1, 0.03), (0.2, 0.03)),
        ((0.0, 0.03), (0.0, 0.03)),
        ((0.0, -0.1), (0.1, 0.03)),
    ],
)
def test_bad_profiles_are_rejected(profile):
    with pytest.raises(ValueError):
        cont.Container('bad', profile)


@pytest.mark.parametrize('profile', [((0, 30), (120, 30)), ((0.0, 30.0), (0.12, 30.0))])
def test_a_profile_in_millimetres_is_refused_as_such(profile):
    with pytest.raises(ValueError, match='millimetres'):
        cont.Container('mm', profile)


def test_load_containers(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('containers:\n  glass: {profile: [[0, 0.03], [0.12, 0.033]]}\n')
    c = cont.load_containers(p)['glass']
    assert c.height == pytest.approx(0.12)
    p.write_text('containers:\n  glass: {radius: 3}\n')
    with pytest.raises(ValueError, match='profile'):
        cont.load_containers(p)
    p.write_text('containers:\n  glass: {profile: [[0, 0.03], [0.12, 0.033]}\n')  # a ] short
    with pytest.raises(ValueError, match='c.yaml: not valid YAML'):
        cont.load_containers(p)
    # (each of these raised an AttributeError: a traceback)
    for text in ('containers:\n', 'containers: [glass]\n', 'containers:\n  glass: [1, 2]\n'):
        p.write_text(text)
        with pytest.raises(ValueError, match='mapping|profile'):
            cont.load_containers(p)


def test_a_scale_reading_becomes_h_a_through_the_profile_or_a_calibration():
    from audio_pouring.core.containers import Container

    glass = Container('glass', ((0.0, 0.03), (0.12, 0.03)))
    grams = 150.0  # of water
    h = glass.air_column_for_weight(grams)
    assert glass.volume_for_air_column(h) * 1e6 == pytest.approx(grams, rel=1e-3)
    # a calibration (a quadratic through weight/H_a pairs) wins over the profile
    pairs = tuple((w, 0.12 - 1e-4 * w - 1e-7 * w**2) for w in range(0, 301, 20))
    calibrated = Container('glass', glass.profile, pairs)
    assert calibrated.air_column_for_weight(grams) == pytest.approx(
        0.12 - 1e-4 * grams - 1e-7 * grams**2, abs=1e-9
    )
    with pytest.raises(ValueError, match='calibration needs'):
        Container('bad', glass.profile, ((0.0, 0.1), (10.0, 0.09)))
