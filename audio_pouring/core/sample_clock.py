"""
When a stream's samples were heard, from when its chunks came.

The audio topic carries no stamp, so spectrogram_node dates its frames by the
chunks' arrival. Taken chunk by chunk, arrival squeezes a burst (a
descheduled node reading its queue, a sound server catching up after a stall)
into a few milliseconds: 20 chunks of 512 samples handed over back to back
were 192 ms of sound stamped within 2 ms, with steps backwards. A sample
counter keeps the spacing the sound had.
"""

from collections import deque

# s: a lag behind the count that every chunk this long had is the clock's (a source
# clock slower than its nominal rate, a chunk lost), not a burst's: a burst's last
# chunks come on time
FOLLOW_WINDOW_S = 1.0
# s: a chunk that comes this much later than the count says follows a gap (a source
# that stopped, many chunks lost): the clock starts over from its arrival. Half a
# second of sound unread is also when pour_controller_node gives up on the readings.
GAP_S = 0.5


class SampleClock:
    """
    The time the newest sample of each chunk was heard.

    From chunk to chunk the time goes on by the chunk's samples at the stream's
    rate. It is never later than the chunk's arrival (a sample cannot have been
    heard after it came: the count runs on from there); it moves on by the lag
    that every chunk of the last FOLLOW_WINDOW_S had, and starts over at a gap.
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
