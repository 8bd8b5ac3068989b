#!/usr/bin/env bash
# The swarm across three network-namespace hosts on this machine (needs root and iproute2):
# a router and the base on h1, antennas on h2, antennas and the agent on h3; h2's link goes
# down for a few seconds and comes back; the hosts' logs are merged into OUT/run.mcap and
# checked.  Usage: deploy/multihost/netns-demo.sh OUT [--secure] [--speed X] [--partition hN]
# [--at SIM_S] [--for WALL_S].  Every namespace and process it made is removed on exit.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY="${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}"
exec "$PY" -m manet_mesh.testbed.demo "$@"
