# Single machine (the default when no profile is given): every process is a client of a router on
# loopback, which `tmw launch` starts for you (or `tmw router` by hand). Nothing leaves the machine.
#   tmw list --network configs/network/local.yaml
mode: client
connect: [tcp/127.0.0.1:7447]
connect_timeout_s: 3.0
