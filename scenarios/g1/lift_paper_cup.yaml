# Lift an empty paper cup with the left hand (deformable: squeezing folds it).
description: Lift the paper cup with the left hand and hold it; a coffee spill mark lies on the right.
objects:
  - {name: paper_cup, model: paper_cup.sdf, xyz: [-0.19, 0.13, 0.045]}
  - {name: spill, model: spill.sdf, xyz: [-0.05, -0.15, 0.0], fixed: true}
left:
  waypoints:
    - {t: 1.0, xyz: [-0.07, 0.0, 0.12], rpy: [0, 0.6, 0], relative_to: paper_cup}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.060], rpy: [0, 0.6, 0], relative_to: paper_cup}
    - {t: 2.5, xyz: [0.0, 0.0, 0.0], rpy: [0, 0.6, 0], relative_to: paper_cup}
    - {t: 3.1, xyz: [0.0, 0.0, 0.0], rpy: [0, 0.6, 0], relative_to: paper_cup}
    - {t: 4.1, xyz: [0.0, 0.0, 0.140], rpy: [0, 0.6, 0], relative_to: paper_cup}
  close_at: [2.6]
duration: 6.5
seed: 3
ground_truth:
  task_label: lift the paper cup with the left hand
  impedance_id: lift_paper_cup
  gripper_id: paper_cup
outcomes:
  - {kind: lifted, object: paper_cup, height: 0.10, hold: 2.0, max_slip: 0.01}
  # a thin-walled paper cup buckles at roughly 5-10 N of side load
  - {kind: max_force, object: paper_cup, max: 6.0}
