# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""One module per node, one Node subclass each, and a main()."""
