# Pick up a ripe tomato with the right hand (fragile: a crushing grip splits it).
description: Pick up the ripe tomato from the table (right hand) and hold it; a basket stands on the left.
objects:
  - {name: tomato, model: tomato.sdf, xyz: [-0.18, -0.13, 0.03]}
  - {name: basket, model: basket.sdf, xyz: [-0.08, 0.16, 0.0], fixed: true}
right:
  waypoints:
    - {t: 1.0, xyz: [-0.07, 0.0, 0.14], relative_to: tomato}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.064], relative_to: tomato}
    - {t: 2.5, xyz: [0.0, 0.0, 0.004], relative_to: tomato}
    - {t: 3.1, xyz: [0.0, 0.0, 0.004], relative_to: tomato}
    - {t: 4.1, xyz: [0.0, 0.0, 0.144], relative_to: tomato}
  close_at: [2.6]
duration: 6.5
seed: 2
ground_truth:
  task_label: pick up the ripe tomato
  impedance_id: pick_tomato
  gripper_id: tomato
outcomes:
  - {kind: lifted, object: tomato, height: 0.10, hold: 2.0, max_slip: 0.01}
  # a ripe tomato bruises from about 15 N of squeeze
  - {kind: max_force, object: tomato, max: 15.0}
