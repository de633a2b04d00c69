# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The UR5 stand-in, driven by the real ur_rtde client.

The stand-in runs in a child process (URStandInProcess): ur_rtde's constructors
hold the GIL while they connect, so threads of this process could not answer.
Each test binds its own loopback address. Measured numbers are printed (-s).
"""

import socket
import struct
import threading
import time

from audio_pouring.arm.ur_rtde import URLink
from audio_pouring.arm.ur_standin import loopback_host
from audio_pouring.arm.ur_standin import MOVEJ
from audio_pouring.arm.ur_standin import STOPS
from audio_pouring.arm.ur_standin import URStandIn
from audio_pouring.arm.ur_standin import URStandInProcess
from audio_pouring.core import ur5
import numpy as np
import pytest

rtde_control = pytest.importorskip('rtde_control')
rtde_receive = pytest.importorskip('rtde_receive')
dashboard_client = pytest.importorskip('dashboard_client')

HOME = np.array(ur5.HOME)


def wait_for(condition, timeout, what):
    """Poll condition every 0.5 ms; return the seconds it took to hold, fail after timeout."""
    start = time.monotonic()
    while not condition():
        elapsed = time.monotonic() - start
        assert elapsed < timeout, f'{what}: not within {timeout} s'
        time.sleep(0.0005)
    return time.monotonic() - start


@pytest.fixture
def connect():
    """Start a stand-in on host and connect clients to it; disconnect all, then close it."""
    standins, clients = [], []

    def _connect(host, control=True, standin=True):
        if standin:
            standins.append(URStandInProcess(host).start())
        start = time.monotonic()
        clients.append(rtde_receive.RTDEReceiveInterface(host))
        if control:
            clients.append(rtde_control.RTDEControlInterface(host))
        elapsed = time.monotonic() - start
        return (standins[-1], *clients[-1 - control:], elapsed)

    yield _connect
    for client in clients:
        if client.isConnected():
            client.disconnect()
    for standin in standins:
        standin.close()


def lead_speed(receive):
    return float(np.abs(receive.getActualQd()).max())


def test_connect_and_blocking_movej(connect):
    arm, receive, control, elapsed = connect(loopback_host(11))
    print(f'receive + control connected in {elapsed * 1e3:.1f} ms')
    assert np.allclose(receive.getActualQ(), HOME, atol=1e-9)
    assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1
    goal = HOME + [0.6, -0.3, 0.2, 0.0, 0.1, 0.0]
    speed, acceleration = 1.0, 3.0
    speeds, done = [], threading.Event()

    def sample():  # moveJ releases the GIL while it blocks
        while not done.wait(0.0005):
            speeds.append((receive.getTimestamp(), lead_speed(receive)))

    sampler = threading.Thread(target=sample)
    start = time.monotonic()
    sampler.start()
    assert control.moveJ(list(goal), speed, acceleration)
    took = time.monotonic() - start
    done.set()
    sampler.join()
    stamps, speeds = np.array(speeds).T
    moved = stamps[speeds > 0]
    print(f'blocking moveJ of 0.6 rad took {took:.3f} s, moved for {np.ptp(moved):.3f} s '
          f'of controller time, peak speed {speeds.max():.4f} rad/s')
    assert speed * 0.99 < speeds.max() <= speed + 1e-9
    assert not arm.moving
    assert np.allclose(arm.q, goal, atol=1e-4)
    # The leading joint's trapezoid: cruise distance / speed plus speed / acceleration;
    # moveJ returns no sooner, and the samples (however few) fall inside the motion.
    trapezoid = 0.6 / speed + speed / acceleration
    assert took >= 0.6 / speed and np.ptp(moved) <= trapezoid + 0.01
    wait_for(lambda: np.allclose(receive.getActualQ(), goal, atol=1e-4), 1.0, 'RTDE shows goal')
    assert arm.commands[-1][1:] == (1, (tuple(goal), speed, acceleration, False))


def test_async_movej_then_stopj_decelerates_at_a(connect):
    arm, receive, control, _ = connect(loopback_host(12))
    # The stand-in's own clock times each sample, but this process must run to take them:
    # a stop it slept through (a busy machine) is measured again, back the other way.
    for direction in (1.0, -1.0, 1.0):
        goal = np.array(receive.getActualQ()) + [3.0 * direction, 0, 0, 0, 0, 0]
        assert control.moveJ(list(goal), 1.0, 4.0, True)  # cruising for 3 s, until stopJ
        status = control.getAsyncOperationProgressEx()
        assert status.isAsyncOperationRunning() and status.progress() == 0
        wait_for(lambda: lead_speed(receive) > 0.999, 5.0, 'cruise speed')
        samples = [(receive.getTimestamp(), lead_speed(receive))]  # at cruise still
        control.stopJ(2.0, True)
        while samples[-1][1] > 0.0:
            samples.append((receive.getTimestamp(), lead_speed(receive)))
            assert samples[-1][0] - samples[0][0] < 2.0 or samples[-1][1] == 0.0, (
                'arm does not stop')
        t, v = np.array(samples).T
        ramp = (v > 0.1) & (v < 0.9)
        if ramp.sum() >= 5:
            break
    else:
        pytest.fail('three stops of 0.5 s each, none sampled five times on the ramp')
    deceleration = -np.polyfit(t[ramp], v[ramp], 1)[0]
    # The stop began between the last sample at cruise and the next, ended at the first zero.
    assert v[0] > 0.999
    braking = np.flatnonzero(v < 0.999)[0]
    shortest, longest = t[-2] - t[braking], t[-1] - t[braking - 1]
    print(f'stopJ(2.0): deceleration {deceleration:.3f} rad/s^2, '
          f'stopped in {shortest:.3f} to {longest:.3f} s')
    assert deceleration == pytest.approx(2.0, rel=0.05)
    assert shortest - 0.01 < 1.0 / 2.0 < longest + 0.01
    assert not arm.moving
    assert not control.getAsyncOperationProgressEx().isAsyncOperationRunning()
    assert [c[1] for c in arm.commands] == [1, 34]


def test_new_goal_mid_motion_keeps_velocity_continuous(connect):
    arm, receive, control, _ = connect(loopback_host(13))
    assert control.moveJ(list(HOME + [1.0, 0.5, 0, 0, 0, 0]), 1.0, 4.0, True)
    wait_for(lambda: lead_speed(receive) > 0.9, 5.0, 'moving')
    goal = HOME + [0.2, -0.4, 0.3, 0, 0, 0]
    assert control.moveJ(list(goal), 1.0, 4.0, True)
    samples = {}
    while arm.moving:
        stamp, qd = receive.getTimestamp(), receive.getActualQd()
        if receive.getTimestamp() == stamp:  # both read from the same packet
            samples.setdefault(stamp, qd)
    t, qd = np.array(list(samples)), np.array(list(samples.values()))
    qdd = (np.abs(np.diff(qd, axis=0)) / np.diff(t)[:, None]).max()
    print(f'replanned moveJ: peak joint acceleration {qdd:.2f} rad/s^2 (a = 4)')
    assert qdd < 4.0 * 1.1  # landing on the goal may overshoot the limit by a fraction of a step
    assert np.allclose(arm.q, goal, atol=1e-4)


def test_protective_stop(connect):
    arm, receive, control, _ = connect(loopback_host(14))
    assert control.moveJ(list(HOME + [1.5, 0, 0, 0, 0, 0]), 1.0, 4.0, True)
    wait_for(lambda: lead_speed(receive) > 0.5, 5.0, 'moving')
    stopped_at = arm.protective_stop().timestamp
    seen = []  # (timestamp, safety mode) read from one packet

    def stop_seen():
        stamp, mode = receive.getTimestamp(), receive.getSafetyMode()
        if receive.getTimestamp() == stamp:
            seen.append((stamp, mode))
        return receive.isProtectiveStopped()

    wait_for(stop_seen, 5.0, 'isProtectiveStopped')
    # by the controller's clock: every state stamped after the stop says so
    late = [stamp - stopped_at for stamp, mode in seen if stamp > stopped_at and mode != 3]
    assert not late, f'states {late} s after the protective stop say safety mode normal'
    assert receive.getSafetyMode() == 3
    wait_for(lambda: not arm.moving, 0.5, 'halt at 20 rad/s^2')
    halted, stamp = arm.q, receive.getTimestamp()
    assert not control.moveJ(list(HOME), 1.0, 4.0)
    wait_for(lambda: receive.getTimestamp() > stamp + 0.1, 5.0, 'controller time')
    assert np.array_equal(arm.q, halted)
    assert receive.getRuntimeState() == 1 and not control.isProgramRunning()

    dashboard = dashboard_client.DashboardClient(loopback_host(14))
    dashboard.connect()
    dashboard.unlockProtectiveStop()
    dashboard.disconnect()
    wait_for(lambda: not receive.isProtectiveStopped(), 1.0, 'unlocked')
    assert control.reuploadScript()
    wait_for(control.isProgramRunning, 5.0, 'script running again')
    assert control.moveJ(list(HOME), 1.0, 4.0)
    assert np.allclose(arm.q, HOME, atol=1e-4)


def test_link_drops(connect):
    arm, receive, control, _ = connect(loopback_host(15))
    assert control.moveJ(list(HOME + [1.5, 0, 0, 0, 0, 0]), 1.0, 4.0, True)
    dropped_at = arm.drop_link('reset').timestamp
    wait_for(lambda: not receive.isConnected(), 5.0, 'receive sees the reset')
    assert receive.getTimestamp() <= dropped_at  # by the controller's clock: nothing after
    with pytest.raises(RuntimeError):
        rtde_receive.RTDEReceiveInterface(loopback_host(15))
    wait_for(lambda: not control.isConnected(), 5.0, 'control sees the reset')
    # Before the link is back: RTDEControlInterface's receive thread reconnects by
    # itself if it finds the link up, and a disconnect() racing that can crash.
    receive.disconnect()
    control.disconnect()
    arm.restore_link()
    _, receive, control, elapsed = connect(loopback_host(15), standin=False)
    print(f'reconnected in {elapsed * 1e3:.1f} ms')
    assert np.allclose(receive.getActualQ(), arm.q, atol=0.01)

    changed = [time.monotonic(), receive.getTimestamp()]

    def stalled(window=0.2):
        stamp, now = receive.getTimestamp(), time.monotonic()
        if stamp != changed[1]:
            changed[:] = now, stamp
        return now - changed[0] > window

    dropped_at = arm.drop_link('silent').timestamp
    wait_for(stalled, 5.0, 'timestamp stalls')
    assert changed[1] <= dropped_at  # by the controller's clock: nothing sent after the drop
    assert receive.isConnected()
    arm.restore_link()
    wait_for(lambda: receive.getTimestamp() > changed[1], 1.0, 'stream resumes')
    assert control.moveJ(list(HOME), 1.0, 4.0)
    _, fresh, _ = connect(loopback_host(15), control=False, standin=False)
    assert np.allclose(fresh.getActualQ(), HOME, atol=1e-4)


def rtde_version_handshake(host):
    with socket.create_connection((host, ur5.RTDE_PORT), timeout=1.0) as sock:
        sock.sendall(struct.pack('>HBH', 5, ord('V'), 2))
        return sock.recv(64)


def test_close_frees_ports(connect):
    host = loopback_host(16)
    arm, receive, _ = connect(host, control=False)
    with socket.create_connection((host, ur5.DASHBOARD_PORT), timeout=1.0) as dashboard:
        lines = dashboard.makefile('rb')
        assert lines.readline() == b'Connected: Universal Robots Dashboard Server\n'
        dashboard.sendall(b'quit\n')
        assert lines.readline() == b'Disconnected\n'
        assert lines.readline() == b''  # the server hung up first: its port is in TIME_WAIT
    arm.close()  # with receive still connected
    arm.close()
    wait_for(lambda: not receive.isConnected(), 1.0, 'receive sees the close')
    with URStandInProcess(loopback_host(16)).start():
        receive = rtde_receive.RTDEReceiveInterface(loopback_host(16))
        assert np.allclose(receive.getActualQ(), HOME)
        receive.disconnect()

    threads = threading.active_count()
    for _ in range(2):  # in this process too, where nothing holds the GIL against it
        with URStandIn(loopback_host(16), q0=np.zeros(6)).start() as standin:
            assert rtde_version_handshake(loopback_host(16)) == struct.pack('>HBB', 4, ord('V'), 1)
            standin.drop_link('reset')
            with pytest.raises(ConnectionRefusedError):
                rtde_version_handshake(loopback_host(16))
            standin.restore_link()
            assert rtde_version_handshake(loopback_host(16))[2:] == b'V\x01'
        assert threading.active_count() == threads
    with pytest.raises(ConnectionRefusedError):
        rtde_version_handshake(loopback_host(16))


def _first_message(link, got, kind, timeout):
    """Receive from the link into got until a message of this kind has come; return it."""
    wait_for(lambda: got.extend(link.receive()) or any(m[0] == kind for m in got), timeout, kind)
    return next(m for m in got if m[0] == kind)


def test_a_command_ur_rtde_refuses_comes_up_the_link_with_its_reason():
    # (a speed above 3.14 rad/s: ur_rtde's moveJ raises ValueError)
    standin = URStandInProcess(loopback_host(17)).start()
    link = URLink(loopback_host(17))
    try:
        got = []
        assert _first_message(link, got, 'connected', 30) == ('connected', loopback_host(17))
        link.send('move', ur5.HOME, 3.5, 1.0, 0.5, 4.0)
        reason = _first_message(link, got, 'error', 10)[1]
        print(reason)
        assert 'ValueError' in reason and '3.14' in reason
        wait_for(lambda: not link.alive, 10, 'the child to end')
    finally:
        link.close(wait=True)
        standin.close()


def test_a_move_that_hears_nothing_is_stopped_by_the_deadman_which_says_how_long():
    standin = URStandInProcess(loopback_host(18)).start()
    link = URLink(loopback_host(18))
    try:
        got = []
        assert _first_message(link, got, 'connected', 30) == ('connected', loopback_host(18))
        goal = tuple(q + 0.5 for q in ur5.HOME)
        link.send('move', goal, 0.2, 1.0, 0.3, 4.0)  # deadman_timeout 0.3 s, then no beat
        silent = _first_message(link, got, 'deadman', 10)[1]
        print(f'the deadman stopped the move after {silent * 1e3:.0f} ms without a command')
        assert silent > 0.3
        log = [cmd for _, cmd, _ in standin.commands]
        assert MOVEJ in log and set(STOPS) & set(log[log.index(MOVEJ):]), log
    finally:
        link.close(wait=True)
        standin.close()


def test_a_node_that_stops_reading_the_link_cannot_hold_off_the_deadman():
    # At 500 states/s the pipe filled in 0.33 s, and the child then waited in its
    # send, deadman and all: a move with a 0.6 s deadman ran its whole leg.
    standin = URStandInProcess(loopback_host(19)).start()
    link = URLink(loopback_host(19), stream_hz=500.0)
    try:
        got = []
        assert _first_message(link, got, 'connected', 30) == ('connected', loopback_host(19))
        goal = tuple(q + 1.0 for q in ur5.HOME)
        link.send('move', goal, 0.5, 3.0, 0.6, 4.0)  # 2 s of travel
        time.sleep(2.5)  # the node stalls: nothing read from the link
        log = standin.commands  # by the stand-in's clock, from the move it received
        moved = next(t for t, cmd, _ in log if cmd == MOVEJ)
        stops = [t - moved for t, cmd, _ in log if t > moved and cmd in STOPS]
        print(f'stops reached the robot {[round(t, 3) for t in stops]} s after the move')
        assert stops and stops[0] < 0.6 + 0.3
        assert _first_message(link, got, 'deadman', 10)[1] > 0.6
    finally:
        link.close(wait=True)
        standin.close()
