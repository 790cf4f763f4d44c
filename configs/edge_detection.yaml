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
  motor_command: {module: motor_command}
  tactile_sensor: {module: tactile_sensor}
  active_perception:
    module: active_perception
    config: {mode: "${mode}", threshold: "${threshold}", decide_on: position}
  action_generation:
    module: action_generation
    config: {explore: false}
  controller:
    module: controller
    ends_application: true
    config:
      experiment: edge_detection
      out: "${out}"
      start_x_mm: "${start_offset_mm}"
      start_y_mm: 0.0
      peers: [sim_world, motor_command, tactile_sensor, active_perception, action_generation]
