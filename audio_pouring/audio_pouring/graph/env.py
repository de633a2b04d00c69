# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The environment every ROS process of a test, demo or benchmark gets.

Loopback-only discovery, a private domain and log folder per run, and the
Fast DDS profile config/fastdds_loopback.xml, which announces a new
participant 20 times in its first 2 s, so two fresh processes find each other
in < 1 s instead of ~2.5 s a third of the time (ros2-wheels-facts.md).

User data goes over UDPv4 on 127.0.0.1, not shared memory: there a SIGKILLed
subscriber can black out a writer's delivery to its other readers for about a
second (docs/decisions.md). Discovery keeps what
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST gives it (shared memory + UDPv4, whatever
the XML says), so NodeProcesses cleans the segments a killed process leaves in
/dev/shm (`fastdds shm clean`).
"""

import itertools
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

from ..resources import fastdds_loopback_profile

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
