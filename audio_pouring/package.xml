<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>audio_pouring</name>
  <version>0.1.0</version>
  <description>Closed-loop robotic pouring by sound: a streaming spectrogram, PouringNet (LSTM) air-column estimation, a pour controller, and simulated microphone and arm.</description>
  <maintainer email="audio-pouring@example.com">audio_pouring team</maintainer>
  <license>MIT</license>

  <!-- the Pour action, built by colcon beside this package (make setup: from the wheels) -->
  <depend>audio_pouring_interfaces</depend>
  <exec_depend>rclpy</exec_depend>
  <!-- spectrogram_node's audio_input audio_common (imported only then) -->
  <exec_depend>audio_common_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-soundfile</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <!-- bags.py, recording.py: bag_replay_node, pour_recorder_node, report, finetune -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mic_node: sounddevice and the PortAudio library it loads -->
  <exec_depend>python3-sounddevice-pip</exec_depend>
  <exec_depend>portaudio19-dev</exec_depend>
  <!-- ur5_arm_node needs ur_rtde, which has no rosdep key: `pip install ur-rtde` (README) -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
