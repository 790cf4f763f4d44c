# Replay a recorded run through the live pipeline: the taps come from a recording (tmw launch ... --record),
# one per tap the robot makes; the robot is kinematic (no world behind it). With the recording of a
# contour-following run, perception makes the same decisions again.
#   tmw launch configs/contour_following.yaml --record runs/cf.mcap
#   tmw launch configs/replay.yaml --set params.recording=runs/cf.mcap
name: replay
description: perception, action and control fed by the taps of a recorded run
params:
  recording: runs/contour_following.mcap
  mode: active
  threshold: 0.9
  step_mm: 2.0
  start_x_mm: 22.9
  start_y_mm: 0.0
  max_steps: 120
  out: runs/replay
network:
  namespace: replay
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  motor_command:
    module: motor_command
    config:
      backend: {id: kinematic}
    inputs: {commands: action_generation/moves, reflexes: tactile_sensor/reflex}
    clients: {world: null}          # no simulated world: the kinematic robot goes where it is told
  tactile_sensor:
    module: tactile_sensor
    config:
      backend: {id: replay, params: {recording: "${recording}", port: /sim_world/skin}}
    # One recorded tap per tap the robot makes: the module hands motor command's state to the replay.
    inputs: {motor_state: motor_command/state, world_skin: null}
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
      start_x_mm: "${start_x_mm}"
      start_y_mm: "${start_y_mm}"
      max_steps: "${max_steps}"
      ground_truth: false
    inputs:
      decisions: active_perception/decision
      world: null
      motor: motor_command/state
      taps: tactile_sensor/taps
    clients:
      action_rpc: action_generation/rpc
      world_rpc: null
      motor_rpc: motor_command/rpc
      sensor_rpc: tactile_sensor/rpc
