"""The ROS-free core: DSP, model, physics, containers. No rclpy imports here."""
