# Bimanual placement: the right (softer) arm moves the egg onto its plate, the left arm
# moves the sauce bottle onto the other plate. Both are lowered 1.5 cm past contact, so
# the arm's stiffness sets the placing force.
description: Pick the egg (right) and the sauce bottle (left) and set each down on its plate.
objects:
  - {name: egg, model: egg.sdf, xyz: [-0.19, -0.17, 0.022], rpy: [0, 1.5708, 0]}
  - {name: sauce_bottle, model: sauce_bottle.sdf, xyz: [-0.20, 0.22, 0.08]}
  - {name: egg_plate, model: placement_plate.sdf, xyz: [-0.15, -0.04, 0.0], fixed: true}
  - {name: bottle_plate, model: placement_plate.sdf, xyz: [-0.15, 0.12, 0.0], fixed: true}
right:
  waypoints:
    - {t: 1.2, xyz: [-0.04, 0.0, 0.06], relative_to: egg}
    - {t: 2.2, xyz: [0.0, 0.0, 0.004], relative_to: egg}
    - {t: 2.8, xyz: [0.0, 0.0, 0.004], relative_to: egg}
    - {t: 3.6, xyz: [0.0, 0.0, 0.08], relative_to: egg}
    - {t: 4.8, xyz: [0.0, 0.0, 0.08], relative_to: egg_plate}
    - {t: 5.8, xyz: [0.0, 0.0, 0.021], relative_to: egg_plate}
    - {t: 6.4, xyz: [0.0, 0.0, 0.021], relative_to: egg_plate}
    - {t: 7.4, xyz: [-0.04, 0.0, 0.08], relative_to: egg_plate}
  close_at: [2.3]
  open_at: [6.4]
left:
  waypoints:
    - {t: 1.2, xyz: [-0.04, 0.0, 0.04], relative_to: sauce_bottle}
    - {t: 2.2, xyz: [0.0, 0.0, -0.02], relative_to: sauce_bottle}
    - {t: 2.8, xyz: [0.0, 0.0, -0.02], relative_to: sauce_bottle}
    - {t: 3.6, xyz: [0.0, 0.0, 0.04], relative_to: sauce_bottle}
    - {t: 4.8, xyz: [0.0, 0.0, 0.13], relative_to: bottle_plate}
    - {t: 5.8, xyz: [0.0, 0.0, 0.055], relative_to: bottle_plate}
    - {t: 6.4, xyz: [0.0, 0.0, 0.055], relative_to: bottle_plate}
    - {t: 7.4, xyz: [-0.04, 0.0, 0.12], relative_to: bottle_plate}
  close_at: [2.3]
  open_at: [6.4]
duration: 8.0
seed: 5
ground_truth:
  task_label: bimanual placement of an egg and a sauce bottle
  impedance_id: dual_placement
  gripper_id: egg_and_sauce_bottle
