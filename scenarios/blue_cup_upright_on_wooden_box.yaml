# Paper task 8: the blue cup upright on the wooden box. The cup starts lying
# on its side, so upright vs upside-down is a real choice.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: blue cup upright on the wooden box
instruction: place the blue cup upright on the wooden box
objects:
  wooden_box: {pose_range: {x: [0.38, 0.44], y: [0.10, 0.16], yaw: [-0.3, 0.3]}}
  blue_cup: {pose_range: {x: [0.30, 0.40], y: [-0.18, -0.08], yaw: [-3.14159, 3.14159], rpy: [1.5708, 0.0, 0.0]}}
success: {all: [{"on": [blue_cup, wooden_box]}, {upright: [blue_cup]}]}
