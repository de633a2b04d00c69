# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Audio as spectrogram_node reads it: AudioChunk, and audio_common's PCM with its AudioInfo."""

from types import SimpleNamespace

from audio_pouring.core.contracts import AudioMessageError
from audio_pouring.core.contracts import unpack_audio_chunk
from audio_pouring.core.contracts import unpack_audio_common
import numpy as np
import pytest


def info(channels=1, rate=44100, sample_format='S16LE', coding_format='wave'):
    # the fields of audio_common_msgs/AudioInfo
    return SimpleNamespace(channels=channels, sample_rate=rate, sample_format=sample_format,
                           bitrate=0, coding_format=coding_format)


def test_interleaved_pcm_is_read_as_the_mean_of_its_channels():
    left = np.array([0.5, -0.25, 0.0, 1.0 - 2**-15])
    right = np.array([0.0, 0.25, -0.5, 0.0])
    pcm = np.round(np.stack([left, right], 1).ravel() * 32768).astype('<i2')
    samples, rate = unpack_audio_common(pcm.tobytes(), info(channels=2))
    assert rate == 44100 and samples.dtype == np.float32
    np.testing.assert_allclose(samples, (left + right) / 2, atol=1e-4)
    floats = np.array([0.1, -0.2, 0.3], '<f4')
    samples, _ = unpack_audio_common(list(floats.tobytes()), info(sample_format='F32LE'))
    np.testing.assert_allclose(samples, floats)  # (rclpy gives uint8[] as a list or array)
    half = np.array([2**30, -2**30, 0], '<i4')
    samples, _ = unpack_audio_common(half.tobytes(), info(sample_format='s32le'))
    np.testing.assert_allclose(samples, [0.5, -0.5, 0.0], atol=1e-6)


@pytest.mark.parametrize('data, meta, why', [
    (b'\0\0', None, 'no audio_info yet'),
    (b'\0\0', info(coding_format='mp3'), 'only raw PCM'),
    (b'\0\0', info(sample_format='S24LE'), 'none of'),
    (b'\0\0', info(rate=1000), 'outside 4-384 kHz'),
    (b'\0\0\0', info(), 'not whole 1-channel S16LE frames'),
    (b'\0\0', info(channels=2), 'not whole 2-channel'),
    (b'', info(), 'not whole'),
    (np.array([np.nan, 0.0], '<f4').tobytes(), info(sample_format='F32LE'), 'NaN'),
])
def test_audio_that_cannot_be_read_is_refused_with_why(data, meta, why):
    with pytest.raises(AudioMessageError, match=why):
        unpack_audio_common(data, meta)


def chunk(samples, channels=1, rate=48000):
    # the fields of audio_pouring_interfaces/AudioChunk that carry the audio
    return SimpleNamespace(sample_rate=rate, channels=channels, samples=list(samples))


def test_an_audio_chunk_is_read_as_the_mean_of_its_channels():
    samples, rate = unpack_audio_chunk(chunk([0.5, 0.0, -0.25, 0.25], channels=2))
    assert rate == 48000
    np.testing.assert_allclose(samples, [0.25, 0.0])
    for bad, why in ((chunk([0.1, 0.2, 0.3], channels=2), 'whole 2-channel'),
                     (chunk([]), 'whole 1-channel'), (chunk([0.1], rate=100), 'outside'),
                     (chunk([0.1], channels=0), '0 channels'),
                     (chunk([float('inf')]), 'NaN or inf')):
        with pytest.raises(AudioMessageError, match=why):
            unpack_audio_chunk(bad)
