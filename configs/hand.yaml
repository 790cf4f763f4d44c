# Contour following of a circle with a whole iCub hand's skin: the world writes the five fingertips into
# the 192-row hand stream (/icub/skin/right_hand order), one tactile sensor reads it and slices the
# fingertips out for perception, which fuses them (thesis future work, chapter 7: "five fingers").
#   tmw launch configs/hand.yaml
# Results: ${out}/results.json and ${out}/contour.png. docs/hardware.md, "The whole hand's skin".
name: hand
description: contour following of a simulated circle with the five fingertips of one hand skin stream
params:
  threshold: 0.9
  spacing_mm: 2.0         # middle and ring: this far toward the flat and the air, along the edge normal
  outer_mm: 4.0           # little and thumb: this far
  radius_mm: 22.9
  step_mm: 2.0
  seed: 1
  max_steps: 60
  out: runs/hand
network:
  namespace: hand
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  sim_world:
    module: sim_world
    config:
      object: {kind: circle, radius_mm: "${radius_mm}"}
      seed: "${seed}"
      skin_layout: hand      # one 192-row tap per tap on /sim_world/hand_skin
      fingertips:            # index (the reference, at the robot's pose), middle, ring, little, thumb
        - {along_mm: 0.0, finger: index}
        - {along_mm: "-${spacing_mm}", finger: middle}
        - {along_mm: "${spacing_mm}", finger: ring}
        - {along_mm: "-${outer_mm}", finger: little}
        - {along_mm: "${outer_mm}", finger: thumb}
  motor_command:
    module: motor_command
    inputs: {commands: action_generation/moves, reflexes: tactile_sensor/reflex}
    clients: {world: sim_world/robot}
  tactile_sensor:
    module: tactile_sensor
    config:
      layout: hand
      fingers: [index, middle, ring, little, thumb]
    inputs: {motor_state: motor_command/state, world_skin: sim_world/hand_skin}
  active_perception:
    module: active_perception
    config:
      threshold: "${threshold}"
      fingertips: [0.0, "-${spacing_mm}", "${spacing_mm}", "-${outer_mm}", "${outer_mm}"]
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
