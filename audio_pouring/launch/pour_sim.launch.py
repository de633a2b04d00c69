# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Launch the simulated pour loop on a full ROS 2 install.

`ros2 launch audio_pouring pour_sim.launch.py container:=glass target_air_column:=0.05`,
then `ros2 service call /pour_controller_node/start std_srvs/srv/Trigger`.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    container = LaunchConfiguration('container')
    # a double even when written `target_air_column:=0` (an integer would fail the
    # declared type instead of the range check, with a less helpful reason)
    target = ParameterValue(LaunchConfiguration('target_air_column'), value_type=float)
    return LaunchDescription(
        [
            DeclareLaunchArgument('container', default_value='glass'),
            DeclareLaunchArgument('target_air_column', default_value='0.05'),
            Node(package='audio_pouring', executable='fake_arm_node'),
            Node(
                package='audio_pouring',
                executable='fake_mic_node',
                parameters=[{'container': container}],
            ),
            Node(package='audio_pouring', executable='spectrogram_node'),
            Node(
                package='audio_pouring',
                executable='inference_node',
                parameters=[{'container': container}],
            ),
            Node(
                package='audio_pouring',
                executable='pour_controller_node',
                parameters=[{'container': container, 'target_air_column': target}],
            ),
        ]
    )
