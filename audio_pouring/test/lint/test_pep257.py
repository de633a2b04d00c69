# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from ament_pep257.main import main
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=['--exclude', 'build', '.', 'test'])
    assert rc == 0, 'Found code style errors / warnings'
