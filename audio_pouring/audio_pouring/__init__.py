# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Closed-loop robotic pouring by sound (PouringNet) for ROS 2 Jazzy."""
