# audio_common's messages (ros-drivers/audio_common, released for Jazzy as
# ros-jazzy-audio-common-msgs), for the tests of spectrogram_node's audio_common input
# where no ROS install provides them: make setup builds this into the venv. Not a
# package of this repository's (colcon does not look inside audio_pouring/).
cmake_minimum_required(VERSION 3.8)
project(audio_common_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AudioData.msg"
  "msg/AudioDataStamped.msg"
  "msg/AudioInfo.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
