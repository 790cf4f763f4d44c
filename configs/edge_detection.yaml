# Edge detection (thesis Algorithm 1): from a start off the edge, reposition until the position belief
# crosses the threshold.
#   tmw launch configs/edge_detection.yaml --set params.start_offset_mm=-6 --set params.mode=passive
name: edge_detection
description: find the edge of a simulated straight object by active repositioning
params:
  mode: active
  threshold: 0.9
  angle_deg: 0.0
  start_offset_mm: -5.0   # signed distance of the start from the edge along its normal (negative: on the flat)
  seed: 1
  out: runs/edge_detection
network:
  namespace: edge_detection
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
    config: {mode: "${mode}", threshold: "${threshold}", decide_on: position}
    inputs: {taps: tactile_sensor/taps}
  action_generation:
    module: action_generation
    config: {explore: false}
    inputs: {decisions: active_perception/decision, control: controller/control}
  controller:
    module: controller
    ends_application: true
    config:
      experiment: edge_detection
      out: "${out}"
      start_x_mm: "${start_offset_mm}"
      start_y_mm: 0.0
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
