# Contour following of a circle with a finger assembly of three fingertips (thesis future work, chapter 7):
# one tactile sensor per fingertip, their taps joined tap by tap and their likelihoods fused.
#   tmw launch configs/multi_fingertip.yaml --set params.threshold=0.9
# Results: ${out}/results.json and ${out}/contour.png. docs/perception-library.md, "Several fingertips".
name: multi_fingertip
description: contour following of a simulated circle with three fingertips, their evidence fused
params:
  threshold: 0.9          # belief threshold
  spacing_mm: 2.0         # between neighbouring fingertips, along the edge normal
  radius_mm: 22.9
  step_mm: 2.0
  seed: 1
  max_steps: 60
  out: runs/multi_fingertip
network:
  namespace: fingertips
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  sim_world:
    module: sim_world
    config:
      object: {kind: circle, radius_mm: "${radius_mm}"}
      seed: "${seed}"
      # The reference fingertip (the robot's pose) first; its skin goes out on /sim_world/skin, the
      # others' on /sim_world/skin_1 and /sim_world/skin_2.
      fingertips:
        - {along_mm: 0.0}
        - {along_mm: "-${spacing_mm}"}
        - {along_mm: "${spacing_mm}"}
  motor_command:
    module: motor_command
    inputs: {commands: action_generation/moves, reflexes: tactile_sensor/reflex}
    clients: {world: sim_world/robot}
  tactile_sensor:             # the reference fingertip (its reflex reaches motor command)
    module: tactile_sensor
    inputs: {motor_state: motor_command/state, world_skin: sim_world/skin}
  tactile_sensor_1:
    module: tactile_sensor
    inputs: {motor_state: motor_command/state, world_skin: sim_world/skin_1}
  tactile_sensor_2:
    module: tactile_sensor
    inputs: {motor_state: motor_command/state, world_skin: sim_world/skin_2}
  fingertip_taps:             # one stacked tap per robot tap, the reference fingertip's rows first
    module: fingertip_taps
    inputs: {fingertip_0: tactile_sensor/taps, fingertip_1: tactile_sensor_1/taps,
             fingertip_2: tactile_sensor_2/taps}
  active_perception:
    module: active_perception
    config:
      threshold: "${threshold}"
      fingertips: [0.0, "-${spacing_mm}", "${spacing_mm}"]
    inputs: {taps: fingertip_taps/taps}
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
      taps: fingertip_taps/taps
    clients:
      action_rpc: action_generation/rpc
      world_rpc: sim_world/rpc
      motor_rpc: motor_command/rpc
      sensor_rpc: tactile_sensor/rpc
