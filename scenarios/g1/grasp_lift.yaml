# Grasp the wooden block from the table with the right hand and lift it 12 cm.
description: Grasp a wooden block from the table (right hand), lift it and hold it.
objects:
  - {name: wooden_block, model: wooden_block.sdf, xyz: [-0.18, -0.13, 0.025], rpy: [0, 0, 0]}
right:
  waypoints:
    - {t: 1.2, xyz: [-0.04, 0.0, 0.06], rpy: [0, 0.9, 0], relative_to: wooden_block}
    - {t: 2.2, xyz: [0.0, 0.0, 0.012], rpy: [0, 0.9, 0], relative_to: wooden_block}
    - {t: 2.8, xyz: [0.0, 0.0, 0.012], rpy: [0, 0.9, 0], relative_to: wooden_block}
    - {t: 3.8, xyz: [0.0, 0.0, 0.132], rpy: [0, 0.9, 0], relative_to: wooden_block}
  close_at: [2.3]
duration: 6.0
seed: 1
ground_truth:
  task_label: grasp the wooden block from the table and lift it
  impedance_id: grasp_lift
  gripper_id: wooden_block
