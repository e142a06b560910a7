# Lift a plush teddy bear with the left hand (soft).
description: Lift the plush toy with the left hand and hold it.
objects:
  - {name: plush_toy, model: plush_toy.sdf, xyz: [-0.19, 0.13, 0.05], rpy: [0, 0, 3.14159]}
left:
  waypoints:
    - {t: 1.2, xyz: [-0.045, 0.0, 0.05], relative_to: plush_toy}
    - {t: 2.2, xyz: [0.0, 0.0, -0.012], relative_to: plush_toy}
    - {t: 2.8, xyz: [0.0, 0.0, -0.012], relative_to: plush_toy}
    - {t: 3.8, xyz: [0.0, 0.0, 0.108], relative_to: plush_toy}
  close_at: [2.3]
duration: 6.0
seed: 4
ground_truth:
  task_label: lift the plush toy with the left hand
  impedance_id: lift_plush_toy
  gripper_id: plush_toy
