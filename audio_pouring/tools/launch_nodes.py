# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
The nodes a launch file would start, read without the `launch` package.

This machine has no `launch` (ROS 2 from PyPI wheels); a test that follows
the README's bring-up runs what launch/pour_robot.launch.py says instead of a
copy of it. `nodes(path, args)` runs the file's generate_launch_description
against stand-ins for the few launch and launch_ros names it uses, resolves
every substitution with `args` (and the arguments' defaults), and returns the
nodes whose condition holds, in order.
"""

from dataclasses import dataclass
from dataclasses import field
import importlib.util
from pathlib import Path
import sys
import types

SHARE = Path(__file__).resolve().parents[1]  # what FindPackageShare('audio_pouring') finds


@dataclass
class LaunchNode:
    package: str
    executable: str
    parameters: dict = field(default_factory=dict)
    remappings: dict = field(default_factory=dict)
    arguments: list = field(default_factory=list)


def _resolve(value, args):
    """Resolve a substitution, a list of them (joined), or a plain value, with args."""
    if isinstance(value, (list, tuple)):
        parts = [_resolve(v, args) for v in value]
        return ''.join(map(str, parts)) if len(parts) != 1 else parts[0]
    return value.resolve(args) if hasattr(value, 'resolve') else value


def _stand_ins(declared, choices_of):
    """Build modules named as launch and launch_ros, with what this repo's files use."""

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def resolve(self, args):
            if self.name in args:
                return args[self.name]
            if declared.get(self.name) is None:
                raise KeyError(f'launch argument {self.name!r} is required')
            return _resolve(declared[self.name], args)

    class PathJoinSubstitution:
        def __init__(self, parts):
            self.parts = parts

        def resolve(self, args):
            return str(Path(*(str(_resolve(p, args)) for p in self.parts)))

    class PythonExpression:
        def __init__(self, parts):
            self.parts = parts

        def resolve(self, args):
            return eval(''.join(str(_resolve(p, args)) for p in self.parts), {})  # noqa: S307

    class FindPackageShare:
        def __init__(self, package):
            self.package = package

        def resolve(self, args):
            if self.package != 'audio_pouring':
                raise KeyError(f'no share folder for {self.package} here')
            return str(SHARE)

    class ParameterValue:
        def __init__(self, value, value_type=str):
            self.value, self.value_type = value, value_type

        def resolve(self, args):
            return self.value_type(_resolve(self.value, args))

    class DeclareLaunchArgument:
        def __init__(self, name, default_value=None, choices=None, description=''):
            declared[name] = default_value
            choices_of[name] = choices

    class IfCondition:
        def __init__(self, expr):
            self.expr = expr

        def holds(self, args):
            return str(_resolve(self.expr, args)).lower() in ('true', '1')

    class UnlessCondition(IfCondition):
        def holds(self, args):
            return not super().holds(args)

    class Node:
        def __init__(self, package, executable, parameters=(), remappings=(), arguments=(),
                     condition=None):
            self.package, self.executable = package, executable
            self.parameters, self.remappings, self.condition = parameters, remappings, condition
            self.arguments = arguments

    def LaunchDescription(actions):  # noqa: N802 (the class it stands in for)
        return list(actions)

    names = {
        'launch': {'LaunchDescription': LaunchDescription},
        'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
        'launch.conditions': {'IfCondition': IfCondition, 'UnlessCondition': UnlessCondition},
        'launch.substitutions': {
            'LaunchConfiguration': LaunchConfiguration,
            'PathJoinSubstitution': PathJoinSubstitution,
            'PythonExpression': PythonExpression,
        },
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.parameter_descriptions': {'ParameterValue': ParameterValue},
        'launch_ros.substitutions': {'FindPackageShare': FindPackageShare},
    }
    modules = {}
    for name, attrs in names.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        modules[name] = mod
    return modules, Node


def _params_file(path, node) -> dict:
    """Return what a params file sets for `node`, as rcl reads it: '/**', then the node's."""
    import yaml

    rules = yaml.safe_load(Path(path).read_text()) or {}
    out = {}
    for key in ('/**', f'/**/{node}', node, f'/{node}'):
        out.update((rules.get(key) or {}).get('ros__parameters') or {})
    return out


def nodes(path, args: dict) -> list:
    """Return the LaunchNodes that `path` starts given the launch arguments `args`."""
    declared, choices_of = {}, {}
    modules, node_class = _stand_ins(declared, choices_of)
    saved = {name: sys.modules.get(name) for name in modules}
    sys.modules.update(modules)
    try:
        spec = importlib.util.spec_from_file_location('_launch_file', path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        actions = module.generate_launch_description()
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod
    unknown = set(args) - set(declared)
    if unknown:
        raise KeyError(f'{Path(path).name} declares no {sorted(unknown)}')
    for name, value in args.items():
        if choices_of[name] and value not in choices_of[name]:
            raise ValueError(f'{name}:={value} is not one of {choices_of[name]}')
    out = []
    for a in actions:
        if not isinstance(a, node_class) or (a.condition and not a.condition.holds(args)):
            continue
        params = {}
        for d in a.parameters:  # a dict, or the path of a params file (launch_ros's two)
            d = d if isinstance(d, dict) else _params_file(_resolve(d, args), a.executable)
            params.update({k: _resolve(v, args) for k, v in d.items()})
        remaps = {_resolve(k, args): _resolve(v, args) for k, v in a.remappings}
        argv = [str(_resolve(v, args)) for v in a.arguments]
        out.append(LaunchNode(a.package, a.executable, params, remaps, argv))
    return out
