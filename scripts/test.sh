#!/usr/bin/env bash
# Runs the whole test suite (creates the environment first if needed). Extra args go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
# A private DDS domain for this run, discovery kept on this machine.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
ruff check motion_control sim_bridge test bench examples
exec python -m pytest -q "$@"
