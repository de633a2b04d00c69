# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""Packaging: what `ros2 run`, colcon and a pip install rely on."""

import ast
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET

from audio_pouring.graph.processes import NODE_MODULES
from audio_pouring.graph.processes import pour_graph
from audio_pouring.nodes.param_specs import NODES
import pytest
from tools.launch_nodes import nodes as launch_nodes
from tools.params_docs import params_yaml
from tools.params_docs import readme_with_tables

ROOT = Path(__file__).resolve().parents[2]  # the package's folder
REPO = ROOT.parent


def test_setup_and_orchestrator_name_the_same_nodes():
    setup_src = (ROOT / 'setup.py').read_text()
    listed = re.search(r'NODES = \[(.*?)\]', setup_src, re.S).group(1)
    assert sorted(re.findall(r"'(\w+)'", listed)) == sorted(NODE_MODULES) == sorted(NODES)


def test_setup_cfg_puts_scripts_where_ros2_run_looks():
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/audio_pouring' in cfg
    assert 'install_scripts=$base/lib/audio_pouring' in cfg


def test_the_launch_file_starts_the_nodes_the_orchestrator_does_with_their_container():
    launched = {n.executable: n.parameters for n in launch_nodes(
        ROOT / 'launch' / 'pour_sim.launch.py', {'container': 'mug'})}

    class Started:
        nodes = {}

        def start(self, exe, params=None):
            self.nodes[exe] = dict(params or {})

    pour_graph(Started(), 'mug')
    assert set(launched) == set(Started.nodes)
    for exe, params in Started.nodes.items():
        if 'container' in params:
            assert launched[exe].get('container') == 'mug', exe


def test_every_imported_ros_package_is_declared_in_package_xml():
    declared = {
        e.text
        for e in ET.parse(ROOT / 'package.xml').getroot()
        if e.tag in ('depend', 'exec_depend')
    }
    used = set()
    for path in (ROOT / 'audio_pouring').rglob('*.py'):
        used |= set(
            re.findall(r'^\s*from (\w+)\.(?:msg|srv|action) import', path.read_text(), re.M)
        )
        used |= set(
            re.findall(r'^\s*(?:from|import) (rclpy|ament_index_python)\b', path.read_text(), re.M)
        )
    assert used <= declared, f'not in package.xml: {sorted(used - declared)}'


@pytest.mark.parametrize('node', sorted(NODES))
def test_params_files_match_the_declared_parameters(node):
    assert (ROOT / 'config' / f'{node}.yaml').read_text() == params_yaml(
        node
    ), 'regenerate with: python -m audio_pouring.nodes.param_specs --write'


def test_readme_parameter_tables_match_the_declared_parameters():
    readme = (REPO / 'README.md').read_text()
    assert readme == readme_with_tables(
        readme
    ), 'regenerate with: python -m audio_pouring.nodes.param_specs --write'


def test_ros2_run_resolution_finds_every_node_in_the_install():
    from ament_index_python.packages import get_package_prefix

    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    prefix = Path(get_package_prefix('audio_pouring'))
    for node in NODES:
        exe = prefix / 'lib' / 'audio_pouring' / node
        assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing: run `make setup`'


def test_every_shipped_file_is_installed_to_share():
    # what the nodes load from share/ (resources.py), and the profile that users point
    # FASTRTPS_DEFAULT_PROFILES_FILE at
    from ament_index_python.packages import get_package_share_directory

    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    share = Path(get_package_share_directory('audio_pouring'))
    shipped = [f for d in ('config', 'models', 'launch') for f in (ROOT / d).glob('*.*')]
    assert ROOT / 'config' / 'fastdds_loopback.xml' in shipped
    for f in shipped:
        installed = share / f.parent.name / f.name
        assert installed.is_file(), f'{installed} missing: setup.py data_files, `make setup`'
        assert installed.read_bytes() == f.read_bytes(), f'{installed} is stale: `make setup`'


def test_a_resolved_executable_starts_as_a_node_and_stops_cleanly(tmp_path):
    """What `ros2 run audio_pouring spectrogram_node --ros-args ...` does, minus ros2cli."""
    from ament_index_python.packages import get_package_prefix
    from audio_pouring.graph.env import ros_env
    import rclpy

    env = ros_env(workdir=tmp_path)  # its logs in pytest's tmp, not a new folder each run
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    exe = Path(get_package_prefix('audio_pouring')) / 'lib' / 'audio_pouring' / 'spectrogram_node'
    proc = subprocess.Popen(
        [
            str(exe),
            '--ros-args',
            '--params-file',
            str(ROOT / 'config' / 'spectrogram_node.yaml'),
            '-r',
            '__node:=resolution_probe',
            '-p',
            'expected_sample_rate:=48000',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        probe = rclpy.create_node('probe', context=ctx)
        import time

        deadline = time.monotonic() + 30
        while 'resolution_probe' not in probe.get_node_names():
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, 'node never appeared'
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        probe.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.try_shutdown(context=ctx)


def test_readme_figures_are_the_recorded_bench_results():
    from tools.figures import readme_with_figures

    readme = (REPO / 'README.md').read_text()
    assert readme == readme_with_figures(
        readme
    ), 'regenerate with: python -m tools.figures --write'


def installed_package_dir():
    """
    Return the installed copy of the package: in `make setup`'s venv, or colcon's install.

    None where there is none apart from the source (colcon build --symlink-install).
    """
    import sysconfig

    from ament_index_python.packages import get_package_prefix
    from ament_index_python.packages import PackageNotFoundError

    version = sysconfig.get_python_version()
    sites = [Path(sysconfig.get_paths()['purelib'])]
    try:
        sites.append(Path(get_package_prefix('audio_pouring'))
                     / 'lib' / f'python{version}' / 'site-packages')
    except (PackageNotFoundError, OSError):  # (OSError: no AMENT_PREFIX_PATH at all)
        pass
    for site in sites:
        pkg = site / 'audio_pouring'
        if pkg.is_dir() and pkg.resolve() != (ROOT / 'audio_pouring').resolve():
            return pkg
    return None


def test_the_install_holds_the_package_and_no_repository_tooling():
    # bench/ and tools/ write into the source tree and read ../shared: not installed
    pkg = installed_package_dir()
    if pkg is None:
        pytest.skip('no installed copy: the package is linked to its source')
    installed = {p.relative_to(pkg.parent).as_posix() for p in pkg.rglob('*.py')}
    source = {p.relative_to(ROOT).as_posix() for p in (ROOT / 'audio_pouring').rglob('*.py')}
    assert not any((pkg.parent / name / '__init__.py').is_file() for name in ('bench', 'tools'))
    assert installed == source, f'stale install (`make setup`): {sorted(installed ^ source)}'
    stale = [f for f in sorted(source) if (pkg.parent / f).read_bytes() != (ROOT / f).read_bytes()]
    assert not stale, f'stale install (`make setup`): {stale}'


# Each third-party module the package imports: its rosdep key (as in ros/rosdistro's
# rosdep yaml; None: it has none) and its pip distribution
THIRD_PARTY = {
    'numpy': ('python3-numpy', 'numpy'),
    'scipy': ('python3-scipy', 'scipy'),
    'yaml': ('python3-yaml', 'PyYAML'),
    'tqdm': ('python3-tqdm', 'tqdm'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'soundfile': ('python3-soundfile', 'soundfile'),
    'torch': ('python3-torch', 'torch'),
    'rosbags': ('python3-rosbags-pip', 'rosbags'),
    'sounddevice': ('python3-sounddevice-pip', 'sounddevice'),
    'rtde_control': (None, 'ur-rtde'),
    'rtde_receive': (None, 'ur-rtde'),
}
# not rosdep keys, or deprecated ones: `rosdep install` stopped on this package
NOT_KEYS = {'python3-pytorch-pip', 'libportaudio2', 'python3-ur-rtde-pip'}
ROS_PACKAGES = {
    'rclpy', 'ament_index_python', 'launch', 'launch_ros', 'builtin_interfaces',
    'diagnostic_msgs', 'geometry_msgs', 'rcl_interfaces', 'sensor_msgs', 'std_msgs',
    'std_srvs', 'trajectory_msgs', 'audio_pouring_interfaces', 'audio_common_msgs',
}


def test_rosdep_keys_and_pip_requirements_agree_with_the_imports():
    declared = {e.text for e in ET.parse(ROOT / 'package.xml').getroot() if 'depend' in e.tag}
    setup_src = (ROOT / 'setup.py').read_text()
    tree = ast.parse(setup_src)
    kw = {k.arg: k.value for c in ast.walk(tree) if isinstance(c, ast.Call)
          for k in c.keywords if k.arg in ('install_requires', 'extras_require')}
    pip = set(ast.literal_eval(kw['install_requires']))
    pip |= {d for deps in ast.literal_eval(kw['extras_require']).values() for d in deps}
    imported = set()
    for path in (ROOT / 'audio_pouring').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split('.')[0])
    third = imported - set(sys.stdlib_module_names) - ROS_PACKAGES - {'audio_pouring'}
    assert third <= set(THIRD_PARTY), f'undeclared imports: {sorted(third - set(THIRD_PARTY))}'
    for module in sorted(third):
        key, dist = THIRD_PARTY[module]
        assert key is None or key in declared, f'{module}: rosdep key {key} not in package.xml'
        assert dist in pip, f'{module}: {dist} not in setup.py install_requires or extras'
    assert not declared & NOT_KEYS, declared & NOT_KEYS
    assert 'ros2launch' in declared  # the README's `ros2 launch`


def test_the_license_is_one_across_license_package_xml_and_setup_py():
    text = (REPO / 'LICENSE').read_text()
    assert text.startswith('MIT License') and 'Copyright (c)' in text
    assert ET.parse(ROOT / 'package.xml').getroot().findtext('license') == 'MIT'
    assert "license='MIT'" in (ROOT / 'setup.py').read_text()


# every way a launch file can be taken: its arguments' choices
LAUNCHES = [
    ('pour_sim.launch.py', {}),
    ('pour_robot.launch.py', {'container': 'glass', 'robot_ip': '192.168.1.10'}),
    ('pour_robot.launch.py', {'container': 'glass', 'arm': 'ur_driver'}),
    ('pour_robot.launch.py', {'container': 'glass', 'robot_ip': '192.168.1.10', 'record': 'true'}),
]


def test_every_launch_file_is_taken_every_way():
    assert {f for f, _ in LAUNCHES} == {p.name for p in (ROOT / 'launch').glob('*.py')}


@pytest.mark.parametrize('launch_file, args', LAUNCHES)
def test_a_launch_file_starts_nodes_that_exist_with_parameters_they_declare(launch_file, args):
    started = launch_nodes(ROOT / 'launch' / launch_file, args)
    depends = {e.text for e in ET.parse(ROOT / 'package.xml').getroot().iter('exec_depend')}
    others = [n for n in started if n.package != 'audio_pouring']
    assert {n.package for n in others} <= depends, 'a launched package is not an exec_depend'
    started = [n for n in started if n.package == 'audio_pouring']
    for n in started:
        assert n.executable in NODES, n
        declared = {p.name: p for p in NODES[n.executable]}
        unknown = set(n.parameters) - set(declared)
        assert not unknown, (n.executable, unknown)
        for name, value in n.parameters.items():
            kind = type(declared[name].default)
            assert isinstance(value, kind) or (kind is float and isinstance(value, int)), (
                n.executable, name, value, kind)
    assert len(started) >= 4  # (with the UR driver, no arm node)


def test_with_the_ur_driver_the_controller_takes_the_drivers_topics():
    from audio_pouring.core.trajectory_controller import DRIVER_PROGRAM_RUNNING

    started = launch_nodes(ROOT / 'launch' / 'pour_robot.launch.py',
                           {'container': 'glass', 'arm': 'ur_driver'})
    (ctl,) = [n for n in started if n.executable == 'pour_controller_node']
    assert ctl.parameters['arm_driver'] == 'ur_driver'
    assert ctl.remappings == {
        'joint_trajectory': '/scaled_joint_trajectory_controller/joint_trajectory',
        'robot_program_running': DRIVER_PROGRAM_RUNNING,
    }


def test_the_frames_the_robot_messages_name_are_in_tf():
    # a Range or an Image in a frame that TF does not know cannot be placed (rviz, MoveIt)
    args = {'container': 'glass', 'robot_ip': '192.168.1.10', 'mic_z': '0.25'}
    started = launch_nodes(ROOT / 'launch' / 'pour_robot.launch.py', args)
    placed = {}
    for n in started:
        if n.executable == 'static_transform_publisher':
            argv = dict(zip(n.arguments[::2], n.arguments[1::2]))
            placed[argv['--child-frame-id']] = argv
    named = {
        p.default for exe in ('spectrogram_node', 'inference_node') for p in NODES[exe]
        if p.name == 'frame_id'
    }
    assert named == {'microphone', 'container_mouth'}
    assert named <= set(placed), f'not in TF: {named - set(placed)}'
    mic = placed['microphone']
    assert mic['--z'] == '0.25' and mic['--frame-id'] == 'base_link'


def test_the_robot_launch_gives_every_node_a_params_file_over_its_arguments(tmp_path):
    # (step 6's start_pose, upright_position and limits had no way in through the launch)
    args = {'container': 'glass', 'robot_ip': '192.168.1.10', 'target_air_column': '0.05'}
    launch = ROOT / 'launch' / 'pour_robot.launch.py'
    shipped = {n.executable: n.parameters for n in launch_nodes(launch, args)}
    assert 'max_tilt' not in shipped['pour_controller_node']  # config/robot.yaml sets none
    cell = tmp_path / 'cell.yaml'
    cell.write_text(
        '/**/pour_controller_node:\n  ros__parameters: {max_tilt: 0.9, target_air_column: 0.06}\n'
        '/**/ur5_arm_node:\n  ros__parameters: {upright_position: 0.7}\n'
    )
    mine = {n.executable: n.parameters
            for n in launch_nodes(launch, {**args, 'params_file': str(cell)})}
    assert mine['pour_controller_node']['max_tilt'] == 0.9
    assert mine['pour_controller_node']['target_air_column'] == 0.06  # over the argument
    assert mine['ur5_arm_node']['upright_position'] == 0.7
    assert mine['inference_node'] == shipped['inference_node']
