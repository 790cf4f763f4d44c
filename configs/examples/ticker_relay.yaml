# The middleware's own example: a ticker and a relay that scales its ticks.
#   tmw launch configs/examples/ticker_relay.yaml --set params.ticks=50
name: ticker_relay
description: a ticker publishes counts; a relay scales and republishes them
params:
  ticks: 20
  gain: 2.0
  period_s: 0.05
network:
  namespace: example
router:
  listen: [tcp/127.0.0.1:7447]
modules:
  relay:
    module: relay
    config: {gain: "${gain}"}
    inputs: {ticks_in: ticker/ticks}
    restart: on-failure
    max_restarts: 2
  ticker:
    module: ticker
    config: {limit: "${ticks}", period_s: "${period_s}"}
    ends_application: true
