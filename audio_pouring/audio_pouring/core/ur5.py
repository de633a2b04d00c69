# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The UR5's facts that the controller, both arms and the UR stand-in share: one copy."""

JOINTS = (
    'shoulder_pan_joint',
    'shoulder_lift_joint',
    'elbow_joint',
    'wrist_1_joint',
    'wrist_2_joint',
    'wrist_3_joint',
)
# rad: upright, the pour's default start_pose (wrist_3 tilts the source)
HOME = (0.0, -1.571, 1.571, -1.571, -1.571, 0.8)
JOINT_RANGE = 6.28  # rad: every UR5 joint turns +-360 deg (2 pi, rounded in)
MAX_SPEED = (3.15, 3.15, 3.15, 3.2, 3.2, 3.2)  # rad/s per joint, the UR5's data sheet
RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORTS = (30001, 30002, 30003)  # primary, secondary, real-time: where URScript lands
