# Contour following of a circle with all six modules as processes (thesis Algorithm 2, Fig. 4.8/4.10).
#   tmw launch configs/contour_following.yaml --set params.mode=passive --set params.threshold=0.5
# Results: ${out}/results.json and ${out}/contour.png.
name: contour_following
description: active Bayesian contour following of a simulated circle
params:
  mode: active            # active | passive
  threshold: 0.9          # belief threshold
  strategy: none          # none | smc1 | smc2 (thesis chapter 5)
  alpha: 0.0              # confidence in the forward model, 0..1, or adaptive (chapter 6)
  repositioning: fixation # fixation (eq. 3.12) | infogain (expected information gain)
  radius_mm: 22.9         # one 2 mm step turns the edge by one angle class (5 degrees)
  step_mm: 2.0
  seed: 1
  max_steps: 120
  out: runs/contour_following
network:
  namespace: contour
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  sim_world:
    module: sim_world
    config:
      object: {kind: circle, radius_mm: "${radius_mm}"}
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
    config: {mode: "${mode}", threshold: "${threshold}", strategy: "${strategy}", alpha: "${alpha}",
             repositioning: "${repositioning}"}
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
      start_x_mm: "${radius_mm}"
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
