# The Fetch home station (diagrams/fetch/station.py): the plant, the joint-level control
# rate and gains, and the head camera. Loaded by models/fetch/config.py (FetchStationConfig).
# A scenario (scenarios/fetch/*.yaml) starts from these and may override `plant`,
# `control_period`, `camera` and `gains` field by field (e.g. `camera: {width: 320}`).

# Discrete plant (SAP) at 1/150 s (6.7 ms) with hydroelastic contact and point-contact
# fallback: the largest step tried that keeps the expert's grasps. At 10 ms held objects
# turn in the grasp and small ones tip over when released (46/52 strict with the rigid
# target; sap_near_rigid_threshold 0.1 at 10 ms: 32/40); at 5 ms it is about 1.15x slower
# (README, Fetch speed). (Drake's MultibodyPlantConfig: fields not given keep Drake's
# defaults.)
plant:
  time_step: 0.006666666666666667   # s, 1/150
  discrete_contact_approximation: sap
  contact_model: hydroelastic_with_fallback

# Sample period of the controllers' commands to the plant (desired state, gravity
# feed-forward) [s].
control_period: 0.01

# Head RGB-D camera (Drake's CameraConfig, applied with ApplyCameraConfig) on the MJCF's
# optical frame (+z forward, +x right, +y down; scoped name in the plant: Parser scope
# "fetch", model "fetch"): 640 x 480, vertical field of view 50 deg (the MJCF's
# head_camera_rgb fovy), the render world's VTK renderer. The images reach the systems
# through ports; nothing is published over LCM. Fields not given keep Drake's defaults.
camera:
  name: head_camera
  width: 640
  height: 480
  focal: !FovDegrees {y: 50.0}
  clipping_near: 0.05   # m
  clipping_far: 15.0    # m
  z_near: 0.05          # m
  z_far: 10.0           # m
  X_PB: {base_frame: "fetch::fetch::head_camera_rgb_optical_frame"}
  renderer_name: vtk
  rgb: true
  depth: true
  label: true

# PD gains of the plant's actuators (PdControllerGains), per group.
gains:
  base_kp: 2.0e+4       # base x / y prismatic joints [N/m]
  base_kd: 4.0e+3       # [N s/m]
  yaw_kp: 4.0e+3        # base yaw [N m/rad]
  yaw_kd: 1.0e+3        # [N m s/rad]
  torso_kp: 2.0e+4      # torso lift [N/m]
  torso_kd: 2.0e+3      # [N s/m]
  # Arm joints shoulder_pan .. wrist_roll [N m/rad, N m s/rad].
  arm_kp: [600.0, 600.0, 400.0, 400.0, 200.0, 200.0, 100.0]
  arm_kd: [60.0, 60.0, 40.0, 40.0, 20.0, 20.0, 10.0]
  head_kp: 40.0         # head pan / tilt
  head_kd: 4.0
  # Fingers [N/m, N s/m]; the closing force saturates at the URDF effort limit (60 N).
  finger_kp: 2000.0
  finger_kd: 40.0
