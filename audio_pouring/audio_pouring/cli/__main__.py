# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""`python -m audio_pouring.cli`: the `audio-pouring` command."""

import sys

from . import main

sys.exit(main())
