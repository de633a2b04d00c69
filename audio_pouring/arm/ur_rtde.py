"""
ur_rtde in a child process, so that nothing it does can freeze the node.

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
"""

from dataclasses import dataclass
import multiprocessing
import select
import signal
import socket
import sys
import threading
import time

from ..core import ur5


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
