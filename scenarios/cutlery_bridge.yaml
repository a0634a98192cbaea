# Paper task 6: the long cutlery box as a bridge across two support boxes
# (support inner faces 110-130 mm apart; the 250 mm box spans both).
# World frame: origin on the table top below the robot base, +x towards the base
# camera, +z up. Objects within ~0.25-0.5 m of the base (Gen3 Lite reach ~0.76 m).
# The success condition is the ground truth, independent of the instruction text.
description: cutlery box as a bridge on two support boxes
instruction: use the long cutlery box as a bridge between the two boxes
objects:
  support_box_a: {pose_range: {x: [0.44, 0.46], y: [-0.075, -0.065], yaw: [-0.05, 0.05]}}
  support_box_b: {pose_range: {x: [0.44, 0.46], y: [0.165, 0.175], yaw: [-0.05, 0.05]}}
  cutlery_box: {pose_range: {x: [0.26, 0.30], y: [-0.26, -0.22], yaw: [-0.3, 0.3]}}
success: {bridge: [cutlery_box, support_box_a, support_box_b]}
