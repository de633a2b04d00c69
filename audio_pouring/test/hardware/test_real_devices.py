# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Against real hardware, gated: each test runs only where its device is named.

AUDIO_POURING_MIC names a capture device for mic_node; UR_ROBOT_IP a UR5 in
Remote Control for ur5_arm_node (README, Hardware tests). Where neither is
set they skip, with the reason; they never pretend.
"""

import os

from audio_pouring.graph.monitor import Session
from audio_pouring.graph.processes import NodeProcesses
import pytest


@pytest.mark.skipif(
    not os.environ.get('AUDIO_POURING_MIC'),
    reason='AUDIO_POURING_MIC is not set: no real microphone named (see README, Hardware tests)',
)
def test_a_real_microphone_captures():
    device = os.environ['AUDIO_POURING_MIC']
    with NodeProcesses() as procs:
        procs.start('mic_node', {'device': device})
        with Session(procs) as s:
            diagnostics = s.node.diagnostics  # node name -> (level, message, values)

            def blocks():
                return (
                    int(diagnostics['mic_node'][2]['blocks'])
                    if 'mic_node' in diagnostics
                    else 0
                )

            s.spin_until(lambda: blocks() > 100, 30.0, f'audio from {device}')
            _, _, values = diagnostics['mic_node']
            print(f'{device}: {values}')


@pytest.mark.skipif(
    not os.environ.get('UR_ROBOT_IP'),
    reason='UR_ROBOT_IP is not set: no real UR5 to connect to (see README, Hardware tests)',
)
def test_a_real_robot_connects_and_reports_its_joints():
    host = os.environ['UR_ROBOT_IP']
    with NodeProcesses() as procs:
        procs.start('ur5_arm_node', {'robot_ip': host})
        with Session(procs) as s:
            states = s.node.arm_states
            s.spin_until(lambda: states and states[-1][1] == 'READY', 30.0, f'the robot at {host}')
            s.spin_until(lambda: len(s.node.joint_log) > 250, 5.0, 'joint_states')
