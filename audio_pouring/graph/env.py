"""
The environment every ROS process of a test, demo or benchmark gets.

Loopback-only discovery, a private domain and log folder per run, and the
Fast DDS profile config/fastdds_loopback.xml, which announces a new
participant 20 times in its first 2 s, so two fresh processes find each other
in < 1 s instead of ~2.5 s a third of the time (ros2-wheels-facts.md).

User data goes over UDPv4 on 127.0.0.1 (the profile's default unicast
locator); discovery keeps what ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST gives
it (rmw_fastrtps sets shared memory + UDPv4 for it whatever the XML says).
Why: over shared memory, a SIGKILLed subscriber can black out a writer's
delivery to all its other readers for about a second (about as long as Fast
DDS's SHM port health check waits, healthy_check_timeout_ms: an inference).
Killing fake_mic_node mid-pour with one core kept busy, the controller lost
the arm's joint_states for 969-1004 ms, beginning ~40 ms after the kill, in
2 of 15 runs, and aborted on 'no joint_states', while the arm's own timer
kept ticking (at most 15-18 ms between ticks in those runs); CI saw it once.
With user data on UDP: 0 of 10. A SIGKILLed node still leaves its discovery
segments in /dev/shm; NodeProcesses cleans up after a graph in which a
process was killed (`fastdds shm clean`).
"""

import itertools
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile

from ..resources import fastdds_loopback_profile

# A node's run() dumps its threads' stacks on it; the orchestrator sends it to a node
# that does not stop on SIGINT, before killing it.
DUMP_STACKS_SIGNAL = signal.SIGUSR1

# Each graph of a run gets its own domain: a process left over by one test
# cannot talk to the next one's nodes. 1..230 are valid on any host.
_domains = (1 + (os.getpid() * 7 + k) % 230 for k in itertools.count())


def ros_env(domain_id: int = None, workdir: Path = None) -> dict:
    """Return a copy of os.environ set up for an isolated ROS graph on this machine."""
    workdir = Path(workdir or tempfile.mkdtemp(prefix='audio_pouring_ros_'))
    workdir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)  # whole: the wheels' bootstrap needs LD_LIBRARY_PATH with it
    env.update(
        {
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_DOMAIN_ID': str(domain_id if domain_id is not None else next(_domains)),
            'ROS_LOG_DIR': str(workdir / 'log'),
            'FASTRTPS_DEFAULT_PROFILES_FILE': str(fastdds_loopback_profile()),
            'OPENBLAS_NUM_THREADS': '1',
            'OMP_NUM_THREADS': '1',
            'PYTHONUNBUFFERED': '1',
        }
    )
    return env


def clean_dead_shm() -> str:
    """
    Remove the Fast DDS shared-memory ports and segments of processes that died.

    `fastdds shm clean` removes only those whose owner is gone, so it is safe
    beside live graphs. Returns its report ('' when the tool is not installed).
    """
    tool = Path(sys.executable).with_name('fastdds')
    tool = str(tool) if tool.exists() else shutil.which('fastdds')
    if not tool:
        return ''
    done = subprocess.run(
        [tool, 'shm', 'clean'], capture_output=True, text=True, timeout=60, check=False
    )
    return done.stdout


GRAPH_VARIABLES = (
    'ROS_AUTOMATIC_DISCOVERY_RANGE',
    'ROS_DOMAIN_ID',
    'ROS_LOG_DIR',
    'FASTRTPS_DEFAULT_PROFILES_FILE',
)


def apply_to_this_process(env: dict) -> dict:
    """Join this process to env's graph; return what to restore_this_process with."""
    saved = {k: os.environ.get(k) for k in GRAPH_VARIABLES}
    for k in GRAPH_VARIABLES:
        os.environ[k] = env[k]
    return saved


def restore_this_process(saved: dict) -> None:
    """Put back the variables apply_to_this_process replaced (a graph's logs may be gone)."""
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
