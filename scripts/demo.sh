#!/usr/bin/env bash
# Runs the demo (creates the environment first if needed). Extra args go to the demo.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec demo "$@"
