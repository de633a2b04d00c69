# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
When a stream's samples were heard, from when its chunks came.

The audio topic carries no stamp, so spectrogram_node dates its frames by the
chunks' arrival; a sample count keeps the spacing the sound had where arrival
squeezes a burst of chunks into a few milliseconds.
"""

from collections import deque

import numpy as np

# s: a lag every chunk this long had is the source clock's, not a burst's
FOLLOW_WINDOW_S = 1.0
# s: a chunk this far off the count follows a gap: the clock starts over at its arrival
GAP_S = 0.5


class SampleClock:
    """
    The time the newest sample of each chunk was heard.

    The time goes on by each chunk's samples, never later than the chunk's arrival; it
    moves on by the lag every chunk of the last FOLLOW_WINDOW_S had, and starts over at a gap.
    """

    def __init__(self, rate: float):
        self.rate = rate
        self.end = None  # s: when the newest sample so far was heard
        self._lags = deque()  # (arrival, s later than the count) of the last chunks

    def push(self, arrival_s: float, n: int) -> float:
        """Take a chunk of n samples that came at arrival_s; return when its last was heard."""
        counted = None if self.end is None else self.end + n / self.rate
        if counted is None or abs(arrival_s - counted) > GAP_S:  # (or the clock went back)
            self.end = arrival_s
            self._lags.clear()
            return self.end
        self.end = min(counted, arrival_s)
        lags = self._lags
        lags.append((arrival_s, arrival_s - self.end))
        while len(lags) > 1 and lags[1][0] <= arrival_s - FOLLOW_WINDOW_S:
            lags.popleft()
        lag = min(x for _, x in lags)
        if lags[0][0] <= arrival_s - FOLLOW_WINDOW_S and lag > 0:
            self.end += lag
            self._lags = deque((a, x - lag) for a, x in lags)
        return self.end

    def skip(self, seconds: float) -> None:
        """Count on from `seconds` later: that much audio was lost before the next chunk."""
        if self.end is not None and seconds:
            self.end += seconds
            self._lags = deque((a, x - seconds) for a, x in self._lags)


# s of arrivals a stream's rate is judged over, and how far off its label it may come
RATE_WINDOW_S = 4.0
RATE_TOLERANCE = 0.5
# The rates audio devices run at. A stream that comes within DEVICE_RATE_MATCH of one
# of them above its label is mislabelled: 48 kHz labelled 44.1 kHz hears every sound 8 %
# low, and reads the air column long (an overfill). Only above: audio lost on the way (a
# loaded host, a mic's dropped buffers) makes a stream slower, never faster, and a slower
# mislabel reads the column short, an early stop
DEVICE_RATES = (8000, 11025, 16000, 22050, 24000, 32000, 44100, 48000, 88200, 96000, 192000)
DEVICE_RATE_MATCH = 0.015


class RateCheck:
    """
    Whether a stream's samples come about as fast as its rate label says.

    Interleaved stereo taken for mono comes at twice its label: the spectrogram then
    hears every sound an octave low (H_a twice as long). Judged over RATE_WINDOW_S of
    arrivals, within RATE_TOLERANCE (bursts of a loaded host average out; a mic's clock
    is off by far less) and not at a DEVICE_RATES above it, and started over after a gap
    of GAP_S (a stall is no rate).
    """

    def __init__(self, rate: float):
        self.rate = rate
        self._chunks = deque()  # (arrival s, samples)
        self._samples = 0  # in _chunks

    def push(self, arrival_s: float, n: int) -> str:
        """Take a chunk of n samples that came at arrival_s; say why the rate is off, or ''."""
        c = self._chunks
        if c and not 0.0 <= arrival_s - c[-1][0] <= GAP_S:
            c.clear()
            self._samples = 0
        c.append((arrival_s, n))
        self._samples += n
        while len(c) > 1 and c[1][0] <= arrival_s - RATE_WINDOW_S:
            self._samples -= c.popleft()[1]
        span = arrival_s - c[0][0]
        if span < 0.75 * RATE_WINDOW_S:
            return ''
        came = (self._samples - c[0][1]) / span  # the first and last chunk: quick, swayed
        if abs(came / self.rate - 1.0) > DEVICE_RATE_MATCH:  # by a stall: then judged again
            came = self._samples_per_second()
        if abs(came / self.rate - 1.0) > RATE_TOLERANCE:
            return (
                f'samples come at {came:.0f} a second where the stream says {self.rate:.0f} '
                'Hz: interleaved channels sent as mono, or a wrong rate label'
            )
        device = next((r for r in DEVICE_RATES if r > self.rate
                       and abs(came / r - 1.0) <= DEVICE_RATE_MATCH), None)
        if device is not None:
            return (
                f'samples come at {came:.0f} a second, as a device at {device} Hz, where the '
                f'stream says {self.rate:.0f} Hz: a wrong rate label'
            )
        return ''

    def _samples_per_second(self) -> float:
        # Between the chunks least late (against the label's clock) of the window's first
        # and last quarters: a stall only makes chunks later, and its burst then comes late
        # too; the first and last chunk alone could fall in one (GAP_S < a quarter)
        t = np.fromiter((a for a, _ in self._chunks), float, len(self._chunks))
        counted = np.cumsum(np.fromiter((n for _, n in self._chunks), float, len(t)))
        late = t - counted / self.rate
        quarter = (t[-1] - t[0]) / 4.0
        early, recent = np.flatnonzero(t <= t[0] + quarter), np.flatnonzero(t >= t[-1] - quarter)
        i, j = early[np.argmin(late[early])], recent[np.argmin(late[recent])]
        return float((counted[j] - counted[i]) / (t[j] - t[i]))
