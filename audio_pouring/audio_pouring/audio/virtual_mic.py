# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
A PulseAudio virtual microphone: what is played into it, mic_node hears.

A private PulseAudio daemon (its own XDG_RUNTIME_DIR, so a desktop's sound
server is left alone) with a null sink whose monitor is the default source
(the recipe in ../shared/reference/audio-facts.md). Tests and `make bench`
run mic_node on it: a real capture stream through PortAudio, no sound card.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import tempfile
import threading
import time

SINK = 'vsink'
TOOLS = ('pulseaudio', 'pactl', 'parec', 'paplay')


class PulseError(RuntimeError):
    """The virtual source cannot be brought up; the message says what is missing."""


class VirtualSource:
    def __init__(self, rate=44100):
        missing = [t for t in TOOLS if shutil.which(t) is None]
        if missing:
            raise PulseError(
                f'{", ".join(missing)} not found: apt-get install pulseaudio pulseaudio-utils '
                'libasound2-plugins libportaudio2 (make setup does this as root)'
            )
        self.rate = rate
        self.dir = Path(tempfile.mkdtemp(prefix='pulse-'))
        self.dir.chmod(0o700)
        # the runtime dir is all a client needs to find this daemon
        self.env = {**os.environ, 'XDG_RUNTIME_DIR': str(self.dir)}
        for var in ('PULSE_SERVER', 'PULSE_SOURCE', 'PULSE_SINK'):
            self.env.pop(var, None)
        self.daemon = None
        self._keepalive = None
        self._players = []

    def start(self, timeout=15.0) -> 'VirtualSource':
        self.daemon = subprocess.Popen(
            [
                'pulseaudio',
                '--daemonize=no',
                '--exit-idle-time=-1',
                '--disallow-exit',
                '-n',  # no default config: it would suspend the idle sink and stall capture
                # anonymous: a client with another HOME has no cookie to show
                '--load=module-native-protocol-unix auth-anonymous=1',
                '--log-target=stderr',
            ],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=open(self.dir / 'pulseaudio.log', 'w'),
        )
        deadline = time.monotonic() + timeout
        while self._pactl('info', check=False).returncode != 0:
            if self.daemon.poll() is not None or time.monotonic() > deadline:
                log = (self.dir / 'pulseaudio.log').read_text()[-2000:]
                self.close()
                raise PulseError(f'pulseaudio did not come up:\n{log}')
            time.sleep(0.05)
        self._pactl(
            'load-module',
            'module-null-sink',
            f'sink_name={SINK}',
            f'rate={self.rate}',
            'channels=1',
        )
        self._pactl('set-default-source', f'{SINK}.monitor')
        # A fresh daemon delivers nothing to any reader for its first ~2 s, and
        # a reader that joins then loses that audio: keep one reader running and
        # return only once it hears the monitor.
        self._keepalive = subprocess.Popen(
            ['parec', '--latency-msec=5', '-d', f'{SINK}.monitor'],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        flowing = threading.Event()
        threading.Thread(target=self._drain, args=(flowing,), daemon=True).start()
        if not flowing.wait(max(0.1, deadline - time.monotonic())):
            self.close()
            raise PulseError(f'the virtual source delivered no audio within {timeout:.0f} s')
        return self

    def _drain(self, flowing):
        while self._keepalive.stdout.read(4096):
            flowing.set()

    def _pactl(self, *args, check=True):
        return subprocess.run(
            ['pactl', *args], env=self.env, capture_output=True, text=True, check=check, timeout=10
        )

    def play(self, wav_path) -> subprocess.Popen:
        """Start playing a file into the virtual microphone; returns the player."""
        p = subprocess.Popen(
            ['paplay', '-d', SINK, str(wav_path)],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        self._players.append(p)
        return p

    def pause(self, seconds: float) -> None:
        """Freeze the sound server (SIGSTOP) for a while: a stalled audio source."""
        self.daemon.send_signal(signal.SIGSTOP)
        try:
            time.sleep(seconds)
        finally:
            self.daemon.send_signal(signal.SIGCONT)

    def close(self) -> None:
        for p in [*self._players, self._keepalive, self.daemon]:
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
