# Wipe the table: the sponge starts in the right hand, sticking out past the fingertips;
# the hand presses its end onto the spill and wipes sideways twice.
description: Wipe the coffee spill on the table with the sponge held in the right hand.
objects:
  - {name: spill, model: spill.sdf, xyz: [-0.17, -0.10, 0.0], fixed: true}
  - {name: sponge, model: sponge.sdf, xyz: [0.035, 0.0, 0.0], relative_to: right_hand}
initial_posture:  # the right hand holds the tool in the camera's view
  right_shoulder_pitch_joint: -0.4
  right_shoulder_roll_joint: 0.0
  right_elbow_joint: 0.0
  right_wrist_pitch_joint: 0.9
  right_finger_a_joint: 0.06
  right_finger_b_joint: 0.06
right:
  waypoints:
    - {t: 1.2, xyz: [-0.04, -0.05, 0.12], rpy: [0, 0.9, 0], relative_to: spill}
    - {t: 2.0, xyz: [-0.04, -0.05, 0.055], rpy: [0, 0.9, 0], relative_to: spill}
    - {t: 3.0, xyz: [-0.04, 0.05, 0.055], rpy: [0, 0.9, 0], relative_to: spill}
    - {t: 4.0, xyz: [-0.04, -0.05, 0.055], rpy: [0, 0.9, 0], relative_to: spill}
    - {t: 5.0, xyz: [-0.04, 0.05, 0.055], rpy: [0, 0.9, 0], relative_to: spill}
    - {t: 5.7, xyz: [-0.04, 0.05, 0.12], rpy: [0, 0.9, 0], relative_to: spill}
  close_at: [-1.0]
duration: 6.5
seed: 9
ground_truth:
  task_label: wipe the table with a sponge
  impedance_id: wipe_table
  gripper_id: sponge
outcomes:
  # the sponge keeps pressing on the table while wiping, without jamming
  - {kind: contact_kept, arm: right, window: [2.1, 5.0], fraction: 0.9, max: 15.0}
