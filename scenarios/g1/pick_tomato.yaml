# Pick up a ripe tomato with the right hand (fragile: a crushing grip splits it).
description: Pick up the ripe tomato from the table (right hand) and hold it; a basket stands on the left.
objects:
  - {name: tomato, model: tomato.sdf, xyz: [-0.18, -0.13, 0.03]}
  - {name: basket, model: basket.sdf, xyz: [-0.08, 0.16, 0.0], fixed: true}
right:
  waypoints:
    - {t: 1.2, xyz: [-0.04, 0.0, 0.06], relative_to: tomato}
    - {t: 2.2, xyz: [0.0, 0.0, 0.004], relative_to: tomato}
    - {t: 2.8, xyz: [0.0, 0.0, 0.004], relative_to: tomato}
    - {t: 3.8, xyz: [0.0, 0.0, 0.124], relative_to: tomato}
  close_at: [2.3]
duration: 6.0
seed: 2
ground_truth:
  task_label: pick up the ripe tomato
  impedance_id: pick_tomato
  gripper_id: tomato
