# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
import csv
import os

from audio_pouring.cli import main
from audio_pouring.core.containers import cylinder
from audio_pouring.core.model import load_model
from audio_pouring.sim.pour import PourProfile
from audio_pouring.sim.synth import Acoustics
from audio_pouring.sim.synth import render_pour
from audio_pouring.sim.synth import Room
from bench.run import REAL_POUR_S
from bench.run import REAL_RECORDING
import numpy as np
import pytest
import soundfile as sf
import torch


@pytest.fixture(scope='module')
def stereo_wav(tmp_path_factory):
    clip = render_pour(
        cylinder('glass', 0.12, 0.03),
        PourProfile(0.5, 1.5, 30e-6, 0.2, 0.2, 0.0),
        Acoustics(),
        Room(noise={'broadband': -40.0}),
        3.0,
        48000,
        np.random.default_rng(0),
    )
    path = tmp_path_factory.mktemp('rec') / 'pour.wav'
    sf.write(path, np.stack([clip.audio, 0.5 * clip.audio], axis=1), 48000, subtype='PCM_16')
    return path


def test_estimate_writes_a_row_per_frame_and_a_plot(stereo_wav, tmp_path, tiny_model):
    out, png = tmp_path / 'o.csv', tmp_path / 'o.png'
    assert (
        main(
            [
                'estimate',
                str(stereo_wav),
                '--csv',
                str(out),
                '--plot',
                str(png),
                '--model',
                str(tiny_model),
                '--mouth-radius',
                '0.03',
            ]
        )
        == 0
    )
    rows = list(csv.DictReader(open(out)))
    n_frames = 1 + (3 * 16000 - 512) // 256
    assert len(rows) == n_frames
    assert list(rows[0]) == ['time_s', 'air_column_mm', 'pour_probability', 'physics_mm']
    times = [float(r['time_s']) for r in rows]
    assert times[0] == pytest.approx(0.032, abs=0.002) and np.all(np.diff(times) > 0)
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize('rate, warned', [(8000, True), (16000, False), (44100, False)])
def test_estimate_warns_of_audio_sampled_below_what_the_model_hears(
    tmp_path, capsys, tiny_model, rate, warned
):
    path = tmp_path / 'tel.wav'
    sf.write(path, np.random.default_rng(0).normal(0, 0.01, rate), rate)
    assert main(['estimate', str(path), '--csv', str(tmp_path / 'x.csv'), '--model',
                 str(tiny_model)]) == 0
    err = capsys.readouterr().err
    assert ('holds nothing above 4000 Hz' in err) == warned, err


@pytest.mark.parametrize('content', [None, b'', b'not audio at all'])
def test_estimate_explains_a_bad_recording(tmp_path, content, capsys, tiny_model):
    path = tmp_path / 'bad.wav'
    if content is not None:
        path.write_bytes(content)
    assert (
        main(['estimate', str(path), '--csv', str(tmp_path / 'x.csv'), '--model', str(tiny_model)])
        == 2
    )
    err = capsys.readouterr().err
    assert 'bad.wav' in err and 'error' in err


def test_estimate_refuses_a_recording_with_nan_samples(tmp_path, capsys, tiny_model):
    # one NaN would leave the network's state NaN: every frame after it 'no reading'
    x = np.zeros((16000, 1), np.float32)
    x[8000] = np.nan
    path = tmp_path / 'nan.wav'
    sf.write(path, x, 16000, subtype='FLOAT')
    args = ['estimate', str(path), '--csv', str(tmp_path / 'x.csv'), '--model', str(tiny_model)]
    assert main(args) == 2
    assert '1 samples are NaN or inf, the first at 0.500 s' in capsys.readouterr().err
    assert (tmp_path / 'x.csv').is_file()  # (the rows before it are kept)


def test_estimate_refuses_float_audio_beyond_full_scale_as_the_node_does(
    tmp_path, capsys, tiny_model
):
    # int16 values in a float WAV: read as they are, a pour heard in silence
    x = np.random.default_rng(0).normal(0.0, 3000.0, (16000, 1)).astype(np.float32)
    path = tmp_path / 'int_as_float.wav'
    sf.write(path, x, 16000, subtype='FLOAT')
    args = ['estimate', str(path), '--csv', str(tmp_path / 'x.csv'), '--model', str(tiny_model)]
    assert main(args) == 2
    assert 'beyond the [-1, 1] of float audio' in capsys.readouterr().err


def test_a_mouth_radius_in_millimetres_is_refused(stereo_wav, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(['estimate', str(stereo_wav), '--csv', str(tmp_path / 'x.csv'), '--mouth-radius',
              '30'])
    assert exit_.value.code == 2
    assert 'millimetres' in capsys.readouterr().err
    assert not (tmp_path / 'x.csv').exists()


def test_a_missing_model_is_a_clear_error(stereo_wav, tmp_path, capsys):
    assert (
        main(
            [
                'estimate',
                str(stereo_wav),
                '--csv',
                str(tmp_path / 'x.csv'),
                '--model',
                str(tmp_path / 'none.pt'),
            ]
        )
        == 2
    )
    assert 'model file not found' in capsys.readouterr().err


# ../shared is beside the checkout for developers and CI, not in a colcon workspace:
# skip there, but never in CI, where a missing recording must fail.
needs_shared = pytest.mark.skipif(
    not REAL_RECORDING.is_file() and not os.environ.get('CI'),
    reason=f'{REAL_RECORDING} is not here (no ../shared beside the checkout)',
)


@needs_shared
def test_the_real_recording_falls_during_the_pour_and_is_silent_outside():
    """The shipped model on the one real pour (../shared/data/real, in CI too)."""
    from audio_pouring.analysis.estimate import score_known_pour
    from audio_pouring.resources import default_model_path

    r = score_known_pour(REAL_RECORDING, REAL_POUR_S, default_model_path())
    assert r['reading_fraction_outside_pour'] < 0.01
    assert r['reading_fraction_during_pour'] > 0.5
    assert r['trend_mm_per_s'] < -3.0 and r['start_mm'] - r['end_mm'] > 30.0
    assert r['max_jump_mm'] <= 10.0  # between consecutive frames once locked on


@needs_shared
def test_the_controller_hears_the_real_pour_as_one_and_stops_it_at_its_target():
    """The real pour's readings, fed to the controller as inference_node publishes them."""
    from audio_pouring.analysis.estimate import estimate
    from audio_pouring.core.control import PourConfig
    from audio_pouring.core.control import PourController
    from audio_pouring.core.control import PourState
    from audio_pouring.resources import default_model_path

    readings, _, _ = estimate(REAL_RECORDING, default_model_path(), 0.03)
    heard = [r for r in readings if r.air_column_mm is not None]
    target = 0.5 * (heard[30].air_column_mm + heard[-30].air_column_mm) / 1e3
    # (the recording runs 10.7 s before the pour starts: more than the hear_timeout a
    # pour started by the controller gets)
    c = PourController(
        PourConfig(target_air_column=target, stop_compensation=False, hear_timeout=30.0)
    )
    c.on_joints(0.0, c.cfg.start_pose, [0.0] * 6)
    c.on_air_column(0.0, None)
    c.start(0.0)
    for r in readings:
        c.on_joints(r.time_s, c.cfg.start_pose, [0.1] + [0.0] * 5)
        c.on_air_column(r.time_s, None if r.air_column_mm is None else r.air_column_mm / 1e3)
        c.tick(r.time_s)
        if c.state != PourState.POURING:
            break
    # heard (readings in one run, gaps of no reading and all) and stopped on its reading
    assert c.state == PourState.STOPPING, (c.state, c.result.reason)
    assert c.result.air_column_at_stop <= target


def test_ensemble_combines_model_files_and_refuses_mismatched_ones(tiny_model, tmp_path, capsys):
    from audio_pouring.core.model import ModelConfig
    from audio_pouring.core.model import PouringEnsemble
    from audio_pouring.core.model import PouringNet
    from audio_pouring.core.model import save_model

    out = tmp_path / 'ens.pt'
    assert main(['ensemble', str(tiny_model), str(tiny_model), '--out', str(out)]) == 0
    model = load_model(out)
    assert isinstance(model, PouringEnsemble) and len(model.members) == 2
    assert model.cfg.trained['command'] == 'audio-pouring ensemble tiny.pt tiny.pt'

    small = tmp_path / 'small.pt'
    save_model(PouringNet(ModelConfig(hidden=64, norm_mean=tuple([-60.0] * 257))).eval(), small)
    capsys.readouterr()
    assert main(['ensemble', str(tiny_model), str(small), '--out', str(tmp_path / 'x.pt')]) == 2
    assert 'differ in' in capsys.readouterr().err and not (tmp_path / 'x.pt').exists()
    assert main(['ensemble', str(tiny_model), '--out', str(tmp_path / 'x.pt')]) == 2
    assert 'two or more' in capsys.readouterr().err


def test_train_goes_on_from_a_model_with_tilting_pours_and_keeps_its_config(tmp_path, tiny_model):
    from audio_pouring.core.model import ensemble
    from audio_pouring.core.model import save_model
    from audio_pouring.learn.train import train

    init = load_model(tiny_model)
    kw = {
        'steps': 4,
        'batch': 2,
        'train_seeds': range(0, 3),
        'val_seeds': range(500000, 500002),
        'cache_dir': tmp_path,
        'tilting': 2,
    }
    out = tmp_path / 'next.pt'
    train(init=tiny_model, out=out, **kw)
    model = load_model(out)
    assert model.cfg.norm_mean == init.cfg.norm_mean and model.cfg.span_mm == init.cfg.span_mm
    assert not torch.equal(model.encoder.weight_hh_l0, init.encoder.weight_hh_l0)
    command = model.cfg.trained['command']
    assert '--tilting 2' in command and command.endswith('--init tiny.pt')
    both = tmp_path / 'both.pt'
    save_model(ensemble([init, init], {}), both)
    with pytest.raises(ValueError, match='ensemble'):
        train(init=both, **kw)


def test_train_and_finetune_pass_on_only_what_was_given(monkeypatch):
    # Fine-tuning once ran 12000 steps (the training default) and dropped --lr and
    # --batch: what is not given is left to the function's own defaults.
    import audio_pouring.learn.finetune
    import audio_pouring.learn.train

    calls = []

    def fake_finetune(init, bags, out, **kw):
        calls.append(kw)
        return {'before': {}, 'after': {}}

    monkeypatch.setattr(audio_pouring.learn.finetune, 'finetune', fake_finetune)
    monkeypatch.setattr(audio_pouring.learn.train, 'train', lambda **kw: calls.append(kw))
    base = ['finetune', 'b1', 'b2', '--init', 'm.pt', '--out', 'o.pt']
    assert main(base + ['--lr', '1e-5', '--batch', '4', '--synthetic', '0.25']) == 0
    assert calls[-1] == {'seed': 0, 'lr': 1e-5, 'batch': 4, 'synthetic': 0.25}  # steps: its own
    assert main(['train', '--out', 'o.pt', '--lr', '1e-3', '--tilting', '600']) == 0
    assert calls[-1] == {'seed': 0, 'out': 'o.pt', 'threads': 2, 'init': None, 'lr': 1e-3,
                         'tilting': 600}
    n = len(calls)
    training_only, fine_tuning_only = ['--tilting', '600'], ['--hold-out-every', '4']
    for wrong in (base + training_only, ['train', '--out', 'o.pt'] + fine_tuning_only):
        with pytest.raises(SystemExit):  # argparse: an option of the other verb
            main(wrong)
    assert len(calls) == n


@pytest.mark.parametrize(
    'args, why',
    [
        (['--container', 'mug2'], "container 'mug2' is not in"),
        (['--pours', '0'], 'at least 1'),
        # its third pour (+50 %) is above the 120 mm glass: said before two pours ran
        (['--target', '0.1', '--pours', '3'], 'pour 3 of 3, to 0.1500 m: target_air_column'),
    ],
)
def test_demo_refuses_what_it_cannot_pour_before_starting_a_node(args, why, capsys):
    assert main(['demo'] + args) == 2
    assert why in capsys.readouterr().err


def test_estimate_streams_a_long_recording_in_the_memory_of_a_short_one(tmp_path):
    # it held the whole recording and every frame: a 3-hour WAV took 8.3 GB
    import resource
    import subprocess
    import sys

    def peak_after(seconds):
        path = tmp_path / f'{seconds}s.wav'
        rng = np.random.default_rng(0)
        with sf.SoundFile(path, 'w', 16000, 1, 'PCM_16') as f:
            for _ in range(seconds // 60 or 1):
                f.write((0.01 * rng.standard_normal(16000 * min(seconds, 60))).astype(np.float32))
        args = ['estimate', str(path), '--csv', str(tmp_path / 'x.csv')]
        subprocess.run([sys.executable, '-m', 'audio_pouring.cli', *args], check=True)
        return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB, the largest yet

    short = peak_after(60)
    long = peak_after(900)  # 15 x longer: 56 000 frames
    assert long - short < 40_000, (short, long)  # KiB


def test_version_is_the_installed_one_and_steps_0_is_refused_before_any_work(capsys, tmp_path):
    from importlib import metadata

    with pytest.raises(SystemExit) as exit_:
        main(['--version'])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f'audio-pouring {metadata.version("audio_pouring")}'
    for verb in ('train', 'finetune'):
        with pytest.raises(SystemExit) as exit_:
            main([verb, '--steps', '0', '--out', str(tmp_path / 'm.pt')])
        assert exit_.value.code == 2 and 'must be 1 or more' in capsys.readouterr().err
    assert not (tmp_path / 'm.pt').exists()


def _options_help(verb):
    """{dest: (default, help as --help prints it)} of a verb's options."""
    from audio_pouring.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == 'command').choices[verb]
    fmt = sub._get_formatter()
    return {
        a.dest: (a.default, fmt._expand_help(a) if a.help else '')
        for a in sub._actions if a.option_strings and a.dest != 'help'
    }


def test_help_shows_each_default_a_user_could_pass():
    opts = _options_help('train')
    assert opts['seed'][1].endswith('(default: 0)') and opts['threads'][1].endswith('(default: 2)')
    assert '(default' not in opts['out'][1]  # required: it has none
    assert 'default: glass' in _options_help('demo')['container'][1]


@pytest.mark.parametrize('verb, function', [
    ('train', 'audio_pouring.learn.train:train'),
    ('finetune', 'audio_pouring.learn.finetune:finetune'),
])
def test_help_says_the_defaults_the_training_functions_have(verb, function):
    # these options pass only when given (cli._args.given): the function's default is the
    # one that runs, and the help must say that one
    import importlib
    import inspect
    import re

    module, name = function.split(':')
    params = inspect.signature(getattr(importlib.import_module(module), name)).parameters
    verb_module = importlib.import_module(f'audio_pouring.cli.{verb}')
    checked = 0
    for dest, (_, text) in _options_help(verb).items():
        if dest not in verb_module.OPTIONAL:
            continue
        said = re.search(r'\(default:? ([^)]*)\)', text)
        real = params[dest].default
        if real is None:  # nothing to say but what None means
            continue
        assert said, f'{verb} --{dest}: its help does not say its default {real!r}'
        value = said.group(1)
        if isinstance(real, str):
            assert value == real, (dest, value, real)
        else:
            assert float(value) == pytest.approx(float(real)), (dest, value, real)
        checked += 1
    assert checked >= 3


def test_estimate_reads_as_a_robot_told_its_container_does(
    stereo_wav, tmp_path, tiny_model, capsys
):
    out = tmp_path / 'told.csv'
    args = ['estimate', str(stereo_wav), '--csv', str(out), '--model', str(tiny_model)]
    assert main(args + ['--container', 'glass', '--tracker-weight', '0.75']) == 0
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert any(r['physics_mm'] for r in rows)  # the tracker, told the glass, reads too
    assert main(args + ['--container', 'no_such_cup']) == 2
    assert main(args + ['--tracker-weight', '0.75']) == 2  # no container: no tracker
    (tmp_path / 'bottles.yaml').write_text(
        'containers:\n  carafe: {profile: [[0.0, 0.048], [0.15, 0.048], [0.25, 0.022]]}\n'
    )
    told = ['--container', 'carafe', '--containers-file', str(tmp_path / 'bottles.yaml')]
    assert main(args + told + ['--tracker-weight', '0.75']) == 0
    assert 'the network alone' in capsys.readouterr().err
    with open(out) as f:
        assert not any(r['physics_mm'] for r in csv.DictReader(f))  # a neck: no tracker


def test_estimate_never_writes_over_its_own_recording(stereo_wav, tmp_path, capsys):
    rec = tmp_path / 'pour.wav'
    rec.write_bytes(stereo_wav.read_bytes())
    for out in (['--csv', str(rec)], ['--csv', str(tmp_path / 'x.csv'), '--plot', str(rec)]):
        # (--csv was opened, and so emptied, before the recording was read)
        assert main(['estimate', str(rec), *out]) == 2
        assert 'is the recording' in capsys.readouterr().err
        assert rec.read_bytes() == stereo_wav.read_bytes()


@pytest.mark.parametrize('args, why', [
    (['estimate', 'REC', '--csv', 'TMP'], 'is a folder'),  # (IsADirectoryError, a traceback)
    (['estimate', 'REC', '--csv', 'TMP/no/x.csv'], 'does not exist'),
    (['score-real', 'TMP', '--json', 'TMP'], 'is a folder'),  # (after the whole score)
    (['score-real', 'TMP', '--tracker-weight', '2'], 'a share, 0 .. 1'),  # (scored anyway)
    (['score-real', 'TMP', '--tracker-weight', 'nan'], 'a share, 0 .. 1'),
    (['finetune', 'B', '--init', 'M', '--out', 'TMP/no/m.pt'], 'does not exist'),  # (30 min on)
])
def test_an_output_or_share_that_cannot_be_used_is_refused_before_any_work(
    stereo_wav, tmp_path, capsys, args, why
):
    args = [a.replace('REC', str(stereo_wav)).replace('TMP', str(tmp_path)) for a in args]
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2 and why in capsys.readouterr().err


def test_an_os_error_is_one_clear_line_not_a_traceback(tmp_path, capsys):
    a_file = tmp_path / 'clips.csv'
    a_file.write_text('')
    assert main(['score-real', str(a_file)]) == 2  # (NotADirectoryError escaped)
    assert 'Not a directory' in capsys.readouterr().err


def test_estimate_refuses_clipped_audio_where_it_starts_and_keeps_the_rows_before(
    tmp_path, capsys, tiny_model
):
    rng = np.random.default_rng(0)
    clean = 0.01 * rng.standard_normal(32000)  # 2 s
    square = np.sign(np.sin(2 * np.pi * 500 * np.arange(16000) / 16000))  # full scale
    path = tmp_path / 'clips.wav'
    sf.write(path, np.concatenate([clean, square]).astype(np.float32), 16000, subtype='FLOAT')
    out = tmp_path / 'x.csv'
    assert main(['estimate', str(path), '--csv', str(out), '--model', str(tiny_model)]) == 2
    # (it said 'the first at 0.000 s', the start of the 10 s block, and kept no row)
    assert 'clipped' in (err := capsys.readouterr().err) and 'the first at 2.000 s' in err
    with open(out) as fh:
        times = [float(r['time_s']) for r in csv.DictReader(fh)]
    assert len(times) > 100 and max(times) <= 2.0
