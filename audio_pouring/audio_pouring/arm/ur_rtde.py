# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The UR5 through ur_rtde: URLink runs ur_rtde in a child process, URArm drives it.

URLink: ur_rtde in a child process, so that nothing it does can freeze the node.

The ur_rtde constructors hold the GIL while they connect and can block for
minutes or forever (../shared/reference/ur-rtde-facts.md). In a child process
they block only the child, which the node kills after its connect timeout.
The child streams the robot state up a pipe and takes motion commands down
it; when the pipe breaks (the node died) it stops the arm before it exits.
The deadman lives here too, next to the robot: a move that gets no heartbeat
for its deadman timeout is stopped even when the node itself has stalled (the
states it does not read are dropped, so the child never waits on it).

Messages up: ('connected', host), ('error', reason), ('state', RobotState),
('deadman', silent_s) when it stopped a move that had heard nothing for silent_s.
Messages down: ('move', q, speed, acceleration, deadman_timeout, deceleration),
('leg', ...the same): the next leg of a move (not a sign of life: a node that
kept sending legs after its commands stopped must not defeat the deadman),
('beat',) the command stream is alive, ('stop', deceleration).

URArm: the arm interface (arm.Arm) over a URLink, without ROS. It cuts moves
into bounded legs, ranks faults, tells a lost link, reconnects with back-off,
and turns the source upright by itself when the commands stop (arm.Upright).
What it cannot do is return upright when it is gone or the link is: the child
then only stops the arm (a UR stops where it is at most move_horizon later).
Both in one module, long, because they are the two ends of one message set.
"""

from dataclasses import dataclass
import logging
import multiprocessing
import select
import signal
import socket
import sys
import threading
import time
from typing import Optional

import numpy as np

from . import ArmStatus
from . import Upright
from ..core import ur5
from ..core.backoff import Backoff

WORKER_TIMEOUT_S = 0.5  # no state from the ur_rtde process this long: it hangs
STREAM_START_GRACE_S = 1.0  # for the robot clock to start after connecting
LEG_START_TIMEOUT_S = 0.3  # a leg not started after this long is sent again
# ur_rtde restarts its control script by itself after a hiccup; a script that
# stays stopped this long was stopped (the pendant, a URScript error)
SCRIPT_GRACE_S = 0.5
FAULT_RANK = {'emergency stop': 3, 'protective stop': 2, 'the control script is not running': 1}


@dataclass
class RobotState:
    sent_at: float  # time.monotonic() in the child (same clock as the node's)
    timestamp: float  # the controller's own clock (s): it stops when the link does
    q: tuple
    qd: tuple
    protective_stop: bool
    emergency_stop: bool
    connected: bool
    program_running: bool


def probe(host: str, timeout: float) -> str:
    """'' when the RTDE and dashboard ports accept a connection, else the reason."""
    for port in (ur5.RTDE_PORT, ur5.DASHBOARD_PORT):
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as exc:
            return f'cannot reach the robot at {host}:{port} ({exc or type(exc).__name__})'
    return ''


def _run(conn, host, frequency, stream_hz, probe_timeout):
    # SIGTERM unwinds through the finally below, which stops the arm
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    reason = probe(host, probe_timeout)
    if reason:
        conn.send(('error', reason))
        return
    try:
        import rtde_control
        import rtde_receive
    except ImportError:
        conn.send(('error', 'ur_rtde is not installed: pip install ur-rtde (audio_pouring[ur])'))
        return
    try:
        rcv = rtde_receive.RTDEReceiveInterface(host, frequency)
        ctl = rtde_control.RTDEControlInterface(host, frequency)
    except RuntimeError as exc:
        conn.send(('error', f'ur_rtde could not connect to {host}: {exc}'))
        return
    conn.send(('connected', host))
    last_decel = 4.0
    deadman = None  # (timeout, last heartbeat) while a move runs
    period = 1.0 / stream_hz
    next_t = time.monotonic()
    try:
        while True:
            while conn.poll():
                cmd = conn.recv()
                if cmd[0] in ('move', 'leg'):
                    _, q, speed, accel, timeout, last_decel = cmd
                    if cmd[0] == 'leg' and deadman is None:
                        continue  # the move it continues was stopped meanwhile
                    ctl.moveJ(list(q), speed, accel, True)
                    beat = time.monotonic() if cmd[0] == 'move' else deadman[1]
                    deadman = (timeout, beat)
                elif cmd[0] == 'beat' and deadman is not None:
                    deadman = (deadman[0], time.monotonic())
                elif cmd[0] == 'stop':
                    last_decel, deadman = cmd[1], None
                    ctl.stopJ(last_decel, True)
            silent = None if deadman is None else time.monotonic() - deadman[1]
            if silent is not None and silent > deadman[0]:
                ctl.stopJ(last_decel, True)
                deadman = None
                conn.send(('deadman', silent))
            # the script flag first: a stop ends the script after it sets the
            # safety flags, so this order never reads 'script ended' for a stop
            running = ctl.isProgramRunning()
            state = RobotState(
                time.monotonic(),
                rcv.getTimestamp(),
                tuple(rcv.getActualQ()),
                tuple(rcv.getActualQd()),
                rcv.isProtectiveStopped(),
                rcv.isEmergencyStopped(),
                rcv.isConnected() and ctl.isConnected(),
                running,
            )
            # A node that stalls stops reading: its states are dropped rather than
            # block this loop on a full pipe, where the deadman could not run.
            if select.select([], [conn], [], 0)[1]:
                conn.send(('state', state))
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
    except (EOFError, BrokenPipeError, OSError):
        pass  # the node is gone or closed the link: stop the arm on the way out
    except Exception as exc:  # ur_rtde refused a command or failed: say why, then stop
        try:
            conn.send(('error', f'ur_rtde failed: {type(exc).__name__}: {exc}'))
        except OSError:
            pass
    finally:
        try:
            ctl.stopJ(last_decel, False)
            ctl.disconnect()
            rcv.disconnect()
        except RuntimeError:
            pass


class URLink:
    """The node's end: start the child, send commands, read what came up."""

    def __init__(self, host, frequency=-1.0, stream_hz=250.0, probe_timeout=0.8):
        ctx = multiprocessing.get_context('spawn')  # no fork of a DDS process
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=_run,
            args=(child, host, frequency, stream_hz, probe_timeout),
            name=f'ur_rtde {host}',
            daemon=True,
        )
        self.proc.start()
        child.close()
        self.started_at = time.monotonic()

    def send(self, *cmd) -> bool:
        try:
            self.conn.send(cmd)
            return True
        except (BrokenPipeError, OSError):
            return False

    def receive(self) -> list:
        """Every message the child sent since the last call ([] if it has died)."""
        out = []
        try:
            while self.conn.poll():
                out.append(self.conn.recv())
        except (EOFError, OSError):
            pass
        return out

    @property
    def alive(self) -> bool:
        return self.proc.is_alive()

    def close(self, wait=False, timeout=2.0) -> None:
        """
        Close the pipe: the child stops the arm and exits; killed if it hangs.

        Returns at once unless wait: ur_rtde's disconnect alone sleeps 500 ms,
        and the caller is an executor that must keep running.
        """
        self.conn.close()

        def reap():
            self.proc.join(timeout)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join()

        if wait:
            reap()
        else:
            threading.Thread(target=reap, daemon=True).start()


@dataclass(frozen=True)
class URConfig:
    """URArm's settings (ur5_arm_node's parameters); retry_max_interval is read once."""

    host: str
    acceleration: float  # rad/s^2 while following goals
    stop_deceleration: float  # rad/s^2
    deadman_timeout: float  # s without a command before the child stops a move
    max_speed: float  # rad/s, the cap of every move
    move_horizon: float  # s of travel: the robot is never sent further ahead
    link_timeout: float  # s the robot clock may stand still before the link counts as lost
    connect_timeout: float  # s for a connection attempt
    retry_max_interval: float  # s, the longest wait between connection attempts
    rtde_frequency: float  # Hz; 0: the controller's own rate
    stream_hz: float  # robot states up the link per second
    upright: Optional[Upright] = Upright()  # its own return when the commands stop; None: none


class URArm:
    """
    A UR5 behind the Arm interface, over a URLink; `now` is time.monotonic().

    A protective stop, an emergency stop or a lost link is a fault: reported,
    and no motion until reset() (after the robot itself is cleared). A lost
    link also drops the connection and reconnects with back-off. A robot
    sample is reported fresh once, so while the robot's clock does not advance
    no positions look fresh. Moves are cut into legs of move_horizon of travel:
    a UR finishes its last move even when the link to it is gone.
    """

    def __init__(self, config: URConfig, link=URLink, log=None):
        self.config = config
        self._new_link = link  # (host, frequency, stream_hz) -> a URLink
        self.log = log or logging.getLogger(__name__)
        self.link = None
        self._closing = None  # the link dropped last, while its child winds down
        self.connected = False
        self.state = None  # the last RobotState
        self.fault = ''
        self.error = ''  # why the last connection attempt failed
        self.goal = None  # (q, speed) of the move running, None when stopped
        self.counts = {
            'deadman_stops': 0,
            'upright_returns': 0,
            'faults': 0,
            'max_clock_gap_ms': 0.0,  # longest the robot clock stood still (link quality)
            'deadman_silence_ms': 0.0,  # how long the last deadman stop had heard nothing
        }
        self._retry = Backoff(config.retry_max_interval)
        self._published_timestamp = None  # robot clock of the last sample reported fresh
        self._clock_advanced_at = None  # time.monotonic() the robot clock last moved
        self._moved_since_stop = False  # a move or leg was sent after the last stop
        self._segment = None  # the goal of the leg the robot was last sent
        self._segment_sent_at = 0.0
        self._script_stopped_at = None  # time.monotonic() the control script was seen stopped
        self._commanded_at = None  # the caller's last move or stop; None: none since a fault
        self.returning = False  # on its own way upright, since the commands stopped
        self._stepped_at = None  # the caller's last step
        self._awake_since = None  # when the caller stepped again after a stall of its own

    # --- the Arm interface --------------------------------------------------
    def move(self, now, goal, duration) -> None:
        goal, duration = np.array(goal, float), max(duration, 1e-3)
        if goal.shape != (len(ur5.JOINTS),) or not np.all(np.isfinite(goal)):
            raise ValueError(f'goal must be {len(ur5.JOINTS)} finite joint positions')
        reason = self.refusal()
        if reason:
            raise ValueError(reason)
        self._commanded_at, self.returning = now, False
        if self.goal is not None:
            self.link.send('beat')
        here = np.array(self.state.q)
        speed = float(np.clip(np.abs(goal - here).max() / duration, 1e-3, self.config.max_speed))
        if self.goal is not None:
            q0, s0 = self.goal
            if np.abs(goal - q0).max() < 1e-4 and abs(speed - s0) <= 0.05 * s0:
                return  # the heartbeat of the same move
        self.goal, self._segment = (goal, speed), None
        self._advance(now, here, 'move')

    def stop(self, now) -> None:
        self._halt()
        if not self.fault:  # (in fault, none: once reset, nothing moves until commanded)
            self._commanded_at = now

    def refuse(self, now) -> None:
        """Stop for a command refused: no sign of life, and a return upright goes on."""
        if not self.returning:
            self._halt()

    def _halt(self) -> None:
        # Forwarded unless the child has had a stop since its last move: the goal
        # cannot tell, as a deadman report still in the pipe may have cleared the goal
        # of a move that started after it.
        if self.link is not None and self.connected and self._moved_since_stop:
            self.link.send('stop', self.config.stop_deceleration)
        self._moved_since_stop = False
        self.goal, self.returning = None, False

    def step(self, now) -> ArmStatus:
        fresh = False
        if self._stepped_at is None or now - self._stepped_at > WORKER_TIMEOUT_S:
            # stalled itself: the child dropped what it had no room for in the pipe,
            # and what is left there is old (that is this node's stall, not the child's)
            self._awake_since = now
        self._stepped_at = now
        if self.link is None:
            # A UR refuses the RTDE input registers to a second client (IN_USE) while
            # the old child still holds them, stopping the arm and disconnecting.
            if self._retry.due(now) and not (self._closing and self._closing.alive):
                self._connect()
        else:
            fresh = self._poll(now)
        if self.connected and not self.fault and self.state is not None:
            self._upright(now)
        if self.connected and self.goal is not None and self.state is not None:
            self._advance(now, np.array(self.state.q))
        s = self.state
        return ArmStatus(
            tuple(s.q) if s else (),
            tuple(s.qd) if s else (),
            bool(s and max(map(abs, s.qd)) > 1e-4),
            fresh,
            self.fault,
            '' if self.connected else (self.error or self.config.host),
        )

    # --- beyond it ----------------------------------------------------------
    def refusal(self) -> str:
        """Why no move can be sent now, or ''."""
        if self.fault:
            return f'the arm is in fault ({self.fault}); call ~/reset'
        if not self.connected or self.state is None:
            return 'not connected to the robot'
        return ''

    def reset(self, now) -> tuple:
        """Clear a fault once the robot is connected and cleared: (done, why)."""
        if self.fault and not (self.connected and self.state is not None):
            # cleared now, the fault would let the arm move whenever the link returns
            return False, 'not connected to the robot: reset once it is reachable again'
        s = self.state
        if s is not None and (s.protective_stop or s.emergency_stop):
            return False, 'the robot is still stopped: clear it on the teach pendant first'
        was, self.fault = self.fault, ''
        if self.link is not None and self.connected and s is not None and not s.program_running:
            # the control script died with the stop: a new connection uploads it again
            self._drop('reconnecting to restart the control script', now)
            self._retry.next_try = 0.0
        return True, f'cleared: {was}' if was else 'no fault'

    def close(self) -> None:
        if self.link is not None:
            self.link.close(wait=True)  # the child stops the arm as it goes

    def _upright(self, now) -> None:
        """
        Turn the source upright once the commands have stopped for deadman_timeout.

        A move still running is first stopped by the child's deadman (its report
        clears the goal): the return starts from a stopped arm.
        """
        up, cfg = self.config.upright, self.config
        if up is None or self._commanded_at is None:
            return
        if self.returning:
            if self.goal is None:
                return
            q, qd = np.array(self.state.q), np.array(self.state.qd)
            if np.abs(self.goal[0] - q).max() < 1e-3 and np.abs(qd).max() < 1e-3:
                self.goal = None  # upright: it stays
            else:
                self.link.send('beat')  # its own heartbeat: the child's deadman still holds
            return
        if self.goal is not None or now - self._commanded_at <= cfg.deadman_timeout:
            return
        goal = up.goal(self.state.q)
        if goal is None:
            return
        self.returning = True
        self.counts['upright_returns'] += 1
        self.log.warning(
            f'no command for {now - self._commanded_at:.3f} s: turning joint {up.joint} '
            f'upright to {up.position:.3f} rad at {up.speed:.2f} rad/s'
        )
        self.goal, self._segment = (np.array(goal), min(up.speed, cfg.max_speed)), None
        self._advance(now, np.array(self.state.q), 'move')

    # --- the link -----------------------------------------------------------
    def _connect(self):
        # (ur_rtde takes -1 for the controller's own rate)
        cfg = self.config
        self.link = self._new_link(cfg.host, cfg.rtde_frequency or -1.0, cfg.stream_hz)
        self.connected, self.state, self._clock_advanced_at = False, None, None
        self._script_stopped_at = None

    def _drop(self, reason, now):
        """Give up the connection; try again after a doubling back-off."""
        if self.link is not None:
            self.link.close()
        self._closing = self.link
        self.link, self.connected, self.goal = None, False, None
        self.error = reason
        wait = self._retry.failed(now)
        self.log.error(f'{reason} (next try in {wait:.1f} s)')

    def _set_fault(self, reason):
        if not self.fault:
            self.counts['faults'] += 1
        # a protective stop also ends the control script, and one sample can show
        # the second before the first: the more specific reason wins
        if not self.fault or FAULT_RANK.get(reason, 0) > FAULT_RANK.get(self.fault, 0):
            self.fault = reason
            self.log.error(f'fault: {reason}; no motion until ~/reset')
        if self.link is not None and self.connected:
            self.link.send('stop', self.config.stop_deceleration)
        self.goal, self._moved_since_stop = None, False
        # once reset, nothing moves until commanded: an operator clears a fault
        self._commanded_at, self.returning = None, False

    def _poll(self, now) -> bool:
        """Read what came up the link; whether a robot sample not reported before came."""
        cfg = self.config
        for kind, *body in self.link.receive():
            if kind == 'error':
                if self.connected:  # it failed under a running arm: a fault, as a lost link
                    self._set_fault(body[0])
                self._drop(body[0], now)
                return False
            if kind == 'connected':
                self.connected, self.error = True, ''
                self._retry.succeeded()
                self._clock_advanced_at = now + STREAM_START_GRACE_S
                self.log.info(f'connected to {body[0]}')
            elif kind == 'state':
                self._on_state(body[0])
            elif kind == 'deadman':
                self.goal = None
                self.returning = False  # (its own return stopped: it starts again)
                self.counts['deadman_stops'] += 1
                self.counts['deadman_silence_ms'] = 1e3 * body[0]
                self.log.warning(
                    f'no command for {body[0]:.3f} s (deadman_timeout '
                    f'{cfg.deadman_timeout:.3f} s): stopped'
                )
        if not self.connected:
            if not self.link.alive:
                self._drop('the ur_rtde process ended', now)
            elif now - self.link.started_at > cfg.connect_timeout:
                self._drop(
                    f'no answer from {cfg.host} within connect_timeout '
                    f'{cfg.connect_timeout:.1f} s',
                    now,
                )
            return False
        # judged on the child's sample times, so a stall of this node (or of the
        # pipe) is not taken for a stall of the robot
        s = self.state
        if s is None and now <= self._clock_advanced_at and self.link.alive:
            return False  # connected; the first state is on its way
        stale = s is None or s.sent_at - self._clock_advanced_at > cfg.link_timeout
        hung = s is None or now - max(s.sent_at, self._awake_since) > WORKER_TIMEOUT_S
        lost = not self.link.alive or (s is not None and not s.connected)
        if lost or stale or hung:
            self._set_fault(f'link to {cfg.host} lost')
            self._drop(f'link to {cfg.host} lost', now)
            return False
        if s.emergency_stop:  # (the one that outranks: one sample can show both)
            self._set_fault('emergency stop')
        elif s.protective_stop:
            self._set_fault('protective stop')
        elif s.program_running:
            self._script_stopped_at = None
        elif self._script_stopped_at is None:
            self._script_stopped_at = now
        elif now - self._script_stopped_at > SCRIPT_GRACE_S:
            self._set_fault('the control script is not running')
        if s.timestamp == self._published_timestamp:
            return False  # a sample repeated is not fresh
        self._published_timestamp = s.timestamp
        return True

    def _on_state(self, s):
        previous = self.state.timestamp if self.state is not None else None
        if s.timestamp > 0.0 and s.timestamp != previous:
            if previous is not None:
                gap = s.sent_at - self._clock_advanced_at
                self.counts['max_clock_gap_ms'] = max(self.counts['max_clock_gap_ms'], 1e3 * gap)
            self._clock_advanced_at = s.sent_at
        self.state = s

    def _advance(self, now, here, kind='leg'):
        """
        Send the next leg of the move when the current one is half done.

        A UR finishes an asynchronous moveJ even when the link to it is gone,
        so the arm is never sent further than move_horizon seconds of travel
        ahead: that bounds how far it can go on without us. (Re-sending every
        heartbeat instead would restart the move each time: a UR does.)
        """
        goal, speed = self.goal
        cfg = self.config
        reach = speed * cfg.move_horizon
        if self._segment is not None:
            left = np.abs(self._segment - here).max()
            # a leg the robot never started (ur_rtde restarting its script drops
            # commands) is sent again
            ignored = (
                now - self._segment_sent_at > LEG_START_TIMEOUT_S
                and left > 1e-3
                and np.abs(self.state.qd).max() < 1e-3
            )
            if not ignored and (left > 0.5 * reach or np.abs(self._segment - goal).max() < 1e-9):
                return
        self._segment_sent_at = now
        step = goal - here
        scale = min(1.0, reach / max(np.abs(step).max(), 1e-12))
        self._segment = here + step * scale
        self._moved_since_stop = True
        self.link.send(
            kind,
            tuple(self._segment),
            speed,
            cfg.acceleration,
            cfg.deadman_timeout,
            cfg.stop_deceleration,
        )
