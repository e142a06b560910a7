# Bimanual placement: the right (softer) arm moves the egg onto its plate, the left arm
# moves the sauce bottle onto the other plate. Both are lowered 1.5 cm past contact, so
# the arm's stiffness sets the placing force.
description: Pick the egg (right) and the sauce bottle (left) and set each down on its plate.
objects:
  - {name: egg, model: egg.sdf, xyz: [-0.19, -0.17, 0.022], rpy: [0, 1.5708, 0]}
  - {name: sauce_bottle, model: sauce_bottle.sdf, xyz: [-0.20, 0.20, 0.08]}
  - {name: egg_plate, model: placement_plate.sdf, xyz: [-0.15, -0.06, 0.0], fixed: true}
  - {name: bottle_plate, model: placement_plate.sdf, xyz: [-0.15, 0.10, 0.0], fixed: true}
right:
  waypoints:
    - {t: 1.0, xyz: [-0.07, 0.0, 0.14], relative_to: egg}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.064], relative_to: egg}
    - {t: 2.5, xyz: [0.0, 0.0, 0.004], relative_to: egg}
    - {t: 3.1, xyz: [0.0, 0.0, 0.004], relative_to: egg}
    - {t: 3.9, xyz: [0.0, 0.0, 0.08], relative_to: egg}
    - {t: 5.1, xyz: [0.0, 0.0, 0.08], relative_to: egg_plate}
    - {t: 6.1, xyz: [0.0, 0.0, 0.021], relative_to: egg_plate}
    - {t: 6.7, xyz: [0.0, 0.0, 0.021], relative_to: egg_plate}
    - {t: 7.7, xyz: [-0.04, 0.0, 0.08], relative_to: egg_plate}
  close_at: [2.6]
  open_at: [6.7]
left:
  waypoints:
    - {t: 0.6, xyz: [-0.11, 0.09, 0.0], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 1.1, xyz: [-0.11, 0.0, 0.0], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 1.7, xyz: [-0.06, 0.0, -0.02], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 2.5, xyz: [0.0, 0.0, -0.02], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 3.1, xyz: [0.0, 0.0, -0.02], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 3.9, xyz: [0.0, 0.0, 0.03], rpy: [0, 0.6, 0], relative_to: sauce_bottle}
    - {t: 5.1, xyz: [0.0, 0.0, 0.09], rpy: [0, 0.6, 0], relative_to: bottle_plate}
    - {t: 6.1, xyz: [0.0, 0.0, 0.055], rpy: [0, 0.6, 0], relative_to: bottle_plate}
    - {t: 6.7, xyz: [0.0, 0.0, 0.055], rpy: [0, 0.6, 0], relative_to: bottle_plate}
    - {t: 7.7, xyz: [-0.06, 0.0, 0.07], rpy: [0, 0.6, 0], relative_to: bottle_plate}
  close_at: [2.6]
  open_at: [6.7]
duration: 8.5
seed: 5
ground_truth:
  task_label: bimanual placement of an egg and a sauce bottle
  impedance_id: dual_placement
  gripper_id: egg_and_sauce_bottle
outcomes:
  # egg intact: peak contact force below the shell's failure load. A hen's egg breaks at
  # about 25-45 N between flat plates; 25 N is the conservative end.
  - {kind: max_force, object: egg, max: 25.0}
  - {kind: placed, object: egg, zone: egg_plate, radius: 0.05, max_tilt_deg: 20}
  - {kind: placed, object: sauce_bottle, zone: bottle_plate, radius: 0.05, max_tilt_deg: 20}
