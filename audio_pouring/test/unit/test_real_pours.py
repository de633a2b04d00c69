# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The real-pour score's pieces: the weak label, the folds, the batch path, a real clip."""

import os

from audio_pouring.core.containers import Container
from audio_pouring.core.fusion import fuse
from audio_pouring.core.model import ModelConfig
from audio_pouring.core.model import PouringNet
from audio_pouring.learn import finetune_real
from audio_pouring.learn import real_score
from audio_pouring.learn import sow
from bench.run import SOW_TRAIN
import numpy as np
import pytest
import torch

# ../shared is beside a checkout (developers, CI), not in a colcon workspace: skip there,
# never in CI, where missing data must fail
needs_sow = pytest.mark.skipif(
    not (SOW_TRAIN / 'clips.csv').is_file() and not os.environ.get('CI'),
    reason=f'{SOW_TRAIN} is not here (no ../shared beside the checkout)',
)


def test_the_frustum_label_runs_from_the_brim_to_full_with_the_volume_linear_in_time():
    h, rb, rt, duration = 0.1, 0.025, 0.035, 8.0
    t = np.linspace(0, duration, 41)
    ha = sow.frustum_air_column_m(t, duration, h, rb, rt)
    assert ha[0] == pytest.approx(h) and ha[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(ha) < 0)
    v = sow.frustum_volume(h - ha, h, rb, rt)
    assert np.allclose(v, v[-1] * t / duration, atol=1e-4 * v[-1])
    assert sow.frustum_air_column_m(duration / 4, duration, h, 0.03, 0.03) == pytest.approx(0.075)


def test_the_batch_readout_equals_the_streaming_one():
    torch.manual_seed(0)
    net = PouringNet(ModelConfig(hidden=16, head_hidden=8)).eval()
    frames = np.random.default_rng(0).normal(-60, 20, (120, 257)).astype(np.float32)
    assert real_score.check_streaming(net, frames, 0.03) < 1e-3
    cup = Container('cup', ((0.0, 0.025), (0.1, 0.03)))
    assert real_score.check_streaming(net, frames, 0.03, cup, 0.75) < 1e-3


def test_the_fused_reading_is_the_network_pulled_toward_the_tracker():
    assert fuse(60.0, 40.0, 0.75) == pytest.approx(45.0)
    assert fuse(60.0, None, 0.75) == 60.0  # the tracker has none: the network's
    assert fuse(None, 40.0, 0.75) is None  # the network hears no pour: none
    assert fuse(60.0, 40.0, 0.0) == 60.0
    assert fuse(160.0, 40.0, 0.75, ceiling_mm=130.0) == 40.0  # the network above the brim
    assert fuse(160.0, None, 0.75, ceiling_mm=130.0) is None  # ... and no tracker reading
    assert fuse(160.0, None, 0.0, ceiling_mm=130.0) == 160.0  # not fusing: the network's
    net = np.array([60.0, np.nan, 50.0, 150.0])
    cup = Container('cup', ((0.0, 0.03), (0.12, 0.03)))  # its tracker reads up to 130 mm
    fused = real_score.fused_readings(net, np.array([40.0, 30.0, np.nan, 45.0]), 0.5, cup)
    assert fused[0] == pytest.approx(50.0) and np.isnan(fused[1]) and fused[2] == 50.0
    assert fused[3] == 45.0


def test_the_label_floor_is_measured_only_where_the_two_readings_agree():
    label = np.array([100.0, 90.0, 80.0, 70.0])
    network = {'reading': np.array([110.0, 90.0, np.nan, 50.0]), 'label': label}
    tracker = {'reading': np.array([108.0, 70.0, 80.0, 52.0])}
    # a second clip, agreeing on its one frame 2 mm from the label
    network2 = {'reading': np.array([40.0, 30.0]), 'label': np.array([42.0, 10.0])}
    tracker2 = {'reading': np.array([40.0, 60.0])}
    floor = real_score.label_floor([network, network2], [tracker, tracker2], agree_mm=5.0)
    # clip 1: frames 0 and 3 agree (mean 109 and 51: 9 and 19 from the label); 1 and 2 do not
    assert floor['share_of_frames'] == 0.5
    assert floor['median_mm'] == pytest.approx(9.0)  # of the frames 9, 19 and 2
    assert floor['median_clip_mae_mm'] == pytest.approx(8.0)  # of the clips' 14 and 2
    assert floor['mean_clip_mae_mm'] == pytest.approx(8.0)
    skewed = real_score.label_floor([network, network2, network2],
                                    [tracker, tracker2, tracker2], agree_mm=5.0)
    assert skewed['median_clip_mae_mm'] == pytest.approx(2.0)
    assert skewed['mean_clip_mae_mm'] == pytest.approx(6.0)  # (14 + 2 + 2) / 3


def test_the_balanced_median_weighs_every_container_the_same():
    maes = [1.0, 1.0, 1.0, 1.0, 10.0, 20.0]
    containers = ['often', 'often', 'often', 'often', 'once', 'also_once']
    assert np.median(maes) == 1.0  # the container poured four times decides it
    assert real_score.balanced_median(maes, containers) == 10.0
    # a clip without a reading is left out; the rest of its container shares the weight
    assert real_score.balanced_median(maes + [np.nan], containers + ['once']) == 10.0
    assert real_score.balanced_median([np.nan], ['once']) is None
    # an even split is halfway, as the plain median (it took the lower value: biased low)
    assert real_score.balanced_median([3.99, 9.64], ['cup', 'cup']) == pytest.approx(6.815)
    assert real_score.balanced_median([1.0, 2.0, 3.0, 9.0], ['a', 'a', 'b', 'b']) == 2.5


def test_a_clip_whose_audio_cannot_be_scored_is_left_out_and_the_rest_scored(tmp_path):
    import soundfile as sf

    def clip(item, lead=0.0, duration=2.0):
        return sow.Clip(item, 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', lead, duration,
                        duration, False, tmp_path / f'{item}.flac')

    rng = np.random.default_rng(0)
    for item in ('good', 'silent_lead'):
        sf.write(tmp_path / f'{item}.flac', 0.01 * rng.standard_normal(32000), 16000)
    nan = 0.01 * rng.standard_normal(32000)
    nan[100] = np.nan  # (float audio in a file that says .flac: libsndfile reads it)
    sf.write(tmp_path / 'nan.flac', nan, 16000, format='WAV', subtype='FLOAT')
    sf.write(tmp_path / 'loud.flac', 3.0 * np.ones(32000), 16000, format='WAV', subtype='FLOAT')
    sf.write(tmp_path / 'short.flac', np.zeros(100), 16000)
    whole = (tmp_path / 'good.flac').read_bytes()
    (tmp_path / 'cut.flac').write_bytes(whole[:len(whole) // 2])  # (it stops decoding)
    clips = [clip('good'), clip('nan'), clip('loud'), clip('short'), clip('cut'),
             clip('silent_lead', lead=2.0)]
    torch.manual_seed(0)
    net = PouringNet(ModelConfig(hidden=16, head_hidden=8)).eval()
    with pytest.warns(UserWarning, match='left out') as caught:
        s = real_score.score(net, clips=clips, physics=False)
    # (each of these ended the whole score, one with a traceback, or was scored as NaN)
    assert [r['item'] for r in s['per_clip']] == ['good']
    assert sorted(s['clips_unread']) == ['cut', 'loud', 'nan', 'short', 'silent_lead']
    said = ' '.join(str(w.message) for w in caught)
    for why in ('NaN or inf', 'beyond the [-1, 1]', 'shorter than one frame', 'no frame to score'):
        assert why in said


def test_clips_csv_from_a_spreadsheet_reads_and_a_repeated_or_empty_one_is_refused(tmp_path):
    head = 'item_id,container_id,d_top_mm,d_bottom_mm,net_height_mm,duration_s'
    csv = tmp_path / 'clips.csv'
    csv.write_text(f'{head}\na,cup,60,60,100,5\n', encoding='utf-8-sig')  # (a BOM first)
    assert [c.item for c in sow.load_clips(tmp_path)] == ['a']
    csv.write_text(f'{head}\na,cup,60,60,100,5\na,cup,60,60,100,5\n')
    with pytest.raises(ValueError, match="line 3: item_id 'a' again"):
        sow.load_clips(tmp_path)
    csv.write_text(f'{head}\na,cup,60,,100,5\n')
    with pytest.warns(UserWarning), pytest.raises(ValueError, match='none of its 1 rows'):
        sow.load_clips(tmp_path)


def test_folds_that_miss_a_container_are_refused_before_any_audio_is_read(tmp_path):
    import json

    (tmp_path / 'folds.json').write_text(json.dumps({'containers': {'other': 'm.pt'}}))
    torch.manual_seed(0)
    from audio_pouring.core.model import save_model
    save_model(PouringNet(ModelConfig(hidden=16, head_hidden=8)).eval(), tmp_path / 'm.pt')
    clip = sow.Clip('a', 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', 0.0, 2.0, 2.0, False,
                    tmp_path / 'no_audio_needed.flac')
    with pytest.raises(ValueError, match='names no model for cup'):
        real_score.score(None, clips=[clip], folds_dir=tmp_path)
    (tmp_path / 'folds.json').write_text('["m.pt"]')
    with pytest.raises(ValueError, match='expected {container: model file}'):
        real_score.score(None, clips=[clip], folds_dir=tmp_path)


def test_a_bottles_crude_label_is_scored_apart(tmp_path):
    def clip(item, crude):
        return sow.Clip(item, item, 0.03, 0.07, 0.2, 'cylindrical', 'glass', 0.0, 8.0, 8.0,
                        crude, tmp_path / f'{item}.flac')

    frames = np.zeros((500, 257))
    recs = [
        real_score.clip_record(c, frames, np.full(len(frames), 50.0))
        for c in (clip('glass', False), clip('bottle', True))
    ]
    kinds = real_score.score_records(recs)['by_label_kind']
    assert {k: g['clips'] for k, g in kinds.items()} == {'crude': 1, 'frustum': 1}
    assert 'by_label_kind' in real_score.table(real_score.score_records(recs))


def test_a_bottle_is_told_its_neck_and_read_by_the_network_alone(tmp_path):
    from audio_pouring.core.physics import ResonanceTracker

    head = ('item_id,container_id,d_top_mm,d_bottom_mm,net_height_mm,duration_s,label_crude,'
            'neck_height_mm,d_neck_mm')
    (tmp_path / 'clips.csv').write_text(
        f'{head}\nbottle,b,80,80,200,8,1,150,30\nno_neck,b,80,80,200,8,1,,\n'
        'glass,g,60,60,100,5,0,,\n'
    )
    bottle, no_neck, glass = sow.load_clips(tmp_path)
    assert bottle.as_container().profile == ((0.0, 0.04), (0.15, 0.04), (0.2, 0.015))
    assert bottle.mouth_radius_m == pytest.approx(0.015)  # the network is told the neck
    assert bottle.air_column_m(4.0) == pytest.approx(0.1)  # the label stays the frustum
    assert 'neck' in ResonanceTracker.unmodelled(bottle.as_container())
    for frustum in (no_neck, glass):
        assert len(frustum.as_container().profile) == 2
        assert ResonanceTracker.unmodelled(frustum.as_container()) is None
    frames = np.random.default_rng(0).normal(-40.0, 5.0, (200, 257))
    assert np.isnan(real_score.physics_readings(frames, bottle.as_container())).all()
    net = np.full(200, 120.0)
    fused = real_score.fused_readings(net, real_score.physics_readings(
        frames, bottle.as_container()), 0.75, bottle.as_container())
    assert np.array_equal(fused, net)


def test_a_clip_whose_audio_cannot_be_read_is_left_out_by_name(tmp_path):
    import soundfile as sf

    def clip(item):
        return sow.Clip(item, 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', 0.0, 0.5, 0.5,
                        False, tmp_path / f'{item}.flac')

    sf.write(tmp_path / 'good.flac', 0.01 * np.ones(8000), 16000)
    (tmp_path / 'text.flac').write_text('not audio')
    clips = [clip('good'), clip('missing'), clip('text')]
    with pytest.warns(UserWarning, match='left out: its audio cannot be read') as caught:
        ok, unread = real_score.readable(clips)
    assert sorted(str(w.message).split()[0] for w in caught) == ['missing', 'text']
    assert [c.item for c in ok] == ['good'] and sorted(unread) == ['missing', 'text']
    long = sow.Clip('good', 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', 0.0, 8.0, 8.0,
                    False, ok[0].path)
    frames = np.zeros((500, 257))
    s = real_score.score_records([real_score.clip_record(long, frames, np.full(500, 50.0))])
    s['clips_unread'] = unread
    assert 'left out, audio unreadable: missing, text' in real_score.table(s)


def test_cached_frames_belong_to_the_file_not_the_item_name(tmp_path):
    import soundfile as sf

    def clip(folder, amplitude):
        (tmp_path / folder).mkdir()
        path = tmp_path / folder / 'pour_1.flac'
        sf.write(path, amplitude * np.ones(8000), 16000)
        return sow.Clip('pour_1', 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', 0.0, 0.5, 0.5,
                        False, path)

    cache = tmp_path / 'frames.npz'
    quiet, loud = clip('a', 0.01), clip('b', 0.5)  # the same item id in two folders
    first = real_score.clip_frames([quiet], cache=cache)['pour_1']
    second = real_score.clip_frames([loud], cache=cache)['pour_1']
    assert second.max() > first.max() + 20  # dB: the loud file's frames, not the cached ones
    again = real_score.clip_frames([quiet], cache=cache)['pour_1']
    assert np.array_equal(again, first)  # both kept; a cache hit reads as the miss did
    loud.path.unlink()
    with pytest.raises(FileNotFoundError, match='pour_1: no audio at'):
        real_score.clip_frames([loud], cache=cache)


def test_a_clip_without_its_geometry_is_left_out_with_its_line(tmp_path):
    head = 'item_id,container_id,shape,material,d_top_mm,d_bottom_mm,net_height_mm,duration_s'
    (tmp_path / 'clips.csv').write_text(
        f'{head}\na,cup,cylindrical,glass,60,60,100,5.0\nb,cup,cylindrical,glass,60,,100,5.0\n'
    )
    with pytest.warns(UserWarning, match=r"line 3 \(b\) left out: d_bottom_mm '' is not a"):
        clips = sow.load_clips(tmp_path)
    assert [c.item for c in clips] == ['a']
    (tmp_path / 'clips.csv').write_text('item_id,container_id,d_top_mm,duration_s\na,cup,60,5\n')
    with pytest.raises(ValueError, match='has no column d_bottom_mm, net_height_mm'):
        sow.load_clips(tmp_path)
    # only what the label needs: shape and material are optional
    (tmp_path / 'clips.csv').write_text(
        'item_id,container_id,d_top_mm,d_bottom_mm,net_height_mm,duration_s\na,cup,60,60,100,5\n'
    )
    assert sow.load_clips(tmp_path)[0].material == 'unknown'


def test_a_clip_at_another_rate_is_resampled_to_the_models(tmp_path):
    import soundfile as sf

    t = np.arange(48000) / 48000
    tone = 0.3 * np.sin(2 * np.pi * 1000.0 * t)  # 1 s at 1 kHz: bin 32 at 16 kHz / 512

    def clip(name, rate):
        path = tmp_path / f'{name}.flac'
        sf.write(path, tone[:: 48000 // rate], rate)
        return sow.Clip(name, 'cup', 0.06, 0.06, 0.1, 'cylindrical', 'glass', 0.0, 1.0, 1.0,
                        False, path)

    frames = real_score.clip_frames([clip('at16', 16000), clip('at48', 48000)], cache=None)
    a, b = frames['at16'][2:-2], frames['at48'][2:-2]  # (the ends hold the filter's edges)
    assert a.shape == b.shape
    assert np.all(a.argmax(axis=1) == 32) and np.all(b.argmax(axis=1) == 32)
    assert np.abs(a[:, 32] - b[:, 32]).max() < 0.5  # dB


@needs_sow
def test_the_folds_hold_every_container_out_once():
    clips = sow.load_clips(SOW_TRAIN)
    assert len(clips) == 195 and clips[0].path.is_file()
    split = finetune_real.fold_split(clips)
    assert set(split) == {c.container for c in clips} and set(split.values()) == {0, 1, 2}
    assert min(sum(split[c.container] == f for c in clips) for f in range(3)) >= 50


@needs_sow
def test_the_real_model_hears_real_pours_the_default_one_misses():
    # the real-tuned model shipped beside the default: on a few clips of containers it
    # was tuned on, it reads nearly every frame; the simulator-only model about half
    from audio_pouring.core.model import load_model
    from audio_pouring.resources import share_file

    clips = sow.load_clips(SOW_TRAIN)[::40]
    frames = real_score.clip_frames(clips, cache=None)

    def score(model_file):
        model = load_model(share_file('models', model_file))
        return real_score.score(model, SOW_TRAIN, clips=clips, frames=frames, physics=False)

    real, default = score('pouringnet_lstm_real.pt'), score('pouringnet_lstm.pt')
    assert real['coverage'] > 0.9 > 0.7 > default['coverage']
    assert real['median_mae_mm'] < default['median_mae_mm']
