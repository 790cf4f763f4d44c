# The robot machine (sensor, motor command, world) on the secured hub (secure-router.yaml): it may read
# every port and publish its own modules' (taps, reflexes, motor and world state), but not motor commands,
# and send only read-only commands (help, status, describe, get); see docs/operations.md.
#   tmw launch APP --host B    with this as hosts.B.network of the application file
mode: client
connect: [tls/10.77.0.1:7447]
connect_timeout_s: 5.0
tls:
  root_ca_certificate: /etc/tmw/certs/ca.pem
  connect_certificate: /etc/tmw/certs/robot.pem
  connect_private_key: /etc/tmw/certs/robot.key
  enable_mtls: true
auth:
  user: robot
  password_file: /etc/tmw/certs/robot.password
