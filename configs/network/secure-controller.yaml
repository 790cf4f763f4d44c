# The controller machine (controller, action generation, perception) on the secured hub
# (secure-router.yaml): the only login allowed to publish motor commands (/action_generation/moves,
# /controller/moves), and the operator's
# (every RPC command to every module).
#   tmw launch APP --host A    with this as hosts.A.network of the application file
mode: client
connect: [tls/10.77.0.1:7447]
connect_timeout_s: 5.0
tls:
  root_ca_certificate: /etc/tmw/certs/ca.pem
  connect_certificate: /etc/tmw/certs/controller.pem
  connect_private_key: /etc/tmw/certs/controller.key
  enable_mtls: true
auth:
  user: controller
  password_file: /etc/tmw/certs/controller.password   # the secret stays out of this file
