# Paper task 2: lemon into the white cup.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: lemon into the white cup
instruction: put the lemon in the white cup
objects:
  white_cup: {pose_range: {x: [0.34, 0.44], y: [0.08, 0.18], yaw: [-3.14159, 3.14159]}}
  lemon: {pose_range: {x: [0.30, 0.42], y: [-0.18, -0.06], yaw: [-3.14159, 3.14159]}}
success: {"in": [lemon, white_cup]}
