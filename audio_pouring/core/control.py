"""
The pour state machine.

IDLE -> POURING -> STOPPING -> RETURNING -> DONE, or ABORTED (and tilted
back) on stale perception, a timeout, "no reading" during a pour, or an arm
fault. ROS-free: the node feeds it readings and
joint states with their times and sends the commands it returns.

Every tick while the arm moves, the controller emits a fresh command (the
arm's deadman stops it when they stop coming): a move toward the goal at the
configured speed, or a stop.

Stop compensation: liquid in flight and the arm's deceleration keep filling
after the stop command, and perception lags the sound. The controller measures
the rate of H_a (a least-squares slope over the last `rate_window` s) and stops
when H_a + rate * (age + stop_lead_time) reaches the target, so that the final
H_a lands on it; the paper just stops at the target and overshoots. Readings
count at the time their sound was heard (their stamp), not when they came:
age is how old the last one is at the tick, so a reading that comes late, or
with others in a bunch from a pipeline that fell behind, neither stops the
pour late nor skews the rate. The lead time learns from each finished pour,
once its stream has ended (the arm can be back before): the level heard settling
after the stop (the median of the last readings before the stream ended,
SettledLevel; drops that ring on after it are not the level) against the reading
and rate at the stop says how long the container really kept filling, on this
robot with this perception latency; a fading average of what the pours say, each
weighted by its rate squared, and of the configured value, which never fades
(StopLead), is the lead used (`adapt_stop_lead`). A pour that says more than
MAX_STOP_LEAD_S, or less than nothing, misheard its level: it is reported and not
learned.

Approach: the error a late or early stop makes is the rate times its
lateness, and the rate is highest at the stop, since the flow grows with the
tilt (its quasi-steady value, for the simulated source, as sec^2 of the tilt
times the tilt speed). So once the stop is predicted within `approach_time` at
the measured rate, the tilt slows to `approach_speed` for the rest of the pour:
the flow falls to about that share before the stop, and a flow no longer
rising is also one that the 1.5 s rate window and the network's reading follow
without the lag they have on a rising flow. 12 DDS pours into the tall vase
(targets 40-100 mm, a quiet host): rate at the stop 33-48 mm/s, the
controller's 13-21 % under the true one, the last reading -0.9 to +3.2 mm off
the level; 9 with the approach (a host with both cores busy): 19-29 mm/s,
2-14 %, -1.4 to +0.3 mm.

Even at approach_speed the flow keeps rising as the tilt steepens, and a narrow
container turns it into a fast level: tall_glass (240 mm tall, radius 24 mm,
inside the training geometry) filled to 40 mm at 50 mm/s at the stop, the
network's reading 60-140 ms behind the level, and 24 lockstep pours into it
(seeds 0-7, 40/70/100 mm) missed by up to 6.3 mm (mean 2.5). So while H_a falls
faster than `approach_rate`, the approach's tilt slows further, by
approach_rate / |rate| (never below a tenth of approach_speed), the rate taken
over the last APPROACH_RATE_WINDOW_S: with the 1.5 s rate the slowing came so
late that the tilt sped up again on a flow already rising (the same pours, lead
0.26 s: mean / max 1.03 / 5.1 mm; with 0.5 s, 0.72 / 2.1; with the lead measured
for it, 0.22 s: 1.05 / 4.6, one pour read 3.8 mm high at the stop). The bench's 9
tall_glass pours: mean / max error 2.15 / 4.1 -> 1.25 / 2.5 mm.

A wide container does the opposite: a high flow, a slow level. The network reads
high in proportion to the flow (the bench's wide_jar pour to 100 mm: +0.5 mm at 24
mL/s, +3.4 mm at 57 mL/s at the stop, at 3.6 mm/s of H_a), and the rate cap never
bites. So when the controller knows the container (`container`), the flow into
it, the rate times the liquid's surface, caps the approach's tilt in the same way
at `approach_flow`. The bench's 44 lockstep pours (seeds 1000+), mean / max error,
the lead as it was (0.22 s): 1.04 / 3.80 -> 0.87 / 2.16 mm, the wide jar at 100 mm
-3.8 -> -1.0 mm (57 -> 34 mL/s at the stop); with seeds 2000+, 1.02 / 3.02 -> 0.93 /
2.42; 3000+, 0.93 / 2.67 -> 0.95 / 2.43 mm; the stops come 0.7 s later on average. A
cap of 25 mL/s did less on the bench (0.95 / 2.62 mm), though in DDS it landed the
glass at 70 mm -0.7 to -1.6 mm (3 runs), where 15 mL/s lands it -1.5 to -2.7 (5).
The slower flow at the stop filled for less time after it: the lead, the bench's
uncompensated median, went 0.238 -> 0.177 s, and with it 0.87 / 2.16 -> 0.78 / 2.12
mm (2000+: 0.88 / 2.41, 3000+: 0.89 / 2.73).

The pour counts as heard once readings have come without a break for
`lock_on_time`: a lone reading (a drop still falling from the last pour, a
clatter) neither starts the `no_reading_timeout` clock nor stops the pour.
Readings from that first `lock_on_time` are not used for the stop or the rate
either: the network is still locking on, and a swing there would read as a
huge rate. Nor is a rate used before the readings span a whole `rate_window`:
a slope over the first few tenths of a second of a pour swung between -12 and
+5 mm/s while the level fell at 1-2.5 mm/s, and times a learned lead near 1 s
that stopped a CI pour to 100 mm in a 120 mm glass with 1 mm poured. Until
then only H_a <= target stops.
"""

from collections import deque
from dataclasses import dataclass
import enum
import itertools
import math
from typing import Optional

import numpy as np

from . import ur5
from .containers import Container

# The learned stop lead time forgets each pour by this factor at the next (so, at
# equal rates, the newest pour weighs half); the configured value counts as a pour at
# PRIOR_RATE that is never forgotten (StopLead).
LEAD_MEMORY = 0.5
PRIOR_RATE = 0.03  # m/s: the configured lead weighs as a pour this fast
# A gap between ticks longer than this share of the shorter of joint_state_timeout and
# perception_timeout is the controller's own stall, not its inputs' silence.
STALL_SHARE = 0.5
# s between readings that breaks a run of them (6 frames), before the pour is heard
# and after the stop. A CI pour was aborted for "no reading" 1.1 s after its start:
# a reading of the last pour's drops, in flight at the start, had counted as the
# pour heard.
HEARD_GAP_S = 0.1
# The level heard settling after the stop: the median of the last this many readings
# before the stream ended (SettledLevel). Its single last reading was 5-9 mm off in
# DDS runs whose pours ended in drops, and taught a stop lead 0.15 s too long.
# Taken 0.1 s before the stream's end instead (the network's reading carries on falling
# for 0.1-0.2 s after the flow stops), the learned-lead pours' max error over 3 lockstep
# seed sets went 2.77-4.27 -> 2.60-2.99 mm; but a fill still going there teaches a lead
# too short, which overfills: in a CI run the vase learned 0.11 s and overfilled the
# next pour by 3.1 mm. A pour stopped short can be topped up; an overfilled one cannot.
SETTLE_READINGS = 5
# The stream has ended at the first 'no reading' after the stop from which at least
# half of this many frames are 'no reading'. On the real recording in ../shared/data
# the pour's flickers (73 of its 500 frames, in runs of 1-7) left at most 5 of 16
# frames without a reading until its last 2 s; the drops after 30 DDS pours' streams,
# at least 10 of 16. Ending at the first 'no reading' would have cut the real pour
# short every 0.3 s.
STREAM_END_FRAMES = 16
MAX_STOP_LEAD_S = 2.0  # s: an observation beyond this is a misreading, not a lead
# what moves the arm: while it pours or returns, these stay as they were at the start
MOTION_FIELDS = ('start_pose', 'tilt_joint', 'max_tilt')
APPROACH_RATE_WINDOW_S = 0.5  # s of readings for the rate that steers the approach's tilt


class PourState(str, enum.Enum):
    IDLE = 'IDLE'
    POURING = 'POURING'
    STOPPING = 'STOPPING'
    RETURNING = 'RETURNING'
    DONE = 'DONE'
    ABORTED = 'ABORTED'


@dataclass(frozen=True)
class PourConfig:
    target_air_column: float = 0.05  # m
    # rad, UR5 order; the source starts tilted 0.8 rad, just short of its spill angle
    start_pose: tuple = ur5.HOME
    tilt_joint: int = 5  # index into ur5.JOINTS
    max_tilt: float = 1.0  # rad beyond the start pose
    tilt_speed: float = 0.05  # rad/s
    # s: the tilt slows to approach_speed once the stop is predicted this soon at the
    # measured rate (approach, in the module's docstring); 0: never. The lockstep
    # bench's 35 pours then (e62bf69), each with its measured lead: mean / max error
    # 1.14 / 3.17 -> 0.81 / 2.16 mm, 0.9 s longer to the stop; the same pours with other
    # seeds (lead 0.38 s without): 1.00 / 2.93 -> 0.90 / 2.65 mm. At 0.02 rad/s: 1.44 /
    # 3.66 mm (the network reads a flow that falls for long ahead of the level).
    approach_time: float = 3.5
    approach_speed: float = 0.03  # rad/s
    # m/s: while H_a falls faster than this, the approach's tilt slows further (approach,
    # in the module's docstring); 0: never. The bench's 44 pours at 010287f, each with its
    # measured lead: mean / max error 1.08 / 4.10 -> 1.00 / 3.04 mm; the same pours with
    # other seeds (2000+): 1.13 / 5.28 -> 1.05 / 3.86 mm, the worst of them into tall_glass
    approach_rate: float = 0.015
    # mL/s: while the flow into the container (H_a's rate times the liquid's surface,
    # from the container profile) is above this, the approach's tilt slows further, as
    # for approach_rate; 0, or no container: never (approach, in the module's docstring)
    approach_flow: float = 15.0
    container: Optional[Container] = None  # the target container, if known
    return_speed: float = 1.0  # rad/s
    perception_timeout: float = 0.5  # s without a fresh air_column message
    joint_state_timeout: float = 0.2  # s without joint_states
    max_pour_duration: float = 40.0  # s from start
    # s from start until the pour must be heard. The simulated 450 mL source pours
    # 2.8 s into the tilt; at 10 s, 0.5 rad into it, one with 260 mL left. Full tilt is
    # 20 s: a dead microphone must not let the whole tilt pour unheard.
    hear_timeout: float = 10.0
    no_reading_timeout: float = 1.0  # s of "no reading" tolerated once heard
    stop_compensation: bool = True
    # s of filling after the stop command: the median of the bench's uncompensated
    # pours (0.177 s; 0.365 without the approach, 0.26 with it at a fixed speed, 0.238
    # before approach_flow)
    stop_lead_time: float = 0.18
    adapt_stop_lead: bool = True  # learn stop_lead_time from each pour that ends DONE
    lock_on_time: float = 0.5  # s after the pour is first heard before readings count
    # s of readings for the H_a rate. The model's error wobbles slowly (bias, not frame
    # noise), so a 0.5 s slope was off by up to half the rate; 1.5 s averages the wobble
    # out, and the lag it adds to a rising flow is the same from pour to pour, so the
    # stop lead absorbs it (0.30 -> 0.38 s). Lockstep bench, same 35 pours, before the
    # approach: mean error 1.31 -> 1.21 mm, within 3 mm 89 -> 97 %.
    rate_window: float = 1.5
    settled_velocity: float = 0.01  # rad/s: the arm counts as stopped
    position_tolerance: float = 0.005  # rad: the arm is back at the start pose


@dataclass(frozen=True)
class Command:
    """'move': go to positions, arriving after duration s; 'stop': stop now."""

    kind: str
    positions: tuple = ()
    duration: float = 0.0


@dataclass
class PourResult:
    state: PourState
    reason: str = ''
    start_time: Optional[float] = None
    slowed_at: Optional[float] = None  # when the tilt slowed to approach_speed
    air_column_at_slowing: Optional[float] = None  # the level then, as carried to it
    stop_time: Optional[float] = None
    air_column_at_stop: Optional[float] = None  # the last reading, carried on to the stop
    rate_at_stop: Optional[float] = None  # m/s (negative while filling)
    last_reading: Optional[float] = None
    last_reading_after_stop: Optional[float] = None  # the settled level, as heard
    stop_lead_observed: Optional[float] = None  # s: what this pour says the lead is
    settled: bool = False  # the settled level is final, and the lead learned from it


class PourError(RuntimeError):
    """A request the controller cannot honour in its current state."""


class StopLead:
    """
    The stop lead time, learned from finished pours.

    A pour that stops at rate r and keeps filling by f says lead = f / r, but
    that is a ratio of a settled level misheard by a millimetre or two to the
    rate: at 2.7-4.9 mm/s (a target near the start of the pour) five DDS pours
    said 0.0 to 0.83 s, at 17-19 mm/s five said 0.41 to 0.55 s. The final error the lead makes is
    r x (the true lead - the lead), so the lead that minimises the squared
    error in mm is the least-squares slope of f on r: a pour weighs by r^2,
    and a slow pour's misheard level moves it little. Older pours fade by
    LEAD_MEMORY each.

    The configured lead is a measurement too (the bench's, of this loop), and
    it never fades: it weighs as a pour at PRIOR_RATE. When it weighed as a pour
    at 10 mm/s and faded like one, a single misheard pour set the lead: a CI-like
    DDS run's first pour into the tall vase (18 mm/s) heard its level settle 2.1
    mm low and said 0.52 s, the lead went 0.18 -> 0.47 s, and the next pour
    stopped 6.0 mm short (2 of 6 such runs missed by more than 4 mm). Now a pour at
    18 mm/s moves the lead a quarter of the way to what it says, and pours that
    agree, at r, move it 2 r^2 / (2 r^2 + PRIOR_RATE^2) of the way: 0.18 at 10 mm/s,
    0.58 at 25. Lockstep learned-lead pours (the bench's 44, seeds 1000+ / 2000+),
    mean / max error: 1.04 / 2.77, 1.08 / 4.27 -> 0.77 / 2.12, 0.93 / 2.67 mm, as
    with the configured lead alone (0.78 / 2.12, 0.88 / 2.41); PRIOR_RATE 0.02:
    0.83 / 2.67 (1000+); LEAD_MEMORY 0.8: 0.80 / 2.53, 0.95 / 3.49.
    """

    def __init__(self, lead_s: float):
        self._configured = lead_s
        self._rr = self._rf = 0.0  # the pours' sums of r^2 and r^2 x lead, fading

    @property
    def time(self) -> float:
        w = PRIOR_RATE**2
        return (w * self._configured + self._rf) / (w + self._rr)

    def observe(self, rate: float, lead: float) -> None:
        """Learn from a pour that stopped at rate (m/s, > 0) and said lead (s)."""
        self._rr = LEAD_MEMORY * self._rr + rate**2
        self._rf = LEAD_MEMORY * self._rf + rate**2 * lead


class PourController:
    def __init__(self, cfg: PourConfig, stop_lead: StopLead = None):
        """stop_lead: the learned lead time to go on from (another controller's), if any."""
        self.cfg = cfg
        self.state = PourState.IDLE
        self.result = PourResult(PourState.IDLE)
        self._readings = deque()
        self._rate = None  # (rate(),) of the readings as they are; None: not computed yet
        self._joints = None  # (time, positions, velocities)
        self._last_message = None
        self._heard_at = None  # when the run of readings that made the pour heard began
        self._run_since = None  # the first reading of the current run, before it is heard
        self._counted_since = None  # the first reading of this pour past its lock-on
        self._last_reading_at = None  # the newest stamp of a reading
        self._newest_heard = None  # the newest stamp of any air_column message
        self._settling = SettledLevel()  # the level heard since the stop
        self._phase = 'rest'  # motion: 'tilt', 'stop', 'return', 'rest', 'halted'
        self._last_tick = None
        # (tick, s): the controller's own last stalls, each ending at that tick, with how
        # much longer than STALL_SHARE of the shorter input timeout it was
        self._stalls = deque(maxlen=8)
        self._arm_fault = None  # why the arm cannot move, as it reported; None: ready
        self.stale_readings = 0  # readings dropped for coming too late after their sound
        self.bad_joint_states = 0  # joint_states dropped for non-finite values
        self._stale_lag = None  # s: how late the stale readings since the last fresh one came
        self.stop_lead = stop_lead or StopLead(cfg.stop_lead_time)  # learned across pours

    # --- inputs -----------------------------------------------------------
    def configure(self, cfg: PourConfig, lead_set=False) -> None:
        """
        Take new parameters; a new target applies at once, even mid-pour.

        lead_set: the user set stop_lead_time (perhaps to the value it has): the
        learned lead starts over from it.
        """
        reason = self.refusal(cfg)
        if reason:
            raise PourError(reason)
        if lead_set or cfg.stop_lead_time != self.cfg.stop_lead_time:
            self.stop_lead = StopLead(cfg.stop_lead_time)
        self.cfg = cfg
        self._rate = None  # (rate_window may have changed)

    def refusal(self, cfg: PourConfig) -> Optional[str]:
        """Say why cfg cannot apply now, if it cannot: where the arm goes stays while it moves."""
        changed = [f for f in MOTION_FIELDS if getattr(cfg, f) != getattr(self.cfg, f)]
        if changed and self._phase != 'rest':
            return (
                f'{", ".join(changed)} cannot change while the arm moves '
                f'({self.state.value}): it would swing the source elsewhere mid-motion'
            )
        return None

    @property
    def stop_lead_time(self) -> float:
        return self.stop_lead.time if self.cfg.adapt_stop_lead else self.cfg.stop_lead_time

    @property
    def has_joints(self) -> bool:
        return self._joints is not None

    @property
    def positions(self) -> Optional[tuple]:
        """The arm's joint positions as last heard, UR5 order; None: not heard."""
        return self._joints[1] if self._joints else None

    def on_joints(self, now, positions, velocities) -> None:
        """Take the arm's joint positions and velocities: non-finite ones are counted, not kept."""
        positions, velocities = tuple(positions), tuple(velocities)
        if not all(map(math.isfinite, positions + velocities)):
            self.bad_joint_states += 1
            return
        self._joints = (now, positions, velocities)

    def on_arm_state(self, fault: Optional[str]) -> None:
        """Take the arm's own report: None when it is ready, else why it cannot move."""
        self._arm_fault = fault

    def on_air_column(self, now, air_column: Optional[float], heard_at=None) -> None:
        """
        Take a reading in metres, or None for 'no reading'.

        heard_at: when its sound was heard (its stamp), on this controller's clock; the
        runs of readings, the rate and the stop go by it. Missing or in the future
        (another clock), it is taken as now. Older than perception_timeout, the
        reading is stale: counted and dropped, it does not keep perception fresh, so
        a pipeline that lags by more than that aborts the pour as one that stopped.
        """
        if heard_at is not None and heard_at < now - self.cfg.perception_timeout:
            self.stale_readings += 1
            self._stale_lag = now - heard_at
            return
        self._last_message = now
        self._stale_lag = None
        if heard_at is None or heard_at > now:
            heard_at = now
        if self._newest_heard is None or heard_at > self._newest_heard:
            self._newest_heard = heard_at
        if self.state == PourState.POURING and heard_at < self.result.start_time:
            # sound from before the start (a queue drained late, the network not reset
            # yet): none of this pour's
            return
        settling = self.result.stop_time is not None and self.state != PourState.ABORTED
        if air_column is None:
            if settling:
                self._settle(None, False)
            return
        last = self._last_reading_at
        if last is not None and heard_at < last:
            return  # out of order, after a newer reading: too late to be the level
        # (a gap that spans this controller's own stall is not a gap in the readings)
        broken = last is None or (heard_at - last > HEARD_GAP_S and not self._stalls_since(last))
        self._last_reading_at = heard_at
        self.result.last_reading = air_column
        if settling:
            self._settle(air_column, broken)
        if self._heard_at is None:
            if broken:
                self._run_since = heard_at
            if heard_at - self._run_since < self.cfg.lock_on_time:
                return  # not heard yet, or the network is still locking on
            self._heard_at = self._run_since
        if self._counted_since is None:
            self._counted_since = heard_at
        self._readings.append((heard_at, air_column))
        while self._readings and self._readings[0][0] < heard_at - self.cfg.rate_window:
            self._readings.popleft()
        self._rate = None

    def start(self, now) -> None:
        if self.state in (PourState.POURING, PourState.STOPPING, PourState.RETURNING):
            raise PourError(f'a pour is already running ({self.state.value})')
        if self._arm_fault:
            raise PourError(f'the arm is not ready: {self._arm_fault}')
        if self._phase != 'rest':
            raise PourError('the arm is still returning from the last pour')
        if self._joints is None or now - self._joints[0] > self.cfg.joint_state_timeout:
            raise PourError('no fresh joint_states from the arm')
        # The tilt's goal is start_pose with the tilt joint turned: from anywhere else
        # every joint would travel toward it while the source pours.
        off = [abs(q - s) for q, s in zip(self._joints[1], self.cfg.start_pose)]
        joint = int(np.argmax(off))
        if off[joint] > self.cfg.position_tolerance:
            raise PourError(
                f'the arm is not at start_pose: joint {joint} is {off[joint]:.3f} rad from it '
                f'(position_tolerance {self.cfg.position_tolerance} rad); move it there first'
            )
        if self._last_message is None or now - self._last_message > self.cfg.perception_timeout:
            raise PourError(
                'no fresh air_column: is inference_node running and connected?' + self._lag_note()
            )
        self.conclude()  # the last pour, with what was heard of its settling
        self._readings.clear()
        self._rate = None
        self._settling = SettledLevel()
        self._heard_at = self._run_since = self._last_reading_at = self._counted_since = None
        self._newest_heard = None
        self.result = PourResult(PourState.POURING, start_time=now)
        self.state = PourState.POURING
        self._phase = 'tilt'

    def _settle(self, air_column, after_break) -> None:
        if self.result.settled:
            return
        self._settling.push(air_column, after_break)
        if self._settling.level is not None:
            self.result.last_reading_after_stop = self._settling.level
        self._conclude_if_settled()

    def abort(self, now, reason: str) -> None:
        if (
            self.state in (PourState.IDLE, PourState.DONE, PourState.ABORTED)
            and self._phase == 'rest'
        ):
            return
        if self.state == PourState.ABORTED:
            # The first reason is the cause: a fault on the way back (joint_states lost
            # while returning) follows it, never takes its place; only the latest such
            # fault is kept, as an arm that keeps reconnecting reports ever new errors.
            cause = self.result.reason.partition('; then ')[0]
            if reason != cause:
                self.result.reason = f'{cause}; then {reason}'
            return
        self.state = PourState.ABORTED
        self.result.state = PourState.ABORTED
        self.result.reason = reason
        if self.result.stop_time is None:
            self.result.stop_time = now
        if self._phase == 'tilt':
            self._phase = 'stop'

    # --- the loop ---------------------------------------------------------
    def rate(self) -> Optional[float]:
        """dH_a/dt (m/s) over the rate window, or None before the readings span it."""
        # once per reading: the stop, the approach and the result ask for it every tick
        if self._rate is None:
            self._rate = (self._fit_rate(),)
        return self._rate[0]

    def _fit_rate(self) -> Optional[float]:
        if len(self._readings) < 5 or self._readings[-1][0] - self._counted_since < (
            self.cfg.rate_window
        ):
            return None
        return _slope(self._readings)

    def _approach_speed(self) -> float:
        """Return the approach's tilt speed: slower while H_a or the flow is above its cap."""
        cfg = self.cfg
        speed = min(cfg.approach_speed, cfg.tilt_speed)  # it never speeds the tilt up
        since = self._readings[-1][0] - APPROACH_RATE_WINDOW_S
        recent = [x for x in self._readings if x[0] >= since]
        r = _slope(recent) if len(recent) >= 5 else None
        if r is None or r >= 0:
            return speed
        share = 1.0
        if cfg.approach_rate > 0:
            share = cfg.approach_rate / -r
        if cfg.approach_flow > 0 and cfg.container is not None:
            flow_ml = -r * cfg.container.cross_section(self._readings[-1][1]) * 1e6
            share = min(share, cfg.approach_flow / flow_ml)
        return speed * min(max(share, 0.1), 1.0)

    def _level_now(self, now):
        """(H_a now, rate): the last reading carried on to now at the rate, if any."""
        heard_at, h = self._readings[-1]
        r = self.rate()
        return (h if r is None else h + r * (now - heard_at)), r

    def _should_stop(self, now) -> bool:
        if not self._readings:
            return False
        target = self.cfg.target_air_column
        if self._readings[-1][1] <= target:
            return True
        if self.cfg.stop_compensation:
            h, r = self._level_now(now)
            if r is not None and r < 0 and h + r * self.stop_lead_time <= target:
                return True
        return False

    def _stop_is_near(self, now) -> bool:
        """Whether the stop is due within approach_time at the measured rate."""
        if not self._readings or self.cfg.approach_time <= 0:
            return False
        h, r = self._level_now(now)
        if r is None or r >= 0:
            return False
        to_go = (h - self.cfg.target_air_column) / -r
        if self.cfg.stop_compensation:
            to_go -= self.stop_lead_time
        return to_go < self.cfg.approach_time

    def _silent_for(self, now, last) -> float:
        # The controller's own stalls since the input was last heard do not count: the
        # messages of a stall wait unread in its queue, and the executor drains them
        # over several callbacks (each of which ticks). Only what a stall took beyond
        # STALL_SHARE of the timeout is excused, so that a controller ticking that
        # slowly all along still sees its inputs fall silent.
        if last is None:
            return math.inf
        return now - last - sum(self._stalls_since(last))

    def _stalls_since(self, t) -> list:
        """Return what each of the controller's own stalls that ended after t took too long."""
        return [s for at, s in self._stalls if at > t]

    def _joints_fresh(self, now) -> bool:
        return (
            self._joints is not None
            and self._silent_for(now, self._joints[0]) <= self.cfg.joint_state_timeout
        )

    def _lag_note(self) -> str:
        if self._stale_lag is None:
            return ''
        return (
            f' (it comes {self._stale_lag:.2f} s after its sound was heard: a pipeline that '
            'lags, or clocks that differ between hosts)'
        )

    def _fault(self, now) -> Optional[str]:
        cfg = self.cfg
        if self._arm_fault:
            return f'arm fault: {self._arm_fault}'
        if (
            self.state == PourState.POURING
            and now - self.result.start_time > cfg.max_pour_duration
        ):
            return f'max_pour_duration {cfg.max_pour_duration:.1f} s exceeded'
        if not self._joints_fresh(now):
            return f'arm fault: no joint_states for more than {cfg.joint_state_timeout:.3f} s'
        if self.state != PourState.POURING:
            return None
        if self._silent_for(now, self._last_message) > cfg.perception_timeout:
            return (
                f'stale perception: no air_column for more than {cfg.perception_timeout:.3f} s'
                + self._lag_note()
            )
        if self._heard_at is None and now - self.result.start_time > cfg.hear_timeout:
            return (
                f'no pour heard within hear_timeout {cfg.hear_timeout:.1f} s: is the microphone '
                'live and near the pour? (a source with little left pours later in the tilt)'
            )
        # (how long the sound went without a reading, by the stamps: the pipeline's lag is
        # no silence, and a perception that stops altogether is stale, above)
        heard = self._heard_at is not None
        if heard and self._newest_heard - self._last_reading_at > cfg.no_reading_timeout:
            return f'no reading for more than {cfg.no_reading_timeout:.2f} s during the pour'
        return None

    def tick(self, now) -> Optional[Command]:
        """Advance the state machine; the command to send now (None: nothing)."""
        cfg = self.cfg
        stall = STALL_SHARE * min(cfg.joint_state_timeout, cfg.perception_timeout)
        went_back = self._last_tick is not None and now < self._last_tick
        if went_back:
            self._clock_went_back(now, self._last_tick - now)
        elif self._last_tick is not None and now - self._last_tick > stall:
            self._stalls.append((now, now - self._last_tick - stall))
        self._last_tick = now
        # (the tick the clock went back on has aborted for it: inputs not heard again yet
        # are no fault of their own)
        fault = self._fault(now) if self._phase != 'rest' and not went_back else None
        if fault:
            self.abort(now, fault)
        if self._arm_fault and self._phase != 'rest':
            # a faulted arm takes no motion; once it is reset, stop and go back
            self._phase = 'halted'
            return None
        if self._phase == 'halted':
            self._phase = 'stop'
        if self.state == PourState.POURING and self._should_stop(now):
            self.state = self.result.state = PourState.STOPPING
            self.result.stop_time = now
            self.result.air_column_at_stop, self.result.rate_at_stop = self._level_now(now)
            self._phase = 'stop'
        if self._phase == 'tilt':
            if self.result.slowed_at is None and self._stop_is_near(now):
                self.result.slowed_at = now
                self.result.air_column_at_slowing = self._level_now(now)[0]
            speed = cfg.tilt_speed if self.result.slowed_at is None else self._approach_speed()
            return self._move_toward(self._tilt_goal(), speed)
        # After the stop, the arm moves only on joint_states heard now: on old ones it
        # would be steered by where it was, and the commands would feed its deadman.
        fresh = self._joints_fresh(now)
        if self._phase == 'stop':
            if fresh and max(map(abs, self._joints[2])) < cfg.settled_velocity:
                self._phase = 'return'
                if self.state == PourState.STOPPING:
                    self.state = self.result.state = PourState.RETURNING
            else:
                return Command('stop')
        if self._phase == 'return':
            if not fresh:
                return Command('stop')  # held until the arm is heard again
            err = max(abs(a - b) for a, b in zip(self._joints[1], cfg.start_pose))
            if (
                err <= cfg.position_tolerance
                and max(map(abs, self._joints[2])) < cfg.settled_velocity
            ):
                self._phase = 'rest'
                if self.state == PourState.RETURNING:
                    self.state = self.result.state = PourState.DONE
                    self._conclude_if_settled()
                return Command('stop')
            return self._move_toward(cfg.start_pose, cfg.return_speed)
        return None

    def _clock_went_back(self, now, by) -> None:
        # The inputs timed after now came on the old clock: none can say how old they
        # are. So they are forgotten (the arm is held until it is heard again), and a
        # pour on the move aborts. Those already heard on the new clock stay.
        if self._joints is not None and self._joints[0] > now:
            self._joints = None
        if self._last_message is not None and self._last_message > now:
            self._last_message = None
        if self._newest_heard is not None and self._newest_heard > now:
            self._last_reading_at = self._newest_heard = None
        self._stalls.clear()
        if self.state == PourState.DONE and not self.result.settled:
            # its settling is cut short: the readings to come are another stream's
            self.result.settled = True
        self.abort(now, f'the clock went back {by:.3f} s (a sim time or bag restart?)')

    def _conclude_if_settled(self) -> None:
        if self._settling.ended:
            self.conclude()  # (once its pour is DONE)

    def conclude(self) -> None:
        """
        Take the level heard settling as final and learn the stop lead from it.

        Called once a DONE pour's stream has ended (the arm can be back before it has),
        at the next start, or by a caller that stops listening.
        """
        r = self.result
        if r.state != PourState.DONE or r.settled:
            return
        r.settled = True
        if r.rate_at_stop is None or r.rate_at_stop >= 0 or r.last_reading_after_stop is None:
            return
        observed = (r.air_column_at_stop - r.last_reading_after_stop) / -r.rate_at_stop
        r.stop_lead_observed = float(observed)
        if self.cfg.adapt_stop_lead and plausible_lead(observed):
            self.stop_lead.observe(-r.rate_at_stop, observed)

    def _tilt_goal(self):
        goal = list(self.cfg.start_pose)
        goal[self.cfg.tilt_joint] += self.cfg.max_tilt
        return tuple(goal)

    def _move_toward(self, goal, speed) -> Command:
        here = self._joints[1] if self._joints else goal
        dist = max(abs(a - b) for a, b in zip(goal, here))
        return Command('move', tuple(goal), max(dist / speed, 0.05))


class SettledLevel:
    """
    The level heard settling after the stop, from the air_column messages since it.

    The median of the last SETTLE_READINGS readings before the stream ended: at a
    break (a reading after one is a drop or a clatter), or at the first 'no reading'
    from which at least half of STREAM_END_FRAMES are 'no reading'. The drops that
    ring on after a dribbling end came less than HEARD_GAP_S apart between their own
    silences, and a DDS pour read them up to 19 mm off the level: heard as settling,
    they taught a 2 s stop lead. A 'no reading' waits for the frames after it to be
    judged, and the readings after it with it.
    """

    def __init__(self):
        self._pending = deque()  # messages not judged yet: (reading or None, after a break)
        self._heard = deque(maxlen=SETTLE_READINGS)
        self.ended = False  # the stream has ended: the level is final

    @property
    def level(self) -> Optional[float]:
        return float(np.median(self._heard)) if self._heard else None

    def push(self, reading: Optional[float], after_break: bool) -> None:
        if self.ended:
            return
        self._pending.append((reading, after_break))
        while self._pending:
            h, broken = self._pending[0]
            if self._heard and broken:
                self.ended = True
                return
            if h is None and self._heard:
                ahead = itertools.islice(self._pending, STREAM_END_FRAMES)
                if 2 * sum(x is None for x, _ in ahead) >= STREAM_END_FRAMES:
                    self.ended = True
                    return
                if len(self._pending) < STREAM_END_FRAMES:
                    return  # judged once the frames after it have come
            elif h is not None:
                self._heard.append(h)
            self._pending.popleft()


def plausible_lead(observed: float) -> bool:
    """Whether a pour's observed stop lead (s) can be one, not a misheard level."""
    # (a negative one: the level heard settling above the level at the stop)
    return 0.0 <= observed <= MAX_STOP_LEAD_S


def _slope(readings) -> Optional[float]:
    """Least-squares dH/dt of (time, H) pairs; None if they all share one time."""
    t, h = np.array(readings).T
    t = t - t.mean()
    denom = float(np.dot(t, t))
    return float(np.dot(t, h - h.mean()) / denom) if denom > 0 else None


def validate_target(target_m, span_m, container_height_m=None) -> Optional[str]:
    """None if the target is usable, else the reason it is not."""
    if not isinstance(target_m, float) or not np.isfinite(target_m):
        return f'target_air_column must be a finite number of metres, got {target_m!r}'
    lo, hi = span_m
    if not lo <= target_m <= hi:
        return (
            f'target_air_column {target_m:.4f} m is outside the model span [{lo:.3f}, {hi:.3f}] m'
        )
    if container_height_m is not None and target_m >= container_height_m:
        return (
            f'target_air_column {target_m:.4f} m is not below the container height '
            f'{container_height_m:.3f} m'
        )
    return None


def resolve_target(target_air_column, target_volume_ml, container, span_m):
    """
    Return (the H_a target in m, None) or (None, the reason it is unusable).

    A target volume (mL, when > 0) wins over target_air_column and needs the
    container profile, which turns it into H_a.
    """
    if target_volume_ml > 0:
        if container is None:
            return None, 'target_volume needs `container`: its profile turns mL into H_a'
        capacity_ml = container.capacity * 1e6
        if target_volume_ml >= capacity_ml:
            return None, (
                f'target_volume {target_volume_ml:.1f} mL is not below the capacity of '
                f'{container.name} ({capacity_ml:.1f} mL)'
            )
        target_air_column = float(container.air_column_for_volume(target_volume_ml * 1e-6))
    reason = validate_target(target_air_column, span_m, container.height if container else None)
    if reason and target_volume_ml > 0:
        reason = (
            f'target_volume {target_volume_ml:.1f} mL is H_a {target_air_column:.4f} m: {reason}'
        )
    return (None, reason) if reason else (target_air_column, None)
