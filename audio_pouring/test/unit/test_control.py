# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The pour state machine, without ROS: a table of situations and outcomes."""

import dataclasses
import math

from audio_pouring.core.containers import cylinder
from audio_pouring.core.control import Move
from audio_pouring.core.control import PourConfig
from audio_pouring.core.control import PourController
from audio_pouring.core.control import PourError
from audio_pouring.core.control import PourResult
from audio_pouring.core.control import PourState
from audio_pouring.core.control import STALL_SHARE
from audio_pouring.core.control import Stop
from audio_pouring.core.stop_lead import StopLead
from audio_pouring.core.targets import validate_target
import pytest

CFG = PourConfig(
    target_air_column=0.05,
    perception_timeout=0.25,
    joint_state_timeout=0.1,
    no_reading_timeout=0.4,
    hear_timeout=5.0,
    max_pour_duration=30.0,
)
HOME = CFG.start_pose


def started(cfg=CFG):
    c = PourController(cfg)
    c.on_joints(0.0, HOME, [0.0] * 6)
    c.on_air_column(0.0, None)  # perception is alive (no pour heard yet)
    c.start(0.0)
    return c


def feed(c, t0, t1, ha_fn, dt=0.016, joints=True):
    """Tick every dt s from t0 to t1; ha_fn(t) is the reading (... = no message)."""
    t = t0
    while t < t1:
        if joints:
            c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        ha = ha_fn(t)
        if ha is not ...:
            c.on_air_column(t, ha)
        cmd = c.tick(t)
        t += dt
    return cmd, t


def test_start_needs_joint_states_and_perception():
    c = PourController(CFG)
    with pytest.raises(PourError, match='joint_states'):
        c.start(0.0)
    c.on_joints(0.0, HOME, [0.0] * 6)
    with pytest.raises(PourError, match='air_column'):
        c.start(0.0)


def test_start_needs_the_arm_at_start_pose():
    # (the tilt's goal is start_pose with the tilt joint turned: from elsewhere the
    # base would swing toward it while the source pours)
    c = PourController(CFG)
    c.on_air_column(0.0, None)
    c.on_joints(0.0, (1.2,) + HOME[1:], [0.0] * 6)
    with pytest.raises(PourError, match='joint 0 is 1.200 rad from it'):
        c.start(0.0)
    assert c.state == PourState.IDLE and c.tick(0.0) is None
    near = tuple(q + 0.9 * CFG.position_tolerance for q in HOME)
    c.on_joints(0.01, near, [0.0] * 6)
    c.start(0.01)
    assert c.state == PourState.POURING


def test_tilts_with_a_heartbeat_then_stops_at_the_target():
    c = started(dataclasses.replace(CFG, stop_compensation=False))
    cmd, t = feed(c, 0.0, 1.0, lambda t: 0.08 - 0.01 * t)
    assert c.state == PourState.POURING and isinstance(cmd, Move)
    assert cmd.positions[CFG.tilt_joint] == pytest.approx(HOME[CFG.tilt_joint] + CFG.max_tilt)
    cmd, t = feed(c, t, 3.5, lambda t: 0.08 - 0.01 * t)
    assert c.state == PourState.STOPPING and isinstance(cmd, Stop)
    assert c.result.air_column_at_stop <= 0.05 + 1e-9


def test_compensation_stops_early_by_rate_times_lead():
    cfg = dataclasses.replace(CFG, stop_lead_time=0.5)
    c = started(cfg)
    rate = -0.01  # m/s
    feed(c, 0.0, 3.5, lambda t: 0.08 + rate * t)
    assert c.state == PourState.STOPPING
    # stops when H_a + rate * lead <= target, i.e. at 0.05 + 0.005 m
    assert c.result.air_column_at_stop == pytest.approx(0.055, abs=0.0003)
    assert c.result.rate_at_stop == pytest.approx(rate, rel=0.05)


@pytest.mark.parametrize('bunch', [6, 10])
def test_a_pour_stops_when_its_sound_says_though_the_readings_come_late_in_bunches(bunch):
    # A loaded host's pipeline falls behind and passes its readings on in bunches,
    # the newest 32 ms after it was heard. Taken when they came, each bunch is a step
    # in the level and the stop comes late; bunches 0.16 s apart are not even a run
    # of readings, and the pour is never heard. Their stamps say when each was heard.
    level = lambda t: 0.08 - 0.01 * t  # noqa: E731

    def pour(stamped):
        c = started(dataclasses.replace(CFG, stop_lead_time=0.5))
        heard = [0.016 * k for k in range(400)]
        due = [0.016 * bunch * (k // bunch + 1) + 0.032 for k in range(400)]
        t, k = 0.0, 0
        while c.state == PourState.POURING and t < 5.0:
            c.on_joints(t, HOME, [0.1] + [0.0] * 5)
            while due[k] <= t:
                c.on_air_column(t, level(heard[k]), heard[k] if stamped else None)
                k += 1
            c.tick(t)
            t += 0.004
        return c

    c = pour(stamped=True)
    assert c.state == PourState.STOPPING
    # stopped at target - rate * lead: 55 mm, as if the readings had come at once
    assert level(c.result.stop_time) == pytest.approx(0.055, abs=1e-4)
    assert c.result.rate_at_stop == pytest.approx(-0.01, rel=0.02)
    assert c.result.air_column_at_stop == pytest.approx(level(c.result.stop_time), abs=1e-4)
    late = pour(stamped=False)
    if bunch == 6:
        assert level(late.result.stop_time) < 0.055 - 3e-4
    else:
        assert late.state == PourState.POURING and late.result.stop_time is None


def _tilt_speed(cmd):
    """Return the speed a move command tilts at (rad/s), the joints held at HOME."""
    assert isinstance(cmd, Move)
    return CFG.max_tilt / cmd.duration


def test_the_time_to_stop_is_the_level_still_to_go_over_the_rate_less_the_lead():
    c = started(dataclasses.replace(CFG, stop_lead_time=0.3, approach_time=0.0))
    assert c.time_to_stop(0.0) is None  # no rate yet
    cmd, t = feed(c, 0.0, 3.0, lambda t: 0.12 - 0.01 * t)  # 10 mm/s
    last = t - 0.016  # the last reading's time
    to_go = (0.12 - 0.01 * last - 0.05) / 0.01 - c.stop_lead_time
    assert c.time_to_stop(last) == pytest.approx(to_go, abs=0.01)
    feed(c, t, 3.5, lambda t: 0.12)  # the level holds: not filling, no time to stop
    assert c.time_to_stop(3.5) is None


def test_the_tilt_slows_once_the_stop_is_near_and_stays_slow():
    cfg = dataclasses.replace(CFG, stop_lead_time=0.3, approach_time=2.0)
    c = started(cfg)
    level = lambda t: 0.12 - 0.01 * t  # noqa: E731
    # the stop is due at 0.05 + 0.01 * 0.3 m, t = 6.7 s: the approach from 4.7 s
    cmd, t = feed(c, 0.0, 4.6, level)
    assert _tilt_speed(cmd) == pytest.approx(cfg.tilt_speed)
    assert c.result.slowed_at is None
    cmd, t = feed(c, t, 4.8, level)
    assert _tilt_speed(cmd) == pytest.approx(cfg.approach_speed)
    assert c.result.slowed_at == pytest.approx(4.7, abs=0.02)
    assert c.result.air_column_at_slowing == pytest.approx(0.073, abs=0.0003)
    # a flow that stalls (the source running low) keeps the slow tilt, and does not
    # speed the tilt up again to pour out the rest in a gush
    cmd, t = feed(c, t, 8.0, lambda t: 0.072)
    assert c.state == PourState.POURING
    assert _tilt_speed(cmd) == pytest.approx(cfg.approach_speed)


@pytest.mark.parametrize(
    'approach_rate, fast_rate, share', [(0.015, 0.04, 0.375), (0.015, 0.3, 0.1), (0.0, 0.04, 1.0)]
)
def test_the_approach_tilts_slower_still_while_the_level_falls_faster_than_approach_rate(
    approach_rate, fast_rate, share
):
    cfg = dataclasses.replace(
        CFG,
        target_air_column=0.02,
        stop_lead_time=0.3,
        approach_time=30.0,  # the approach from the first rate, at 2 s
        approach_rate=approach_rate,
    )
    c = started(cfg)

    def level(t):  # 10 mm/s, but fast_rate from 2.0 s to 2.5 s
        return 0.25 - 0.01 * t - (fast_rate - 0.01) * min(max(t - 2.0, 0.0), 0.5)

    cmd, t = feed(c, 0.0, 2.5, level)
    assert c.result.slowed_at is not None
    assert _tilt_speed(cmd) == pytest.approx(cfg.approach_speed * share, rel=0.02)
    # once the last 0.5 s of readings fall at 10 mm/s, the approach's own speed again
    cmd, t = feed(c, t, 3.1, level)
    assert c.state == PourState.POURING
    assert _tilt_speed(cmd) == pytest.approx(cfg.approach_speed)


@pytest.mark.parametrize(
    'approach_flow, told, share',
    [(20.0, True, 20.0 / 28.27), (40.0, True, 1.0), (20.0, False, 1.0), (0.0, True, 1.0)],
)
def test_the_approach_tilts_slower_still_while_the_flow_is_above_approach_flow(
    approach_flow, told, share
):
    # 10 mm/s into a 30 mm radius: 28.3 mL/s, slower than approach_rate as H_a goes
    glass = cylinder('glass', 0.3, 0.03)
    cfg = dataclasses.replace(
        CFG,
        target_air_column=0.02,
        approach_time=30.0,
        approach_flow=approach_flow,
        container=glass if told else None,
    )
    assert cfg.approach_rate > 0.01
    c = started(cfg)
    cmd, t = feed(c, 0.0, 2.5, lambda t: 0.25 - 0.01 * t)
    assert c.result.slowed_at is not None
    assert _tilt_speed(cmd) == pytest.approx(cfg.approach_speed * share, rel=0.01)


def test_the_approach_never_tilts_faster_than_the_pour():
    # a user who slows the pour with tilt_speed must not see it speed up near the stop
    cfg = dataclasses.replace(CFG, stop_lead_time=0.3, approach_time=2.0, tilt_speed=0.02)
    assert cfg.approach_speed > cfg.tilt_speed
    c = started(cfg)
    cmd, t = feed(c, 0.0, 4.8, lambda t: 0.12 - 0.01 * t)
    assert c.result.slowed_at is not None
    assert _tilt_speed(cmd) == pytest.approx(cfg.tilt_speed)


def test_no_approach_keeps_the_tilt_speed_to_the_stop():
    cfg = dataclasses.replace(CFG, stop_lead_time=0.3, approach_time=0.0)
    c = started(cfg)
    cmd, t = feed(c, 0.0, 6.6, lambda t: 0.12 - 0.01 * t)
    assert c.state == PourState.POURING and c.result.slowed_at is None
    assert _tilt_speed(cmd) == pytest.approx(cfg.tilt_speed)


def test_a_new_target_applies_mid_pour():
    c = started(dataclasses.replace(CFG, stop_compensation=False))
    _, t = feed(c, 0.0, 1.0, lambda t: 0.08 - 0.01 * t)
    c.configure(dataclasses.replace(c.cfg, target_air_column=0.0705))
    feed(c, t, t + 0.1, lambda t: 0.08 - 0.01 * t)
    assert c.state == PourState.STOPPING


@pytest.mark.parametrize(
    'situation, reason',
    [
        ('stale', 'stale perception'),
        ('no_reading', 'no reading'),
        ('never_heard', 'no pour heard'),
        ('joints', 'arm fault'),
    ],
)
def test_aborts(situation, reason):
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: None if situation == 'never_heard' else 0.09)
    if situation == 'stale':
        _, t = feed(c, t, t + 0.2, lambda t: ...)
        assert c.state == PourState.POURING
        feed(c, t, t + 0.1, lambda t: ...)
    elif situation == 'no_reading':
        feed(c, t, t + 0.6, lambda t: None)
    elif situation == 'never_heard':
        feed(c, t, 6.0, lambda t: None)
    else:
        feed(c, t, t + 0.2, lambda t: 0.09, joints=False)
    assert c.state == PourState.ABORTED and reason in c.result.reason


def test_readings_that_come_later_than_perception_timeout_after_their_sound_are_stale():
    # A pipeline that lags by more than perception_timeout keeps air_column coming,
    # but the arm must not keep moving on it: the readings are stale, not fresh.
    lag = CFG.perception_timeout + 0.05
    c = started()
    t = 0.0
    while t < 1.0:
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, 0.09, t if t < 0.5 else t - lag)
        c.tick(t)
        if c.state == PourState.ABORTED:
            break
        t += 0.016
    assert c.state == PourState.ABORTED and 'stale perception' in c.result.reason
    assert f'{lag:.2f} s after its sound' in c.result.reason
    assert 0.5 + CFG.perception_timeout <= t <= 0.5 + CFG.perception_timeout + 0.02
    assert c.stale_readings == pytest.approx((t - 0.5) / 0.016, abs=1)
    # nor does a new pour start on them
    c.on_joints(t, HOME, [0.0] * 6)  # back at rest
    c.tick(t)
    c.on_air_column(t, None, t - lag)
    with pytest.raises(PourError, match='after its sound'):
        c.start(t)


def test_after_joint_states_stop_the_arm_is_only_held_until_they_come_again():
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    tilted = list(HOME)
    tilted[5] += 0.3
    c.on_joints(t, tilted, [0.0] * 6)  # the last joint_states: still, tilted
    cmds = []
    while t < 2.0:
        c.on_air_column(t, 0.09)
        cmds.append(c.tick(t))
        t += 0.016
    assert c.state == PourState.ABORTED and 'arm fault' in c.result.reason
    # Never a move toward the start pose from where the arm was last heard to be
    assert {type(cmd) for cmd in cmds[-50:]} == {Stop}
    c.on_joints(t, tilted, [0.0] * 6)  # heard again: now it goes back
    cmd = c.tick(t)
    assert isinstance(cmd, Move) and cmd.positions == HOME


def test_a_controller_that_was_itself_asleep_reads_its_queue_before_judging():
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    # The process was descheduled for 0.3 s. rclpy runs the timer first, then one
    # message per subscription per cycle, air_column's before joint_states': so
    # ticks come from the timer and from the queued readings while the queued
    # joint_states of those 0.3 s are still unread.
    t += 0.3
    c.tick(t)
    for k in range(3):
        c.on_air_column(t + 0.001 * k, 0.09)
        c.tick(t + 0.001 * k)
    assert c.state == PourState.POURING
    _, t = feed(c, t + 0.003, t + 0.5, lambda t: 0.09)
    assert c.state == PourState.POURING
    # Data that is really missing is caught within one timeout of waking up: the
    # stall excuses only what it took beyond STALL_SHARE of the timeout.
    t += 0.3
    c.tick(t)
    grace = (1 - STALL_SHARE) * CFG.joint_state_timeout
    feed(c, t, t + grace - 0.02, lambda t: 0.09, joints=False)
    assert c.state == PourState.POURING
    feed(c, t + grace - 0.02, t + CFG.joint_state_timeout, lambda t: 0.09, joints=False)
    assert c.state == PourState.ABORTED and 'arm fault' in c.result.reason


@pytest.mark.parametrize('tick_s', [0.5 * CFG.joint_state_timeout, CFG.joint_state_timeout])
def test_a_controller_that_ticks_slowly_all_along_still_sees_its_inputs_stop(tick_s):
    # Every gap between its ticks is as long as a stall: were each excused whole, no
    # timeout would ever fire and the arm would tilt on without data to the end.
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09, dt=tick_s)
    assert c.state == PourState.POURING
    cmds = []
    for k in range(8):  # the inputs stop; the ticks go on, each a little late
        t += tick_s * (1.02 if k % 2 else 0.98)
        cmds.append(c.tick(t))
    assert c.state == PourState.ABORTED and 'no joint_states' in c.result.reason
    assert isinstance(cmds[-1], Stop)


def test_a_clock_that_goes_back_aborts_the_pour_and_holds_the_arm_until_heard_again():
    # A sim time or bag restart: every input's time is then in the future, and the
    # timeouts would wait for the clock to catch up while the arm tilted on.
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    t -= 20.0
    assert isinstance(c.tick(t), Stop)
    assert c.state == PourState.ABORTED and 'the clock went back' in c.result.reason
    assert {type(c.tick(t + 0.01 * k)) for k in range(1, 30)} == {Stop}
    c.on_joints(t + 0.3, HOME[:5] + (HOME[5] + 0.3,), [0.0] * 6)  # heard again
    cmd = c.tick(t + 0.3)
    assert isinstance(cmd, Move) and cmd.positions == HOME


def test_a_clock_that_goes_back_blames_nothing_that_was_heard_on_the_new_clock():
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    t -= 20.0
    c.on_joints(t, HOME, [0.1] + [0.0] * 5)  # already on the new clock
    c.on_air_column(t, 0.09)
    c.tick(t)
    # (it said 'then arm fault: no joint_states', for the one just heard)
    assert c.state == PourState.ABORTED and 'then' not in c.result.reason
    c.on_joints(t + 0.01, HOME[:5] + (HOME[5] + 0.3,), [0.0] * 6)
    assert isinstance(c.tick(t + 0.01), Move)  # and back it goes


def test_a_clock_that_goes_back_while_a_done_pour_settles_learns_nothing_from_it():
    c, level, t = _stopped_at_target(0.048)
    c.on_joints(t, HOME, [0.0] * 6)
    c.tick(t)
    c.tick(t + 0.01)
    assert c.state == PourState.DONE and not c.result.settled
    lead_before = c.stop_lead_time
    t -= 30.0  # the bag or sim time restarts: a new stream's readings follow
    c.on_joints(t, HOME, [0.0] * 6)
    c.tick(t)
    _, t = feed(c, t, t + 0.5, lambda t: 0.11)
    feed(c, t, t + 0.3, lambda t: None)
    assert c.result.settled and c.result.stop_lead_observed is None
    assert c.stop_lead_time == lead_before and c.state == PourState.DONE


def test_a_pipeline_lag_is_not_a_silence_of_the_readings():
    # readings every 16 ms, each 0.15 s after its sound: no_reading_timeout 0.12 s
    # aborted it 'for no reading', with the last one come 6 ms before
    lag = 0.15
    c = started(dataclasses.replace(CFG, no_reading_timeout=0.12))
    t = 0.0
    while t < 2.0:
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, 0.09, max(t - lag, 0.0))
        c.tick(t)
        t += 0.016
    assert c.state == PourState.POURING, c.result.reason
    while t < 2.5:  # and readings that stop coming, as 'no reading' does
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, None, t - lag)
        c.tick(t)
        t += 0.016
    assert c.state == PourState.ABORTED and 'no reading' in c.result.reason


def test_a_reading_that_comes_out_of_order_breaks_no_run():
    c = started()
    t = 0.0
    while t < 0.3:
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, 0.09, t)
        c.tick(t)
        t += 0.016
    c.on_air_column(t, 0.07, t - 0.2)  # late, and older than the last
    assert c.result.last_reading == 0.09  # not the level now
    while t < 0.8:
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, 0.09, t)
        c.tick(t)
        t += 0.016
    # heard lock_on_time after the first reading, not after the late one
    assert c.result.state == PourState.POURING and c._heard_at == 0.0


def test_readings_of_sound_from_before_the_start_are_not_the_pours():
    c = PourController(CFG)
    c.on_joints(1.0, HOME, [0.0] * 6)
    c.on_air_column(1.0, None)
    c.start(1.0)
    t = 1.0
    for k in range(25):  # a queue drained after the start: readings of 0.6-1.0 s
        c.on_air_column(t, 0.09, 0.6 + 0.016 * k)
    while t < 2.0:
        c.on_joints(t, HOME, [0.1] + [0.0] * 5)
        c.on_air_column(t, 0.09, t)
        c.tick(t)
        t += 0.016
    # heard lock_on_time after the start, not after the first of the old readings
    assert c._heard_at == 1.0 and c.state == PourState.POURING


def test_abort_tilts_back_and_ends_at_rest():
    c = started()
    feed(c, 0.0, 0.5, lambda t: 0.09)
    c.abort(0.5, 'abort requested')
    assert c.state == PourState.ABORTED
    c.on_joints(0.6, HOME, [0.5] + [0.0] * 5)
    assert isinstance(c.tick(0.6), Stop)
    tilted = list(HOME)
    tilted[5] += 0.3
    c.on_joints(0.7, tilted, [0.0] * 6)
    cmd = c.tick(0.7)
    assert isinstance(cmd, Move) and cmd.positions == HOME
    c.on_joints(0.8, HOME, [0.0] * 6)
    c.tick(0.8)
    assert c.state == PourState.ABORTED
    c.on_joints(0.9, HOME, [0.0] * 6)
    c.on_air_column(0.9, None)
    c.start(0.9)  # at rest again: a new pour may start
    assert c.state == PourState.POURING


def test_a_fault_after_an_abort_keeps_the_first_reason():
    c = started()
    _, t = feed(c, 0.0, 0.5, lambda t: 0.09)
    c.abort(t, 'abort requested')
    # joint_states lost on the way back: a second fault, ticked again and again
    feed(c, t, t + 0.5, lambda t: None, joints=False)
    assert c.state == PourState.ABORTED
    assert c.result.reason.startswith('abort requested; then arm fault: no joint_states')
    assert c.result.reason.count('arm fault') == 1
    c.on_arm_state('CONNECTING: 192.168.1.10')
    c.tick(t + 0.6)
    assert c.result.reason == 'abort requested; then arm fault: CONNECTING: 192.168.1.10'


def test_done_after_return():
    c = started(dataclasses.replace(CFG, stop_compensation=False))
    feed(c, 0.0, 3.5, lambda t: 0.08 - 0.01 * t)
    c.on_joints(3.6, HOME, [0.0] * 6)
    c.tick(3.6)
    assert c.state == PourState.RETURNING or c.state == PourState.DONE
    c.on_joints(3.7, HOME, [0.0] * 6)
    c.tick(3.7)
    assert c.state == PourState.DONE
    c.on_joints(3.8, HOME, [0.0] * 6)
    c.on_air_column(3.8, None)
    c.start(3.8)  # DONE and at rest: the next pour may start
    with pytest.raises(PourError, match='already running'):
        c.start(3.9)


@pytest.mark.parametrize(
    'target, height, ok',
    [
        (0.05, None, True),
        (-0.01, None, False),
        (0.05, 0.04, False),
        (0.6, None, False),
        (float('nan'), None, False),
        ('0.05', None, False),
        (0.0, 0.1, False),
    ],
)
def test_validate_target(target, height, ok):
    reason = validate_target(target, (0.005, 0.26), height)
    assert (reason is None) == ok


def test_the_lock_on_swing_neither_stops_nor_fakes_a_rate():
    # The first readings of a pour swing from a wrong guess to the truth fast:
    # that must not read as a fill rate that stops the pour at once.
    c = started()
    swing = lambda t: 0.2 - 0.25 * t if t < 0.45 else 0.09 - 0.001 * t  # noqa: E731
    feed(c, 0.0, 2.1, swing)
    assert c.state == PourState.POURING
    assert c.rate() == pytest.approx(-0.001, abs=0.0005)


def test_a_lone_reading_before_the_stream_is_not_the_pour_heard():
    # A reading of the last pour's drops, in flight at the start, once counted as
    # the pour heard: 1.1 s later a CI pour was aborted for "no reading". Nor may
    # such a reading, below the target, stop the pour.
    c = started()
    stream = lambda t: 0.09 - 0.01 * (t - 1.5)  # noqa: E731
    _, t = feed(c, 0.0, 1.5, lambda t: 0.03 if t < 0.01 else None)
    assert c.state == PourState.POURING
    _, t = feed(c, t, 2.5, stream)
    assert c.state == PourState.POURING and c.rate() is None  # locking on, then counting
    feed(c, t, 8.0, stream)
    assert c.state == PourState.STOPPING
    assert c.result.air_column_at_stop == pytest.approx(0.05 + 0.01 * CFG.stop_lead_time, abs=3e-4)


def test_no_rate_stops_a_pour_before_its_readings_span_the_rate_window():
    # A CI pour to 100 mm in a 120 mm glass stopped with 1 mm poured: just past
    # the lock-on the readings fell at -21 mm/s, several times the level's real rate,
    # and times a learned lead of 0.97 s that projected past the target.
    cfg = dataclasses.replace(CFG, target_air_column=0.1, stop_lead_time=1.0)
    c = started(cfg)
    level = lambda t: 0.119 - 0.002 * t  # noqa: E731

    def reading(t):  # heard at 0, counted from 0.5 s: a 7.5 mm dip there and back
        dip = 0.025 * (t - 0.5) if t < 0.8 else max(0.0075 - 0.025 * (t - 0.8), 0.0)
        return level(t) - (dip if t >= 0.5 else 0.0)

    feed(c, 0.0, 3.0, reading)
    assert c.state == PourState.POURING
    feed(c, 3.0, 12.0, reading)
    assert c.state == PourState.STOPPING
    # and once the window is full the compensation works: H_a + rate * 1 s = target
    assert c.result.air_column_at_stop == pytest.approx(0.102, abs=0.0003)


def test_an_arm_fault_aborts_halts_and_returns_only_once_the_arm_is_ready():
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    c.on_arm_state('FAULT: protective stop')
    assert c.tick(t) is None
    assert c.state == PourState.ABORTED and 'protective stop' in c.result.reason
    _, t = feed(c, t, t + 1.0, lambda t: 0.09)
    with pytest.raises(PourError, match='not ready'):
        c.start(t)
    c.on_arm_state(None)  # the arm was reset
    tilted = list(HOME)
    tilted[5] += 0.3
    c.on_joints(t, tilted, [0.0] * 6)
    cmd = c.tick(t)
    assert isinstance(cmd, Move) and cmd.positions == HOME


def _pour_with_overshoot(c, t0, lead_true, rate=-0.01, start=0.08):
    """One pour whose level keeps falling lead_true s after the stop; returns the end time."""
    c.on_air_column(t0, None)
    c.on_joints(t0, HOME, [0.0] * 6)
    c.start(t0)
    level = lambda t: start + rate * (t - t0)  # noqa: E731
    _, t = feed(c, t0, t0 + 6.0, lambda t: level(t) if c.state == PourState.POURING else ...)
    stop = c.result.stop_time
    assert stop is not None
    final = level(stop + lead_true)
    feed(c, t, t + 0.3, lambda t: level(min(t, stop + lead_true)))  # the last drops land
    feed(c, t + 0.3, t + 0.5, lambda t: None)  # then the pour falls silent
    c.on_joints(t + 0.5, HOME, [0.0] * 6)
    c.tick(t + 0.5)
    assert c.state == PourState.DONE, c.state
    return t + 0.6, final


def test_the_stop_lead_time_is_learned_from_pours_that_overshoot():
    # fast pours (25 mm/s): each says the lead well, and moves the learned one far
    cfg = dataclasses.replace(CFG, stop_lead_time=0.1)
    c = PourController(cfg)
    t, lead_true, errors, leads = 0.0, 0.4, [], [c.stop_lead_time]
    for _ in range(4):
        t, final = _pour_with_overshoot(c, t, lead_true, rate=-0.025, start=0.15)
        errors.append(abs(final - cfg.target_air_column))
        leads.append(c.stop_lead_time)
        assert c.result.stop_lead_observed == pytest.approx(lead_true, abs=0.05)
    assert leads == sorted(leads) and leads[-1] < lead_true
    assert leads[-1] - 0.1 > 0.5 * (lead_true - 0.1)
    assert errors[-1] < 0.5 * errors[0]
    # with adaptation off the configured value stays
    fixed = PourController(dataclasses.replace(cfg, adapt_stop_lead=False))
    _pour_with_overshoot(fixed, 0.0, lead_true)
    assert fixed.stop_lead_time == 0.1


def test_a_slow_pour_moves_the_learned_stop_lead_less_than_a_fast_one():
    # The same misheard level says a longer lead the slower the pour, and makes a
    # smaller error in the next: least squares weighs each pour by its rate squared.
    slow, fast = StopLead(0.4), StopLead(0.4)
    slow.observe(0.003, 1.0)
    fast.observe(0.015, 1.0)
    assert 0.4 < slow.time < fast.time
    assert slow.time - 0.4 < 0.1 * (fast.time - 0.4)


def test_one_misheard_pour_cannot_set_the_learned_stop_lead():
    # A first pour at 18 mm/s that heard its level 2.1 mm low (docs/decisions.md, StopLead):
    # the configured lead stays in the fit for good.
    lead = StopLead(0.18)
    lead.observe(0.0184, 0.517)
    assert 0.18 < lead.time < 0.18 + 0.3 * (0.517 - 0.18)
    for _ in range(20):  # pours that agree, however many, move it part of the way
        lead.observe(0.01, 0.6)
    assert 0.18 < lead.time < 0.18 + 0.3 * (0.6 - 0.18)
    for _ in range(20):  # faster pours that agree, further
        lead.observe(0.03, 0.6)
    assert lead.time > 0.18 + 0.6 * (0.6 - 0.18)


def _stopped_at_target(settles_at):
    """Return a pour stopped at its 50 mm target (no compensation), its level and the time."""
    c = started(dataclasses.replace(CFG, stop_compensation=False))
    level = lambda t: max(0.08 - 0.01 * t, settles_at)  # noqa: E731
    _, t = feed(c, 0.0, 3.2, level)
    assert c.state == PourState.STOPPING
    return c, level, t


def test_the_settled_level_is_the_end_of_the_pours_own_readings():
    # DDS pours that ended in drops heard "settling" 5-9 mm off the truth: their last
    # reading was a drop's, or one misread frame at the stream's end.
    c, level, t = _stopped_at_target(0.048)
    _, t = feed(c, t, t + 0.4, level)
    _, t = feed(c, t, t + 0.01, lambda t: 0.040)  # the stream's last frame, misread 8 mm off
    _, t = feed(c, t, t + 0.2, lambda t: None)  # the stream has fallen silent
    _, t = feed(c, t, t + 0.045, lambda t: 0.030)  # a drop rings, read 18 mm off
    feed(c, t, t + 0.3, lambda t: None)
    assert c.result.last_reading_after_stop == pytest.approx(0.048, abs=1e-4)


def test_drops_heard_between_silences_are_not_the_settled_level():
    # A DDS pour's drops came less than HEARD_GAP_S apart, a few 'no reading' frames
    # between them, read 12-19 mm off the level: heard as settling there, they taught a
    # stop lead of 2 s, and the next pour, to 40 mm, stopped 12.5 mm short.
    c, level, t = _stopped_at_target(0.048)
    _, t = feed(c, t, t + 0.4, level)
    for _ in range(6):
        _, t = feed(c, t, t + 0.048, lambda t: None)
        _, t = feed(c, t, t + 0.032, lambda t: 0.030)
    feed(c, t, t + 0.3, lambda t: None)
    assert c.result.last_reading_after_stop == pytest.approx(0.048, abs=1e-4)


def test_flickers_of_a_live_stream_do_not_end_its_settling():
    # On the real recording the pour's stream flickered to 'no reading' in runs of 1-7
    # frames, every 0.3 s: the level heard is where it settles, not where it flickered.
    c, level, t = _stopped_at_target(0.044)
    for _ in range(8):  # it keeps filling for 0.4 s, then settles at 44 mm
        _, t = feed(c, t, t + 0.08, level)
        _, t = feed(c, t, t + 0.032, lambda t: None)
    feed(c, t, t + 0.4, lambda t: None)
    assert c.result.last_reading_after_stop == pytest.approx(0.044, abs=1e-4)


def test_a_stall_of_the_controller_itself_does_not_end_the_settling_run():
    c, level, t = _stopped_at_target(0.046)
    _, t = feed(c, t, t + 0.05, level)
    t += 0.3  # descheduled: the readings of the stall wait in the queue
    c.on_joints(t, HOME, [0.1] + [0.0] * 5)
    c.tick(t)  # rclpy runs the timer first
    _, t = feed(c, t, t + 0.3, level)
    feed(c, t, t + 0.3, lambda t: None)
    assert c.result.last_reading_after_stop == pytest.approx(0.046, abs=1e-4)


def test_the_lead_is_learned_once_the_stream_has_ended_not_when_the_arm_is_back():
    # The arm can be back before the stream's last readings have come (in lockstep,
    # 0.4-0.7 s after the stop): learned then, the lead came from mid-fill.
    c, level, t = _stopped_at_target(0.048)
    c.on_joints(t, HOME, [0.0] * 6)  # a fast arm: still, and home, at once
    c.tick(t)
    c.tick(t + 0.01)
    assert c.state == PourState.DONE
    assert not c.result.settled and c.result.stop_lead_observed is None
    _, t = feed(c, t + 0.01, t + 0.4, level)  # it keeps filling to 48 mm
    assert not c.result.settled
    lead_before = c.stop_lead_time
    feed(c, t, t + 0.3, lambda t: None)  # the stream has ended
    r = c.result
    assert r.settled and r.last_reading_after_stop == pytest.approx(0.048, abs=1e-4)
    assert r.stop_lead_observed == pytest.approx(
        (r.air_column_at_stop - 0.048) / -r.rate_at_stop, abs=1e-6
    )
    assert r.stop_lead_observed > 0.15
    assert c.stop_lead_time == pytest.approx(_learned(lead_before, r))


def _learned(lead_before, r):
    """Return the stop lead that a pour's result teaches StopLead(lead_before)."""
    lead = StopLead(lead_before)
    lead.observe(-r.rate_at_stop, r.stop_lead_observed)
    return lead.time


def test_a_pour_whose_stream_never_ended_is_learned_from_at_the_next_start():
    c, level, t = _stopped_at_target(0.048)
    c.on_joints(t, HOME, [0.0] * 6)
    c.tick(t)
    c.tick(t + 0.01)
    _, t = feed(c, t + 0.01, t + 0.5, level)  # readings go on: a noisy room
    done, lead_before = c.result, c.stop_lead_time
    assert not done.settled
    c.on_joints(t, HOME, [0.0] * 6)
    c.start(t)
    assert done.settled and done.stop_lead_observed > 0.15
    assert c.stop_lead_time == pytest.approx(_learned(lead_before, done))


@pytest.mark.parametrize('misheard', [0.023, 0.058])
def test_a_lead_beyond_what_a_pour_can_take_is_reported_not_learned(misheard):
    # settling heard 27 mm below the level at the stop says a 2.7 s lead; 8 mm above
    # it, a negative one: misreadings, which would stop the next pours far off
    c, level, t = _stopped_at_target(0.048)
    lead_before = c.stop_lead_time
    _, t = feed(c, t, t + 0.2, lambda t: misheard)
    c.on_joints(t, HOME, [0.0] * 6)
    c.tick(t)
    feed(c, t, t + 0.3, lambda t: None, joints=False)
    assert c.state == PourState.DONE and c.result.settled
    assert not 0.0 <= c.result.stop_lead_observed <= 2.0
    assert c.stop_lead_time == lead_before


def test_where_the_arm_goes_cannot_change_while_it_moves():
    c = started()
    _, t = feed(c, 0.0, 1.0, lambda t: 0.09)
    changes = (
        {'max_tilt': 0.5},
        {'tilt_joint': 1},
        {'start_pose': (0.0,) * 6},
        {'tilt_speed': 1.0},
        {'approach_speed': 0.05},
    )
    for change in changes:
        with pytest.raises(PourError, match=next(iter(change))):
            c.configure(dataclasses.replace(c.cfg, **change))
        assert c.refusal(dataclasses.replace(c.cfg, **change))
    assert c.cfg.max_tilt == CFG.max_tilt and c.cfg.tilt_joint == CFG.tilt_joint
    assert c.cfg.tilt_speed == CFG.tilt_speed
    c.configure(dataclasses.replace(c.cfg, target_air_column=0.06))  # this may
    c.abort(t, 'abort requested')
    for k in range(3):  # it stops, and is back home
        c.on_joints(t + 0.016 * k, HOME, [0.0] * 6)
        c.tick(t + 0.016 * k)
    c.configure(dataclasses.replace(c.cfg, max_tilt=0.5))  # at rest, it may
    assert c.cfg.max_tilt == 0.5


def test_setting_the_stop_lead_time_to_its_own_value_restarts_the_learning():
    c = PourController(CFG)
    c.stop_lead.observe(0.02, 0.6)
    assert c.stop_lead_time > CFG.stop_lead_time + 0.1
    c.configure(CFG)  # another parameter set: the learning stays
    assert c.stop_lead_time > CFG.stop_lead_time + 0.1
    c.configure(CFG, lead_set=True)
    assert c.stop_lead_time == pytest.approx(CFG.stop_lead_time)


def test_non_finite_joint_states_are_counted_and_not_taken():
    c = started()
    _, t = feed(c, 0.0, 0.5, lambda t: 0.09)
    for bad in ((HOME[:5] + (float('nan'),), [0.0] * 6), (HOME, [float('inf')] + [0.0] * 5)):
        c.on_joints(t, *bad)
    assert c.bad_joint_states == 2
    cmd = c.tick(t)
    assert isinstance(cmd, Move) and all(map(math.isfinite, cmd.positions + (cmd.duration,)))


def test_a_target_volume_becomes_an_air_column_through_the_container():
    from audio_pouring.core.containers import load_containers
    from audio_pouring.core.targets import resolve_target
    from audio_pouring.resources import default_containers_file

    glass = load_containers(default_containers_file())['glass']
    span = (0.005, 0.25)
    h, reason = resolve_target(0.05, 100.0, glass, span)
    assert reason is None
    assert glass.volume_for_air_column(h) * 1e6 == pytest.approx(100.0, rel=1e-3)
    assert resolve_target(0.05, 0.0, glass, span) == (0.05, None)  # 0: unset
    assert 'needs `container`' in resolve_target(0.05, 100.0, None, span)[1]
    assert 'capacity' in resolve_target(0.05, glass.capacity * 1e6 + 1, glass, span)[1]
    # a volume so small that its H_a is beyond the model's span
    _, reason = resolve_target(0.05, 1.0, glass, (0.005, 0.05))
    assert 'target_volume 1.0 mL is H_a' in reason and 'model span' in reason


def test_a_result_sums_up_its_stop_and_its_settled_level_in_log_lines():
    r = PourResult(
        PourState.DONE,
        slowed_at=9.5,
        air_column_at_slowing=0.0621,
        stop_time=12.0,
        air_column_at_stop=0.0512,
        rate_at_stop=-0.0104,
        last_reading_after_stop=0.0497,
        stop_lead_observed=0.144,
        settled=True,
    )
    assert r.summary(0.05, 0.172) == [
        'done: heard settling at H_a 49.7 mm (-0.3 mm)',
        'stopped at 51.2 mm (-10.4 mm/s), 2.5 s after slowing at 62.1 mm, heard settling at '
        '49.7 mm: lead 0.144 s, stop_lead_time now 0.172 s',
    ]
    # with the container, the level in mL too: 0.3 mm too little H_a is liquid too much
    jar = cylinder('jar', 0.2, 0.03)
    assert r.summary(0.05, 0.172, jar)[0] == (
        'done: heard settling at H_a 49.7 mm (-0.3 mm), 425 mL (+0.8 mL)'
    )
    misheard = dataclasses.replace(r, slowed_at=None, stop_lead_observed=2.5)
    assert misheard.summary(0.05, 0.172)[1] == (
        'stopped at 51.2 mm (-10.4 mm/s), heard settling at 49.7 mm: lead 2.500 s, '
        'not learned (beyond 0-2 s: a misheard level)'
    )
    assert PourResult(PourState.DONE, settled=True).summary(0.05, 0.172) == []


@pytest.mark.parametrize('why', ['above', 'rising'])
def test_readings_that_cannot_be_the_level_abort_the_pour_and_tilt_back(why):
    glass = cylinder('glass', 0.12, 0.03) if why == 'above' else None  # rising needs none
    c = started(dataclasses.replace(CFG, container=glass, target_air_column=0.03))
    _, t = feed(c, 0.0, 2.0, lambda t: 0.10 - 0.005 * t)  # a level that falls: plausible
    assert c.state == PourState.POURING and c.plausibility.implausible == 0
    if why == 'above':  # (stereo sent as mono read 318 of 332 readings above the glass)
        _, t = feed(c, t, t + 0.5, lambda t: 0.15 if int(t / 0.016) % 4 else 0.05)
        assert c.state == PourState.POURING  # not yet a second of them
        feed(c, t, t + 0.6, lambda t: 0.15 if int(t / 0.016) % 4 else 0.05)
    else:
        feed(c, t, t + 3.0, lambda t: 0.09 + 0.06 * (t - 2.0))  # 60 mm/s up
    assert c.state == PourState.ABORTED and 'implausible readings' in c.result.reason
    assert ('above the container' if why == 'above' else 'rising') in c.result.reason
    assert c.plausibility.implausible > 0
    assert c.result.stop_time is not None  # the tilt stops, then returns upright


def test_a_few_readings_above_the_container_are_counted_and_do_not_abort():
    glass = cylinder('glass', 0.12, 0.03)
    c = started(dataclasses.replace(CFG, container=glass, target_air_column=0.03))
    _, t = feed(c, 0.0, 4.0, lambda t: 0.2 if int(t / 0.016) % 5 == 0 else 0.10 - 0.005 * t)
    assert c.state == PourState.POURING and c.plausibility.implausible > 20


def test_recover_brings_an_arm_left_elsewhere_back_slowly_so_that_a_pour_can_start():
    from audio_pouring.core.control import RECOVER_SPEED

    c = PourController(CFG)  # a controller restarted after one died mid-pour
    tilted = HOME[:5] + (HOME[5] + 0.6,)
    c.on_joints(0.0, tilted, [0.0] * 6)
    c.on_air_column(0.0, None)
    with pytest.raises(PourError, match='recover'):
        c.start(0.0)
    assert 'returning' in c.recover(0.0)
    cmd = c.tick(0.0)
    assert isinstance(cmd, Move) and cmd.positions == HOME
    assert cmd.duration == pytest.approx(0.6 / RECOVER_SPEED)
    with pytest.raises(PourError, match='moving'):
        c.recover(0.01)
    c.on_joints(0.02, HOME, [0.0] * 6)  # there
    assert isinstance(c.tick(0.02), Stop) and c.state == PourState.IDLE
    assert c.recover(0.03) == 'the arm is at start_pose'
    c.on_air_column(0.03, None)
    c.start(0.03)
    assert c.state == PourState.POURING


def test_for_a_trajectory_controller_joint_states_that_stop_mid_return_never_turn_it_back():
    from audio_pouring.core.trajectory_controller import tick_for_trajectory_controller

    c = started()
    tilted = HOME[:5] + (HOME[5] + 0.6,)
    c.abort(0.01, 'test')
    t, cmd = 0.01, None
    while not isinstance(cmd, Move):  # settled, tilted: on its way back upright
        t += 0.01
        c.on_joints(t, tilted, [0.0] * 6)
        c.on_air_column(t, None)
        assert t < 1.0
        cmd = c.tick(t)
    heard_at = t
    sent = []
    while t < heard_at + 3 * CFG.joint_state_timeout:  # joint_states stop; the arm goes on
        t += 0.01
        c.on_air_column(t, None)
        cmd = tick_for_trajectory_controller(c, t, 0.2)
        sent.append((t - heard_at, cmd))
    # toward upright from the last position heard; then nothing, never a hold back there
    # (the arm is past it by then, and a hold there tilted it back at 4 rad/s)
    assert all(cmd.positions[5] < tilted[5] for dt, cmd in sent if cmd is not None)
    assert all(cmd is None for dt, cmd in sent if dt > CFG.joint_state_timeout + 1e-9)
    assert any(cmd is not None for _, cmd in sent)


def test_for_a_trajectory_controller_a_stop_holds_where_the_arm_is_and_goals_are_near():
    from audio_pouring.core.trajectory_controller import for_trajectory_controller
    from audio_pouring.core.trajectory_controller import HOLD_S

    here = HOME[:5] + (HOME[5] + 0.1,)
    # an empty trajectory (the stop) is refused by ros2_control's controller: hold here
    assert for_trajectory_controller(Stop(), here, 0.2) == Move(here, HOLD_S)
    assert for_trajectory_controller(Stop(), None, 0.2) is None  # (nowhere to hold)
    assert for_trajectory_controller(Move(HOME, 20.0), None, 0.2) is None  # (nor to cut from)
    far = Move(HOME[:5] + (HOME[5] + 1.1,), 20.0)  # 1 rad in 20 s
    near = for_trajectory_controller(far, here, 0.2)  # no deadman there: 0.2 s of it
    assert near.duration == 0.2
    assert near.positions[5] == pytest.approx(here[5] + 1.0 * 0.2 / 20.0)
    assert near.positions[:5] == pytest.approx(HOME[:5])
    short = Move(HOME, 0.1)
    assert for_trajectory_controller(short, here, 0.2) == short
