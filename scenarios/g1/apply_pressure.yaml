# Apply pressure: grasp the massage ball from the exercise mat, lift it, press it into the
# mat (commanded 2 cm past contact) for 1.5 s, then lift it again.
description: Hold the massage ball (right hand) and press it down onto the exercise mat.
objects:
  - {name: exercise_mat, model: exercise_mat.sdf, xyz: [-0.17, -0.10, 0.0], fixed: true}
  - {name: massage_ball, model: massage_ball.sdf, xyz: [-0.18, -0.13, 0.04]}
right:
  waypoints:
    - {t: 1.0, xyz: [-0.07, 0.0, 0.14], relative_to: massage_ball}
    - {t: 1.7, xyz: [-0.045, 0.0, 0.064], relative_to: massage_ball}
    - {t: 2.5, xyz: [0.0, 0.0, 0.004], relative_to: massage_ball}
    - {t: 3.1, xyz: [0.0, 0.0, 0.004], relative_to: massage_ball}
    - {t: 3.7, xyz: [0.0, 0.0, 0.05], relative_to: massage_ball}
    - {t: 4.5, xyz: [0.0, 0.0, -0.016], relative_to: massage_ball}
    - {t: 6.0, xyz: [0.0, 0.0, -0.016], relative_to: massage_ball}
    - {t: 6.6, xyz: [0.0, 0.0, 0.06], relative_to: massage_ball}
  close_at: [2.6]
duration: 7.2
seed: 6
ground_truth:
  task_label: apply pressure with the massage ball
  impedance_id: apply_pressure
  gripper_id: massage_ball
outcomes:
  # the pressing force on the hand stays in the massage band while pressing
  - {kind: force_band, arm: right, window: [4.7, 6.0], min: 2.0, max: 10.0, fraction: 0.8}
