# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""A pouring-sound simulator: flow and level dynamics, acoustics, synthesis."""
