# Tool interaction: the fork starts in the right hand (handle between the fingers, tines
# along the hand's x axis); the hand tilts the tines down over the cheese, pokes 1.5 cm
# into it twice and withdraws. Tine tips sit 12 cm along the hand's x axis from H.
description: Poke the block of cheese with the fork held in the right hand.
objects:
  - {name: cheese_block, model: cheese_block.sdf, xyz: [-0.17, -0.10, 0.0], fixed: true}
  - {name: fork, model: fork.sdf, xyz: [0.03, 0.0, 0.0], relative_to: right_hand}
initial_posture:  # the right hand holds the tool in the camera's view
  right_shoulder_pitch_joint: -0.4
  right_shoulder_roll_joint: 0.0
  right_elbow_joint: 0.0
  right_wrist_pitch_joint: 0.9
  right_finger_a_joint: 0.33
  right_finger_b_joint: 0.33
right:
  waypoints:
    - {t: 1.5, xyz: [-0.055, 0.0, 0.20], rpy: [0, 1.1, 0], relative_to: cheese_block}
    - {t: 2.5, xyz: [-0.055, 0.0, 0.16], rpy: [0, 1.1, 0], relative_to: cheese_block}
    - {t: 3.0, xyz: [-0.055, 0.0, 0.142], rpy: [0, 1.1, 0], relative_to: cheese_block}
    - {t: 3.6, xyz: [-0.055, 0.0, 0.20], rpy: [0, 1.1, 0], relative_to: cheese_block}
    - {t: 4.4, xyz: [-0.045, 0.02, 0.142], rpy: [0, 1.1, 0], relative_to: cheese_block}
    - {t: 5.0, xyz: [-0.045, 0.02, 0.22], rpy: [0, 1.1, 0], relative_to: cheese_block}
  close_at: [-1.0]
duration: 6.0
seed: 8
ground_truth:
  task_label: poke the food with a fork
  impedance_id: tool_interaction
  gripper_id: fork
