# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The spike filter on H_a readings: spikes go, trends and real changes stay."""

from audio_pouring.core.spikes import SpikeFilter


def run(readings, threshold_mm=3.0):
    f = SpikeFilter(threshold_mm)
    return [f(r) for r in readings]


def test_a_one_frame_spike_reads_as_the_median_of_its_neighbourhood():
    out = run([100.0, 99.0, 98.0, 88.0, 96.0, 95.0])
    assert out == [100.0, 99.0, 98.0, 98.0, 96.0, 95.0]


def test_a_fast_true_fall_passes_without_lag():
    fall = [100.0 - 2.5 * k for k in range(20)]  # 156 mm/s, faster than any pour here
    assert run(fall) == fall


def test_a_lasting_change_passes_one_frame_late():
    assert run([50.0, 50.0, 60.0, 60.0, 60.0]) == [50.0, 50.0, 50.0, 60.0, 60.0]


def test_no_reading_passes_and_starts_afresh():
    assert run([100.0, 100.0, None, 80.0, 80.5]) == [100.0, 100.0, None, 80.0, 80.5]


def test_a_zero_threshold_passes_every_reading():
    readings = [100.0, 99.0, 98.0, 88.0, 96.0]
    assert run(readings, 0.0) == readings
