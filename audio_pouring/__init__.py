"""Closed-loop robotic pouring by sound (PouringNet) for ROS 2 Jazzy."""
