# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
mic_node on a real capture stream: PortAudio reading a PulseAudio virtual source.

A synthesised pour is played into the virtual microphone; mic_node ->
spectrogram_node -> inference_node, each its own process, must track it as
well as the same audio fed straight into the pipeline (fake_mic's path).
"""

from audio_pouring.audio.virtual_mic import VirtualSource
from audio_pouring.core.containers import load_containers
from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.estimator import StreamingEstimator
from audio_pouring.core.model import load_model
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
from audio_pouring.resources import default_containers_file
from audio_pouring.resources import default_model_path
import numpy as np
import pytest
from tools.make_test_bags import render_test_pour

RATE = 44100


@pytest.fixture(scope='module')
def source():
    with VirtualSource(RATE) as vs:
        yield vs


def mic_env(source):
    return {'XDG_RUNTIME_DIR': source.env['XDG_RUNTIME_DIR']}


def truth_at(clip, sample):
    """H_a (m) at clip sample indices; inf where nothing is pouring or outside the clip."""
    sample = np.asarray(sample).astype(int)
    inside = (sample >= 0) & (sample < len(clip.audio))
    s = np.clip(sample, 0, len(clip.audio) - 1)
    return np.where(inside & clip.pouring[s], clip.air_column[s], np.inf)


def score(pred, truth, hop_s):
    """Mean |error| (mm) and the no-reading share over pour frames 0.5 s after onset."""
    pour = np.isfinite(truth)
    scored = pour & (np.cumsum(pour) > 0.5 / hop_s)
    err = np.abs(pred[scored] - truth[scored]) * 1e3
    return float(np.nanmean(err)), float(np.isnan(pred[scored]).mean()), int(scored.sum())


def test_a_played_pour_is_tracked_like_the_same_audio_fed_directly(source, tmp_path):
    from audio_pouring.nodes.common import LOSSLESS_STREAM_QOS
    from audio_pouring.core.contracts import unpack_audio
    import soundfile as sf
    from std_msgs.msg import Float32MultiArray

    clip, container = render_test_pour('pour_glass')
    wav = tmp_path / 'pour.wav'
    sf.write(wav, clip.audio, RATE, subtype='FLOAT')
    radius = load_containers(default_containers_file())[container].mouth_radius
    dsp = DspConfig()

    # fake_mic's path: the same samples straight into the streaming pipeline
    est = StreamingEstimator(load_model(default_model_path(), dsp), RATE, radius)
    ref = est.push(clip.audio)
    ref_pred = np.array(
        [np.nan if r.air_column_mm is None else r.air_column_mm / 1e3 for r in ref]
    )
    ref_truth = truth_at(clip, np.array([r.time_s for r in ref]) * RATE)
    ref_err, _, _ = score(ref_pred, ref_truth, dsp.hop_s)

    with NodeProcesses() as procs:
        procs.start('spectrogram_node', {'lossless': True})
        procs.start('inference_node', {'container': container, 'lossless': True})
        procs.start('mic_node', {'device': 'pulse', 'lossless': True}, env=mic_env(source))
        with Session(procs) as s:
            n = s.node
            heard = []  # (receipt time, samples) of every block mic_node published
            n.create_subscription(
                Float32MultiArray,
                'audio',
                lambda m: heard.append((n.t(), unpack_audio(m)[0])),
                LOSSLESS_STREAM_QOS,
            )
            s.spin_until(lambda: n.counts['air_column'] > 20 and len(heard) > 20, 60.0, 'audio')
            player = source.play(wav)
            s.spin_until(lambda: player.poll() is not None, 30.0, 'the playback to end')
            assert player.returncode == 0, player.stderr.read()
            s.spin_for(1.0)
            procs.check_alive()

    mic = np.concatenate([a for _, a in heard])
    starts = np.cumsum([0] + [len(a) for _, a in heard])
    # where the clip begins in what the mic heard (the clip's first 2 s)
    from scipy.signal import correlate

    probe = clip.audio[: 2 * RATE]
    lag = int(np.argmax(correlate(mic, probe, mode='valid', method='fft')))
    # the wall time of clip sample 0: a block is received just after its last
    # sample, so the earliest-received blocks of the clip give the offset
    first = int(np.searchsorted(starts, lag, side='right')) - 1
    clip_t0 = min(t - (starts[i + 1] - lag) / RATE for i, (t, _) in enumerate(heard) if i >= first)
    stamps = np.array(n.reading_stamp)
    pred = np.array([np.nan if v is None else v for v in n.reading_values])
    truth = truth_at(clip, (stamps - clip_t0) * RATE)
    mic_err, mic_none, frames = score(pred, truth, dsp.hop_s)
    lost_s = float(n.diagnostics['mic_node'][2]['lost_time_s'])
    silent = ~np.isfinite(truth)
    print(
        f'mic path: {frames} pour frames, mean |error| {mic_err:.2f} mm, no reading on '
        f'{mic_none:.1%}; direct path {ref_err:.2f} mm; readings outside the pour '
        f'{np.isfinite(pred[silent]).mean():.1%}; mic lost time {lost_s:.3f} s'
    )
    # the alignment assumes the mic lost nothing while the clip played
    assert len(mic) - lag >= len(clip.audio) - 512
    assert frames > 150
    assert abs(mic_err - ref_err) <= 2.0
    assert mic_none < 0.05
    assert np.isfinite(pred[silent]).mean() < 0.1


def test_mic_node_stamps_audio_chunks_with_their_capture_time(source):
    from audio_pouring.nodes.common import LOSSLESS_STREAM_QOS
    from audio_pouring.nodes.messages import seconds
    from audio_pouring_interfaces.msg import AudioChunk
    from sensor_msgs.msg import Image

    block = 512
    with NodeProcesses() as procs:
        procs.start('mic_node', {'device': 'pulse', 'audio_output': 'audio_chunk',
                                 'block_size': block, 'lossless': True}, env=mic_env(source))
        procs.start('spectrogram_node', {'audio_input': 'audio_chunk', 'lossless': True})
        with Session(procs) as s:
            n = s.node
            chunks, frames = [], []  # (receipt time, message)
            n.create_subscription(AudioChunk, 'audio_chunk',
                                  lambda m: chunks.append((n.t(), m)), LOSSLESS_STREAM_QOS)
            n.create_subscription(Image, 'spectrogram', frames.append, LOSSLESS_STREAM_QOS)
            s.spin_until(lambda: len(chunks) > 200 and len(frames) > 100, 60.0, 'chunks, frames')
            procs.check_alive()

    stamps = np.array([seconds(m.header.stamp) for _, m in chunks])
    received = np.array([t for t, _ in chunks])
    assert {(m.sample_rate, m.channels, len(m.samples)) for _, m in chunks} == {(RATE, 1, block)}
    assert chunks[0][1].header.frame_id == 'microphone'
    # each first sample heard one block after the last one's, and before its block arrived
    # (the same clock: the nodes' and the test's are this machine's)
    gaps = np.diff(stamps)
    print(f'audio_chunk stamps: gap median {np.median(gaps) * 1e3:.2f} ms (a block: '
          f'{block / RATE * 1e3:.2f} ms), p99 |gap - block| '
          f'{np.percentile(np.abs(gaps - block / RATE), 99) * 1e3:.2f} ms; receipt - stamp '
          f'median {np.median(received - stamps) * 1e3:.1f} ms')
    assert np.median(np.abs(gaps - block / RATE)) < 1e-3
    ahead = np.max(stamps + (block - 1) / RATE - received)  # the last sample after its block came
    assert ahead <= 0.0, f'a chunk stamped {ahead * 1e3:.2f} ms after it was received'
    frame_t = np.array([seconds(m.header.stamp) for m in frames])
    assert np.all(np.diff(frame_t) > 0)
    assert stamps[0] - 1.0 < frame_t[0] < stamps[-1] + 1.0  # dated from the chunks' stamps


def _diag(s, name, predicate, timeout, what):
    s.spin_until(
        lambda: name in s.node.diagnostics and predicate(*s.node.diagnostics[name]), timeout, what
    )
    return s.node.diagnostics[name]


def test_a_missing_device_is_a_clear_error_and_the_node_keeps_running(source):
    with NodeProcesses() as procs:
        procs.start('mic_node', {'device': 'no-such-microphone'}, env=mic_env(source))
        with Session(procs) as s:
            level, message, _ = _diag(s, 'mic_node', lambda lv, m, v: True, 30.0, 'diagnostics')
            assert level == 2, message
            assert "no input device matching 'no-such-microphone'" in message
            assert "'pulse'" in message  # the devices that do exist are listed
            assert s.node.hardware['mic_node'] == "PortAudio input 'no-such-microphone'"
            seen = s.node.diagnostics_count['mic_node']
            s.spin_until(
                lambda: s.node.diagnostics_count['mic_node'] >= seen + 2, 10.0, 'more diagnostics'
            )
            procs.check_alive()
        assert 'next try in' in procs.log('mic_node')


# a stall within stall_timeout, and one past it that reopens the stream (whose new
# ADC clock cannot tell the gap: it was not counted)
@pytest.mark.parametrize('stall_s, params, lost_s', [
    (1.0, {}, (0.6, 1.3)),
    (3.0, {'stall_timeout': 1.0}, (2.5, 5.0)),
])
def test_a_stalled_source_shows_up_as_lost_time(source, stall_s, params, lost_s):
    with NodeProcesses() as procs:
        params = {'device': 'pulse', 'max_latency': 0.25, **params}
        procs.start('mic_node', params, env=mic_env(source))
        with Session(procs) as s:
            _diag(s, 'mic_node', lambda lv, m, v: int(v['blocks']) > 50, 30.0, 'capture')
            level, _, values = s.node.diagnostics['mic_node']
            assert float(values['lost_time_s']) == 0.0, values
            assert s.node.hardware['mic_node'] == f"PortAudio input {values['device']!r}"
            source.pause(stall_s)
            _, _, values = _diag(
                s,
                'mic_node',
                lambda lv, m, v: float(v['lost_time_s']) > 0.0,
                10.0,
                'lost time in diagnostics',
            )
            blocks = int(values['blocks'])
            # counted once the backlog is through: it is dropped block by block, and a
            # diagnostics tick may fall within it
            _, _, values = _diag(
                s, 'mic_node', lambda lv, m, v: int(v['blocks']) > blocks + 50, 10.0, 'resume'
            )
            print(f'{stall_s} s stall -> lost_time_s {values["lost_time_s"]}')
            # the audio that came too late was dropped, the rest published
            assert lost_s[0] <= float(values['lost_time_s']) <= lost_s[1], values
            procs.check_alive()
