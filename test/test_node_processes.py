"""The orchestrator's own care: what a killed node leaves behind on this machine."""

from pathlib import Path
import signal
import time

from audio_pouring.orchestrate import NodeProcesses

SHM = Path('/dev/shm')


def segments():
    # a participant's segment and its lock; the port files are shared by all
    return {p.name for p in SHM.glob('fastrtps_*') if not p.name.startswith('fastrtps_port')}


def test_a_killed_node_leaves_no_shared_memory_behind():
    before = segments()
    with NodeProcesses() as procs:
        procs.start('spectrogram_node')
        deadline = time.monotonic() + 30.0
        while not segments() - before:
            assert time.monotonic() < deadline, 'the node made no shared-memory segment'
            procs.check_alive()
            time.sleep(0.05)
        theirs = segments() - before
        procs.kill('spectrogram_node', signal.SIGKILL)
        assert theirs <= segments()  # SIGKILL left them: Fast DDS could not close them
    assert not theirs & segments()
