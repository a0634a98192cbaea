# The demo: one cube into one open box.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: the demo scene, a yellow cube and a white box
instruction: put the yellow cube in the white box
objects:
  white_box: {pose: {xyz: [0.40, 0.12, 0.0], rpy: [0.0, 0.0, 0.2]}}
  yellow_cube: {pose_range: {x: [0.32, 0.40], y: [-0.14, -0.06], yaw: [-0.8, 0.8]}}
success: {"in": [yellow_cube, white_box]}
