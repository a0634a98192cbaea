# Paper task 1 (Table II): banana into the basket.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: banana into the basket
instruction: put the banana in the basket
objects:
  basket: {pose_range: {x: [0.36, 0.42], y: [0.10, 0.18], yaw: [-0.4, 0.4]}}
  banana: {pose_range: {x: [0.30, 0.42], y: [-0.22, -0.10], yaw: [-3.14159, 3.14159]}}
success: {"in": [banana, basket]}
