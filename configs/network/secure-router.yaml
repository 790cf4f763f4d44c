# The secured hub: TLS with client certificates (mTLS), user/password logins, and an access-control list
# by which each user may publish, serve and announce only its own machine's modules, and send only the
# RPC commands its role allows.
# Make the files it names (on the hub; then copy ca.pem and each machine's own files to it):
#   tmw certs create /etc/tmw/certs router=10.77.0.1 controller robot --user controller --user robot
# Run it (relative paths would be taken from this file's folder; see docs/operations.md):
#   tmw router --network configs/network/secure-router.yaml --listen tls/0.0.0.0:7447
#
# How the list reads (docs/operations.md, "The security model"): everything not allowed here is denied.
# Zenoh applies a rule to a message only when the message's key expression is *included* in the rule's,
# so a put or query on a wildcard (`contour/motor_command/*`, `contour/**`, `**`) matches none of the
# exact-port rules below and is denied like any key nobody was given. `**/` in front of a port name
# covers every namespace. A user must match both its login and its certificate's name (one subject
# with both lists); a login or certificate named in no policy may connect but do nothing.
# `tmw acl APP --login A=controller --login B=robot` makes this list from an application's placement and
# connections (tests/middleware/test_wiring.py checks that it allows exactly what this one does).
mode: router
listen: [tls/0.0.0.0:7447]
connect: []
tls:
  root_ca_certificate: /etc/tmw/certs/ca.pem      # only certificates this CA signed get in
  listen_certificate: /etc/tmw/certs/router.pem   # names 10.77.0.1, the address clients dial
  listen_private_key: /etc/tmw/certs/router.key
  enable_mtls: true                               # clients must show a certificate too
auth:
  dictionary_file: /etc/tmw/certs/passwords.txt   # user:password lines; anyone else is refused
access_control:
  enabled: true
  default_permission: deny
  rules:
    # --- every user in a policy: watch everything, get what it subscribed to or serves ---
    - id: observe
      messages: [declare_subscriber, declare_liveliness_subscriber, liveliness_query, reply]
      flows: [ingress, egress]
      permission: allow
      key_exprs: ["**"]
    - id: be_delivered
      messages: [put, delete, query, liveliness_token, declare_queryable]
      flows: [egress]                             # the router passing on what it allowed in
      permission: allow
      key_exprs: ["**"]
    - id: run_recorders
      messages: [liveliness_token]
      flows: [ingress]
      permission: allow
      key_exprs: ["**/_alive/recorder_$*", "**/_alive/recorder_$*/**"]
    - id: read_only_commands                      # tmw rpc NAME help|status|describe|get
      messages: [query]
      flows: [ingress]
      permission: allow
      key_exprs: ["**/rpc/help", "**/rpc/status", "**/rpc/describe", "**/rpc/get"]
    # --- the robot machine: world, motor command, tactile sensor ---
    - id: robot_publishes
      messages: [put, delete]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/sim_world/skin"
        - "**/sim_world/skin_1"
        - "**/sim_world/skin_2"
        - "**/sim_world/skin_3"
        - "**/sim_world/skin_4"
        - "**/sim_world/hand_skin"
        - "**/sim_world/state"
        - "**/sim_world/clock"
        - "**/motor_command/state"
        - "**/tactile_sensor/taps"
        - "**/tactile_sensor/reflex"
    - id: robot_serves
      messages: [declare_queryable]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/sim_world/rpc/*"
        - "**/sim_world/robot"
        - "**/motor_command/rpc/*"
        - "**/tactile_sensor/rpc/*"
    - id: robot_announces
      messages: [liveliness_token]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/_alive/sim_world"
        - "**/_alive/sim_world/**"
        - "**/_alive/motor_command"
        - "**/_alive/motor_command/**"
        - "**/_alive/tactile_sensor"
        - "**/_alive/tactile_sensor/**"
    - id: robot_calls                             # motor command's sim backend moves the world's robot
      messages: [query]
      flows: [ingress]
      permission: allow
      key_exprs: ["**/sim_world/robot"]
    # --- the controller machine: controller, active perception, action generation; the operator ---
    - id: controller_publishes
      messages: [put, delete]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/action_generation/moves"            # the motor commands: the only login that may move
        - "**/controller/moves"                   # the robot (motor command reads one of these)
        - "**/controller/control"
        - "**/active_perception/belief"
        - "**/active_perception/decision"
    - id: controller_serves
      messages: [declare_queryable]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/controller/rpc/*"
        - "**/active_perception/rpc/*"
        - "**/action_generation/rpc/*"
    - id: controller_announces
      messages: [liveliness_token]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "**/_alive/controller"
        - "**/_alive/controller/**"
        - "**/_alive/active_perception"
        - "**/_alive/active_perception/**"
        - "**/_alive/action_generation"
        - "**/_alive/action_generation/**"
    - id: every_command                           # quit, set, start, resume, ... on any module
      messages: [query]                           # and start, signal, stop on any daemon: who may launch
      flows: [ingress]
      permission: allow
      key_exprs: ["**/rpc/*"]
    - id: announce_launches                       # tmw launch over several hosts (tmw daemon)
      messages: [liveliness_token]
      flows: [ingress]
      permission: allow
      key_exprs: ["_tmw/_alive/launch_$*"]
    # --- the daemons (tmw daemon --host NAME): each machine's login runs its own host's ---
    # A daemon named after its machine's login: `tmw daemon --host robot` on the robot machine,
    # `--host controller` on the controller machine; application files place modules on those hosts.
    - id: robot_daemon
      messages: [liveliness_token, declare_queryable, put]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "_tmw/_alive/daemon_robot"
        - "_tmw/_alive/daemon_robot/**"
        - "_tmw/daemon_robot/rpc/*"
        - "_tmw/daemon_robot/events/**"
    - id: controller_daemon
      messages: [liveliness_token, declare_queryable, put]
      flows: [ingress]
      permission: allow
      key_exprs:
        - "_tmw/_alive/daemon_controller"
        - "_tmw/_alive/daemon_controller/**"
        - "_tmw/daemon_controller/rpc/*"
        - "_tmw/daemon_controller/events/**"
  subjects:
    # Login AND certificate name: a robot login with the controller's certificate matches neither.
    - {id: robot, usernames: [robot], cert_common_names: [robot]}
    - {id: controller, usernames: [controller], cert_common_names: [controller]}
  policies:
    - rules: [observe, be_delivered, run_recorders, read_only_commands,
              robot_publishes, robot_serves, robot_announces, robot_calls, robot_daemon]
      subjects: [robot]
    - rules: [observe, be_delivered, run_recorders, read_only_commands,
              controller_publishes, controller_serves, controller_announces, every_command,
              announce_launches, controller_daemon]
      subjects: [controller]
