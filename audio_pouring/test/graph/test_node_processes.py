# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The orchestrator's own care: what a killed node leaves behind on this machine."""

from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from audio_pouring.graph.env import ros_env
from audio_pouring.graph.processes import NodeProcesses
import pytest

SHM = Path('/dev/shm')


def segments():
    # a participant's segment and its lock; the port files are shared by all
    return {p.name for p in SHM.glob('fastrtps_*') if not p.name.startswith('fastrtps_port')}


def segments_of(pid):
    """Return the participant segments a process has mapped, and their locks."""
    # by its own memory map, not by what appeared in /dev/shm meanwhile: another test
    # run on this machine makes and removes segments of its own at the same time
    maps = Path(f'/proc/{pid}/maps').read_text().splitlines()
    mine = {Path(line.split()[-1]).name for line in maps if f'{SHM}/fastrtps_' in line}
    mine = {m for m in mine if not m.startswith('fastrtps_port')}
    return mine | {f'{m}_el' for m in mine}


def test_a_killed_node_leaves_no_shared_memory_behind():
    with NodeProcesses() as procs:
        procs.start('spectrogram_node')
        pid = procs.procs['spectrogram_node'].pid
        deadline = time.monotonic() + 30.0
        while not segments_of(pid):
            assert time.monotonic() < deadline, 'the node made no shared-memory segment'
            procs.check_alive()
            time.sleep(0.05)
        theirs = segments_of(pid)
        procs.kill('spectrogram_node', signal.SIGKILL)
        assert theirs <= segments()  # SIGKILL left them: Fast DDS could not close them
    assert not theirs & segments()


def run_script(script, arg, workdir):
    """Run a node script in a fresh Python with ROS's environment; return its outcome."""
    return subprocess.run([sys.executable, '-c', script, arg], env=ros_env(workdir=workdir),
                          capture_output=True, text=True, timeout=60)


ENDING_NODE = """
import os
import signal
import sys
import time
import rclpy
import rclpy.signals
from rclpy.node import Node
from audio_pouring.nodes.common import run


class Ends(Node):
    def __init__(self):
        super().__init__('ends')
        self.create_timer(0.01, self.tick)

    def tick(self):
        if sys.argv[1] == 'in_shutdown':
            rclpy.try_shutdown()
        elif sys.argv[1] == 'on_sigint':
            # The SIGINT lands before rclpy's own handler has shut the context down
            # (it does that from a thread of its own): here, it never will.
            rclpy.signals.uninstall_signal_handlers()
            try:  # as rclpy's pybind11 take turns the interrupt into its RuntimeError
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)
            except KeyboardInterrupt:
                pass
        raise RuntimeError('a message could not be taken')


run(Ends)
"""


@pytest.mark.parametrize('when, code', [('in_shutdown', 0), ('on_sigint', 0), ('running', 1)])
def test_a_node_that_fails_once_shutdown_began_exits_cleanly_and_not_otherwise(
    tmp_path, when, code
):
    # Under load, a SIGINT landed while rclpy took a message, which raised
    # (ros/joint_state_publisher#117): three nodes in two CI runs exited 1 on it.
    done = run_script(ENDING_NODE, when, tmp_path)
    assert done.returncode == code, done.stderr[-2000:]
    assert 'a message could not be taken' in done.stderr


FAILING_START = """
import sys
from rclpy.node import Node
from audio_pouring.nodes.common import run


class Bad(Node):
    def __init__(self):
        super().__init__('bad')
        raise {'input': ValueError, 'bug': AttributeError}[sys.argv[1]]('the reason')


run(Bad)
"""


@pytest.mark.parametrize('kind, traceback', [('input', False), ('bug', True)])
def test_a_node_that_cannot_start_says_why_in_one_line_and_a_bug_shows_its_traceback(
    tmp_path, kind, traceback
):
    done = run_script(FAILING_START, kind, tmp_path)
    assert done.returncode == 1, done.stderr[-2000:]
    assert ('Traceback' in done.stderr) == traceback, done.stderr[-2000:]
    assert 'the reason' in done.stderr
    assert ('Bad cannot start: ValueError: the reason' in done.stderr) != traceback


HANGING_NODE = """
import time
from rclpy.node import Node
from audio_pouring.nodes.common import run


class Hangs(Node):
    def __init__(self):
        super().__init__('hangs')
        print('up', flush=True)

    def destroy_node(self):
        while True:  # a shutdown that never ends
            time.sleep(0.05)


run(Hangs)
"""


def test_a_node_that_hangs_in_its_shutdown_is_killed_and_its_kept_log_shows_where(capsys):
    with NodeProcesses() as procs:
        log = procs.workdir / 'hangs.log'
        with open(log, 'w') as out:  # started as NodeProcesses.start starts a node
            procs.procs['hangs'] = subprocess.Popen(
                [sys.executable, '-c', HANGING_NODE],
                env=procs.env,
                cwd=Path(__file__).resolve().parents[2],
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 30.0
        while 'up' not in log.read_text():
            assert time.monotonic() < deadline, log.read_text()
            procs.check_alive()
            time.sleep(0.05)
    # reported, not failed; the stack faulthandler wrote before the kill is in the log
    assert 'hangs did not stop within 5 s of SIGINT: killed' in capsys.readouterr().err
    assert 'in destroy_node' in log.read_text(), log.read_text()
    shutil.rmtree(procs.workdir)
