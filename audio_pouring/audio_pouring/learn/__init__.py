# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
