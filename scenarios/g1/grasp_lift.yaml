# Grasp the wooden block from the table with the right hand, lift it 14 cm and hold it 2 s.
# The hand turns with the block's randomized yaw (turn_with_frame), so the fingers close
# across two faces; closing across a yawed cube let it turn and slip in 2 of 8 seeds.
description: Grasp a wooden block from the table (right hand), lift it and hold it.
objects:
  - {name: wooden_block, model: wooden_block.sdf, xyz: [-0.18, -0.13, 0.025]}
right:
  waypoints:
    - {t: 1.0, xyz: [-0.07, 0.0, 0.14], relative_to: wooden_block, turn_with_frame: true}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.072], relative_to: wooden_block, turn_with_frame: true}
    - {t: 2.5, xyz: [0.0, 0.0, 0.012], relative_to: wooden_block, turn_with_frame: true}
    - {t: 3.1, xyz: [0.0, 0.0, 0.012], relative_to: wooden_block, turn_with_frame: true}
    - {t: 4.1, xyz: [0.0, 0.0, 0.152], relative_to: wooden_block, turn_with_frame: true}
  close_at: [2.6]
duration: 6.5
seed: 1
ground_truth:
  task_label: grasp the wooden block from the table and lift it
  impedance_id: grasp_lift
  gripper_id: wooden_block
outcomes:
  - {kind: lifted, object: wooden_block, height: 0.10, hold: 2.0, max_slip: 0.01}
