# The secured hub: TLS with client certificates (mTLS), user/password logins, and an access-control
# list by which only the controller machine's user may publish motor commands.
# Make the files it names (on the hub; then copy ca.pem and each machine's own files to it):
#   tmw certs create /etc/tmw/certs router=10.77.0.1 controller robot --user controller --user robot
# Run it (relative paths would be taken from this file's folder; see docs/operations.md):
#   tmw router --network configs/network/secure-router.yaml --listen tls/0.0.0.0:7447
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
  default_permission: allow
  rules:
    - id: no_motor_commands
      messages: [put, delete]
      flows: [ingress]
      permission: deny
      key_exprs: ["**/motor_command/commands"]    # the port /motor_command/commands in any namespace
  subjects:
    # Every user but controller, by login and by certificate: deny wins over allow, so a user missing
    # here could publish motor commands. Add each new non-controller user to both lists.
    - {id: robot_login, usernames: [robot]}
    - {id: robot_certificate, cert_common_names: [robot]}
  policies:
    - {rules: [no_motor_commands], subjects: [robot_login, robot_certificate]}
