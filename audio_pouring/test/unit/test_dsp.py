# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from audio_pouring.core.dsp import DspConfig
from audio_pouring.core.dsp import resample_batch
from audio_pouring.core.dsp import Resampler
from audio_pouring.core.dsp import spectrogram_db
from audio_pouring.core.dsp import StftFramer
import numpy as np
import pytest
from scipy import signal


def _chunked(fn, x, seed, max_chunk=900):
    rng = np.random.default_rng(seed)
    out, i = [], 0
    while i < len(x):
        n = int(rng.integers(0, max_chunk))  # 0-length chunks too
        out.append(fn(x[i:i + n]))
        i += n
    return np.concatenate(out)


@pytest.mark.parametrize('rate', [44100, 48000, 16000, 22050, 8000])
def test_resampler_streaming_equals_batch(rate):
    x = np.random.default_rng(1).standard_normal(rate)
    r = Resampler(rate)
    y = _chunked(r.push, x, seed=rate)
    ref = resample_batch(x, rate)
    assert len(y) == len(ref) == 16000
    np.testing.assert_allclose(y, ref, atol=1e-12)


@pytest.mark.parametrize('rate', [44100, 48000])
def test_resampler_keeps_a_tone_and_removes_aliases(rate):
    t = np.arange(rate) / rate
    x = np.sin(2 * np.pi * 1000 * t) + np.sin(2 * np.pi * 11000 * t)  # 11 kHz would alias to 5 kHz
    y = Resampler(rate).push(x)[2000:]
    spec = np.abs(np.fft.rfft(y * np.hanning(len(y))))
    f = np.fft.rfftfreq(len(y), 1 / 16000)
    assert abs(f[np.argmax(spec)] - 1000) < 2
    assert spec[np.argmin(abs(f - 5000))] < 1e-3 * spec.max()
    assert np.std(y) == pytest.approx(np.sqrt(0.5), rel=0.01)


def test_resampler_rejects_nonsense_rates():
    with pytest.raises(ValueError):
        Resampler(0)
    # 16000/44101: an 882k-tap filter, and no device runs at it
    with pytest.raises(ValueError, match='16000/44101'):
        Resampler(44101)
    Resampler(44056)  # an old video rate, 2000/5507: still a device's
    Resampler(11127)  # the old Macs', 16000/11127


def test_a_long_chunk_is_resampled_as_chunks_are():
    x = np.random.default_rng(2).standard_normal(3 * 44100 + 123)  # in one push
    np.testing.assert_allclose(Resampler(44100).push(x), resample_batch(x, 44100), atol=1e-12)


def test_stft_framer_streaming_equals_batch():
    cfg = DspConfig()
    x = np.random.default_rng(2).standard_normal(16000)
    framer = StftFramer(cfg)
    frames = _chunked(lambda c: framer.push(c), x, seed=3)
    ref = spectrogram_db(x, cfg)
    assert frames.shape == ref.shape == (1 + (16000 - 512) // 256, 257)
    np.testing.assert_allclose(frames, ref, atol=1e-4)


def test_stft_frames_are_complete_and_immediate():
    framer = StftFramer()
    assert len(framer.push(np.zeros(511))) == 0
    assert len(framer.push(np.zeros(1))) == 1  # the 512th sample completes frame 0
    assert len(framer.push(np.zeros(255))) == 0
    assert len(framer.push(np.zeros(1))) == 1  # one hop later, frame 1


def test_spectrogram_matches_scipy_stft_magnitude():
    x = np.random.default_rng(4).standard_normal(4096)
    _, _, z = signal.stft(
        x,
        nperseg=512,
        noverlap=256,
        window='hann',
        boundary=None,
        padded=False,
        scaling='spectrum',
    )
    ref = 20 * np.log10(np.abs(z) * np.sum(signal.get_window('hann', 512))).T
    np.testing.assert_allclose(spectrogram_db(x), ref, atol=1e-3)


def test_db_floor_makes_silence_finite():
    frames = spectrogram_db(np.zeros(2048))
    assert np.all(frames == DspConfig().db_floor)


def test_the_sample_clock_keeps_a_bursts_spacing_and_never_runs_ahead_of_arrival():
    from audio_pouring.core.sample_clock import SampleClock

    rate, n = 44100, 706  # 16 ms chunks
    span = n / rate
    sound = 100.0 + span * np.arange(200)  # when each chunk's last sample sounded
    arrival = sound + 0.002
    arrival[100:120] = arrival[120]  # a stall: 20 chunks read at once after 0.32 s
    clock = SampleClock(rate)
    got = np.array([clock.push(a, n) for a in arrival])
    assert np.all(got <= arrival)
    # the burst keeps its sound's spacing (arrival squeezed it to nothing) ...
    np.testing.assert_allclose(np.diff(got[100:121]), span, rtol=0.02)
    # ... and the times stay within the transport delay of the sound's
    assert np.all(np.abs(got - sound) <= 0.002 + 1e-9)


@pytest.mark.parametrize('drift, lag_s', [(1e-4, 3e-4), (1e-2, 0.025)])
def test_the_sample_clock_follows_a_slow_source_clock(drift, lag_s):
    from audio_pouring.core.sample_clock import SampleClock

    rate, n = 16000, 256
    clock = SampleClock(rate)
    # a source whose chunks come at (1 + drift) times their nominal length, 20 s long
    arrival = 5.0 + (1 + drift) * (n / rate) * np.arange(1250)
    got = np.array([clock.push(a, n) for a in arrival])
    assert np.all(got <= arrival) and arrival[-1] - got[-1] < lag_s


def test_the_sample_clock_starts_over_after_a_gap_or_a_clock_that_went_back():
    from audio_pouring.core.sample_clock import GAP_S
    from audio_pouring.core.sample_clock import SampleClock

    clock = SampleClock(16000)
    for k in range(10):
        clock.push(1.0 + 0.016 * k, 256)
    assert clock.push(1.144 + GAP_S + 0.1, 256) == 1.144 + GAP_S + 0.1  # samples lost
    assert clock.push(0.5, 256) == 0.5  # the clock went back


def test_the_sample_clock_catches_up_on_a_lost_chunk_within_its_window():
    from audio_pouring.core.sample_clock import FOLLOW_WINDOW_S
    from audio_pouring.core.sample_clock import SampleClock

    clock = SampleClock(16000)
    arrival = 2.0 + 0.016 * np.delete(np.arange(300), 100)  # chunk 100 never came
    got = np.array([clock.push(a, 256) for a in arrival])
    late = arrival - got
    assert late[:100].max() < 1e-9 and late[100:150].min() == pytest.approx(0.016)
    after = arrival >= arrival[100] + FOLLOW_WINDOW_S + 1e-9
    assert late[after].max() < 1e-9


def test_audio_lost_before_a_chunk_does_not_date_it_early():
    from audio_pouring.core.sample_clock import SampleClock

    rate, n = 44100, 512
    clock, t = SampleClock(rate), 100.0
    for _ in range(200):  # a steady stream: each chunk's last sample heard as it came
        t += n / rate
        clock.push(t, n)
    t += 0.3  # 0.3 s the device never delivered (under GAP_S: counted on, not started over)
    clock.skip(0.3)
    for _ in range(100):
        t += n / rate
        assert clock.push(t, n) == pytest.approx(t, abs=1e-9)  # (it was 0.3 s early)


def test_a_stream_whose_samples_come_at_twice_its_rate_is_told_apart():
    from audio_pouring.core.sample_clock import RateCheck

    def run(per_chunk, bursty=False):
        check, rng = RateCheck(44100), np.random.default_rng(0)
        reasons = []
        for k in range(500):  # 10 s of 20 ms chunks
            arrival = 0.02 * k + (rng.uniform(0, 0.3) if bursty and k % 25 == 0 else 0.0)
            reasons.append(check.push(arrival, per_chunk))
        return reasons

    assert not any(run(882)) and not any(run(882, bursty=True))
    twice = run(2 * 882)  # interleaved stereo sent as mono
    assert not any(twice[:100]) and all(twice[200:]) and 'interleaved' in twice[-1]
    device = run(960)  # 48 kHz labelled 44.1 kHz: every sound 8 % low
    assert not any(device[:100]) and all(device[200:]) and 'device at 48000 Hz' in device[-1]
    # a source losing a quarter of its audio (a loaded host) comes as a 32 kHz device would:
    # no mislabel (it was refused, and the pour went unheard)
    assert not any(run(648)) and not any(run(648, bursty=True))


def test_stalls_and_their_bursts_are_no_wrong_rate():
    from audio_pouring.core.sample_clock import RateCheck

    rng = np.random.default_rng(5)
    check, queued, reasons = RateCheck(48000), 0, []
    stalls = [(a, a + rng.uniform(0.05, 0.49)) for a in rng.uniform(0.0, 20.0, 30)]
    for k in range(1000):  # 20 s of 20 ms chunks, held back by the sender's stalls
        t = 0.02 * k
        queued += 960
        if any(a <= t < b for a, b in stalls):
            continue
        sent = t + abs(rng.normal(0.0, 0.003))
        while queued:  # then sent in a burst
            reasons.append(check.push(sent, 960))
            queued -= 960
    # (the first and last chunk alone, or the slope of samples against arrival, read
    # some of these as a device at 44.1 kHz)
    assert not any(reasons)
