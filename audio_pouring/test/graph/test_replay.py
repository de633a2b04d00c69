# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Recorded audio topics, replayed.

Through spectrogram_node + inference_node, each in its own process; H_a is
checked against the recorded truth.
"""

from pathlib import Path

from audio_pouring.bags.reader import deserialize
from audio_pouring.bags.reader import read_messages
from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.dsp import Resampler
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
import numpy as np
import pytest
from tools.make_test_bags import TEST_BAGS

DATA = Path(__file__).resolve().parents[1] / 'data'


def recorded_truth(bag):
    """Truth H_a (m, inf while not pouring) per 16 kHz frame of the recorded audio."""
    msgs = read_messages(bag, ['/audio', '/sim/air_column'])
    audio = [deserialize(raw, t) for topic, t, _, raw in msgs if topic == '/audio']
    truth = [deserialize(raw, t).range for topic, t, _, raw in msgs if topic == '/sim/air_column']
    chunk, rate = len(audio[0].data), int(audio[0].layout.dim[0].label.split('@')[1][:-2])
    dsp = DspConfig()
    n_in = chunk * len(audio)
    n16 = len(Resampler(rate, dsp.sample_rate).push(np.zeros(n_in)))
    n_frames = 1 + (n16 - dsp.n_fft) // dsp.hop
    end_s = (np.arange(n_frames) * dsp.hop + dsp.n_fft) / dsp.sample_rate
    idx = np.minimum((end_s * rate / chunk).astype(int), len(truth) - 1)
    return np.array(truth)[idx], n_frames


# and once as a user might start it: the topic without its slash, and the node on sim
# time with nothing publishing /clock (its pacing must not wait for it)
REPLAYS = [(bag, container, {}) for bag, container, _ in TEST_BAGS] + [
    (TEST_BAGS[0][0], TEST_BAGS[0][1], {'topics': ['audio'], 'use_sim_time': True})
]


@pytest.mark.parametrize('bag, container, replay', REPLAYS)
def test_replayed_pour_is_tracked(bag, container, replay):
    truth, n_frames = recorded_truth(DATA / bag)
    with NodeProcesses() as procs:
        procs.start('spectrogram_node', {'lossless': True})
        procs.start('inference_node', {'container': container, 'lossless': True})
        with Session(procs) as s:
            n = s.node
            # the monitor must see every reading: reliable but not latched, so
            # wait until spectrogram_node's and inference_node's publishers have
            # matched their readers (bag_replay_node waits for its own)
            s.wait_listened(('spectrogram_node', 'inference_node'))
            procs.start(
                'bag_replay_node', {'bag': str(DATA / bag), 'rate': 1.0, **replay}, one_shot=True
            )
            s.spin_until(
                lambda: n.counts['air_column'] >= n_frames, 60.0, 'every frame to be read'
            )
            s.spin_for(0.3)
    assert n.counts['air_column'] == n_frames  # no chunk lost, none duplicated
    pred = np.array([np.nan if v is None else v for v in n.reading_values])
    pour = np.isfinite(truth)
    scored = pour & (np.cumsum(pour) > 0.5 / DspConfig().hop_s)
    err_mm = np.abs(pred[scored] - truth[scored]) * 1e3
    print(
        f'{bag}: {scored.sum()} frames, mean |error| {np.nanmean(err_mm):.2f} mm, '
        f'no reading on {np.isnan(pred[scored]).mean():.1%} of pour frames, '
        f'{np.isfinite(pred[~pour]).mean():.1%} readings outside the pour'
    )
    assert np.isnan(pred[scored]).mean() < 0.02
    assert np.nanmean(err_mm) < 3.0
    assert np.isfinite(pred[~pour]).mean() < 0.1


def test_a_lossless_replay_far_faster_than_real_time_loses_nothing():
    # (at 100x, 135 of 342 frames never came: the readers' keep-last history overwrote
    # what they had not taken yet, and the replay still said it finished)
    bag, container, _ = TEST_BAGS[0]
    _, n_frames = recorded_truth(DATA / bag)
    with NodeProcesses() as procs:
        procs.start('spectrogram_node', {'lossless': True, 'check_rate': False})
        procs.start('inference_node', {'container': container, 'lossless': True})
        with Session(procs) as s:
            n = s.node
            s.wait_listened(('spectrogram_node', 'inference_node'))
            # (this monitor's audio reader and spectrogram_node's: with one, the replay can
            # start before spectrogram_node's reader is matched, which then gets only what the
            # writer kept)
            procs.start(
                'bag_replay_node', {'bag': str(DATA / bag), 'rate': 100.0, 'min_subscribers': 2},
                one_shot=True,
            )
            s.spin_until(
                lambda: n.counts['air_column'] >= n_frames, 60.0, 'every frame to be read'
            )
            s.spin_for(0.3)
    assert n.counts['air_column'] == n_frames
