# Data collection (thesis section 3.3): tap a straight edge at every angle and offset and write a dataset
# in the project's format (${out}/dataset.npz), which `tmw experiment ... --train` and active_perception's
# `train:` accept. On the simulated robot the taps come from the synthetic sensor model at the exact pose.
#   tmw launch configs/collect_dataset.yaml --set params.n_angles=8 --set params.n_taps=30
name: collect_dataset
description: collect a tactile dataset over angles and offsets
params:
  n_angles: 72
  n_taps: 90
  offset_step_mm: 0.2
  taps_per_position: 5
  seed: 7
  out: runs/collect_dataset
network:
  namespace: collect
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  sim_world:
    module: sim_world
    config:
      object: {kind: line, angle_deg: 0.0}
      source: sensor
      seed: "${seed}"
  motor_command:
    module: motor_command
    # No action generation here: the controller owns the motor commands, one per grid position.
    inputs: {commands: controller/moves, reflexes: tactile_sensor/reflex}
    clients: {world: sim_world/robot}
  tactile_sensor:
    module: tactile_sensor
    inputs: {motor_state: motor_command/state, world_skin: sim_world/skin}
  controller:
    module: controller
    ends_application: true
    config:
      experiment: collect_dataset
      out: "${out}"
      collect:
        n_angles: "${n_angles}"
        n_taps: "${n_taps}"
        offset_step_mm: "${offset_step_mm}"
        taps_per_position: "${taps_per_position}"
    inputs:
      decisions: null             # no perception: the controller taps a grid
      world: sim_world/state
      motor: motor_command/state
      taps: tactile_sensor/taps
    clients:
      action_rpc: null
      world_rpc: sim_world/rpc
      motor_rpc: motor_command/rpc
      sensor_rpc: tactile_sensor/rpc
