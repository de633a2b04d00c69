# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Capture's bookkeeping, fed blocks the way PortAudio's callback hands them over."""

import time
from types import SimpleNamespace

from audio_pouring.audio import capture as capture_module
from audio_pouring.audio.capture import Capture
import numpy as np
import pytest

RATE = 8000
BLOCK = 400


def feed(cap, left, right):
    """Queue one fresh two-channel block through the stream's callback, then read it."""
    data = np.stack([np.full(BLOCK, left), np.full(BLOCK, right)], axis=1).astype(np.float32)
    adc = time.time() - BLOCK / RATE  # (no stream: the capture's clock is time.time())
    timing, status = SimpleNamespace(inputBufferAdcTime=adc), SimpleNamespace(input_overflow=False)
    cap._callback(data, BLOCK, timing, status)
    return cap.read()


@pytest.mark.parametrize('channel, clipped', [(0, 0), (1, BLOCK), (-1, BLOCK)])
def test_clipping_counts_the_channels_that_are_heard(channel, clipped):
    cap = Capture(sample_rate=RATE, channels=2, channel=channel, block_size=BLOCK)
    assert len(feed(cap, 0.1, 1.0)) == 1  # the right channel clips
    assert cap.clipped == clipped


def test_the_level_is_of_the_last_second_and_none_once_blocks_stop(monkeypatch):
    cap = Capture(sample_rate=RATE, channels=2, channel=0, block_size=BLOCK)
    assert cap.level_dbfs == float('-inf')
    feed(cap, 0.1, 0.0)
    assert cap.level_dbfs == pytest.approx(-20.0, abs=0.01)
    later = time.monotonic() + 1.5
    clock = SimpleNamespace(monotonic=lambda: later, time=time.time)
    monkeypatch.setattr(capture_module, 'time', clock)
    assert cap.level_dbfs == float('-inf')  # a stream that stopped shows no level


def test_a_missing_sounddevice_is_a_device_error_with_the_install_line(monkeypatch):
    import sys

    from audio_pouring.audio import capture

    monkeypatch.setitem(sys.modules, 'sounddevice', None)  # import raises ImportError
    with pytest.raises(capture.DeviceError, match='pip install sounddevice'):
        capture._sounddevice()


def test_each_block_says_what_audio_was_lost_before_it():
    cap = Capture(sample_rate=RATE, channels=1, block_size=BLOCK)
    blk = BLOCK / RATE
    start = time.time() - 3 * blk  # (no stream: the capture's clock is time.time())

    def take(adc):
        status = SimpleNamespace(input_overflow=False)
        cap._callback(np.zeros((BLOCK, 1), np.float32), BLOCK,
                      SimpleNamespace(inputBufferAdcTime=adc), status)
        return cap.read()

    assert [b.lost_before for k in range(3) for b in take(start + k * blk)] == [0.0] * 3
    after = take(start + 3 * blk + 0.3)  # 0.3 s the device never delivered
    assert [b.lost_before for b in after] == [pytest.approx(0.3)] and cap.lost_s > 0.29
    assert take(start + 4 * blk + 0.3)[0].lost_before == 0.0


def test_a_rescan_that_portaudio_fails_is_a_device_error_mic_node_retries(monkeypatch):
    class PortAudioError(Exception):
        pass

    def fail():
        raise PortAudioError('Error querying host APIs [PaErrorCode -9999]')

    sd = SimpleNamespace(PortAudioError=PortAudioError, _terminate=lambda: None, _initialize=fail)
    monkeypatch.setattr(capture_module, '_sounddevice', lambda: sd)
    cap = Capture(sample_rate=RATE, block_size=BLOCK)
    with pytest.raises(capture_module.DeviceError, match='cannot rescan the devices'):
        cap.start()
