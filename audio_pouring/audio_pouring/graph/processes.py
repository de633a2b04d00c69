# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Start the node graph as separate processes, and stop them.

There is no `launch` on a PyPI ROS install, so this small orchestrator does
what a launch file would: start each node as its own process (with the same
`--ros-args` a user would pass) and stop everything it started, also on
errors. graph.monitor's Session watches and drives the graph it started.
`make demo`, the graph tests and the benchmarks use it.
"""

from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from .env import apply_to_this_process
from .env import clean_dead_shm
from .env import restore_this_process
from .env import ros_env
from ..core.contracts import DUMP_STACKS_SIGNAL
from ..nodes.param_specs import NODES
from ..resources import SOURCE_ROOT

NODE_MODULES = {node: f'audio_pouring.nodes.{node}' for node in NODES}
STACK_DUMP_S = 0.5  # s a node that would not stop gets to write its stacks before SIGKILL


def ros_arg(value) -> str:
    """Format a Python value as a `-p name:=value` literal of the right ROS type."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if ('.' in repr(value) or 'e' in repr(value)) else f'{value}.0'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(ros_arg(v) for v in value) + ']'
    return str(value)


def _prepare_node_process():
    """
    Have a node die with the process that started it, and take SIGINT.

    Without the first, a test runner killed mid-test leaves its graph running, and
    the next runs share the CPU with it. SIGINT is how stop_all ends a node, but a
    process started from a background job inherits it ignored (bash ignores SIGINT
    in asynchronous commands without job control), and so did its nodes until their
    own handler was in place: a local CI run's fake_arm_node lost a SIGINT sent
    during its imports, spun on, and was killed 5 s later. At its default, such a
    SIGINT ends the node there (-SIGINT, which stop_all takes as a clean end).
    """
    import ctypes

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


class NodeProcesses:
    """
    Node processes of one isolated ROS graph; a context manager that kills them.

    Their logs go to workdir (a new temporary folder by default). A temporary
    one is removed when the block ends cleanly and kept, with a note on
    stderr, when it ends in an error or a node had to be killed, or always
    with keep_logs.
    """

    def __init__(self, domain_id=None, workdir=None, keep_logs=False, namespace=''):
        """namespace: start every node in it (a Session's monitor joins it)."""
        self.namespace = namespace
        self._remove_workdir = workdir is None and not keep_logs
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix='audio_pouring_graph_'))
        self.env = ros_env(domain_id, self.workdir)
        self.procs = {}
        self.one_shot = set()
        self.killed = False  # a process died without closing its shared memory
        self.hung = False  # a node had to be killed at the end

    def start(
        self, exe, params=None, remaps=None, name=None, one_shot=False, env=None, module=None
    ):
        """
        Start a node; one_shot: it may end by itself (exit 0), e.g. a replay; env: extra.

        module: run that module (`python -m`, from the source tree) in place of
        the package's node exe, e.g. a benchmark's own node.
        """
        name = name or exe
        if one_shot:
            self.one_shot.add(name)
        module = module or NODE_MODULES[exe]
        args = [sys.executable, '-m', module, '--ros-args', '-r', f'__node:={name}']
        if self.namespace:
            args += ['-r', f'__ns:={self.namespace}']
        for k, v in (params or {}).items():
            args += ['-p', f'{k}:={ros_arg(v)}']
        for a, b in (remaps or {}).items():
            args += ['-r', f'{a}:={b}']
        with open(self.workdir / f'{name}.log', 'w') as log:
            self.procs[name] = subprocess.Popen(
                args,
                env={**self.env, **(env or {})},
                cwd=SOURCE_ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=_prepare_node_process,
            )
        return self.procs[name]

    def log(self, name) -> str:
        p = self.workdir / f'{name}.log'
        return p.read_text() if p.exists() else ''

    def _failure(self, what: dict) -> RuntimeError:
        details = '\n'.join(f'--- {n} {why}:\n{self.log(n)[-3000:]}' for n, why in what.items())
        return RuntimeError(f'node processes failed: {sorted(what)}\n{details}')

    def _died(self, name, p) -> bool:
        return p.poll() is not None and not (name in self.one_shot and p.returncode == 0)

    def check_alive(self):
        dead = {n: f'exited {p.returncode}' for n, p in self.procs.items() if self._died(n, p)}
        if dead:
            raise self._failure(dead)

    def reap(self, name, timeout=60.0) -> int:
        """Wait for a node that must end by itself (a refused start-up): its exit code."""
        code = self.procs[name].wait(timeout=timeout)  # (on a timeout, stop_all stops it)
        del self.procs[name]
        self.killed = self.killed or code < 0
        return code

    def kill(self, name, sig=signal.SIGKILL):
        """Kill a node on purpose (a fault test): it is no longer watched."""
        p = self.procs.pop(name)
        p.send_signal(sig)
        p.wait(timeout=10)
        self.killed = True

    def stop_all(self, timeout=5.0) -> dict:
        """
        SIGINT every node, SIGKILL those still running after timeout.

        Returns {name: what went wrong} for each node that had died before it
        was asked to stop, or exited non-zero on SIGINT. A node that had to be
        killed is only reported on stderr: under load, 2 of the ~60 graphs of a
        CI run had a node still in its shutdown after 5 s (it had done its work).
        Before the kill it is asked for its threads' stacks, which land in its
        log, and the logs are kept.
        """
        trouble = {}
        for n, p in self.procs.items():
            if self._died(n, p):
                trouble[n] = f'had exited {p.returncode} before the end'
            elif p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for n, p in self.procs.items():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.send_signal(DUMP_STACKS_SIGNAL)
                try:
                    p.wait(timeout=STACK_DUMP_S)  # (it runs on: faulthandler's dump)
                except subprocess.TimeoutExpired:
                    pass
                p.kill()
                p.wait()
                self.killed = self.hung = True
                print(
                    f'{n} did not stop within {timeout:g} s of SIGINT: killed; the stacks '
                    f'of its threads are at the end of {self.workdir / f"{n}.log"}',
                    file=sys.stderr,
                )
                continue
            # (-SIGINT: the signal came before the node's own handler was in place)
            if p.returncode not in (0, -signal.SIGINT):
                trouble.setdefault(n, f'exited {p.returncode} on SIGINT')
            self.killed = self.killed or p.returncode < 0
        return trouble

    def __enter__(self):
        # the in-process monitor joins the same graph, and leaves it at the end
        self._saved_env = apply_to_this_process(self.env)
        return self

    def __exit__(self, exc_type, *exc):
        trouble = self.stop_all()
        restore_this_process(self._saved_env)
        if self.killed:
            clean_dead_shm()
        keep = exc_type is not None or trouble or self.hung
        if self._remove_workdir and not keep:
            shutil.rmtree(self.workdir, ignore_errors=True)
        elif self._remove_workdir:
            print(f'node logs kept in {self.workdir}', file=sys.stderr)
        if trouble and exc_type is None:
            # a node that crashed after the last check, or on its way out
            raise self._failure(trouble)


def pour_graph(
    procs: NodeProcesses,
    container='glass',
    controller=None,
    mic=None,
    arm=None,
    arm_node='fake_arm_node',
):
    """Start the five nodes of the simulated pour loop; arm_node None: all but the arm."""
    from ..core.control import PourConfig

    start_pose = list(PourConfig().start_pose)
    if arm_node == 'fake_arm_node':
        arm = {'initial_positions': start_pose, **(arm or {})}
    if arm_node:
        procs.start(arm_node, arm)
    procs.start('fake_mic_node', {'container': container, **(mic or {})})
    procs.start('spectrogram_node')
    procs.start('inference_node', {'container': container})
    procs.start(
        'pour_controller_node',
        {'container': container, 'start_pose': start_pose, **(controller or {})},
    )
