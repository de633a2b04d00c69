# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
from glob import glob
import os
import sys

from setuptools import find_packages
from setuptools import setup

package_name = 'audio_pouring'
NODES = [
    'spectrogram_node',
    'inference_node',
    'pour_controller_node',
    'fake_arm_node',
    'fake_mic_node',
    'bag_replay_node',
    'mic_node',
    'ur5_arm_node',
    'pour_recorder_node',
]


def ros2_run_launchers():
    """
    Write lib/audio_pouring/<node> launchers for a pip install.

    `ros2 run` looks only in lib/<package>/; colcon installs the console
    scripts there itself, pip puts them in bin/. Written only for a wheel:
    colcon loads this file in the source tree, which may be read-only.
    """
    if not {'bdist_wheel', 'editable_wheel'} & set(sys.argv):
        return []
    out = os.path.join('build', 'ros2_run_launchers')
    os.makedirs(out, exist_ok=True)
    paths = []
    for node in NODES:
        path = os.path.join(out, node)
        with open(path, 'w') as fh:
            fh.write(
                '#!/bin/sh\n'
                '# ros2 run launcher: the interpreter of this prefix, else python3 on PATH\n'
                'py="$(dirname "$0")/../../bin/python3"\n'
                '[ -x "$py" ] || py=python3\n'
                f'exec "$py" -m audio_pouring.nodes.{node} "$@"\n'
            )
        os.chmod(path, 0o755)
        paths.append(path)
    return paths


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['audio_pouring', 'audio_pouring.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (
            os.path.join('share', package_name, 'config'),
            glob('config/*.yaml') + glob('config/*.xml'),
        ),
        (os.path.join('share', package_name, 'models'), glob('models/*')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.py')),
        (os.path.join('lib', package_name), ros2_run_launchers()),
    ],
    install_requires=[
        'setuptools',
        'numpy',
        'scipy',
        'soundfile',
        'PyYAML',
        'tqdm',
        'matplotlib',
        'torch',
        'rosbags',  # bags.py: recorded pours, replay, fine-tuning
    ],
    zip_safe=True,
    maintainer='audio_pouring team',
    maintainer_email='audio-pouring@example.com',
    description='Closed-loop robotic pouring by sound (PouringNet) for ROS 2 Jazzy.',
    license='MIT',
    # mic_node and ur5_arm_node only: `pip install .[mic,ur]` (ur-rtde has no rosdep key)
    extras_require={'mic': ['sounddevice'], 'ur': ['ur-rtde'], 'test': ['pytest']},
    entry_points={
        'console_scripts': ['audio-pouring = audio_pouring.cli:main']
        + [f'{node} = audio_pouring.nodes.{node}:main' for node in NODES],
    },
)
