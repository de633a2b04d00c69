# Your cell's parameters for pour_robot.launch.py (README, "A first real pour", step 6): copy
# this file, set what your robot needs, and launch with params_file:=<your copy>. Keyed by
# node name, as config/<node>.yaml (which lists every parameter and its default), e.g.
#
#   /**/pour_controller_node:
#     ros__parameters:
#       start_pose: [0.0, -1.571, 1.571, -1.571, -1.571, 0.8]
#       max_tilt: 1.0
#   /**/ur5_arm_node:
#     ros__parameters:
#       upright_position: 0.8
#
# What is set here wins over the launch file's arguments. This copy sets nothing.
/**:
  ros__parameters: {}
