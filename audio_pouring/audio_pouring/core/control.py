# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The pour state machine, ROS-free.

IDLE -> POURING -> STOPPING -> RETURNING -> DONE, or ABORTED (and tilted back) on stale
perception, a timeout, "no reading" during a pour, readings that cannot be the level
(plausibility.py), or an arm fault. The node feeds it readings
and joint states with their times; tick() returns a fresh Move or Stop each tick while the arm
moves (the arm's deadman stops it when they stop coming).

Readings count at the time their sound was heard (their stamp). The pour is heard once they
have come without a HEARD_GAP_S break for `lock_on_time`, and only later ones count. The rate
is the least-squares slope of H_a over `rate_window`, once the readings span it. The pour stops
when H_a + rate * (age of the last reading + stop lead) reaches the target, or H_a does. Once
the stop is due within `approach_time` the tilt slows to `approach_speed`, and further under
the `approach_rate` and `approach_flow` caps. The stop lead is learned from each DONE pour
(stop_lead.py). Why each rule, and the runs behind it: docs/decisions.md. Long because it
is one state machine: its inputs, timers and commands share its state.
"""

from collections import deque
from dataclasses import dataclass
import enum
import math
from typing import Optional
from typing import Union

import numpy as np

from . import ur5
from .containers import Container
from .plausibility import Plausibility
from .stop_lead import MAX_STOP_LEAD_S
from .stop_lead import plausible_lead
from .stop_lead import SettledLevel
from .stop_lead import StopLead

# A gap between ticks longer than this share of the shorter of joint_state_timeout and
# perception_timeout is the controller's own stall, not its inputs' silence.
STALL_SHARE = 0.5
# s between readings that breaks a run of them (6 frames), before the pour is heard and
# after the stop: a lone drop or clatter is not the pour.
HEARD_GAP_S = 0.1
# where the arm goes and how fast it tilts: while it pours or returns, these stay as they
# were at the start (a faster tilt mid-pour pours faster than the stop can catch)
MOTION_FIELDS = ('start_pose', 'tilt_joint', 'max_tilt', 'tilt_speed', 'approach_speed')
APPROACH_RATE_WINDOW_S = 0.5  # s of readings for the rate that steers the approach's tilt
CONTROL_RATE_HZ = 100.0  # ticks a second: commands, the arm's heartbeat, the timeouts
RECOVER_SPEED = 0.3  # rad/s at most: recover() moves every joint, from wherever the arm is


class PourState(str, enum.Enum):
    IDLE = 'IDLE'
    POURING = 'POURING'
    STOPPING = 'STOPPING'
    RETURNING = 'RETURNING'
    DONE = 'DONE'
    ABORTED = 'ABORTED'


class MotionPhase(enum.Enum):
    """What the arm is doing; the pour's state outlives it (a DONE pour may still settle)."""

    TILT = 'tilt'
    STOP = 'stop'
    RETURN = 'return'
    REST = 'rest'
    HALTED = 'halted'  # the arm faulted: no motion until it is ready, then stop and return


@dataclass(frozen=True)
class PourConfig:
    target_air_column: float = 0.05  # m
    # rad, UR5 order; the source starts tilted 0.8 rad, just short of its spill angle
    start_pose: tuple = ur5.HOME
    tilt_joint: int = 5  # index into ur5.JOINTS
    max_tilt: float = 1.0  # rad beyond the start pose
    tilt_speed: float = 0.05  # rad/s
    # s: the tilt slows to approach_speed once the stop is predicted this soon; 0: never
    approach_time: float = 3.5
    approach_speed: float = 0.03  # rad/s
    # m/s: while H_a falls faster than this, the approach's tilt slows further; 0: never
    approach_rate: float = 0.015
    # mL/s: the same cap on the flow into the container (rate x surface); 0 or none: never
    approach_flow: float = 15.0
    container: Optional[Container] = None  # the target container, if known
    return_speed: float = 1.0  # rad/s
    perception_timeout: float = 0.5  # s without a fresh air_column message
    joint_state_timeout: float = 0.2  # s without joint_states
    max_pour_duration: float = 40.0  # s from start
    hear_timeout: float = 10.0  # s from start until the pour must be heard (full tilt: 20 s)
    no_reading_timeout: float = 1.0  # s of "no reading" tolerated once heard
    stop_compensation: bool = True
    stop_lead_time: float = 0.18  # s of filling after the stop: the bench's measured median
    adapt_stop_lead: bool = True  # learn stop_lead_time from each pour that ends DONE
    lock_on_time: float = 0.5  # s after the pour is first heard before readings count
    # s of readings for the H_a rate: long enough to average the model's slow bias wobble
    rate_window: float = 1.5
    settled_velocity: float = 0.01  # rad/s: the arm counts as stopped
    position_tolerance: float = 0.005  # rad: the arm is back at the start pose


@dataclass(frozen=True)
class Move:
    """Go to positions (rad, UR5 order), arriving after duration s."""

    positions: tuple
    duration: float


@dataclass(frozen=True)
class Stop:
    """Stop now."""


Command = Union[Move, Stop]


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

    def summary(self, target_m: float, stop_lead_s: float, container=None) -> list:
        """
        Return the log lines of a pour's end: the level heard settling, then the stop.

        target_m: the H_a target, m; stop_lead_s: the lead now, s; container: gives mL too.
        """
        lines = []
        h = self.last_reading_after_stop
        if h is not None:
            level = f'H_a {h * 1e3:.1f} mm ({(h - target_m) * 1e3:+.1f} mm)'
            if container is not None:
                v = container.volume_for_air_column(h) * 1e6
                vt = container.volume_for_air_column(target_m) * 1e6
                level += f', {v:.0f} mL ({v - vt:+.1f} mL)'
            lines.append(f'done: heard settling at {level}')
        if self.stop_lead_observed is not None:
            slowed = (
                ''
                if self.slowed_at is None
                else f', {self.stop_time - self.slowed_at:.1f} s after slowing at '
                f'{self.air_column_at_slowing * 1e3:.1f} mm'
            )
            learned = (
                f'stop_lead_time now {stop_lead_s:.3f} s'
                if plausible_lead(self.stop_lead_observed)
                else f'not learned (beyond 0-{MAX_STOP_LEAD_S:g} s: a misheard level)'
            )
            lines.append(
                f'stopped at {self.air_column_at_stop * 1e3:.1f} mm '
                f'({self.rate_at_stop * 1e3:+.1f} mm/s){slowed}, heard settling at '
                f'{h * 1e3:.1f} mm: lead {self.stop_lead_observed:.3f} s, {learned}'
            )
        return lines


class PourError(RuntimeError):
    """A request the controller cannot honour in its current state."""


class PourController:
    def __init__(self, cfg: PourConfig, stop_lead: StopLead = None):
        """stop_lead: the learned lead time to go on from (another controller's), if any."""
        self.cfg = cfg
        self.state = PourState.IDLE
        self.result = PourResult(PourState.IDLE)
        self._readings = deque()
        self._rate = None  # rate() of the readings, valid unless _rate_dirty
        self._rate_dirty = True  # the readings or the rate window changed since it was fit
        self._joints = None  # (time, positions, velocities)
        self._last_message = None
        self._heard_at = None  # when the run of readings that made the pour heard began
        self._run_since = None  # the first reading of the current run, before it is heard
        self._counted_since = None  # the first reading of this pour past its lock-on
        self._last_reading_at = None  # the newest stamp of a reading
        self._newest_heard = None  # the newest stamp of any air_column message
        self._settling = SettledLevel()  # the level heard since the stop
        self._phase = MotionPhase.REST
        self._recovering = False  # the return is recover()'s, at RECOVER_SPEED
        self._last_tick = None
        # (tick, s): the last stalls, ending at that tick, and how far beyond STALL_SHARE
        self._stalls = deque(maxlen=8)
        self._arm_fault = None  # why the arm cannot move, as it reported; None: ready
        self.stale_readings = 0  # readings dropped for coming too late after their sound
        self.bad_joint_states = 0  # joint_states dropped for non-finite values
        self._stale_lag = None  # s: how late the stale readings since the last fresh one came
        self.stop_lead = stop_lead or StopLead(cfg.stop_lead_time)  # learned across pours
        self.plausibility = Plausibility()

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
        self._rate_dirty = True  # (rate_window may have changed)

    def refusal(self, cfg: PourConfig) -> Optional[str]:
        """Say why cfg cannot apply now, if it cannot: where the arm goes stays while it moves."""
        changed = [f for f in MOTION_FIELDS if getattr(cfg, f) != getattr(self.cfg, f)]
        if changed and self._phase is not MotionPhase.REST:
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

    def fresh_positions(self, now) -> Optional[tuple]:
        """Return the arm's joint positions if heard within joint_state_timeout, else None."""
        return self._joints[1] if self._joints_fresh(now) else None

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
            # sound from before the start (a queue drained late): none of this pour's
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
        self._rate_dirty = True
        if self.state == PourState.POURING:
            self.plausibility.judge(heard_at, air_column, self.rate(), self.cfg.container)

    def start_refusal(self, now) -> Optional[str]:
        """Say why a pour cannot start now, if it cannot."""
        if self.state in (PourState.POURING, PourState.STOPPING, PourState.RETURNING):
            return f'a pour is already running ({self.state.value})'
        if self._arm_fault:
            return f'the arm is not ready: {self._arm_fault}'
        if self._phase is not MotionPhase.REST:
            return 'the arm is still returning from the last pour'
        stale = self.stale_input(now)
        if stale:
            return stale
        # the tilt turns one joint from start_pose: from elsewhere every joint would travel
        off = [abs(q - s) for q, s in zip(self._joints[1], self.cfg.start_pose)]
        joint = int(np.argmax(off))
        if off[joint] > self.cfg.position_tolerance:
            return (
                f'the arm is not at start_pose: joint {joint} is {off[joint]:.3f} rad from it '
                f'(position_tolerance {self.cfg.position_tolerance} rad); `recover` moves it '
                'there'
            )
        return None

    def start(self, now) -> None:
        refused = self.start_refusal(now)
        if refused:
            raise PourError(refused)
        self.conclude()  # the last pour, with what was heard of its settling
        self._readings.clear()
        self._rate_dirty = True
        self._settling = SettledLevel()
        self._heard_at = self._run_since = self._last_reading_at = self._counted_since = None
        self._newest_heard = None
        self.plausibility.reset()
        self.result = PourResult(PourState.POURING, start_time=now)
        self.state = PourState.POURING
        self._phase = MotionPhase.TILT

    def stale_input(self, now) -> str:
        """Return what start() finds stale (no joint_states or air_column lately), or ''."""
        if self._joints is None or now - self._joints[0] > self.cfg.joint_state_timeout:
            return 'no fresh joint_states from the arm'
        if self._last_message is None or now - self._last_message > self.cfg.perception_timeout:
            lag = self._lag_note()
            return 'no fresh air_column: is inference_node running and connected?' + lag
        return ''

    def recover(self, now) -> str:
        """
        Move the arm back to start_pose, at most RECOVER_SPEED, from where it rests.

        For an arm left elsewhere: a controller restarted after one died mid-pour,
        an arm faulted and reset. Returns what it does; PourError if it cannot.
        """
        if self._phase is not MotionPhase.REST:
            raise PourError(f'the arm is moving ({self.state.value}): abort first')
        if self._arm_fault:
            raise PourError(f'the arm is not ready: {self._arm_fault}')
        if not self._joints_fresh(now):
            raise PourError('no fresh joint_states from the arm')
        off = max(abs(q - s) for q, s in zip(self._joints[1], self.cfg.start_pose))
        if off <= self.cfg.position_tolerance:
            return 'the arm is at start_pose'
        self._phase, self._recovering = MotionPhase.RETURN, True
        speed = min(self.cfg.return_speed, RECOVER_SPEED)
        return f'returning to start_pose at {speed:.2f} rad/s ({off:.3f} rad off)'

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
            and self._phase is MotionPhase.REST
        ):
            return
        if self.state == PourState.ABORTED:
            # The first reason is the cause: a fault on the way back follows it, the latest
            # only (an arm that keeps reconnecting reports ever new errors).
            cause = self.result.reason.partition('; then ')[0]
            if reason != cause:
                self.result.reason = f'{cause}; then {reason}'
            return
        self.state = PourState.ABORTED
        self.result.state = PourState.ABORTED
        self.result.reason = reason
        if self.result.stop_time is None:
            self.result.stop_time = now
        if self._phase is MotionPhase.TILT:
            self._phase = MotionPhase.STOP

    # --- the loop ---------------------------------------------------------
    def rate(self) -> Optional[float]:
        """dH_a/dt (m/s) over the rate window, or None before the readings span it."""
        # once per reading: the stop, the approach and the result ask for it every tick
        if self._rate_dirty:
            self._rate = self._fit_rate()
            self._rate_dirty = False
        return self._rate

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

    def time_to_stop(self, now) -> Optional[float]:
        """Return the time (s) to the stop at the measured rate; None: no rate, or not filling."""
        if not self._readings:
            return None
        h, r = self._level_now(now)
        if r is None or r >= 0:
            return None
        to_go = (h - self.cfg.target_air_column) / -r
        if self.cfg.stop_compensation:
            to_go -= self.stop_lead_time
        return max(to_go, 0.0)

    def _stop_is_near(self, now) -> bool:
        """Whether the stop is due within approach_time at the measured rate."""
        if self.cfg.approach_time <= 0:
            return False
        to_go = self.time_to_stop(now)
        return to_go is not None and to_go < self.cfg.approach_time

    def _silent_for(self, now, last) -> float:
        # The controller's own stalls are excused (their inputs wait unread in its queue),
        # but only beyond STALL_SHARE of the timeout: one that slow all along still times out.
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
        return self.plausibility.fault()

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
        resting = self._phase is MotionPhase.REST
        fault = self._fault(now) if not resting and not went_back else None
        if fault:
            self.abort(now, fault)
        if self._arm_fault and not resting:
            # a faulted arm takes no motion; once it is reset, stop and go back
            self._phase = MotionPhase.HALTED
            return None
        if self._phase is MotionPhase.HALTED:
            self._phase = MotionPhase.STOP
        if self.state == PourState.POURING and self._should_stop(now):
            self.state = self.result.state = PourState.STOPPING
            self.result.stop_time = now
            self.result.air_column_at_stop, self.result.rate_at_stop = self._level_now(now)
            self._phase = MotionPhase.STOP
        if self._phase is MotionPhase.TILT:
            if self.result.slowed_at is None and self._stop_is_near(now):
                self.result.slowed_at = now
                self.result.air_column_at_slowing = self._level_now(now)[0]
            speed = cfg.tilt_speed if self.result.slowed_at is None else self._approach_speed()
            return self._move_toward(self._tilt_goal(), speed)
        # After the stop, the arm moves only on joint_states heard now: on old ones it
        # would be steered by where it was, and the commands would feed its deadman.
        fresh = self._joints_fresh(now)
        if self._phase is MotionPhase.STOP:
            if fresh and max(map(abs, self._joints[2])) < cfg.settled_velocity:
                self._phase = MotionPhase.RETURN
                if self.state == PourState.STOPPING:
                    self.state = self.result.state = PourState.RETURNING
            else:
                return Stop()
        if self._phase is MotionPhase.RETURN:
            if not fresh:
                return Stop()  # held until the arm is heard again
            err = max(abs(a - b) for a, b in zip(self._joints[1], cfg.start_pose))
            if (
                err <= cfg.position_tolerance
                and max(map(abs, self._joints[2])) < cfg.settled_velocity
            ):
                self._phase, self._recovering = MotionPhase.REST, False
                if self.state == PourState.RETURNING:
                    self.state = self.result.state = PourState.DONE
                    self._conclude_if_settled()
                return Stop()
            speed = min(cfg.return_speed, RECOVER_SPEED) if self._recovering else cfg.return_speed
            return self._move_toward(cfg.start_pose, speed)
        return None

    def _clock_went_back(self, now, by) -> None:
        # Inputs timed after now came on the old clock, so none can say how old it is: they
        # are forgotten (the arm is held until heard again), and a pour on the move aborts.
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
        return Move(tuple(goal), max(dist / speed, 0.05))


def _slope(readings) -> Optional[float]:
    """Least-squares dH/dt of (time, H) pairs; None if they all share one time."""
    t, h = np.array(readings).T
    t = t - t.mean()
    denom = float(np.dot(t, t))
    return float(np.dot(t, h - h.mean()) / denom) if denom > 0 else None
