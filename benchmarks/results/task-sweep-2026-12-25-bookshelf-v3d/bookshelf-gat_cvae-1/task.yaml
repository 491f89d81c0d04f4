# the task of this run, as validated (overrides applied); rpo replay benchmarks/results/task-sweep-2026-12-25-bookshelf-v3d/bookshelf-gat_cvae-1 reads it
name: bookshelf
description: ''
backend: pybullet
backend_settings: {}
robot: yumi_palms
surfaces:
- name: table
  kind: table
  size:
  - 0.979
  - 1.0
  - 0.0191
  top:
  - 0.11091
  - 0.0
  - 0.1
  yaw_deg: 0.0
  friction: 0.2
  legs: true
- name: shelf
  kind: box
  size:
  - 0.16
  - 0.24
  - 0.02
  top:
  - 0.42
  - 0.26
  - 0.2
  yaw_deg: 0.0
  friction: 0.2
  legs: true
object:
  shape:
    type: cuboid
    size:
    - 0.16
    - 0.12
    - 0.07
  start:
    surface: table
    xy:
    - 0.44
    - -0.16
    yaw_deg: 80.0
    rpy_deg:
    - 0.0
    - 0.0
    - 0.0
  mass: 0.3
  friction: 0.5
  color:
  - 0.85
  - 0.2
  - 0.2
  - 1.0
goal:
  pose: null
  stable:
    surface: shelf
    xy:
    - 0.42
    - 0.26
    yaw_deg: 90.0
    rpy_deg:
    - 90.0
    - 0.0
    - 0.0
  relative: null
skeleton:
- skill: pull_right
  target: null
- skill: pull_right
  target: null
- skill: pull_right
  target: null
- skill: grasp_reorient
  target: null
- skill: pick_place
  target: shelf
samplers:
  default: gat_cvae
  per_skill: {}
  settings: {}
preconditions:
  grasp_reorient:
  - name: reorient_region
    settings:
      x_range:
      - 0.34
      - 0.46
skill_settings: {}
planner:
  k_max: 10
  timeout_s: 300.0
  seed: 0
execution:
  success_cm: 3.0
  success_deg: 20.0
  replan: true
  replan_cm: 1.5
  replan_deg: 5.0
  replan_timeout_s: 60.0
  max_replans: 3
  video:
    enabled: false
    width: 288
    height: 216
    fps: 8.0
    speed: 3.0
    format: auto
perception:
  width: 640
  height: 480
  fov_deg: 60.0
  n_points: 100
  noise:
    enabled: false
    axial_base: 0.0012
    axial_quadratic: 0.0019
    lateral_px: 0.5
    quantization: 0.001
