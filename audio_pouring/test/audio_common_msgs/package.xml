<?xml version="1.0"?>
<package format="3">
  <name>audio_common_msgs</name>
  <version>0.4.0</version>
  <description>audio_common's message definitions (ros-drivers/audio_common), for tests where no ROS install provides them.</description>
  <maintainer email="audio-pouring@example.com">audio_pouring team</maintainer>
  <license>BSD</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
