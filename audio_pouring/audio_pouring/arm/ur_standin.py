# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A loopback stand-in for a UR5 controller that the real ur_rtde client drives.

Long because it is three protocol servers and the simulated arm behind them,
which share the controller's register state.

It speaks what ur_rtde 1.6.5 needs of a controller: RTDE on TCP 30004 (the
protocol-2 handshake, output recipes streamed at the frequency the client asks,
input recipes written into the controller's input registers), the dashboard
server on 29999, and the script ports 30001-30003, where the uploaded
`def rtde_control(): ... end` program is not interpreted: its register protocol
is emulated instead (command id in input_int_register_0, 1 = ready / 2 = done
in output_int_register_0, the async progress word in output_int_register_2).
Behind it a simulated UR5 integrates its joints at 500 Hz with limited speed and
acceleration: moveJ (a synchronised trapezoid, replanned without a velocity jump
when a new goal comes in mid-motion), stopJ/stopL/speedStop/servoStop, speedJ.
The TCP pose is the UR5's forward kinematics (no tool offset). Tests can trigger
a protective stop and cut the link (reset, or silent like a pulled cable).

What it does not emulate: URScript itself (only the ids above move the arm;
other commands answer at once and are logged), servoJ/servoL and Cartesian
motion, collisions, joint limits, the 5 s wait before a protective stop can be
unlocked, the primary/secondary/real-time streams on 30001-30003 (nothing is
sent there), and the rule that an input register belongs to one RTDE client.
During a link drop the arm keeps executing what it was told, as a real one does.

In-process use: the ur_rtde constructors hold the GIL while they connect, so a
stand-in serving from threads of the client's own process never answers the
handshake and the constructor hangs (observed with ur_rtde 1.6.5). A client in
this process needs `URStandInProcess`, the same API in a child process ('spawn':
forking a process that runs ur_rtde's threads is unsafe). `URStandIn` itself
serves raw-socket clients in-process, and is what the CLI runs:
`python -m audio_pouring.arm.ur_standin --host 127.0.0.2` serves until SIGINT.

Observed beyond the reference notes: ur_rtde ends every recipe's name list with
a comma; the RTDE start answer must precede the first data packet or the client
gives up ("Failed to start RTDE data synchronization"); RTDEIOInterface pauses a
connection that has no outputs and waits for the answer; the control client
sends 23 input recipes; a running script also needs bit 1 (program running) of
robot_status_bits, which isProgramRunning() reads; RTDEControlInterface reconnects
by itself from its receive thread when it finds the link up again.
"""

import argparse
import math
import multiprocessing
import os
import re
import signal
import socket
import struct
import threading
import time
from typing import NamedTuple

import numpy as np

from ..core import ur5

# 5.x makes the client stream at 500 Hz; 5.11 > 5.5 makes it check remote control.
CONTROLLER_VERSION = (5, 11, 1, 108318)
SIM_RATE = 500.0
PROTECTIVE_STOP_DECELERATION = 20.0  # rad/s^2, harder than any commanded stop
NORMAL, PROTECTIVE_STOP = 1, 3  # safety_mode
MOVEJ, SPEEDJ, SPEED_STOP, SERVO_STOP, STOPL, STOPJ, STOP_SCRIPT = 1, 9, 15, 16, 33, 34, 255
STOPS = (SPEED_STOP, SERVO_STOP, STOPL, STOPJ)
# The control script answers these at once and keeps reading: the client never waits.
REALTIME_IDS = frozenset({6, 9, 10, 11, 24, 25, 26, 27, 38, 58})
_SAFETY_BITS = {NORMAL: 1 << 0, PROTECTIVE_STOP: 1 << 2 | 1 << 10}  # + stopped due to safety
# ur_rtde's ports are fixed, so a stand-in is told apart by its address: each process
# (a test run) takes its own 127.a.b.0/24 (Linux routes all of 127/8 to loopback), so
# two test runs on one machine (make test beside colcon test) do not collide.
_LOOPBACK_NET = f'127.{1 + os.getpid() % 250}.{1 + os.getpid() // 250 % 250}'


class TookEffect(NamedTuple):
    """When an injected fault took effect, by the controller's clocks."""

    timestamp: float  # RTDE's timestamp (controller time), s
    system_time: float  # time.time(): the clock DDS source timestamps are on


def loopback_host(n: int) -> str:
    """Return this process's loopback address n (1..254): one per stand-in it starts."""
    if not 1 <= n <= 254:
        raise ValueError(f'loopback host {n} is outside 1..254')
    return f'{_LOOPBACK_NET}.{n}'


_FORMATS = {'VECTOR6D': ('d', 6), 'VECTOR3D': ('d', 3), 'VECTOR6INT32': ('i', 6),
            'DOUBLE': ('d', 1), 'UINT64': ('Q', 1),
            'UINT32': ('I', 1), 'INT32': ('i', 1), 'UINT8': ('B', 1), 'BOOL': ('?', 1)}
# Field types from the UR RTDE guide; any other name is a DOUBLE.
_TYPES = {name: kind for kind, names in {
    'VECTOR6D': 'target_q target_qd target_qdd target_current target_moment actual_q actual_qd '
                'actual_current actual_current_window joint_control_output actual_TCP_pose '
                'actual_TCP_speed actual_TCP_force target_TCP_pose target_TCP_speed '
                'joint_temperatures actual_joint_voltage joint_position_deviation_ratio '
                'ft_raw_wrench payload_inertia actual_current_as_torque external_force_torque',
    'VECTOR3D': 'actual_tool_accelerometer elbow_position elbow_velocity payload_cog',
    'VECTOR6INT32': 'joint_mode',
    'UINT64': 'actual_digital_input_bits actual_digital_output_bits',
    'INT32': 'robot_mode safety_mode safety_status tool_output_voltage',
    'UINT32': 'runtime_state robot_status_bits safety_status_bits analog_io_types tool_mode '
              'tool_analog_input_types output_bit_registers0_to_31 output_bit_registers32_to_63 '
              'input_bit_registers0_to_31 input_bit_registers32_to_63 speed_slider_mask '
              'script_control_line euromap67_input_bits euromap67_output_bits',
    'UINT8': 'tool_output_mode tool_digital_output0_mode tool_digital_output1_mode '
             'standard_digital_output standard_digital_output_mask configurable_digital_output '
             'configurable_digital_output_mask tool_digital_output tool_digital_output_mask '
             'standard_analog_output_mask standard_analog_output_type',
}.items() for name in names.split()}
_REGISTER = re.compile(r'(?:input|output)_(int|double|bit)_register_\d+')
_PROGRAM = re.compile(r'^def \w+\(\):.*?^end\b', re.M | re.S)  # nested blocks are indented

_DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
_DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
_DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def rtde_type(name):
    """Return the RTDE type name of an input or output field."""
    register = _REGISTER.fullmatch(name)
    if register:
        return {'int': 'INT32', 'double': 'DOUBLE', 'bit': 'BOOL'}[register.group(1)]
    return _TYPES.get(name, 'DOUBLE')


def ur5_tcp_pose(q):
    """Return the UR5 flange pose (x, y, z, rx, ry, rz) in the base frame for joints q."""
    t = np.eye(4)
    for qi, d, a, alpha in zip(q, _DH_D, _DH_A, _DH_ALPHA):
        ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(alpha), math.sin(alpha)
        t = t @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                          [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])
    r = t[:3, :3]
    angle = math.acos(min(1.0, max(-1.0, (np.trace(r) - 1.0) / 2.0)))
    if angle < 1e-9:
        return (*t[:3, 3], 0.0, 0.0, 0.0)
    if angle > math.pi - 1e-6:  # the skew part vanishes: take the axis from the diagonal
        k = int(np.argmax(np.diag(r)))
        axis = r[:, k] + np.eye(3)[k]
    else:
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return (*t[:3, 3], *(angle * axis / np.linalg.norm(axis)))


def _thread(target, *args):
    thread = threading.Thread(target=target, args=args, daemon=True,
                              name=f'ur-standin-{target.__name__.strip("_")}')
    thread.start()
    return thread


class _Recipe:
    """An RTDE recipe: its id, field names, types and wire format."""

    def __init__(self, rid, text):
        names = [n for n in text.split(',') if n]  # ur_rtde ends its lists with a comma
        self.rid = rid
        self.types = [rtde_type(n) for n in names]
        self.fields = [(n, _FORMATS[t][1]) for n, t in zip(names, self.types)]
        self.struct = struct.Struct('>' + ''.join(_FORMATS[t][0] * _FORMATS[t][1]
                                                  for t in self.types))
        self.zeros = {n: (False if t == 'BOOL' else 0) if c == 1 else (0,) * c
                      for (n, c), t in zip(self.fields, self.types)}

    def setup_reply(self):
        return bytes([self.rid]) + ','.join(self.types).encode()

    def pack(self, state):
        flat = []
        for name, count in self.fields:
            value = state.get(name, self.zeros[name])
            if count > 1:
                flat.extend(value)
            else:
                flat.append(value)
        return bytes([self.rid]) + self.struct.pack(*flat)

    def unpack(self, data):
        flat, values, i = self.struct.unpack_from(data), {}, 0
        for name, count in self.fields:
            values[name] = flat[i] if count == 1 else flat[i:i + count]
            i += count
        return values


class _Conn:
    """One accepted client socket and the threads that serve it."""

    def __init__(self, sock):
        self.sock = sock
        self.alive = True
        self.write_lock = threading.Lock()
        self.reader = self.streamer = self.output = None
        self.streaming = False
        self.inputs = {}

    def send(self, data):
        with self.write_lock:
            self.sock.sendall(data)

    def kill(self):
        # The shutdown sends a FIN now and wakes the reader, which closes the socket
        # (only its own thread may: a closed fd can be reused); linger 0 makes that an RST.
        self.alive = False
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class URStandIn:
    """
    A simulated UR5 controller serving ur_rtde on its own loopback address.

    All state lives under one lock; the simulation thread publishes a snapshot of
    the RTDE outputs after every step, which the per-client streamers pack.
    """

    def __init__(
        self, host='127.0.0.1', q0=ur5.HOME, max_speed=ur5.MAX_SPEED[0], max_acceleration=15.0
    ):
        self.host = host
        self.max_speed = float(max_speed)
        self.max_acceleration = float(max_acceleration)
        self.commands = []
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._q, self._qd, self._qdd = np.array(q0, dtype=float), np.zeros(6), np.zeros(6)
        self._pose = ur5_tcp_pose(self._q)
        self._mode = 'idle'  # or 'move', 'stop', 'speed'
        self._goal = self._vlim = self._alim = self._target_qd = self._qd
        self._accel = self._decel = self._t = 0.0
        self._safety = NORMAL
        self._running = self._busy = self._handled = self._async = False  # the control script
        self._op = self._writes = 0
        self._inputs, self._out_int = {}, {0: 0, 2: 0}
        self._link = 'up'
        self._listeners, self._conns, self._sim = [], set(), None
        self._conn_lock = threading.Lock()
        self._publish()

    def start(self):
        """Bind every port, then serve and simulate in daemon threads."""
        self._listen()
        self._sim = _thread(self._simulate)
        return self

    def close(self):
        """Stop all threads and close all sockets; safe to call twice."""
        self._stop.set()
        self._hang_up()
        if self._sim is not None:
            self._sim.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def q(self):
        with self._lock:
            return self._q.copy()

    @property
    def qd(self):
        with self._lock:
            return self._qd.copy()

    @property
    def moving(self):
        with self._lock:
            return self._mode != 'idle'

    def protective_stop(self) -> TookEffect:
        """
        Halt at 20 rad/s^2, raise the protective-stop status, kill the control script.

        Every state stamped after the TookEffect's timestamp says so.
        """
        with self._lock:
            self._safety = PROTECTIVE_STOP
            self._stop_program(PROTECTIVE_STOP_DECELERATION)
            self._publish()
            return TookEffect(self._t, time.time())

    def unlock_protective_stop(self):
        """Clear the protective stop; moving again takes a new upload of the script."""
        with self._lock:
            self._safety = NORMAL
            self._publish()

    def drop_link(self, mode='reset') -> TookEffect:
        """
        Cut every client off.

        'reset' resets every client socket and refuses connections until
        restore_link(); 'silent' keeps them open but sends nothing and ignores input.
        No state stamped after the TookEffect's timestamp is sent.
        """
        if mode not in ('reset', 'silent'):
            raise ValueError(f'unknown link drop mode {mode!r}')
        with self._lock:
            self._link = mode
            dropped = TookEffect(self._t, time.time())
        if mode == 'reset':
            self._hang_up()
        return dropped

    def restore_link(self):
        """Listen and talk again after drop_link()."""
        if not self._listeners and not self._stop.is_set():
            self._listen()
        self._link = 'up'

    # Networking: a thread per listener, per client and per RTDE stream.

    def _listen(self):
        handlers = {ur5.RTDE_PORT: self._serve_rtde, ur5.DASHBOARD_PORT: self._serve_dashboard}
        handlers.update(dict.fromkeys(ur5.SCRIPT_PORTS, self._serve_script))
        socks = []
        try:
            for port in handlers:
                socks.append(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
                socks[-1].setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                socks[-1].bind((self.host, port))
                socks[-1].listen(8)
        except OSError:
            for sock in socks:
                sock.close()
            raise
        self._listeners = [(sock, _thread(self._accept, sock, handler))
                           for sock, handler in zip(socks, handlers.values())]

    def _hang_up(self):
        # Resets first, joins after: a client sees the reset before any thread has to run.
        listeners, self._listeners = self._listeners, []
        for sock, _ in listeners:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # wakes accept() at once on Linux
            except OSError:
                pass
        self._kill_conns(join=False)
        for sock, thread in listeners:
            thread.join()
            sock.close()
        self._kill_conns(join=True)  # also any client accepted in the meantime

    def _accept(self, lsock, handler):
        while not self._stop.is_set():
            try:
                sock, _ = lsock.accept()
            except OSError:
                return
            sock.settimeout(0.5)  # bounds a send to a client that stopped reading
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn = _Conn(sock)
            with self._conn_lock:  # finished clients stay until here, so close() can join them
                self._conns = {c for c in self._conns if c.reader.is_alive()}
                self._conns.add(conn)
                conn.reader = _thread(self._serve, conn, handler)

    def _kill_conns(self, join):
        with self._conn_lock:
            conns = list(self._conns)
        for conn in conns:
            conn.kill()
        for conn in conns if join else ():
            conn.reader.join()

    def _serve(self, conn, handler):
        try:
            handler(conn)
        except (OSError, ValueError, struct.error):  # a lost link or garbage: drop the client
            pass
        finally:
            conn.alive = False
            if conn.streamer is not None:
                conn.streamer.join()
            conn.sock.close()

    def _chunks(self, conn):
        while conn.alive and not self._stop.is_set():
            try:
                data = conn.sock.recv(65536)
            except socket.timeout:
                continue
            if not data:
                return
            if self._link == 'up':
                yield data

    def _serve_rtde(self, conn):
        buf = b''
        for data in self._chunks(conn):
            buf += data
            while len(buf) >= 3:
                size, cmd = struct.unpack_from('>HB', buf)
                if size < 3:
                    return
                if len(buf) < size:
                    break
                payload, buf = buf[3:size], buf[size:]
                reply = self._rtde_reply(conn, chr(cmd), payload)
                if reply is not None:
                    conn.send(struct.pack('>HB', len(reply) + 3, cmd) + reply)

    def _rtde_reply(self, conn, cmd, payload):
        if cmd == 'V':
            return b'\x01'
        if cmd == 'v':
            return struct.pack('>4I', *CONTROLLER_VERSION)
        if cmd == 'O':
            (frequency,) = struct.unpack_from('>d', payload)
            conn.period = 1.0 / min(max(frequency, 1.0), SIM_RATE)
            conn.output = _Recipe(1, payload[8:].decode())
            return conn.output.setup_reply()
        if cmd == 'I':
            recipe = _Recipe(len(conn.inputs) + 1, payload.decode())
            conn.inputs[recipe.rid] = recipe
            return recipe.setup_reply()
        if cmd in 'SP':
            with conn.write_lock:  # the answer must go out before the first data packet
                conn.sock.sendall(struct.pack('>HBB', 4, ord(cmd), 1))
                conn.streaming = cmd == 'S' and conn.output is not None
            if conn.streaming and conn.streamer is None:
                conn.streamer = _thread(self._stream, conn)
        elif cmd == 'U' and payload and payload[0] in conn.inputs:
            values = conn.inputs[payload[0]].unpack(payload[1:])
            with self._lock:
                self._inputs.update(values)
                self._script_step(fresh='input_int_register_0' in values)
                self._publish()
        return None

    def _stream(self, conn):
        deadline = time.monotonic()
        while conn.alive:
            deadline += conn.period
            if self._stop.wait(max(0.0, deadline - time.monotonic())):
                return
            deadline = max(deadline, time.monotonic() - conn.period)  # late: skip, no burst
            state = self._snapshot  # before the link's check: none from after a drop is sent
            if conn.streaming and self._link == 'up':
                packet = conn.output.pack(state)
                try:
                    conn.send(struct.pack('>HB', len(packet) + 3, ord('U')) + packet)
                except OSError:
                    conn.kill()
                    return

    def _serve_dashboard(self, conn):
        if self._link == 'up':
            conn.send(b'Connected: Universal Robots Dashboard Server\n')
        buf = b''
        for data in self._chunks(conn):
            *lines, buf = (buf + data).split(b'\n')
            for line in lines:
                reply = self._dashboard_reply(line.decode(errors='replace').strip())
                conn.send(reply.encode() + b'\n')
                if reply == 'Disconnected':
                    return

    def _dashboard_reply(self, line):
        cmd = line.lower()
        if cmd == 'unlock protective stop':
            self.unlock_protective_stop()
            return 'Protective stop releasing'
        with self._lock:
            if cmd == 'stop':  # the client throws unless the answer says 'Stopped'
                self._stop_program(self.max_acceleration)
                return 'Stopped'
            safety = 'NORMAL' if self._safety == NORMAL else 'PROTECTIVE_STOP'
            running = self._running
        if cmd.startswith('popup'):
            return 'showing popup'
        return {
            'polyscopeversion': 'URSoftware {}.{}.{}.{} (Mar 22 2021)'.format(*CONTROLLER_VERSION),
            'get serial number': '20185500000', 'get robot model': 'UR5',
            'is in remote control': 'true', 'robotmode': 'Robotmode: RUNNING',
            'safetymode': f'Safetymode: {safety}', 'safetystatus': f'Safetystatus: {safety}',
            'programstate': ('PLAYING' if running else 'STOPPED') + ' rtde_control',
            'running': f'Program running: {str(running).lower()}',
            'close popup': 'closing popup', 'close safety popup': 'closing safety popup',
            'power on': 'Powering on', 'brake release': 'Brake releasing', 'quit': 'Disconnected',
        }.get(cmd, f"could not understand: '{line}'")

    def _serve_script(self, conn):
        text = ''
        for data in self._chunks(conn):
            text += data.decode(errors='replace')
            while program := _PROGRAM.search(text):
                text = text[program.end():]
                self._start_program()

    # The control script's register protocol.

    def _start_program(self):
        with self._lock:
            if self._safety != NORMAL:  # a real controller refuses to play here
                return
            self._running, self._busy = True, False
            # A command left in the register by the previous program must not run again.
            self._handled = self._inputs.get('input_int_register_0', 0) != 0
            self._script_step(fresh=False)
            self._publish()

    def _stop_program(self, deceleration):
        self._running = self._busy = False
        self._begin_stop(deceleration)

    def _script_step(self, fresh):
        if not self._running:
            return
        if self._busy:
            if self._mode != 'idle':
                return
            self._busy, self._out_int[0] = False, 2
        cmd = self._inputs.get('input_int_register_0', 0)
        if cmd == 0:
            self._out_int[0], self._handled = 1, False
        elif self._out_int[0] == 1 and (fresh if cmd in REALTIME_IDS else not self._handled):
            self._handled = cmd not in REALTIME_IDS
            self._execute(cmd)

    def _execute(self, cmd):
        d = [self._inputs.get(f'input_double_register_{i}', 0.0) for i in range(8)]
        # Only these recipes carry the flag; the others leave a stale value in its register.
        flag = self._inputs.get('input_int_register_1')
        asynchronous = cmd in (MOVEJ, STOPL, STOPJ) and flag == 1
        args = {MOVEJ: (tuple(d[:6]), d[6], d[7], asynchronous),
                SPEEDJ: (tuple(d[:6]), d[6], d[7]),
                STOPL: (d[0], asynchronous), STOPJ: (d[0], asynchronous)}.get(cmd)
        if args is None:
            args = (d[0],) if cmd in STOPS else ()
        self.commands.append((time.monotonic(), cmd, args))
        if cmd in (MOVEJ, SPEEDJ, *STOPS):
            self._end_async()
        if cmd == MOVEJ:
            self._begin_move(np.array(d[:6]), d[6], d[7])
            if asynchronous:
                self._op, self._async = (self._op + 1) % 128, True
                self._write_progress(0)
        elif cmd == SPEEDJ:
            self._target_qd = np.clip(d[:6], -self.max_speed, self.max_speed)
            self._accel, self._mode = self._clamp_acceleration(d[6]), 'speed'
        elif cmd in STOPS:
            self._begin_stop(self._clamp_acceleration(d[0]))
        elif cmd == STOP_SCRIPT:
            self._stop_program(self.max_acceleration)
        if cmd not in REALTIME_IDS and cmd != STOP_SCRIPT:
            self._busy = cmd in (MOVEJ, *STOPS) and not asynchronous
            self._out_int[0] = 0 if self._busy else 2

    def _write_progress(self, progress):
        self._writes = (self._writes + 1) % 128
        self._out_int[2] = (self._writes * 65536 + self._op * 16777216
                            + (progress + 32768 if progress >= 0 else 0))

    def _end_async(self):
        if self._async:
            self._async = False
            self._write_progress(-1)

    # The simulated arm.

    def _clamp_acceleration(self, a):
        return min(max(a, 1e-3), self.max_acceleration)

    def _begin_move(self, goal, speed, acceleration):
        v = min(max(speed, 1e-3), self.max_speed)
        a = self._clamp_acceleration(acceleration)
        # A joint's share of the motion counts its stopping distance, so that a
        # replanned joint still moving the wrong way is not left crawling back.
        reach = np.maximum(np.abs(goal - self._q), self._qd ** 2 / (2.0 * a))
        share = reach / reach.max() if reach.max() > 0 else reach
        self._goal, self._vlim, self._alim, self._decel = goal, v * share, a * share, a
        self._mode = 'move'

    def _begin_stop(self, deceleration):
        peak = np.abs(self._qd).max()
        # Scaled per joint so that all joints stop together on the current path.
        self._alim = deceleration * np.abs(self._qd) / peak if peak else self._qd
        self._mode = 'stop' if peak else 'idle'

    def _step(self, dt):
        qd, q = self._qd, self._q
        if self._mode == 'move':
            e = self._goal - q
            # The speed from which braking at alim, a step at a time, stops on the goal.
            steps = np.sqrt(0.25 + 2.0 * np.abs(e) / np.maximum(self._alim * dt * dt, 1e-300))
            target = np.sign(e) * np.minimum(self._vlim, (steps - 0.5) * self._alim * dt)
            speeding_up = (target * qd >= 0) & (np.abs(target) > np.abs(qd))
            limit = np.where(speeding_up, self._alim, self._decel) * dt
            new = qd + np.clip(target - qd, -limit, limit)
            # Less than a step from the goal at a crawl: land on it, at rest the step after.
            arrive = (np.abs(e) <= np.abs(new) * dt + 1e-12) & (np.abs(new) <= limit + 1e-12)
            new = np.where(arrive, e / dt, new)
            q = np.where(arrive, self._goal, q + new * dt)
            if arrive.all() and not new.any():
                self._mode = 'idle'
        elif self._mode == 'speed':
            new = qd + np.clip(self._target_qd - qd, -self._accel * dt, self._accel * dt)
            q = q + new * dt
        elif self._mode == 'stop':
            new = qd - np.sign(qd) * np.minimum(np.abs(qd), self._alim * dt)
            q = q + new * dt
            if not new.any():
                self._mode = 'idle'
        else:
            new = np.zeros(6)
        self._qdd, self._qd, self._t = (new - qd) / dt, new, self._t + dt
        if not np.array_equal(q, self._q):
            self._q, self._pose = q, ur5_tcp_pose(q)
        if self._mode == 'idle':
            self._end_async()
        self._script_step(fresh=False)

    def _simulate(self):
        dt = 1.0 / SIM_RATE
        deadline = time.monotonic()
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            with self._lock:
                now = time.monotonic()
                # Starved for longer, the simulated time falls behind rather than jump.
                deadline = max(deadline, now - 10 * dt)
                while deadline <= now:
                    self._step(dt)
                    deadline += dt
                self._publish()

    def _publish(self):
        running, safety = self._running, self._safety
        state = dict(self._inputs)
        state.update({
            'timestamp': self._t, 'actual_q': tuple(self._q), 'actual_qd': tuple(self._qd),
            'target_q': tuple(self._q), 'target_qd': tuple(self._qd),
            'target_qdd': tuple(self._qdd), 'actual_TCP_pose': self._pose,
            'target_TCP_pose': self._pose, 'robot_mode': 7, 'joint_mode': (253,) * 6,
            'safety_mode': safety, 'safety_status': safety,
            'safety_status_bits': _SAFETY_BITS[safety], 'runtime_state': 2 if running else 1,
            'robot_status_bits': 3 if running else 1,  # power on, program running
            'speed_scaling': 1.0, 'target_speed_fraction': 1.0,
            'actual_main_voltage': 48.0, 'actual_robot_voltage': 48.0,
        })
        state.update((f'output_int_register_{i}', v) for i, v in self._out_int.items())
        self._snapshot = state  # one reference swap: streamers read it without the lock


_PROXIED = frozenset({'q', 'qd', 'moving', 'commands', 'protective_stop',
                      'unlock_protective_stop', 'drop_link', 'restore_link'})


def _serve_child(pipe, kwargs):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        # A real controller is a real-time machine: ahead of the client's processes
        # (before any thread starts, so they all inherit it). Needs root; else as is.
        os.nice(-10)
    except PermissionError:
        pass
    try:
        standin = URStandIn(**kwargs).start()
    except OSError as e:
        pipe.send((False, repr(e)))
        return
    with standin:
        pipe.send((True, None))
        while True:
            try:
                name, args = pipe.recv()
            except EOFError:  # the parent is gone
                return
            if name not in _PROXIED:  # 'close'
                break
            try:
                value = getattr(standin, name)
                value = value(*args) if callable(value) else value
                pipe.send((True, list(value) if name == 'commands' else value))  # a snapshot
            except Exception as e:  # the parent raises it
                pipe.send((False, repr(e)))
    pipe.send((True, None))


class URStandInProcess:
    """
    A URStandIn in a child process, with the same API.

    For a ur_rtde client in this process. The child exits when the pipe closes,
    so it cannot outlive its parent.
    """

    def __init__(
        self, host='127.0.0.1', q0=ur5.HOME, max_speed=ur5.MAX_SPEED[0], max_acceleration=15.0
    ):
        self.host = host
        self._kwargs = {'host': host, 'q0': tuple(q0), 'max_speed': max_speed,
                        'max_acceleration': max_acceleration}
        self._proc = self._pipe = None
        self._lock = threading.Lock()

    def start(self):
        """Spawn the child and wait until it has bound its ports."""
        ctx = multiprocessing.get_context('spawn')
        self._pipe, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve_child, args=(child, self._kwargs), daemon=True)
        self._proc.start()
        child.close()
        try:
            self._reply()
        except (RuntimeError, TimeoutError):
            self.close()
            raise
        return self

    def close(self):
        """Stop the child and wait for it; safe to call twice."""
        if self._proc is None:
            return
        try:
            self._call('close')
        except (OSError, EOFError, RuntimeError, TimeoutError):
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._pipe.close()
        self._proc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    q = property(lambda self: self._call('q'), doc='Joint positions, rad (a copy).')
    qd = property(lambda self: self._call('qd'), doc='Joint velocities, rad/s (a copy).')
    moving = property(lambda self: self._call('moving'), doc='Whether the arm moves.')
    commands = property(lambda self: self._call('commands'), doc='The command log (a copy).')

    def protective_stop(self) -> TookEffect:
        return self._call('protective_stop')

    def unlock_protective_stop(self):
        self._call('unlock_protective_stop')

    def drop_link(self, mode='reset') -> TookEffect:
        return self._call('drop_link', mode)

    def restore_link(self):
        self._call('restore_link')

    def _reply(self, timeout=30.0):
        if not self._pipe.poll(timeout):
            raise TimeoutError(f'UR stand-in on {self.host} did not answer')
        ok, value = self._pipe.recv()
        if not ok:
            raise RuntimeError(f'UR stand-in on {self.host}: {value}')
        return value

    def _call(self, name, *args):
        with self._lock:
            self._pipe.send((name, args))
            return self._reply()


def main(argv=None):
    """Serve a stand-in until SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(
        description='Loopback UR5 controller for ur_rtde.',
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument('--host', default='127.0.0.1', help='address to bind every port on')
    args = parser.parse_args(argv)
    # Blocked before any thread starts, so that only sigwait() below receives them.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    with URStandIn(host=args.host).start():
        print(f'UR stand-in serving on {args.host}', flush=True)
        signal.sigwait({signal.SIGINT, signal.SIGTERM})


if __name__ == '__main__':
    main()
