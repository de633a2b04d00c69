# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The latency bench's bookkeeping: which audio chunk completed each spectrogram frame."""

from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.dsp import Resampler
from audio_pouring.core.dsp import StftFramer
from bench.latency import chunk_publication
from bench.latency import completing_chunk
import numpy as np
import pytest

DSP = DspConfig()


def framed(n_chunks, chunk, rate):
    """Per frame, as spectrogram_node sees it: (chunk number, samples after the frame)."""
    res, framer = Resampler(rate), StftFramer(DSP)
    out = []
    for i in range(1, n_chunks + 1):
        frames = framer.push(res.push(np.zeros(chunk)))
        pending = framer.samples_since_last_frame
        out += [(i, pending + (len(frames) - 1 - j) * DSP.hop) for j in range(len(frames))]
    return np.array(out)


@pytest.mark.parametrize('chunk, rate', [(706, 44100), (768, 48000), (256, 16000), (100, 44100)])
def test_the_framing_arithmetic_names_the_chunk_that_completes_each_frame(chunk, rate):
    want = framed(3000 if chunk > 200 else 8000, chunk, rate)
    k, behind = completing_chunk(np.arange(1, len(want) + 1), chunk, rate)
    assert np.array_equal(k, want[:, 0]) and np.array_equal(behind, want[:, 1])


def simulated_graph(n_chunks=4000, seed=0):
    """fake_mic -> spectrogram_node: chunks' and frames' publication, frames' stamps, truth."""
    rng = np.random.default_rng(seed)
    res = Resampler(44100)
    published = np.cumsum(rng.uniform(0.0155, 0.0165, n_chunks))
    burst = rng.random(n_chunks) < 0.02  # a late timer tick publishes two blocks at once
    published[1:][burst[1:]] = published[:-1][burst[1:]] + 4e-4
    published = np.maximum.accumulate(published)
    lag = rng.uniform(2e-4, 3e-3, n_chunks)  # publication -> spectrogram_node's callback
    lag[rng.random(n_chunks) < 0.01] = 0.025  # now and then it falls a chunk behind
    handled = np.maximum.accumulate(published + lag)
    frames = framed(n_chunks, 706, 44100)
    chunk_no, behind = frames[:, 0], frames[:, 1]
    stamps = handled[chunk_no - 1] - behind / DSP.sample_rate - res.delay_s
    # each frame is published as its chunk is handled
    return published, np.arange(1, len(frames) + 1), handled[chunk_no - 1], stamps, chunk_no


def test_each_frame_is_paired_with_its_chunk_where_the_stamp_alone_is_not_enough():
    published, frame_no, frame_src, stamps, chunk_no = simulated_graph()
    # fake_mic had published 40 chunks when spectrogram_node subscribed (its chunk 1 is
    # fake_mic's 41), and the monitor came later still: it got fake_mic's 101 onwards
    seq = np.arange(41, 41 + len(published))
    got = seq >= 101
    pub, agreement = chunk_publication(frame_no, frame_src, seq[got], published[got], 706, 44100)
    assert 0.9 < agreement < 1.0  # most frames vote right, not all (a node a chunk behind)
    seen = seq[chunk_no - 1] >= 101
    assert np.array_equal(pub[seen], published[chunk_no - 1][seen])
    assert np.all(np.isnan(pub[~seen]))
    # the first chunk published at or after the stamp: wrong by a whole chunk, often
    alone = np.searchsorted(published, stamps)
    assert np.mean(alone != chunk_no - 1) > 0.02


def test_the_dds_floor_relays_time_each_audio_chunk_through_two_hops():
    from audio_pouring.graph.monitor import Session
    from audio_pouring.graph.processes import NodeProcesses
    from bench.dds_floor import start_relays
    from bench.latency import LatencyMonitor

    with NodeProcesses() as procs:
        procs.start('fake_mic_node', {'container': 'glass'})
        start_relays(procs)
        with Session(procs, monitor_class=LatencyMonitor) as s:
            n = s.node
            # the monitor's own audio reader may match fake_mic after the relays do
            s.spin_until(
                lambda: len(n.floor) >= 100 and len(n.chunk_seq) >= 10,
                60.0,
                '100 relayed chunks, and audio at the monitor',
            )
            first_chunk = len(n.chunk_seq)
            s.spin_for(1.0)
            lat = np.array([x for _, x, _ in n.floor])
            print(f'bare two hops: p50 {np.median(lat) * 1e3:.2f} ms over {len(lat)} chunks')
            assert np.all((lat > 0.0) & (lat < 0.5))
            # One relayed message per audio chunk. fake_mic's sequence numbers count the
            # chunks it published between two the monitor heard, whether the monitor (best
            # effort) heard those between or not.
            seq, src = n.chunk_seq[first_chunk:], n.chunk_src[first_chunk:]
            assert len(seq) >= 2, f'the monitor heard {len(seq)} audio chunks in 1 s'
            # the last chunk heard directly comes through the two hops later
            s.spin_until(lambda: n.floor[-1][2] >= src[-1] - 1e-3, 10.0, 'the relays to catch up')
            published = seq[-1] - seq[0] + 1
            relayed = np.array([c for *_, c in n.floor if src[0] - 1e-3 < c < src[-1] + 1e-3])
            print(f'{published} chunks published, {len(relayed)} relayed, {len(seq)} heard')
            assert abs(len(relayed) - published) <= 3, (len(relayed), published)
            # none twice: a chunk relayed twice carries its publication time twice. (Not
            # a chunk's length apart: a clean-clone run saw fake_mic catch up by publishing
            # two chunks 0.23 ms apart.)
            assert np.all(np.diff(np.sort(relayed)) > 0.0)
            procs.check_alive()


def test_a_dds_floor_relay_refuses_an_unknown_hop():
    from audio_pouring.graph.processes import NodeProcesses
    from bench.dds_floor import MODULE

    with NodeProcesses() as procs:
        procs.start('dds_floor', {'hop': 'elsewhere'}, module=MODULE)
        assert procs.reap('dds_floor') == 1
        assert 'hop must be one of' in procs.log('dds_floor')
