# Paper task 3: yellow cube into the white box (a green cube as distractor).
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: yellow cube into the white box, green cube distractor
instruction: put the yellow cube in the white box
objects:
  white_box: {pose_range: {x: [0.36, 0.42], y: [0.10, 0.16], yaw: [-0.5, 0.5]}}
  yellow_cube: {pose_range: {x: [0.30, 0.42], y: [-0.18, -0.06], yaw: [-3.14159, 3.14159]}}
  green_cube: {pose_range: {x: [0.26, 0.32], y: [0.0, 0.04], yaw: [-3.14159, 3.14159]}}
success: {"in": [yellow_cube, white_box]}
