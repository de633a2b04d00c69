# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Microphone capture through sounddevice (PortAudio), without ROS.

The PortAudio callback only copies each block into a queue with its ADC time
and wakes the consumer; the consumer (mic_node's executor) does the rest.
PulseAudio never sets the input-overflow flag (../shared/reference/
audio-facts.md): after a stall the backlog arrives in a burst with continuous
ADC times. So lost time is counted against the clock instead: a block whose
audio reaches the consumer later than `max_latency` is dropped (it is too old
to pour by) and counted as lost, and so is any gap in the ADC times.
"""

from collections import deque
from dataclasses import dataclass
import queue
import time

import numpy as np

from ..core.contracts import clipped_count

LEVEL_WINDOW_S = 1.0  # s of blocks that level_dbfs is the RMS of


class DeviceError(RuntimeError):
    """No usable input device; the message lists the devices that exist."""


def _sounddevice():
    try:
        import sounddevice
    except ImportError as exc:
        raise DeviceError(
            'sounddevice is not installed: pip install sounddevice (or audio_pouring[mic])'
        ) from exc
    except OSError as exc:  # the PortAudio library itself is missing
        raise DeviceError(f'{exc} (install PortAudio: apt install libportaudio2)') from exc
    return sounddevice


def input_devices(sd) -> list:
    """(index, name, input channels, default rate) of every input device."""
    return [
        (i, d['name'], d['max_input_channels'], d['default_samplerate'])
        for i, d in enumerate(sd.query_devices())
        if d['max_input_channels'] > 0
    ]


def describe_devices(sd) -> str:
    devices = input_devices(sd)
    if not devices:
        return 'no input devices exist'
    return 'input devices: ' + ', '.join(
        f'{i} {name!r} ({ch} ch, {rate:.0f} Hz)' for i, name, ch, rate in devices
    )


def resolve_device(sd, spec: str):
    """Return the PortAudio index for an index or name substring (None: the default)."""
    devices = input_devices(sd)
    if spec == '':
        default = sd.default.device[0]
        if default is None or default < 0 or default not in [d[0] for d in devices]:
            raise DeviceError(f'there is no default input device; {describe_devices(sd)}')
        return None
    if spec.strip().isdigit():
        index = int(spec)
        if index in [d[0] for d in devices]:
            return index
        raise DeviceError(f'no input device with index {index}; {describe_devices(sd)}')
    matches = [i for i, name, _, _ in devices if spec.lower() in name.lower()]
    if not matches:
        raise DeviceError(f'no input device matching {spec!r}; {describe_devices(sd)}')
    return matches[0]


@dataclass
class Block:
    samples: np.ndarray  # mono float32
    adc_time: float  # stream clock (s) of its first sample
    latency: float  # s from the capture of its last sample to when it was read
    lost_before: float = 0.0  # s of audio lost since the block before it


class Capture:
    """
    One input stream: blocks in, mono blocks out, with the stream's health.

    start() raises DeviceError with the reason and the existing devices;
    read() drains what the callback queued; the counters say what was lost.
    """

    def __init__(
        self,
        device='',
        sample_rate=44100,
        channels=1,
        channel=-1,
        block_size=512,
        max_latency=0.25,
        on_block=None,
    ):
        if channel >= channels:
            raise ValueError(f'channel {channel} does not exist with {channels} channel(s)')
        self.device, self.rate, self.channels, self.channel = (
            device,
            sample_rate,
            channels,
            channel,
        )
        self.block_size, self.max_latency = block_size, max_latency
        self._on_block = on_block  # called from the PortAudio thread: must be cheap
        self._queue = queue.SimpleQueue()
        self.stream = None
        self.device_name = ''
        self.blocks = 0
        self.lost_s = 0.0
        self._lost_unsaid = 0.0  # of lost_s, what no Block has said yet
        self.overflows = 0
        self.clipped = 0
        self.last_block_at = None  # time.monotonic() of the last block read
        self._reopened_after = None  # last_block_at of the stream before this one
        self.latencies = deque(maxlen=5000)
        self._next_adc = None
        # (time read, mean square) of ~1 s of blocks
        self._level = deque(maxlen=max(1, int(LEVEL_WINDOW_S * sample_rate / block_size)))

    @property
    def is_open(self) -> bool:
        return self.stream is not None

    def start(self) -> None:
        sd = _sounddevice()
        if self.stream is None:
            # PortAudio lists devices once per initialisation: rescan, so a
            # device plugged in (or a sound server started) since is found.
            try:
                sd._terminate()
                sd._initialize()
            except sd.PortAudioError as exc:  # (not a DeviceError: it ended mic_node's retry)
                raise DeviceError(f'PortAudio cannot rescan the devices: {exc}') from exc
        index = resolve_device(sd, self.device)
        try:
            stream = sd.InputStream(
                device=index,
                samplerate=self.rate,
                channels=self.channels,
                dtype='float32',
                blocksize=self.block_size,
                callback=self._callback,
            )
            stream.start()
        except (sd.PortAudioError, ValueError) as exc:
            raise DeviceError(f'cannot open input {self.device!r}: {exc}; {describe_devices(sd)}')
        self.stream = stream
        self.device_name = sd.query_devices(stream.device)['name']
        self._next_adc = None
        self._reopened_after = self.last_block_at
        self.last_block_at = time.monotonic()

    def stop(self) -> None:
        stream, self.stream = self.stream, None
        if stream is not None:
            try:
                stream.abort()
                stream.close()
            except Exception:  # noqa: BLE001 - a vanished device may fail to close
                pass

    def _callback(self, indata, frames, t, status):
        adc = t.inputBufferAdcTime or t.currentTime - frames / self.rate
        self._queue.put((indata.copy(), adc, bool(status.input_overflow)))
        if self._on_block is not None:
            self._on_block()

    def read(self) -> list:
        """Every block queued since the last read that is still fresh enough to use."""
        out = []
        while True:
            try:
                data, adc, overflow = self._queue.get_nowait()
            except queue.Empty:
                break
            out.extend(self._take(data, adc, overflow))
        return out

    def _take(self, data, adc, overflow):
        n = len(data)
        now = self.last_block_at = time.monotonic()
        self.overflows += overflow
        if self._next_adc is not None and adc - self._next_adc > 0.5 * n / self.rate:
            self._lose(adc - self._next_adc)  # samples the driver never delivered
        elif self._next_adc is None and self._reopened_after is not None:
            # the first block of a reopened stream: its ADC clock is a new one, so the
            # time without audio since the old stream's last block is the gap
            self._lose(max(0.0, now - self._reopened_after - n / self.rate))
            self._reopened_after = None
        self._next_adc = adc + n / self.rate
        heard = data[:, [self.channel]] if self.channel >= 0 else data  # a mix hears them all
        mono = np.ascontiguousarray(heard.mean(axis=1), np.float32)
        latency = self._stream_time() - self._next_adc
        if latency > self.max_latency:
            self._lose(n / self.rate)
            return []
        self.blocks += 1
        self.latencies.append(latency)
        self.clipped += clipped_count(heard)
        self._level.append((now, float(np.mean(mono.astype(np.float64) ** 2))))
        lost, self._lost_unsaid = self._lost_unsaid, 0.0
        return [Block(mono, adc, latency, lost)]

    def _lose(self, seconds) -> None:
        self.lost_s += seconds
        self._lost_unsaid += seconds

    def _stream_time(self) -> float:
        stream = self.stream
        return stream.time if stream is not None else time.time()

    @property
    def level_dbfs(self) -> float:
        """RMS level of the blocks read in the last second, dB re full scale; -inf: none."""
        since = time.monotonic() - LEVEL_WINDOW_S  # a stream that stopped has no level
        powers = [p for t, p in self._level if t >= since]
        if not powers:
            return float('-inf')
        return 10.0 * float(np.log10(max(np.mean(powers), 1e-20)))

    def latency_percentiles_ms(self):
        if not self.latencies:
            return float('nan'), float('nan')
        p50, p99 = np.percentile(np.array(self.latencies), [50, 99]) * 1e3
        return float(p50), float(p99)
