# Lift an empty paper cup with the left hand (deformable: squeezing folds it).
description: Lift the paper cup with the left hand and hold it; a sauce-free table with a spill mark on the right.
objects:
  - {name: paper_cup, model: paper_cup.sdf, xyz: [-0.19, 0.13, 0.045]}
  - {name: spill, model: spill.sdf, xyz: [-0.05, -0.15, 0.0], fixed: true}
left:
  waypoints:
    - {t: 1.2, xyz: [-0.045, 0.0, 0.06], relative_to: paper_cup}
    - {t: 2.2, xyz: [0.0, 0.0, 0.0], relative_to: paper_cup}
    - {t: 2.8, xyz: [0.0, 0.0, 0.0], relative_to: paper_cup}
    - {t: 3.8, xyz: [0.0, 0.0, 0.12], relative_to: paper_cup}
  close_at: [2.3]
duration: 6.0
seed: 3
ground_truth:
  task_label: lift the paper cup with the left hand
  impedance_id: lift_paper_cup
  gripper_id: paper_cup
