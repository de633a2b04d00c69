# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Launch a pour on real hardware: a microphone and a UR5 (README, "A first real pour").

`ros2 launch audio_pouring pour_robot.launch.py robot_ip:=192.168.1.10 container:=glass`
drives the arm through ur_rtde (ur5_arm_node); with `arm:=ur_driver` the UR ROS 2
driver, already running, takes the trajectories instead (ur5_arm_node is not started).
Then `ros2 service call /pour_controller_node/start std_srvs/srv/Trigger`. With
`record:=true` each pour is recorded to a bag of its own under `record_folder`;
`params_file:=<yaml>` gives every node your cell's parameters (config/robot.yaml
shows how), over the arguments.
"""

from audio_pouring.core.fusion import REAL_TRACKER_WEIGHT
from audio_pouring.core.trajectory_controller import DRIVER_PROGRAM_RUNNING
from audio_pouring.core.trajectory_controller import PROGRAM_RUNNING_TOPIC
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.conditions import UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch.substitutions import PathJoinSubstitution
from launch.substitutions import PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

# the UR ROS 2 driver's controller that takes joint trajectories
DRIVER_TRAJECTORY = '/scaled_joint_trajectory_controller/joint_trajectory'
# The frames the messages name, placed in TF from where they are (m, in tf_parent):
# spectrogram_node's `microphone`, and inference_node's `container_mouth`, whose x
# axis points down into the container (REP 117: a Range measures along +x)
FRAMES = (('microphone', 'mic', '0.0'), ('container_mouth', 'mouth', '1.5707963'))


def static_transform(child, prefix, pitch):
    """tf2_ros's static_transform_publisher for a frame at launch arguments <prefix>_x/y/z."""
    arg = LaunchConfiguration
    xyz = [a for axis in 'xyz' for a in (f'--{axis}', arg(f'{prefix}_{axis}'))]
    return Node(
        package='tf2_ros',
        executable='static_transform_publisher',
        arguments=xyz + ['--pitch', pitch, '--frame-id', arg('tf_parent'),
                         '--child-frame-id', child],
    )


def generate_launch_description():
    arg = LaunchConfiguration
    driver = PythonExpression(["'", arg('arm'), "' == 'ur_driver'"])
    model = [PathJoinSubstitution([FindPackageShare('audio_pouring'), 'models', arg('model')])]
    target = ParameterValue(arg('target_air_column'), value_type=float)
    weight = ParameterValue(arg('tracker_weight'), value_type=float)
    own = arg('params_file')  # (last: what it sets wins over the arguments)
    controller = {
        'container': arg('container'),
        'containers_file': arg('containers_file'),
        'target_air_column': target,
        'model_path': model[0],
    }
    return LaunchDescription(
        [
            DeclareLaunchArgument('robot_ip', default_value=''),
            DeclareLaunchArgument(
                'arm', default_value='ur_rtde', choices=['ur_rtde', 'ur_driver']
            ),
            DeclareLaunchArgument('device', default_value='', description='input device'),
            DeclareLaunchArgument('container', description='a profile of containers_file'),
            DeclareLaunchArgument(
                'containers_file', default_value='',
                description='your measured container profiles (YAML); empty: the shipped ones',
            ),
            DeclareLaunchArgument('target_air_column', default_value='0.05'),
            DeclareLaunchArgument('model', default_value='pouringnet_lstm_real.pt'),
            DeclareLaunchArgument('tracker_weight', default_value=str(REAL_TRACKER_WEIGHT)),
            DeclareLaunchArgument(
                'tf_parent', default_value='base_link', description='where mic_*/mouth_* are'
            ),
            DeclareLaunchArgument(
                'record', default_value='false', choices=['true', 'false'],
                description='record each pour to a bag of its own (pour_recorder_node)',
            ),
            DeclareLaunchArgument('record_folder', default_value='pours'),
            DeclareLaunchArgument(
                'params_file',
                default_value=PathJoinSubstitution(
                    [FindPackageShare('audio_pouring'), 'config', 'robot.yaml']
                ),
                description="your cell's parameters by node name: start_pose, upright_position, "
                'limits (README, A first real pour, step 6)',
            ),
            *(
                DeclareLaunchArgument(f'{prefix}_{axis}', default_value='0.0')
                for _, prefix, _ in FRAMES for axis in 'xyz'
            ),
            *(static_transform(*frame) for frame in FRAMES),
            Node(package='audio_pouring', executable='mic_node',
                 # (as a string: launch reads device:=2 as an integer, which mic_node refuses)
                 parameters=[{'device': ParameterValue(arg('device'), value_type=str)}, own]),
            Node(package='audio_pouring', executable='spectrogram_node', parameters=[own]),
            Node(
                package='audio_pouring',
                executable='pour_recorder_node',
                parameters=[{'folder': arg('record_folder')}, own],
                condition=IfCondition(arg('record')),
            ),
            Node(
                package='audio_pouring',
                executable='inference_node',
                parameters=[
                    {'container': arg('container'), 'containers_file': arg('containers_file'),
                     'model_path': model[0], 'tracker_weight': weight},
                    own,
                ],
            ),
            Node(
                package='audio_pouring',
                executable='ur5_arm_node',
                parameters=[{'robot_ip': arg('robot_ip')}, own],
                condition=UnlessCondition(driver),
            ),
            Node(
                package='audio_pouring',
                executable='pour_controller_node',
                parameters=[controller, own],
                condition=UnlessCondition(driver),
            ),
            Node(
                package='audio_pouring',
                executable='pour_controller_node',
                parameters=[{**controller, 'arm_driver': 'ur_driver'}, own],
                remappings=[('joint_trajectory', DRIVER_TRAJECTORY),
                            (PROGRAM_RUNNING_TOPIC, DRIVER_PROGRAM_RUNNING)],
                condition=IfCondition(driver),
            ),
        ]
    )
