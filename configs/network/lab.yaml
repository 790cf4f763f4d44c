# A machine on the lab network: its modules and tools are clients of the hub at 10.77.0.1:7447
# (lab-router.yaml). Change the address to your hub's. Multicast scouting stays off: only this endpoint.
#   tmw launch APP --host B            with this profile as the APP's network (or hosts.B.network)
#   tmw list --network configs/network/lab.yaml --namespace contour
mode: client
connect: [tcp/10.77.0.1:7447]
connect_timeout_s: 5.0
# A machine that vanishes without closing its links (power cut, cable pulled) is seen gone after its
# lease; Zenoh's default is 10 s. To notice sooner, lower it here (keep-alives go 4 times per lease):
# zenoh: {transport/link/tx/lease: 3000}
