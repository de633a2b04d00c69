# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The stop replay: a recorded pour through the nodes' code, its stop scored by the label."""

from dataclasses import replace

from audio_pouring.core.containers import cylinder
from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.dsp import frame_end_s
from audio_pouring.core.dsp import StftFramer
from audio_pouring.core.estimator import ModelReadout
from audio_pouring.core.model import load_model
from audio_pouring.learn.sow import Clip
from audio_pouring.learn.stop_replay import label_at_agreed_targets
from audio_pouring.learn.stop_replay import reader_bounds
from audio_pouring.learn.stop_replay import replay_clip
from audio_pouring.learn.stop_replay import replay_readings
from audio_pouring.learn.stop_replay import replay_targets
from audio_pouring.learn.stop_replay import stop_error_mm
from audio_pouring.learn.stop_replay import stop_replay
from audio_pouring.resources import default_model_path
from audio_pouring.sim.pour import PourProfile
from audio_pouring.sim.synth import Acoustics
from audio_pouring.sim.synth import render_pour
from audio_pouring.sim.synth import Room
import numpy as np
import pytest
import soundfile as sf
import torch

SR = 16000
HEIGHT, RADIUS, FLOW = 0.12, 0.03, 40e-6  # m, m, m^3/s: full in about 8.5 s


def _clip(path, height, d_bottom, d_top, label_s, duration_s=None):
    return Clip(
        item=path.stem,
        container='test_glass',
        d_top_m=d_top,
        d_bottom_m=d_bottom,
        height_m=height,
        shape='cylindrical',
        material='glass',
        lead_silence_s=0.0,
        duration_s=duration_s or label_s,
        label_duration_s=label_s,
        crude=False,
        path=path,
    )


@pytest.fixture(scope='module')
def model():
    torch.set_num_threads(1)
    return load_model(default_model_path())


@pytest.fixture(scope='module')
def poured(tmp_path_factory):
    """Render a pour at a steady flow from t = 0 until the glass is full, as a clip."""
    fill_s = np.pi * RADIUS**2 * HEIGHT / FLOW
    sim = render_pour(
        cylinder('test_glass', HEIGHT, RADIUS),
        PourProfile(0.0, fill_s, FLOW, 0.05, 0.2, 0.0),
        Acoustics(),
        Room(noise={'broadband': -40.0}),
        fill_s,
        SR,
        np.random.default_rng(0),
    )
    path = tmp_path_factory.mktemp('pour') / 'pour.wav'
    sf.write(path, sim.audio, SR, subtype='PCM_16')
    return _clip(path, HEIGHT, 2 * RADIUS, 2 * RADIUS, fill_s)


@pytest.fixture(scope='module')
def silence(tmp_path_factory):
    path = tmp_path_factory.mktemp('silence') / 'silence.wav'
    sf.write(path, np.zeros(3 * SR), SR, subtype='PCM_16')
    return _clip(path, HEIGHT, 2 * RADIUS, 2 * RADIUS, 3.0)


def test_the_stop_error_is_the_label_after_the_stop_lead(tmp_path):
    # a cylinder fills linearly: H_a(t) = H (1 - t / T)
    glass = _clip(tmp_path / 'c.wav', 0.1, 0.06, 0.06, 10.0)
    assert stop_error_mm(glass, 4.82, 0.18, 0.04) == pytest.approx(10.0)
    # a frustum r 20 -> 40 mm over 100 mm holds 19/56 of its volume below 50 mm
    cone = _clip(tmp_path / 'f.wav', 0.1, 0.04, 0.08, 5.6)
    assert stop_error_mm(cone, 1.72, 0.18, 0.06) == pytest.approx(-10.0, abs=1e-3)
    # stopped past the brim: full (H_a 0), overfilled by the whole target
    assert stop_error_mm(glass, 9.9, 0.18, 0.04) == pytest.approx(-40.0)


def test_a_pour_heard_to_its_target_stops_there(poured, model):
    target = 0.5 * HEIGHT
    r = replay_clip(poured, model, target)
    assert r['outcome'] == 'stop', r['reason']
    assert r['stop_lead_s'] > 0
    # scored by the label at the stop plus the lead, not by what the controller heard
    landed = HEIGHT * (1 - (r['stop_time_s'] + r['stop_lead_s']) / poured.label_duration_s)
    assert r['error_mm'] == pytest.approx(1e3 * (landed - target), abs=0.01)
    at_stop = HEIGHT * (1 - r['stop_time_s'] / poured.label_duration_s)
    assert r['label_at_stop_mm'] == pytest.approx(1e3 * at_stop, abs=0.01)
    # the simulated pour is the label: heard well, it stops within a few mm
    assert abs(r['error_mm']) < 5.0
    # on the recording's own clock: the stop comes when the label says the target is near
    due = (1 - target / HEIGHT) * poured.label_duration_s - r['stop_lead_s']
    assert r['stop_time_s'] == pytest.approx(due, abs=0.3)


def test_one_perception_for_several_targets_is_each_pour_alone(poured, model):
    targets = (0.3 * HEIGHT, 0.7 * HEIGHT)
    together = replay_targets(poured, model, targets)
    alone = [replay_clip(poured, model, t) for t in targets]
    keys = ('outcome', 'stop_time_s', 'error_mm', 'heard_at_stop_mm')
    assert [[r[k] for k in keys] for r in together] == [[r[k] for k in keys] for r in alone]
    assert together[0]['stop_time_s'] > together[1]['stop_time_s']


def test_silence_never_stops_and_is_counted(silence, model):
    s = stop_replay([silence], lambda clip: model)
    assert s['silent_clips'] == 1
    assert (s['pours'], s['stops'], s['no_stop'], s['aborts']) == (3, 0, 3, 0)
    assert s['median_abs_mm'] is None
    assert all(r['stop_time_s'] is None and r['error_mm'] is None for r in s['per_pour'])
    assert s['by_target']['50%']['no_stop'] == 1


def test_targets_the_node_would_refuse_are_skipped_and_counted(silence, model):
    tall = replace(silence, height_m=0.5)  # 70 % is 350 mm: beyond the model's span
    assert 0.7 * tall.height_m > model.cfg.span_m[1] > 0.5 * tall.height_m
    s = stop_replay([tall], lambda clip: model)
    assert s['skipped'] == {'70%': 1}
    assert s['pours'] == 2
    assert s['by_target']['70%']['pours'] == 0


def test_the_replay_shows_its_progress(silence, model, capsys):
    # the whole set takes minutes: a silent command looks hung
    stop_replay([silence, silence], lambda clip: model)
    err = capsys.readouterr().err
    assert 'stop replay:' in err and '/2 ' in err  # the bar, with the clips in all


def _heard_mm(clip, model):
    """Read the clip as ModelReadout does, frame by frame: mm, nan for none."""
    readout = ModelReadout(model, clip.mouth_radius_m)
    samples, _ = clip.audio()
    frames = StftFramer(model.cfg.dsp).push(samples)
    return np.array([np.nan if r is None else r for r, _ in map(readout.step, frames)])


def test_readings_replayed_are_the_audio_replayed(poured, model):
    targets = (0.3 * HEIGHT, 0.7 * HEIGHT)
    from_audio = replay_targets(poured, model, targets)
    from_readings = replay_readings(poured, _heard_mm(poured, model), targets)
    keys = ('outcome', 'stop_time_s', 'error_mm', 'heard_at_stop_mm')
    assert [[r[k] for k in keys] for r in from_readings] == [
        [r[k] for k in keys] for r in from_audio
    ]


def test_the_bounds_replay_the_label_and_the_reader_nearest_it(poured, model):
    heard = _heard_mm(poured, model)
    off = heard + 30.0  # a reader 30 mm long: never the nearest to the label
    readings = {poured.item: {'network': off, 'tracker': heard, 'fused': off}}
    b = reader_bounds([poured], readings, lambda clip: model)
    # on the label itself, what is left is the stop rule's: a few mm
    assert b['label']['stops'] == 3 and b['label']['p95_abs_mm'] < 4.0
    alone = replay_readings(poured, heard, [s * HEIGHT for s in (0.3, 0.5, 0.7)])
    p95 = np.percentile([abs(r['error_mm']) for r in alone], 95)
    assert b['best_reader']['p95_abs_mm'] == pytest.approx(p95)


def test_the_label_at_a_target_is_read_where_the_two_readers_agree_on_reaching_it(poured, model):
    label = 1e3 * poured.air_column_m(frame_end_s(np.arange(600), DspConfig()))
    network, tracker = label + 12.0, label + 10.0  # agree (2 mm apart), mean 11 mm above it
    near_half = np.abs(label + 11.0 - 0.5e3 * HEIGHT) < 10.0
    tracker[near_half] = np.nan  # no agreement anywhere near the 50 % target
    readings = {poured.item: {'network': network, 'tracker': tracker}}
    floor = label_at_agreed_targets([poured], readings, lambda clip: model)
    assert (floor['pours'], floor['agreed']) == (3, 2)
    # label minus the agreed mean, not minus the target (that is 11 to 16 mm here)
    assert floor['median_abs_mm'] == pytest.approx(11.0)
    assert floor['p95_abs_mm'] == pytest.approx(11.0)


def test_readings_of_other_frames_than_the_clips_are_refused(tmp_path, model):
    path = tmp_path / 'eight_khz.wav'
    sf.write(path, np.zeros(8000), 8000, subtype='PCM_16')
    with pytest.raises(ValueError, match='8000 Hz'):
        replay_readings(_clip(path, HEIGHT, 0.06, 0.06, 1.0), np.zeros(10), [0.05])
