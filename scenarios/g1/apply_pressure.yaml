# Apply pressure: grasp the massage ball from the exercise mat, lift it, press it into the
# mat (commanded 2 cm past contact) and hold, then lift again.
description: Hold the massage ball (right hand) and press it down onto the exercise mat.
objects:
  - {name: exercise_mat, model: exercise_mat.sdf, xyz: [-0.17, -0.10, 0.0], fixed: true}
  - {name: massage_ball, model: massage_ball.sdf, xyz: [-0.18, -0.13, 0.04]}
right:
  waypoints:
    - {t: 1.2, xyz: [-0.04, 0.0, 0.06], relative_to: massage_ball}
    - {t: 2.2, xyz: [0.0, 0.0, 0.004], relative_to: massage_ball}
    - {t: 2.8, xyz: [0.0, 0.0, 0.004], relative_to: massage_ball}
    - {t: 3.4, xyz: [0.0, 0.0, 0.05], relative_to: massage_ball}
    - {t: 4.2, xyz: [0.0, 0.0, -0.016], relative_to: massage_ball}
    - {t: 5.7, xyz: [0.0, 0.0, -0.016], relative_to: massage_ball}
    - {t: 6.3, xyz: [0.0, 0.0, 0.06], relative_to: massage_ball}
  close_at: [2.3]
duration: 7.0
seed: 6
ground_truth:
  task_label: apply pressure with the massage ball
  impedance_id: apply_pressure
  gripper_id: massage_ball
