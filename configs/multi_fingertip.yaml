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
  tactile_sensor:             # the reference fingertip (its reflex reaches motor command)
    module: tactile_sensor
  tactile_sensor_1:
    module: tactile_sensor
    config:
      backend: {id: sim, params: {skin_port: /sim_world/skin_1}}
  tactile_sensor_2:
    module: tactile_sensor
    config:
      backend: {id: sim, params: {skin_port: /sim_world/skin_2}}
  fingertip_taps:
    module: fingertip_taps
    config:
      inputs: [/tactile_sensor/taps, /tactile_sensor_1/taps, /tactile_sensor_2/taps]
  active_perception:
    module: active_perception
    config:
      threshold: "${threshold}"
      fingertips: [0.0, "-${spacing_mm}", "${spacing_mm}"]
      ports: {/tactile_sensor/taps: /fingertip_taps/taps}   # its declared input, remapped
  action_generation:
    module: action_generation
    config: {step_mm: "${step_mm}"}
  controller:
    module: controller
    ends_application: true
    config:
      experiment: contour_following
      out: "${out}"
      start_x_mm: "${radius_mm}"
      start_y_mm: 0.0
      max_steps: "${max_steps}"
      peers: [sim_world, motor_command, tactile_sensor, tactile_sensor_1, tactile_sensor_2, fingertip_taps,
              active_perception, action_generation]
