# Paper task 5: stack the green cube on the yellow cube.
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: stack the green cube on the yellow cube
instruction: stack the green cube on top of the yellow cube
objects:
  yellow_cube: {pose_range: {x: [0.34, 0.44], y: [0.06, 0.16], yaw: [-3.14159, 3.14159]}}
  green_cube: {pose_range: {x: [0.30, 0.42], y: [-0.16, -0.06], yaw: [-3.14159, 3.14159]}}
success: {stacked: [green_cube, yellow_cube]}
