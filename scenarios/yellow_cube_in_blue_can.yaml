# Paper task 4: yellow cube into the blue can.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: yellow cube into the blue can
instruction: put the yellow cube into the blue can
objects:
  blue_can: {pose_range: {x: [0.34, 0.44], y: [0.08, 0.18], yaw: [-3.14159, 3.14159]}}
  yellow_cube: {pose_range: {x: [0.30, 0.42], y: [-0.18, -0.06], yaw: [-3.14159, 3.14159]}}
success: {"in": [yellow_cube, blue_can]}
