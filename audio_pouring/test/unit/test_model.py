# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from pathlib import Path
import subprocess
import sys

from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.model import ensemble
from audio_pouring.core.model import load_model
from audio_pouring.core.model import ModelConfig
from audio_pouring.core.model import ModelConfigError
from audio_pouring.core.model import PouringEnsemble
from audio_pouring.core.model import PouringNet
from audio_pouring.core.model import save_model
from audio_pouring.core.model import StreamingModel
from audio_pouring.core.model_config import KINDS
from audio_pouring.core.model_config import read_model_config
from audio_pouring.resources import default_model_path
import numpy as np
import pytest
import torch


def _model(kind, seed=0):
    torch.manual_seed(seed)
    m = PouringNet(
        ModelConfig(kind=kind, norm_mean=tuple([-40.0] * 257), norm_std=tuple([20.0] * 257))
    )
    m.train()
    with torch.no_grad():  # give BatchNorm non-trivial running statistics
        for _ in range(3):
            m(torch.randn(4, 40, 257) * 20 - 40)
    return m.eval()


def _ensemble(kind, n=3):
    return ensemble([_model(kind, seed) for seed in range(n)], {'command': 'test'})


@pytest.mark.parametrize('radius', [None, 0.021])
@pytest.mark.parametrize('members', [0, 3])
@pytest.mark.parametrize('kind', KINDS)
def test_streaming_step_equals_batch_forward(kind, members, radius):
    m = _ensemble(kind, members) if members else _model(kind)
    x = torch.randn(1, 120, 257) * 25 - 45
    with torch.no_grad():
        y = m(x, None if radius is None else torch.tensor([radius]))[0]
    s = StreamingModel(m, radius)
    out = np.array([s.step(f) for f in x[0].numpy()])
    np.testing.assert_allclose(out[:, 0], m.to_mm(y).numpy(), atol=1e-3)
    np.testing.assert_allclose(out[:, 1], torch.sigmoid(y[:, 1]).numpy(), atol=1e-5)
    s.reset()
    np.testing.assert_allclose(s.step(x[0, 0].numpy())[0], out[0, 0], atol=1e-6)


def test_save_load_round_trip(tmp_path):
    m = _model('lstm')
    path = tmp_path / 'm.pt'
    save_model(m, path)
    m2 = load_model(path, DspConfig())
    x = torch.randn(2, 30, 257)
    with torch.no_grad():
        torch.testing.assert_close(m(x), m2(x))
    assert m2.cfg == m.cfg
    assert read_model_config(path) == m.cfg


def test_ensemble_is_the_mean_of_its_members_and_round_trips(tmp_path):
    members = [_model('lstm', seed) for seed in range(3)]
    x = torch.randn(2, 30, 257) * 25 - 45
    with torch.no_grad():
        ys = [m(x) for m in members]
    e = ensemble(members, {'command': 'test'})
    path = tmp_path / 'e.pt'
    save_model(e, path)
    e2 = load_model(path, DspConfig())
    assert isinstance(e2, PouringEnsemble) and len(e2.members) == 3
    assert e2.cfg == e.cfg and len(e2.cfg.trained['members']) == 3
    assert read_model_config(path) == e.cfg
    with torch.no_grad():
        y = e2(x)
    mean_ha = torch.stack([m.to_mm(v) for m, v in zip(members, ys)]).mean(0)
    torch.testing.assert_close(e2.to_mm(y), mean_ha)
    presence = torch.stack([torch.sigmoid(v[..., 1]) for v in ys]).mean(0)
    torch.testing.assert_close(torch.sigmoid(y[..., 1]), presence)
    # a member alone differs from the mean: the test can tell them apart
    assert not torch.allclose(e2.to_mm(y), members[0].to_mm(ys[0]))


def test_a_streamed_ensemble_says_how_far_apart_its_members_read():
    members = [_model('lstm', seed) for seed in range(3)]
    frame = np.random.default_rng(0).normal(-45, 25, 257).astype(np.float32)
    alone = [StreamingModel(m).step(frame)[0] for m in members]
    both = StreamingModel(ensemble(members))
    assert both.step(frame)[0] == pytest.approx(np.mean(alone), abs=1e-3)
    assert both.variance_mm2 == pytest.approx(np.var(alone, ddof=1), rel=1e-3)
    assert both.variance_mm2 > 0.0
    one = StreamingModel(members[0])
    one.step(frame)
    assert one.variance_mm2 == 0.0  # one model has no spread: unknown


def test_ensemble_of_mismatched_configs_is_refused():
    other = PouringNet(ModelConfig(hidden=64, norm_mean=tuple([-40.0] * 257)))
    with pytest.raises(ModelConfigError, match=r"differ in \['hidden', 'norm_std'\]"):
        ensemble([_model('lstm'), other])


def test_model_for_another_dsp_is_refused(tmp_path):
    path = tmp_path / 'm.pt'
    save_model(_model('gru'), path)
    with pytest.raises(ModelConfigError, match='running DSP'):
        load_model(path, DspConfig(hop=128))


# Both readers of a model file: the whole model, and the config alone without torch
READERS = (load_model, read_model_config)


@pytest.mark.parametrize('read', READERS)
def test_unknown_config_version_is_refused(tmp_path, read):
    m = _model('fc')
    blob = {'config': {**m.cfg.to_dict(), 'version': 99}, 'state_dict': m.state_dict()}
    torch.save(blob, tmp_path / 'm.pt')
    with pytest.raises(ModelConfigError, match='version 99'):
        read(tmp_path / 'm.pt')


@pytest.mark.parametrize('read', READERS)
def test_pickled_module_is_refused(tmp_path, read):
    torch.save(_model('lstm'), tmp_path / 'whole.pt')  # the research code's format
    with pytest.raises(ModelConfigError, match='not an audio_pouring model'):
        read(tmp_path / 'whole.pt')


@pytest.mark.parametrize('read', READERS)
def test_a_file_that_is_no_model_is_refused(tmp_path, read):
    (tmp_path / 'notes.pt').write_text('not a model\n')
    with pytest.raises(ModelConfigError, match='not an audio_pouring model'):
        read(tmp_path / 'notes.pt')


@pytest.mark.parametrize('read', READERS)
def test_missing_file_is_a_clear_error(tmp_path, read):
    with pytest.raises(FileNotFoundError, match='model file not found'):
        read(tmp_path / 'nope.pt')
    with pytest.raises(FileNotFoundError, match='is a folder, not a model file'):
        read(tmp_path)


def test_the_controller_reads_the_shipped_models_span_without_torch_or_scipy_signal():
    # pour_controller_node validates its target against the span: torch and the
    # whole model cost it 1.5 s and ~200 MB at start-up, scipy.signal another 1.0 s
    code = (
        'import sys\n'
        'from audio_pouring.resources import default_model_path\n'
        'from audio_pouring.nodes import pour_controller_node as n\n'
        'print(*n.read_model_config(default_model_path()).span_m)\n'
        'assert "torch" not in sys.modules, "torch was imported"\n'
        'assert "scipy.signal" not in sys.modules, "scipy.signal was imported"\n'
    )
    out = subprocess.run(
        [sys.executable, '-c', code],
        cwd=Path(__file__).resolve().parents[2],  # the source tree, as the tests import it
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    span_mm = load_model(default_model_path()).cfg.span_mm
    assert [float(v) for v in out.stdout.split()] == [v / 1000.0 for v in span_mm]


def test_the_mouth_radius_input_matters_and_unknown_is_not_zero():
    m = _model('lstm')
    x = torch.randn(1, 20, 257) * 25 - 45
    with torch.no_grad():
        unknown = m(x)
        r30 = m(x, torch.tensor([0.03]))  # the reference radius scales to 0, flag 1
        r45 = m(x, torch.tensor([0.045]))
    assert not torch.allclose(unknown, r30) and not torch.allclose(r30, r45)


def test_a_models_span_is_where_its_training_labels_lie_not_their_extremes():
    from audio_pouring.learn.train import label_span_mm

    # a few frames at the brim among many from 20 to 200 mm: the span leaves them out
    air = np.concatenate([np.linspace(20.0, 200.0, 5000), [0.0, 0.5, 1.0]])
    assert label_span_mm(air) == (20.0, 200.0)
    assert label_span_mm(np.full(100, 7.3)) == (7.0, 8.0)  # whole mm, rounded outward


@pytest.mark.parametrize('name', ['pouringnet_lstm.pt', 'pouringnet_lstm_real.pt',
                                  'audio_gru.pt', 'audio_fc.pt'])
def test_no_shipped_model_claims_the_brim(name):
    # their training pours stop short of the brim; a span from 0.0 let targets reach it
    from audio_pouring.core.targets import MIN_AIR_COLUMN_M

    lo, hi = read_model_config(default_model_path().parent / name).span_m
    assert 0.005 <= lo <= MIN_AIR_COLUMN_M and hi < 0.26
