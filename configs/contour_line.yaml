# Contour following of a straight edge (thesis Fig. 4.7): one angle class all along the object.
#   tmw launch configs/contour_line.yaml --set params.angle_deg=135 --set params.mode=passive
name: contour_line
description: active Bayesian contour following of a simulated straight edge
params:
  mode: active
  threshold: 0.9
  angle_deg: 45.0         # the edge's outward normal
  step_mm: 2.0
  seed: 1
  max_steps: 30
  out: runs/contour_line
network:
  namespace: contour_line
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  sim_world:
    module: sim_world
    config:
      object: {kind: line, angle_deg: "${angle_deg}"}
      seed: "${seed}"
  motor_command:
    module: motor_command
    inputs: {commands: action_generation/moves, reflexes: tactile_sensor/reflex}
    clients: {world: sim_world/robot}
  tactile_sensor:
    module: tactile_sensor
    inputs: {motor_state: motor_command/state, world_skin: sim_world/skin}
  active_perception:
    module: active_perception
    config: {mode: "${mode}", threshold: "${threshold}"}
    inputs: {taps: tactile_sensor/taps}
  action_generation:
    module: action_generation
    config: {step_mm: "${step_mm}"}
    inputs: {decisions: active_perception/decision, control: controller/control}
  controller:
    module: controller
    ends_application: true
    config:
      experiment: contour_following
      out: "${out}"
      start_x_mm: 0.0
      start_y_mm: 0.0
      max_steps: "${max_steps}"
    inputs:
      decisions: active_perception/decision
      world: sim_world/state
      motor: motor_command/state
      taps: tactile_sensor/taps
    clients:
      action_rpc: action_generation/rpc
      world_rpc: sim_world/rpc
      motor_rpc: motor_command/rpc
      sensor_rpc: tactile_sensor/rpc
