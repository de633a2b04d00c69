# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""URArm, the UR5 behind the Arm interface, against a fake URLink: no DDS, no sockets."""

import dataclasses

from audio_pouring.arm import Arm
from audio_pouring.arm.sim_arm import SimArm
from audio_pouring.arm.ur_rtde import RobotState
from audio_pouring.arm.ur_rtde import URArm
from audio_pouring.arm.ur_rtde import URConfig
from audio_pouring.arm.ur_rtde import WORKER_TIMEOUT_S
from audio_pouring.core import ur5
import numpy as np
import pytest

HOST = '10.0.0.9'
CONFIG = URConfig(
    host=HOST,
    acceleration=3.0,
    stop_deceleration=4.0,
    deadman_timeout=0.2,
    max_speed=1.0,
    move_horizon=0.5,
    link_timeout=0.06,
    connect_timeout=1.5,
    retry_max_interval=4.0,
    rtde_frequency=0.0,
    stream_hz=250.0,
)
DT = 0.004  # s, a tick of ur5_arm_node at 250 Hz
GOAL = ur5.HOME[:5] + (ur5.HOME[5] + 2.0,)  # 2 rad of wrist_3 away


class Robot:
    """Follows a moveJ at its speed, all joints arriving together."""

    def __init__(self):
        self.q, self.qd = np.array(ur5.HOME), np.zeros(6)
        self.target, self.speed = None, 0.0

    def follow(self, dt):
        self.qd[:] = 0.0
        if self.target is not None:
            step = self.target - self.q
            far = np.abs(step).max()
            if far > 0.0:
                step *= min(1.0, self.speed * dt / far)
                self.q, self.qd = self.q + step, step / dt


class FakeLink:
    """URLink without its child: commands go to the Robot, the test queues what comes up."""

    def __init__(self, robot, started_at):
        self.robot, self.started_at = robot, started_at
        self.sent = []  # (command, the robot's q when it was sent)
        self.inbox = []
        self.up = False  # the child has connected: the robot streams its state
        self.alive = True
        self.lingers = False  # the child outlives close(), still stopping the arm

    def send(self, *cmd):
        self.sent.append((cmd, self.robot.q.copy()))
        if cmd[0] in ('move', 'leg'):
            self.robot.target, self.robot.speed = np.array(cmd[1]), cmd[2]
        elif cmd[0] == 'stop':
            self.robot.target = None
        return True

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def close(self, wait=False):
        self.alive = self.lingers

    def kinds(self):
        return [cmd[0] for cmd, _ in self.sent]


class Rig:
    """A URArm on fake links, stepped on a fake clock, and the robot's stream."""

    def __init__(self, **changes):
        self.t = 0.0
        self.robot = Robot()
        self.links = []
        self.stamp = 0.0  # the robot's own clock
        self.streaming = True  # states come up the link
        self.clock_runs = True  # the robot's clock advances
        self.flags = {'protective_stop': False, 'emergency_stop': False, 'program_running': True}
        self.arm = URArm(dataclasses.replace(CONFIG, **changes), self.new_link)

    def new_link(self, host, frequency, stream_hz):
        assert (host, frequency, stream_hz) == (HOST, -1.0, 250.0)
        self.links.append(FakeLink(self.robot, self.t))
        return self.links[-1]

    def tick(self, *messages):
        self.t += DT
        self.robot.follow(DT)
        link = self.arm.link
        if link is not None:
            link.inbox += messages
            if link.up and self.streaming:
                self.stamp += DT if self.clock_runs else 0.0
                q, qd = tuple(self.robot.q), tuple(self.robot.qd)
                state = RobotState(self.t, self.stamp, q, qd, **self.flags, connected=True)
                link.inbox.append(('state', state))
        return self.arm.step(self.t)

    def run(self, seconds, each=None):
        """Tick for `seconds`, calling each(t) before each tick; every status."""
        out = []
        for _ in range(round(seconds / DT)):
            if each:
                each(self.t)
            out.append(self.tick())
        return out

    def until(self, predicate, limit_s=10.0):
        """Tick until predicate() holds; the seconds it took."""
        start = self.t
        while not predicate():
            assert self.t - start < limit_s, 'timed out'
            self.tick()
        return self.t - start

    def connect(self):
        self.until(lambda: self.arm.link is not None)  # the arm starts a link
        self.arm.link.up = True
        status = self.tick(('connected', HOST))
        assert status.ready, status
        return self.arm.link


def test_both_backends_implement_arm():
    assert isinstance(URArm(CONFIG), Arm)
    assert isinstance(SimArm(ur5.HOME), Arm)


def test_a_move_is_cut_into_legs_the_robot_cannot_outrun():
    rig = Rig(upright=None)  # (the last second runs on without commands)
    link = rig.connect()
    reach = 0.5 * CONFIG.move_horizon  # 2 rad in 4 s: 0.5 rad/s
    due = rig.t + 4.0
    rig.run(3.5, lambda t: rig.arm.move(t, GOAL, due - t))  # the controller's heartbeat
    rig.run(1.0)
    assert np.abs(rig.robot.q - GOAL).max() < 1e-9
    motions = [(cmd, q) for cmd, q in link.sent if cmd[0] in ('move', 'leg')]
    assert [cmd[0] for cmd, _ in motions[:2]] == ['move', 'leg']
    assert {cmd[0] for cmd, _ in motions[1:]} == {'leg'}
    assert len(motions) >= 2.0 / reach
    for cmd, q in motions:  # never sent further ahead than move_horizon of travel
        assert np.abs(np.array(cmd[1]) - q).max() <= reach * 1.05 + 1e-9, cmd


def test_the_same_move_again_is_a_heartbeat_and_legs_are_not():
    rig = Rig(upright=None)
    link = rig.connect()
    rig.arm.move(rig.t, GOAL, 4.0)
    rig.run(1.0)  # legs go on without the controller
    beats = link.kinds().count('beat')
    for _ in range(3):
        rig.arm.move(rig.t, GOAL, 4.0 - rig.t)
        rig.tick()
    assert link.kinds().count('move') == 1
    assert beats == 0 and link.kinds().count('beat') == 3


def test_a_deadman_report_ends_the_move_and_a_stop_is_still_sent_once():
    rig = Rig()
    link = rig.connect()
    rig.arm.move(rig.t, GOAL, 4.0)
    rig.tick()
    rig.arm.move(rig.t, ur5.HOME, 1.0)  # a new move, sent before the report below is read
    status = rig.tick(('deadman', 0.21))  # the child stopped the move before it
    assert rig.arm.goal is None and rig.arm.counts['deadman_stops'] == 1
    assert rig.arm.counts['deadman_silence_ms'] == pytest.approx(210.0)
    assert status.ready
    sent = len(link.sent)
    rig.run(1.0)
    assert len(link.sent) == sent  # no more legs
    rig.arm.stop(rig.t)  # the controller's stop
    rig.arm.stop(rig.t)  # and its repeat
    assert link.kinds()[sent:] == ['stop']


@pytest.mark.parametrize(
    'how, after_s',
    [
        ('the robot clock stops', CONFIG.link_timeout),
        ('the ur_rtde process hangs', WORKER_TIMEOUT_S),
        ('the ur_rtde process dies', DT),
    ],
)
def test_a_lost_link_stops_the_arm_and_is_a_fault(how, after_s):
    rig = Rig()
    link = rig.connect()
    rig.arm.move(rig.t, GOAL, 4.0)
    rig.run(0.2)
    if how == 'the robot clock stops':
        rig.clock_runs = False
    elif how == 'the ur_rtde process hangs':
        rig.streaming = False
    else:
        link.alive = False
    statuses = rig.run(after_s + 3 * DT)
    fault = next(i for i, s in enumerate(statuses) if s.fault)
    assert after_s - 1e-9 <= (fault + 1) * DT <= after_s + 2 * DT
    assert statuses[fault].fault == f'link to {HOST} lost'
    assert statuses[-1].connecting == f'link to {HOST} lost'
    assert link.kinds()[-1] == 'stop'
    assert rig.arm.link is None and rig.arm.goal is None
    with pytest.raises(ValueError, match='in fault'):
        rig.arm.move(rig.t, GOAL, 4.0)


def test_an_error_under_a_running_arm_is_a_fault_with_its_reason():
    rig = Rig()
    rig.connect()
    status = rig.tick(('error', 'ur_rtde failed: ValueError: speed'))
    assert status.fault == 'ur_rtde failed: ValueError: speed'
    assert rig.arm.link is None


def test_reconnects_back_off_doubling_to_the_cap_and_start_again_after_a_success():
    rig = Rig()
    made = []
    for _ in range(round(20.0 / DT)):
        if rig.arm.link is not None and not rig.arm.link.inbox:
            made.append(rig.t)
            rig.arm.link.inbox.append(('error', f'cannot reach the robot at {HOST}:30004'))
        status = rig.tick()
    gaps = np.diff(made)
    assert gaps[:5] == pytest.approx([0.5, 1.0, 2.0, 4.0, 4.0], abs=2 * DT)
    assert 'cannot reach' in status.connecting and not status.fault
    rig.connect()
    rig.streaming = False
    rig.until(lambda: rig.arm.link is None)
    # lost after a success: the first retry waits 0.5 s again
    assert rig.until(lambda: rig.arm.link is not None) == pytest.approx(0.5, abs=2 * DT)


def test_no_new_link_while_the_old_child_still_holds_the_robot():
    rig = Rig()
    link = rig.connect()
    link.lingers = True  # the old child is still stopping the arm (a UR refuses a second)
    rig.streaming = False
    rig.run(0.6)
    assert rig.arm.link is None
    rig.run(2.0)
    assert len(rig.links) == 1
    link.alive = False
    rig.tick()
    assert len(rig.links) == 2


def test_no_answer_within_connect_timeout_is_an_error_then_a_retry():
    rig = Rig(connect_timeout=1.5)
    statuses = rig.run(1.6)
    assert statuses[-1].connecting == f'no answer from {HOST} within connect_timeout 1.5 s'
    assert sum(s.connecting == HOST for s in statuses) == pytest.approx(1.5 / DT, abs=2)


def test_the_more_specific_stop_wins_and_counts_once():
    rig = Rig()
    link = rig.connect()
    rig.arm.move(rig.t, GOAL, 4.0)
    rig.flags['program_running'] = False
    rig.run(0.6)  # the script stopped longer than its grace: a fault
    assert rig.arm.fault == 'the control script is not running'
    assert link.kinds()[-1] == 'stop'
    rig.flags['protective_stop'] = True
    rig.tick()
    assert rig.arm.fault == 'protective stop'
    rig.flags['emergency_stop'] = True
    rig.tick()
    rig.flags['protective_stop'] = False
    rig.tick()
    assert rig.arm.fault == 'emergency stop' and rig.arm.counts['faults'] == 1


def test_a_script_restarted_within_its_grace_is_no_fault():
    rig = Rig()
    rig.connect()
    rig.flags['program_running'] = False
    rig.run(0.4)  # ur_rtde restarts its script after a hiccup
    rig.flags['program_running'] = True
    rig.tick()
    rig.flags['program_running'] = False
    statuses = rig.run(0.4)
    assert not any(s.fault for s in statuses)
    assert rig.run(0.2)[-1].fault == 'the control script is not running'


def test_reset_waits_for_the_robot_and_restarts_a_dead_script():
    rig = Rig()
    rig.connect()
    rig.flags.update(protective_stop=True, program_running=False)
    rig.tick()
    assert rig.arm.reset(rig.t) == (
        False,
        'the robot is still stopped: clear it on the teach pendant first',
    )
    rig.flags['protective_stop'] = False  # cleared on the pendant
    rig.tick()
    assert rig.arm.reset(rig.t) == (True, 'cleared: protective stop')
    assert rig.arm.link is None  # reconnecting at once to upload the script again
    rig.tick()
    assert len(rig.links) == 2


def test_reset_is_refused_while_the_robot_is_out_of_reach():
    rig = Rig()
    rig.connect()
    rig.streaming = False
    rig.run(0.6)
    assert rig.arm.fault
    ok, why = rig.arm.reset(rig.t)
    assert not ok and 'not connected' in why and rig.arm.fault


def test_each_robot_sample_is_fresh_once():
    rig = Rig()
    rig.connect()
    assert rig.tick().fresh
    rig.clock_runs = False
    assert not rig.tick().fresh  # the same sample again
    rig.clock_runs = True
    status = rig.tick()
    assert status.fresh and len(status.positions) == 6


def test_a_move_before_the_robot_is_connected_is_refused():
    rig = Rig()
    with pytest.raises(ValueError, match='not connected'):
        rig.arm.move(rig.t, GOAL, 1.0)
    rig.tick()
    assert rig.tick().connecting == HOST


def test_when_the_commands_stop_the_arm_turns_the_source_upright_and_beats_for_itself():
    rig = Rig()
    link = rig.connect()
    tilt = ur5.HOME[:5] + (ur5.HOME[5] + 1.0,)
    rig.run(1.0, lambda t: rig.arm.move(t, tilt, 1.0 / 0.3 - t))  # a pour at 0.3 rad/s
    tilted = rig.robot.q[5]
    assert tilted > ur5.HOME[5] + 0.2 and not rig.arm.returning
    rig.run(0.3)  # the controller died: the move runs on until the child's deadman
    assert not rig.arm.returning
    rig.tick(('deadman', 0.201))  # it stopped the move
    rig.until(lambda: rig.arm.returning, 0.1)
    sent = max(i for i, (cmd, _) in enumerate(link.sent) if cmd[0] == 'move')  # its own
    upright = CONFIG.upright
    rig.until(lambda: abs(rig.robot.q[5] - upright.position) < 1e-6, 10.0)
    moves = [cmd for cmd, _ in link.sent[sent:] if cmd[0] in ('move', 'leg')]
    assert moves and all(cmd[2] == upright.speed for cmd in moves)
    assert all(np.allclose(cmd[1][:5], ur5.HOME[:5]) for cmd in moves)  # the tilt joint only
    assert 'beat' in link.kinds()[sent:]  # its own heartbeat, for the child's deadman
    assert rig.arm.counts['upright_returns'] == 1
    rig.run(1.0)
    assert rig.arm.counts['upright_returns'] == 1 and rig.arm.goal is None  # upright: it stays


def test_after_a_stop_the_arm_turns_upright_once_the_commands_stop_for_deadman_timeout():
    rig = Rig()
    rig.connect()
    tilt = ur5.HOME[:5] + (ur5.HOME[5] + 1.0,)
    rig.run(1.0, lambda t: rig.arm.move(t, tilt, 3.0 - t))
    rig.arm.stop(rig.t)  # the controller's stop, then it died
    stopped = rig.t
    rig.until(lambda: rig.arm.returning, 1.0)
    assert rig.t - stopped == pytest.approx(CONFIG.deadman_timeout, abs=2 * DT)
    rig.until(lambda: abs(rig.robot.q[5] - ur5.HOME[5]) < 1e-6, 10.0)


def test_after_a_fault_nothing_moves_by_itself_until_commanded():
    rig = Rig()
    rig.connect()
    tilt = ur5.HOME[:5] + (ur5.HOME[5] + 1.0,)
    rig.run(0.5, lambda t: rig.arm.move(t, tilt, 3.0 - t))
    rig.flags['protective_stop'] = True
    rig.run(0.1)
    rig.flags['protective_stop'] = False  # cleared on the pendant
    rig.tick()
    assert rig.arm.reset(rig.t)[0]
    rig.run(1.0)
    assert not rig.arm.returning and rig.arm.counts['upright_returns'] == 0


def test_after_a_lost_link_a_stop_sent_during_the_fault_moves_nothing_once_reset():
    rig = Rig()
    rig.connect()
    tilt = ur5.HOME[:5] + (ur5.HOME[5] + 1.0,)
    rig.run(0.5, lambda t: rig.arm.move(t, tilt, 3.0 - t))
    rig.arm.link.alive = False  # the link is lost: a fault
    rig.tick()
    assert rig.arm.fault
    rig.arm.stop(rig.t)  # the controller's last commands, before it heard FAULT
    rig.arm.refuse(rig.t)
    rig.until(lambda: rig.arm.link is not None)  # back
    rig.arm.link.up = True
    rig.tick(('connected', HOST))
    assert rig.arm.reset(rig.t)[0]  # and cleared
    held = rig.robot.q.copy()
    rig.run(1.0)  # (an upright return used to start at once, timed from that stop)
    assert not rig.arm.returning and rig.arm.counts['upright_returns'] == 0
    assert np.array_equal(rig.robot.q, held)


def test_refused_commands_stop_the_arm_but_it_still_turns_upright():
    rig = Rig()
    link = rig.connect()
    tilt = ur5.HOME[:5] + (ur5.HOME[5] + 1.0,)
    rig.run(1.0, lambda t: rig.arm.move(t, tilt, 1.0 / 0.3 - t))
    refused_from = len(link.sent)
    # a controller alive but sending what cannot be followed, every tick
    rig.run(0.1, lambda t: rig.arm.refuse(t))
    assert 'stop' in link.kinds()[refused_from:]  # not left on the last move
    rig.run(CONFIG.deadman_timeout, lambda t: rig.arm.refuse(t))
    assert rig.arm.returning  # the refusals were no sign of life
    rig.run(10.0, lambda t: rig.arm.refuse(t))  # nor do they stop the return
    assert abs(rig.robot.q[5] - CONFIG.upright.position) < 1e-6


def test_a_stall_of_the_node_itself_is_not_a_hung_child():
    rig = Rig()
    rig.connect()
    rig.arm.move(rig.t, GOAL, 4.0)
    rig.run(0.2)
    rig.t += 2.0  # this node did not run; the pipe kept the samples from before
    status = rig.arm.step(rig.t)
    assert not status.fault, status  # (it used to be 'link lost', and no return upright)
    assert rig.tick(('deadman', 0.2)).ready  # the child's own deadman stopped the arm
    rig.streaming = False  # and a child that truly hangs still is a fault
    statuses = rig.run(WORKER_TIMEOUT_S + 3 * DT)
    assert statuses[-1].fault == f'link to {HOST} lost'


def test_a_child_that_dies_before_its_first_sample_is_not_ready():
    rig = Rig()
    rig.until(lambda: rig.arm.link is not None)
    assert rig.tick(('connected', HOST)).ready  # (the first sample is on its way)
    rig.arm.link.alive = False
    assert not rig.tick().ready


def test_one_sample_with_both_stops_is_an_emergency_stop():
    rig = Rig()
    rig.connect()
    rig.flags.update(protective_stop=True, emergency_stop=True)
    rig.tick()
    assert rig.arm.fault == 'emergency stop'


def test_a_missing_ur_rtde_is_reported_up_the_link_with_the_install_line(monkeypatch):
    import multiprocessing
    import signal
    import sys

    from audio_pouring.arm import ur_rtde

    monkeypatch.setitem(sys.modules, 'rtde_control', None)  # import raises ImportError
    monkeypatch.setattr(ur_rtde, 'probe', lambda host, timeout: '')  # (a robot that answers)
    here, child = multiprocessing.Pipe()
    handler = signal.getsignal(signal.SIGTERM)
    try:
        ur_rtde._run(child, HOST, -1.0, 250.0, 0.1)  # (the child's body, in this process)
    finally:
        signal.signal(signal.SIGTERM, handler)
    kind, reason = here.recv()
    assert kind == 'error' and 'pip install ur-rtde' in reason
