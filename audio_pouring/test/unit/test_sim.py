# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from dataclasses import replace

from audio_pouring.core import containers as cont
from audio_pouring.core import physics
from audio_pouring.core.dsp import spectrogram_db
from audio_pouring.sim.acoustics import air_column_response
from audio_pouring.sim.dataset import held_out_containers
from audio_pouring.sim.dataset import make_example
from audio_pouring.sim.pour import AUDIBLE_FLOW
from audio_pouring.sim.pour import drip_series
from audio_pouring.sim.pour import PourProfile
from audio_pouring.sim.scene import MAX_BURST_S
from audio_pouring.sim.scene import PouringScene
from audio_pouring.sim.synth import Acoustics
from audio_pouring.sim.synth import BlockConvolver
from audio_pouring.sim.synth import render_pour
from audio_pouring.sim.synth import Room
from audio_pouring.sim.world import LiquidWorld
from audio_pouring.sim.world import SourceConfig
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


def test_block_convolver_equals_one_long_convolution():
    rng = np.random.default_rng(4)
    ir, x = rng.standard_normal(3000), rng.standard_normal(706 * 12)
    conv = BlockConvolver(ir, 706)  # 706 = 2 x 353: the 44.1 kHz block, not a fast FFT length
    y = np.concatenate([conv.push(b) for b in x.reshape(12, 706)])
    np.testing.assert_allclose(y, np.convolve(x, ir)[: len(x)], atol=1e-9)


def test_the_source_starts_pouring_later_the_emptier_it_is():
    def first_flow_tilt(volume):
        world = LiquidWorld(SourceConfig(initial_volume=volume), cont.cylinder('t', 0.12, 0.03))
        for tilt in np.arange(0.0, 1.5, 0.002):
            if world.outflow(tilt) > 0:
                return tilt
        return None

    assert first_flow_tilt(450e-6) < first_flow_tilt(250e-6) < first_flow_tilt(100e-6)


def test_the_world_keeps_the_clock_of_blocks_that_are_not_whole_steps():
    # 706 samples at 44.1 kHz: fake_mic_node's block
    world = LiquidWorld(SourceConfig(), cont.cylinder('t', 0.12, 0.03))
    block_s = 706 / 44100
    for _ in range(1000):
        world.advance(block_s, 0.0)
    assert abs(world.time - 1000 * block_s) < world.dt


def test_the_world_conserves_liquid_and_spills_only_when_full():
    target = cont.cylinder('t', 0.05, 0.03)  # 141 mL: the source's 450 mL overflows it
    world = LiquidWorld(SourceConfig(), target)
    for _ in range(400):
        world.advance(0.05, 1.3)
    in_flight = sum(world._in_flight) * world.dt
    total = world.source_volume + world.target_volume + world.spilled + in_flight
    assert total == pytest.approx(SourceConfig().initial_volume, rel=1e-6)
    assert world.target_volume == pytest.approx(target.capacity)
    assert world.spilled > 0 and world.air_column == pytest.approx(0.0, abs=1e-4)


def _scene():
    return PouringScene(cont.cylinder('glass', 0.12, 0.03), sample_rate=16000, seed=1)


def test_a_scene_on_time_renders_one_block_per_tick_despite_jitter():
    scene, dt = _scene(), 0.016
    jitter = np.random.default_rng(0).uniform(-0.3, 0.3, 200) * dt
    counts = [len(scene.run_until(100.0 + k * dt + j, 0.9)) for k, j in enumerate(jitter)]
    assert counts == [1] * 200
    assert scene.late_blocks == 0 and scene.lost_s == 0.0


def test_a_late_scene_catches_up_and_keeps_the_world_on_the_clock():
    scene, dt = _scene(), 0.016
    scene.run_until(0.0, 1.2)
    blocks = scene.run_until(0.045, 1.2)  # woken 29 ms late: the 3 blocks due by then
    assert len(blocks) == 3 and all(len(b) == 256 for b in blocks)
    assert scene.late_blocks == 2 and scene.lost_s == 0.0
    stalled = scene.run_until(1.1, 1.2)  # a 1 s stall: the newest blocks' sound, the rest lost
    assert len(stalled) == round(MAX_BURST_S / dt)
    assert scene.lost_s == pytest.approx(1.1 - 0.045 - MAX_BURST_S, abs=dt)
    assert scene.world.time == pytest.approx(1.1 + dt / 2, abs=2 * dt)
    assert scene.run_until(1.1 + dt, 1.2) != []  # and then back on time, one block a tick


def test_a_tilting_pour_fills_faster_and_faster_until_it_is_stopped():
    c = cont.cylinder('glass', 0.14, 0.03)
    for seed in range(3):
        ex = make_example(seed, container=c, tilting=True)
        ha = ex.air_mm[ex.pouring]
        drop = -np.diff(ha)
        assert np.all(drop >= -1e-3)  # it only fills
        quarter = len(drop) // 4
        assert drop[-quarter:].mean() > 3 * drop[:quarter].mean()


def test_a_dribbling_end_rings_the_air_column_after_the_pour_and_is_no_pour():
    c = cont.cylinder('glass', 0.14, 0.03)
    room = Room(noise={'broadband': -40.0})
    clean = PourProfile(0.5, 2.0, 40e-6, 0.3, 0.2, 0.0)
    dribbling = replace(clean, drip_rate_hz=20.0, drip_decay_s=1.0)
    a, b = (
        render_pour(c, p, Acoustics(drip_db=5.0), room, 5.0, 16000, np.random.default_rng(0))
        for p in (clean, dribbling)
    )
    # the same pour up to its end: the drops draw nothing from the generator before
    end = np.nonzero(a.pouring)[0][-1]
    np.testing.assert_array_equal(a.audio[:end - 2000], b.audio[:end - 2000])
    np.testing.assert_array_equal(a.pouring, b.pouring)
    np.testing.assert_array_equal(a.air_column, b.air_column)
    tail = slice(end + 1600, end + 16000)  # 0.1-1 s after the stream's end
    assert np.sqrt(np.mean(b.audio[tail] ** 2)) > 3 * np.sqrt(np.mean(a.audio[tail] ** 2))
    # the drops ring the air column: the tail's spectrum peaks at the pour's end's
    spec_end = spectrogram_db(a.audio)[(end - 3200) // 256]
    spec_tail = spectrogram_db(b.audio)[(end + 3200) // 256]
    band = slice(10, 120)
    assert abs(int(np.argmax(spec_tail[band])) - int(np.argmax(spec_end[band]))) <= 2


def test_drops_fall_from_the_last_audible_flow_on_and_thin_out():
    t = np.arange(0, 5, 0.01)
    profile = PourProfile(0.5, 2.0, 40e-6, 0.3, 0.2, 0.0, drip_rate_hz=20.0, drip_decay_s=0.5)
    rel_flow = np.where(t < 3.0, 1.0, 0.0)
    rate = drip_series(profile, t, rel_flow)
    assert np.all(rate[t < 3.0] == 0.0)
    assert rate[np.searchsorted(t, 3.0 + 1e-9)] == pytest.approx(20.0, rel=0.05)
    assert rate[np.searchsorted(t, 3.5 - 1e-9)] == pytest.approx(20.0 / np.e, rel=0.05)
    assert not drip_series(replace(profile, drip_rate_hz=0.0), t, rel_flow).any()


def test_a_live_scene_ends_its_pour_in_drops_when_asked():
    def pour(**drips):  # tilted 3 s, then upright: fake_mic_node's world, block by block
        scene = PouringScene(
            cont.cylinder('glass', 0.12, 0.03),
            noise=('broadband',),
            snr_db=50.0,
            sample_rate=16000,
            seed=1,
            **drips,
        )
        blocks, flows = [], []
        for k in range(int(5.0 / scene.block_s)):
            blocks.append(scene.step(1.2 if k * scene.block_s < 3.0 else 0.0))
            flows.append(scene.world.relative_flow)
        return np.array(blocks), np.array(flows), scene.block_s

    (a, fa, dt), (b, fb, _) = pour(), pour(drip_rate_hz=20.0, drip_decay_s=1.0)
    np.testing.assert_array_equal(fa, fb)  # drops carry no liquid to speak of
    end = np.nonzero(fa > AUDIBLE_FLOW)[0][-1]
    np.testing.assert_array_equal(a[:end + 1], b[:end + 1])  # nothing before the end
    tail = slice(end + int(0.1 / dt), end + int(1.0 / dt))
    assert np.sqrt(np.mean(b[tail] ** 2)) > 2 * np.sqrt(np.mean(a[tail] ** 2))


def test_dribbling_clips_are_pours_labelled_no_pour_after_their_end():
    for seed in range(3):
        ex = make_example(seed, dribble=True)
        assert ex.pouring.any()
        end = np.nonzero(ex.pouring)[0][-1]
        assert len(ex.pouring) - end > 0.5 / 0.016  # the tail of drops


@pytest.mark.parametrize('rate', [8000, 12000, 192000])
def test_the_scene_sounds_across_fake_mic_nodes_declared_rates(rate):
    # at 8 and 12 kHz (inside its declared 8-192 kHz) it raised an IndexError
    scene = PouringScene(cont.cylinder('glass', 0.12, 0.033), sample_rate=rate)
    blocks = [scene.step(0.8 + 0.02 * k) for k in range(100)]
    audio = np.concatenate(blocks)
    assert len(audio) == sum(map(len, blocks)) > 0 and np.all(np.isfinite(audio))
