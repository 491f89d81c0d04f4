# lift_turn — the example plugin's skill in a task: turn a box by 30° in place with both
# palms, lifting it so that it does not slide on the table.
#
#   pip install ./examples/skill_plugin_template
#   rpo run examples/skill_plugin_template/tasks/lift_turn.yaml
name: lift_turn
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.08, 0.09, 0.08]}
  start: {surface: table, xy: [0.37, 0.0], yaw_deg: 0}
goal:
  stable: {surface: table, xy: [0.37, 0.0], yaw_deg: 30}
skeleton: [lift_turn]
samplers:
  default: heuristic
  settings: {heuristic: {max_rotation_deg: 90}}
preconditions:
  lift_turn: [reorient_region, {name: low_object, settings: {max_height: 0.1}}]
planner: {k_max: 10, timeout_s: 120, seed: 0}
