# The lab hub: a Zenoh router (in Python, no zenohd) that every machine's modules connect to.
# Run it on the hub machine (10.77.0.1 here):
#   tmw router --network configs/network/lab-router.yaml --listen tcp/0.0.0.0:7447
# (give --listen: `tmw router` listens on 127.0.0.1:7447 unless told otherwise), or let `tmw launch`
# start it, with `router: {host: A, listen: [tcp/10.77.0.1:7447]}` in the application file.
mode: router
listen: [tcp/0.0.0.0:7447]
connect: []
