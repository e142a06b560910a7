# Follow an irregular surface: the closed right hand sweeps sideways along a foam board
# with three bumps, commanded on a straight line 1 cm below the board's top, so only
# compliance lets it ride over the bumps while keeping contact.
description: Sweep the closed right hand along the bumpy foam board, keeping contact.
objects:
  - {name: wavy_board, model: wavy_board.sdf, xyz: [-0.18, -0.08, 0.0], rpy: [0, 0, 1.5708], fixed: true}
right:
  waypoints:
    - {t: 1.2, xyz: [0.0, -0.17, 0.07], rpy: [0, 1.1, 0], relative_to: wavy_board}
    - {t: 2.0, xyz: [0.0, -0.17, 0.035], rpy: [0, 1.1, 0], relative_to: wavy_board}
    - {t: 5.5, xyz: [0.0, 0.15, 0.035], rpy: [0, 1.1, 0], relative_to: wavy_board}
    - {t: 6.2, xyz: [0.0, 0.15, 0.09], rpy: [0, 1.1, 0], relative_to: wavy_board}
  close_at: [-1.0]
duration: 7.0
seed: 7
ground_truth:
  task_label: follow an irregular surface with the right hand
  impedance_id: follow_surface
  gripper_id: closed_empty
outcomes:
  # contact kept along the sweep, without ploughing through the bumps
  - {kind: contact_kept, arm: right, window: [2.2, 5.5], fraction: 0.9, max: 15.0}
