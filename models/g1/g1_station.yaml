# The G1 tabletop station: what build_g1.py changes in example-robot-data's
# g1_29dof_rev_1_0.urdf, and the joint-level control settings the plant uses.
# Gains are for the plant's own PD actuators (PdControllerGains): kp [N m/rad], kd [N m s/rad].
# Effort limits default to the URDF's <limit effort>.

source_urdf: g1_29dof_rev_1_0.urdf

# Visual/collision meshes above this many triangles are decimated (quadric error metric).
max_mesh_faces: 3000

# Pelvis welded to the world at standing height, facing +x (the table).
pelvis_height: 0.793

# Joints that become fixed at 0 (legs locked): every joint whose name starts with one of these.
locked_joint_prefixes: [left_hip, left_knee, left_ankle, right_hip, right_knee, right_ankle]

# Links whose collision geometry is removed: the locked legs and pelvis never touch the
# table or the objects in these scenes (they stand below and behind the table edge).
no_collision_link_prefixes: [pelvis, left_hip, left_knee, left_ankle, right_hip, right_knee, right_ankle]

# PD gains per actuated joint, by name prefix (first match wins).
pd_gains:
  - {prefix: waist, kp: 400.0, kd: 20.0}
  - {prefix: left_shoulder, kp: 150.0, kd: 6.0}
  - {prefix: right_shoulder, kp: 150.0, kd: 6.0}
  - {prefix: left_elbow, kp: 120.0, kd: 4.0}
  - {prefix: right_elbow, kp: 120.0, kd: 4.0}
  - {prefix: left_wrist_roll, kp: 40.0, kd: 1.0}
  - {prefix: right_wrist_roll, kp: 40.0, kd: 1.0}
  - {prefix: left_wrist, kp: 20.0, kd: 0.5}
  - {prefix: right_wrist, kp: 20.0, kd: 0.5}
  - {prefix: left_finger, kp: 5.0, kd: 0.05}
  - {prefix: right_finger, kp: 5.0, kd: 0.05}

# The 1-DoF two-finger gripper that replaces each rubber hand (the paper's G1 has two
# 1-DoF grippers). Frame G = the URDF's *_hand_palm_joint frame on *_wrist_yaw_link, x along
# the forearm. Two fingers hinge about G's z axis at (hinge_x, +-hinge_y); both finger
# joints follow the same closing-angle command, q = 0 fingers parallel, q > 0 closing.
gripper:
  palm_size: [0.035, 0.10, 0.04]      # box, centred at (palm_size[0]/2, 0, 0) in G [m]
  palm_mass: 0.12                      # kg
  hinge_x: 0.035                       # m
  hinge_y: 0.040                       # m
  finger_size: [0.09, 0.012, 0.025]    # length along x, thickness, height [m]
  finger_mass: 0.03                    # kg
  finger_lower: -0.30                  # rad, fully open (common/envelope.py GRIPPER_OPEN)
  finger_upper: 0.45                   # rad, past fingertip contact (GRIPPER_CLOSED)
  finger_effort: 2.0                   # N m
  finger_friction: 1.0                 # Coulomb friction of the finger pads
  pad_modulus: 2.0e+6                  # Pa: rubber finger pads (compliant hydroelastic): a
                                       # contact patch, not a point, so a held object does
                                       # not pivot between the fingers
  tcp_x: 0.095                         # hand (tool) point H: between the fingers [m]

# The simulated plant: discrete SAP-family solver (the PD actuators need it) with
# hydroelastic contact where both geometries have hydroelastic properties. SAP is
# implicit in contact and in the PD actuators, so 10 ms (two steps per 50 Hz control
# period) is stable; benchmarks/g1_station.py --time-step compares it with 5 ms.
# (Drake's MultibodyPlantConfig: fields not given keep Drake's defaults.)
plant:
  time_step: 0.01
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged

# Joint-space control: differential IK rate, and the gripper's open/close ramp.
control:
  diff_ik_period: 0.02          # s, 50 Hz like the paper's impedance loop
  gripper_ramp: 0.4             # s, linear ramp of the finger target on open/close
  max_hand_speed: 0.4           # m/s, clamp of the inferred Cartesian velocity
  max_hand_rate: 1.5            # rad/s
  posture_gain: 0.05            # null-space pull toward the initial posture
  # Until perception and retrieval choose them (issues 4, 5), both arms use these:
  default_K: [3.0, 3.0, 3.0]    # paper scale
  default_D: [2.0, 2.0, 2.0]    # paper scale
  default_gripper_angle: 0.30   # rad

# Cartesian impedance law (systems/g1/impedance.py) and external-force estimator
# (systems/g1/force_estimator.py). K, D come in the databases' (paper's) scale and map to SI
# by K_SI = k_si_per_unit * K, D_SI = d_si_per_unit * D.
impedance:
  period: 0.02                  # s, 50 Hz as in the paper
  virtual_mass: 1.0             # kg per axis, fixed
  k_si_per_unit: 100.0          # N/m per paper unit
  d_si_per_unit: 20.0           # N s/m per paper unit
  observer_gain: 50.0           # 1/s: the estimate lags with time constant 20 ms
  # Targets of the joint PD moved by -J^T F_ext/kp (systems/g1/joint_targets.py): the
  # object then feels the law's K, not K in series with the joints' PD springs (0.4-0.9 K).
  # Off: the database's gains were calibrated on the uncompensated arm (docs/g1_compliance.md).
  compensate_deflection: false
  deflection_time_constant: 0.3 # s: low-passed, so the contact dynamics keep the PD's spring
  # Contact reflex (systems/g1/contact_reflex.py): before its planned contact an arm whose
  # estimated hand force exceeds K_min * reflex_max_deviation (>= reflex_min_force) stops:
  # it holds its compliant pose moved reflex_retreat along the force, gripper held.
  reflex_max_deviation: 0.025   # m: 3.75-15 N over the database's K 1.5-6
  reflex_min_force: 3.0         # N
  reflex_retreat: 0.03          # m
  reflex_grasp_lead: 0.1        # s before the first gripper close

# Torque-level Cartesian impedance (--control torque, systems/g1/torque_impedance.py): the
# arms' joints take pure effort (no PD gains; effort limits kept), τ = g(q) + Jᵀ W + damping
# + null-space posture. K, D per axis are the retrieved ones, scaled as `impedance` above
# (the same N/m); these are the fixed gains. Rotation: the hand's rotational inertia is
# ~6e-4 kg m², so K_R = 10 N m/rad is ~130 rad/s, below the 10 ms step's limit of 200.
torque:
  rotational_stiffness: 10.0    # N m/rad
  rotational_damping: 0.3       # N m s/rad
  posture_stiffness: 5.0        # N m/rad, per arm joint, null space only
  posture_damping: 0.5          # N m s/rad
  singular_damping: 1.0e-3      # λ² added to J M⁻¹ Jᵀ

# Perception -> retrieval: a label whose confidence (product of the yes/no answer
# probabilities along the question path) is below this gives retrieval's safe fallback.
perception:
  min_label_confidence: 0.5

# Head RGB-D camera on the URDF's d435_link (x forward, z up; the optical frame is
# rotated to Drake's camera convention, z forward, y down, in models/g1/scene.py, with each
# instance's viewpoint jitter). RealSense D435 colour stream at 640 x 480: fx = fy = 615 px
# (55 x 42 deg field of view). Drake's CameraConfig: fields not given keep Drake's defaults.
camera:
  name: head_camera
  width: 640
  height: 480
  focal: !FocalLength {x: 615.0, y: 615.0}
  clipping_near: 0.05           # m
  clipping_far: 4.0             # m
  z_near: 0.1                   # m, D435 minimum range
  z_far: 3.0                    # m
  X_PB: {base_frame: d435_link} # the mounting body (the optical frame's pose is in scene.py)
  renderer_name: vtk
  background: {rgba: [0.82, 0.86, 0.90, 1.0]}  # the renderer's clear colour
  fps: 1.0                      # the streaming camera renders at its own rate, not every step
  rgb: true
  depth: true

# The table's top-centre in world (table.sdf has its origin at the top surface).
table_xyz: [0.55, 0.0, 0.78]

# Initial posture every scenario starts from (a scenario's initial_posture overrides
# joints by name): hands beside the work area, out of the head camera's view of the table.
default_posture:
  left_shoulder_pitch_joint: -0.3
  left_shoulder_roll_joint: 0.65
  left_elbow_joint: 0.2
  left_wrist_pitch_joint: 0.6
  right_shoulder_pitch_joint: -0.3
  right_shoulder_roll_joint: -0.65
  right_elbow_joint: 0.2
  right_wrist_pitch_joint: 0.6
