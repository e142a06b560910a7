# Lift a plush teddy bear with the left hand (soft).
description: Lift the plush toy with the left hand and hold it.
objects:
  - {name: plush_toy, model: plush_toy.sdf, xyz: [-0.19, 0.13, 0.05], rpy: [0, 0, 3.14159]}
left:
  waypoints:
    - {t: 1.0, xyz: [-0.08, 0.0, 0.11], rpy: [0, 0.6, 0], relative_to: plush_toy}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.048], rpy: [0, 0.6, 0], relative_to: plush_toy}
    - {t: 2.5, xyz: [0.0, 0.0, -0.012], rpy: [0, 0.6, 0], relative_to: plush_toy}
    - {t: 3.1, xyz: [0.0, 0.0, -0.012], rpy: [0, 0.6, 0], relative_to: plush_toy}
    - {t: 4.1, xyz: [0.0, 0.0, 0.128], rpy: [0, 0.6, 0], relative_to: plush_toy}
  close_at: [2.6]
duration: 6.5
seed: 4
ground_truth:
  task_label: lift the plush toy with the left hand
  impedance_id: lift_plush_toy
  gripper_id: plush_toy
outcomes:
  - {kind: lifted, object: plush_toy, height: 0.10, hold: 2.0, max_slip: 0.01}
