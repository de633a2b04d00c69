# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The ROS-free core: DSP, model, physics, containers. No rclpy imports here."""
