# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""The layout's one-way imports (README, How the code is laid out), checked on the AST."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = 'audio_pouring'
ROS = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs', 'std_srvs',
    'diagnostic_msgs', 'rcl_interfaces', 'builtin_interfaces', 'launch', 'launch_ros',
}
# subpackage -> the subpackages it may import (itself always)
MAY_IMPORT = {
    'core': set(),
    'sim': {'core', 'arm'},
    'arm': {'core'},
    'audio': {'core'},
    'bags': {'core', 'resources'},  # the installed .msg files of its message types
    'learn': {'core', 'sim', 'arm', 'audio', 'bags', 'resources'},
    'analysis': {'core', 'sim', 'arm', 'audio', 'bags', 'resources'},
    'nodes': {'core', 'sim', 'arm', 'audio', 'bags', 'resources'},
    'graph': {'core', 'nodes', 'resources'},
    'cli': {'core', 'sim', 'arm', 'audio', 'bags', 'learn', 'analysis', 'graph', 'resources'},
    'resources': set(),
}
MAY_IMPORT_ROS = {'nodes', 'graph'}
NOT_INSTALLED = {'bench', 'tools'}


def imported_modules(path: Path, root: Path = ROOT):
    """Yield (line, absolute module) for every import in a file, relative ones resolved."""
    parts = list(path.relative_to(root).with_suffix('').parts)
    package = parts[:-1]  # what a relative import counts from (an __init__ is its package)
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = '.'.join(base + ([node.module] if node.module else []))
            if node.module is None:  # `from . import x`: x is a module of that package
                for alias in node.names:
                    yield node.lineno, f'{module}.{alias.name}'
            else:
                yield node.lineno, module


def violations(path: Path, root: Path = ROOT):
    rel = path.relative_to(root)
    sub = rel.parts[1] if len(rel.parts) > 2 else rel.stem
    if sub == '__init__':
        return []
    found = []
    for line, module in imported_modules(path, root):
        top, *rest = module.split('.')
        where = f'{rel}:{line}: {module}'
        if top in ROS and sub not in MAY_IMPORT_ROS:
            found.append(f'{where} (only {sorted(MAY_IMPORT_ROS)} import ROS)')
        elif top in NOT_INSTALLED:
            found.append(f'{where} (the installed package imports no {top}/)')
        elif top == PACKAGE and rest and rest[0] != sub and rest[0] not in MAY_IMPORT[sub]:
            found.append(f'{where} ({sub}/ may import {sorted(MAY_IMPORT[sub]) or "nothing"})')
    return found


def installed_files():
    return sorted((ROOT / PACKAGE).rglob('*.py'))


def test_every_subpackage_has_a_rule():
    subs = {p.relative_to(ROOT / PACKAGE).parts[0].removesuffix('.py') for p in installed_files()}
    assert subs - {'__init__'} == set(MAY_IMPORT)


def test_the_package_imports_only_downward():
    found = [v for path in installed_files() for v in violations(path)]
    assert not found, 'forbidden imports:\n' + '\n'.join(found)


def test_unit_tests_import_no_ros():
    found = []
    for path in sorted((ROOT / 'test' / 'unit').rglob('*.py')):
        for line, module in imported_modules(path):
            top, *rest = module.split('.')
            if top in ROS or (top == PACKAGE and rest and rest[0] in MAY_IMPORT_ROS):
                found.append(f'{path.relative_to(ROOT)}:{line}: {module}')
    assert not found, 'unit tests run without DDS:\n' + '\n'.join(found)


@pytest.mark.parametrize(
    'sub, source, why',
    [
        ('core', 'from ..nodes import messages\n', 'core/ may import nothing'),
        ('core', 'from audio_pouring.sim import world\n', 'core/ may import nothing'),
        ('bags', 'from std_msgs.msg import String\n', 'import ROS'),
        ('learn', 'import rclpy\n', 'import ROS'),
        ('cli', 'from bench import run\n', 'imports no bench/'),
        ('nodes', 'from tools import figures\n', 'imports no tools/'),
        ('graph', 'from ..learn import train\n', 'graph/ may import'),
    ],
)
def test_a_planted_violation_is_found(tmp_path, sub, source, why):
    planted = tmp_path / PACKAGE / sub / 'planted.py'
    planted.parent.mkdir(parents=True)
    planted.write_text(source)
    found = violations(planted, tmp_path)
    assert len(found) == 1 and why in found[0], found
