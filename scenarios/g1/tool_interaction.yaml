# Tool interaction: the fork starts in the right hand (handle between the fingers, tines
# along the hand's x axis); the hand tilts the tines down over the cheese, pokes 3 cm
# into it twice and withdraws. Tine tips sit 9 cm along the hand's x axis from H; the
# hand pitch stays at 0.8 rad, inside the G1's wrist-pitch range for this reach.
description: Poke the block of cheese with the fork held in the right hand.
objects:
  - {name: cheese_block, model: cheese_block.sdf, xyz: [-0.17, -0.10, 0.0], fixed: true}
  - {name: fork, model: fork.sdf, xyz: [0.0, 0.0, 0.0], relative_to: right_hand}
initial_posture:  # the right hand holds the tool in the camera's view
  right_shoulder_pitch_joint: -0.4
  right_shoulder_roll_joint: 0.0
  right_elbow_joint: 0.0
  right_wrist_pitch_joint: 0.9
  right_finger_a_joint: 0.33
  right_finger_b_joint: 0.33
right:
  waypoints:
    - {t: 1.5, xyz: [-0.063, 0.0, 0.12], rpy: [0, 0.8, 0], relative_to: cheese_block}
    - {t: 2.5, xyz: [-0.063, 0.0, 0.11], rpy: [0, 0.8, 0], relative_to: cheese_block}
    - {t: 3.0, xyz: [-0.063, 0.0, 0.085], rpy: [0, 0.8, 0], relative_to: cheese_block}
    - {t: 3.6, xyz: [-0.063, 0.0, 0.12], rpy: [0, 0.8, 0], relative_to: cheese_block}
    - {t: 4.4, xyz: [-0.053, 0.02, 0.085], rpy: [0, 0.8, 0], relative_to: cheese_block}
    - {t: 5.0, xyz: [-0.053, 0.02, 0.12], rpy: [0, 0.8, 0], relative_to: cheese_block}
  close_at: [-1.0]
duration: 6.0
seed: 8
ground_truth:
  task_label: poke the food with a fork
  impedance_id: tool_interaction
  gripper_id: fork
outcomes:
  # a controlled poke: the fork's peak force on the cheese inside the band
  - {kind: peak_force_band, object: cheese_block, min: 0.5, max: 8.0}
