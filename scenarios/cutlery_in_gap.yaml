# Paper task 7: the long cutlery box into the gap between two boxes
# (support inner faces 100-110 mm apart: the 60 mm wide box drops in with room for
# the fingers of a top-down grasp; the 80 mm supports rise 40 mm above it).
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: cutlery box into the gap between two support boxes
instruction: put the long cutlery box into the gap between the two boxes
objects:
  support_box_a: {pose_range: {x: [0.44, 0.46], y: [-0.070, -0.065], yaw: [-0.05, 0.05]}}
  support_box_b: {pose_range: {x: [0.44, 0.46], y: [0.155, 0.160], yaw: [-0.05, 0.05]}}
  cutlery_box: {pose_range: {x: [0.26, 0.30], y: [-0.26, -0.22], yaw: [-0.3, 0.3]}}
success: {in_gap: [cutlery_box, support_box_a, support_box_b]}
