# Run-time facts of the ABB YuMi with flat palms (the robot description is yumi_palms.urdf,
# generated from the same fact sheet by make_urdf.py). Units: metres, radians, newtons.
robot: yumi_palms
urdf: yumi_palms.urdf

# Configuration vectors are (left 7, right 7) in this joint order.
arm_joint_order:
  left: [yumi_joint_1_l, yumi_joint_2_l, yumi_joint_7_l, yumi_joint_3_l, yumi_joint_4_l, yumi_joint_5_l, yumi_joint_6_l]
  right: [yumi_joint_1_r, yumi_joint_2_r, yumi_joint_7_r, yumi_joint_3_r, yumi_joint_4_r, yumi_joint_5_r, yumi_joint_6_r]
home_configuration:
  left: [-0.473, -1.45, 1.091, 0.031, 0.513, 0.77, -1.669]
  right: [0.413, -1.325, -1.04, -0.053, -0.484, 0.841, -1.546]

# Link groups: the names used in collision allow-lists ("arm_left", "palm_right", ...).
links:
  arm:
    left: [yumi_link_1_l, yumi_link_2_l, yumi_link_3_l, yumi_link_4_l, yumi_link_5_l, yumi_link_6_l, yumi_link_7_l]
    right: [yumi_link_1_r, yumi_link_2_r, yumi_link_3_r, yumi_link_4_r, yumi_link_5_r, yumi_link_6_r, yumi_link_7_r]
  palm:
    left: [yumi_palm_l, yumi_gel_l]
    right: [yumi_palm_r, yumi_gel_r]
  gel: {left: yumi_gel_l, right: yumi_gel_r}
  tip: {left: yumi_tip_l, right: yumi_tip_r}
  body: [yumi_body]
  table: table_top

# Self-collision: pairs of links of one arm (links 1..7, palm, gel in chain order) that
# are at most this many joints apart are never checked (their padded hulls overlap around
# the joints between them), nor are these pairs of physically adjacent links: the first
# links sit on the shoulder housings of the body (their hulls overlap it by ~1 cm at every
# configuration) and the second links turn against them (up to ~1 cm at some). The two
# first links' hulls never meet within the joint limits, so that pair is checked.
self_collision:
  skip_chain_distance: 3
  skip_pairs:
    - [yumi_body, yumi_link_1_l]
    - [yumi_body, yumi_link_1_r]
    - [yumi_body, yumi_link_2_l]
    - [yumi_body, yumi_link_2_r]

# Passive wrist compliance: each palm and gel joint is position-controlled towards 0 with
# these gains and this maximum force, so that small penetrations are taken up.
compliance:
  joints:
    left: [yumi_palm_l, yumi_gel_l]
    right: [yumi_palm_r, yumi_gel_r]
  position_gains: [1.0, 0.1]
  max_force_N: 1.0

# Position control of the arm joints.
arm_control:
  max_force: 300.0
  position_gain: 0.3
  velocity_gain: 1.0

gel_lateral_friction: 1.0
table_lateral_friction: 0.2

# Four RGB-D cameras beyond the table's corners sharing one focal point.
cameras:
  width: 640
  height: 480
  fov_deg: 60
  znear: 0.01
  zfar: 10.0
  focal_point: [0.35, 0.0, 0.15]
  distance: 0.9
  eye_z: 0.75
  names: [front_left, back_left, back_right, front_right]
  azimuths_deg: [45, 135, -135, -45]
  report:
    eye: [1.45, 0.0, 1.0]
    target: [0.2, 0.0, 0.3]
    fov_deg: 50
