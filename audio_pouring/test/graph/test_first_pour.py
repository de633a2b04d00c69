# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The README's "A first real pour", followed against the UR stand-in and a virtual microphone.

Steps 4, 5 and 7 as a user takes them: the container measured into a
containers file of one's own, `audio-pouring estimate` on a recording of a
pour at the microphone's place, then the nodes and parameters of launch/pour_robot.launch.py
(read by tools.launch_nodes: there is no `launch` here), a target, `start`.
The recording is a real pour from Sound of Water, played into a PulseAudio
virtual source that mic_node captures; the arm is the UR stand-in driven
through ur_rtde. A recording cannot react to the arm, so the stop is judged
on the recording's weak label, as the stop replay judges it.
"""

import csv
import itertools
import os
from pathlib import Path

from audio_pouring.arm.ur_standin import loopback_host
from audio_pouring.arm.ur_standin import URStandInProcess
from audio_pouring.audio.virtual_mic import VirtualSource
from audio_pouring.cli import main as cli
from audio_pouring.core.contracts import ARM_READY
from audio_pouring.core.control import PourConfig
from audio_pouring.graph.monitor import Record
from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
from audio_pouring.learn import sow
from audio_pouring.resources import real_model_path
import numpy as np
import pytest
from std_srvs.srv import Trigger
from tools.launch_nodes import nodes

ROOT = Path(__file__).resolve().parents[2]
SOW_TRAIN = ROOT.parents[1] / 'shared' / 'data' / 'sow_train'  # beside the repository
# a 9 s pour into a 100 mm glass that opens with sound (no lead silence)
CLIP = 'VID_20240411_230156_3.8_13.0'
START = PourConfig().start_pose
# the Python stand-in and the test process share two cores with five nodes: the
# same allowances as test_ur5_arm's (a real UR keeps its clock far steadier)
SLOW_HOST = {'ur5_arm_node': {'link_timeout': 0.3},
             'pour_controller_node': {'joint_state_timeout': 0.5}}

pytestmark = pytest.mark.skipif(
    not (SOW_TRAIN / 'clips.csv').is_file() and not os.environ.get('CI'),
    reason=f'{SOW_TRAIN} is not here (no ../shared beside the checkout)',
)


def _silent_before(audio, rate, level=1e-3):
    """Return the index of the first 10 ms block louder than level (rms): the pour's onset."""
    n = rate // 100
    rms = np.sqrt(np.mean(audio[: len(audio) // n * n].reshape(-1, n) ** 2, axis=1))
    return int(np.argmax(rms > level)) * n


def test_a_first_pour_as_the_readme_takes_it(tmp_path):
    import soundfile as sf

    clip = next(c for c in sow.load_clips(SOW_TRAIN) if c.item == CLIP)
    audio, rate = clip.audio()
    wav = tmp_path / 'pour.wav'
    sf.write(wav, audio, rate, subtype='PCM_16')

    # step 4: the container measured into a containers file of one's own
    own = tmp_path / 'my_containers.yaml'
    (bottom, r0), (height, r1) = clip.as_container().profile
    own.write_text(
        f'containers:\n  my_glass:\n    profile: [[{bottom}, {r0}], [{height}, {r1}]]\n'
    )

    # step 5: the recording, read as the robot will read it: H_a falls while it pours
    table = tmp_path / 'pour.csv'
    assert cli([
        'estimate', str(wav), '--csv', str(table), '--model', str(real_model_path()),
        '--tracker-weight', '0.75', '--containers-file', str(own), '--container', 'my_glass',
    ]) == 0
    with table.open() as f:
        rows = list(csv.DictReader(f))
    heard = np.array([float(r['air_column_mm'] or 'nan') for r in rows])
    assert np.isfinite(heard).mean() > 0.8
    first, last = np.nanmedian(heard[:100]), np.nanmedian(heard[-100:])
    assert first - last > 0.5 * 1e3 * clip.height_m, (first, last)
    target = round(0.5 * clip.height_m, 3)

    # step 7: the launch file's nodes, with the README's arguments
    hosts = (loopback_host(i) for i in itertools.count(60))
    with VirtualSource(44100) as source, URStandInProcess(next(hosts), q0=START) as arm:
        arm.start()
        launched = nodes(ROOT / 'launch' / 'pour_robot.launch.py', {
            'robot_ip': arm.host, 'device': 'pulse', 'containers_file': str(own),
            'container': 'my_glass', 'target_air_column': str(target),
        })
        ours = [n for n in launched if n.package == 'audio_pouring']  # (and tf2_ros's)
        assert [n.executable for n in ours] == [
            'mic_node', 'spectrogram_node', 'inference_node', 'ur5_arm_node',
            'pour_controller_node',
        ]
        with NodeProcesses() as procs:
            for n in ours:
                env = {'XDG_RUNTIME_DIR': source.env['XDG_RUNTIME_DIR']}
                params = {**n.parameters, **SLOW_HOST.get(n.executable, {})}
                procs.start(n.executable, params, n.remappings or None, env=env)
            with Session(procs) as s:
                m = s.node
                s.wait_connected(120.0)
                s.spin_until(lambda: m.arm_states and m.arm_states[-1][1] == ARM_READY, 60.0,
                             'the arm')
                m.record = rec = Record(target)
                s.spin_until(lambda: s.call(m.start_client, Trigger.Request()).success, 30.0,
                             'a start')
                player = source.play(wav)
                s.spin_until(lambda: rec.final_state.startswith(('DONE', 'ABORTED')),
                             clip.duration_s + 30.0, 'the pour to end')
                s.spin_until(lambda: player.poll() is not None, 30.0, 'the playback')
                s.spin_until(lambda: np.abs(np.array(arm.q) - START).max() < 0.02, 30.0,
                             'the arm back upright')
                procs.check_alive()

    assert rec.final_state.startswith('DONE'), rec.states
    # the recording's own clock: its first loud block as the monitor received it
    sound = [t - len(x) / r for t, x, r in rec.audio if np.sqrt(np.mean(x ** 2)) > 1e-3]
    assert sound, 'the virtual microphone carried no pour'
    onset = _silent_before(audio, rate) / rate
    stop_s = rec.stop_src - (sound[0] - onset)
    landed = float(clip.air_column_m(stop_s + PourConfig().stop_lead_time))
    print(f'first pour: stop {stop_s:.2f} s into the recording, lands {1e3 * landed:.1f} mm '
          f'for a {1e3 * target:.0f} mm target')
    assert abs(landed - target) < 0.015
