# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Every Python file of the repo opens with the copyright and the LICENSE's identifier."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ('audio_pouring', 'bench', 'launch', 'test', 'tools')
HEADER = ('# Copyright ', '# SPDX-License-Identifier: MIT')


def header_problem(source: str):
    """Return what is wrong with a file's opening lines, or None (a shebang may come first)."""
    lines = source.split('\n')
    if lines and lines[0].startswith('#!'):
        lines = lines[1:]
    if len(lines) < 2 or not lines[0].startswith(HEADER[0]):
        return 'no "# Copyright <year> <holder>" line first'
    if lines[1].strip() != HEADER[1]:
        return f'no "{HEADER[1]}" line after the copyright'
    return None


def test_a_header_check_that_can_fail():
    assert header_problem('"""A module."""\n') is not None
    assert header_problem('# Copyright 2026 x\n# SPDX-License-Identifier: Apache-2.0\n')
    assert header_problem('#!/usr/bin/env python3\n# Copyright 2026 x\n'
                          '# SPDX-License-Identifier: MIT\n') is None


@pytest.mark.linter
def test_every_python_file_has_the_copyright_header():
    files = [p for name in SOURCES for p in sorted((ROOT / name).glob('**/*.py'))
             if '__pycache__' not in p.parts] + [ROOT / 'setup.py']
    assert len(files) > 100, files
    bad = {p.relative_to(ROOT): why for p in files if (why := header_problem(p.read_text()))}
    assert not bad, '\n'.join(f'{f}: {why}' for f, why in sorted(bad.items()))
