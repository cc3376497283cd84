#!/usr/bin/env bash
# Set-up time of a fresh clone (a new venv from requirements.txt, as on a fresh machine; pip's
# download cache is whatever this machine has), with the control_msgs build and without it
# (control_msgs importable from another prefix, as on a ROS machine), in one run.
#
#   bash bench/bench_setup.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/mc-bench-setup.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

setup() {  # $1: the clone; prints the seconds `source scripts/env.sh` took
  local t0 t1
  t0=$(date +%s.%N)
  (cd "$1" && source scripts/env.sh >"$1.log" 2>&1) || { tail -20 "$1.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  echo "$t1 - $t0" | bc
}

git clone -q "$root" "$tmp/with"
with=$(setup "$tmp/with")
du_with=$(du -sm "$tmp/with/.venv" | cut -f1)
cm_kb=$(du -sk "$tmp/with/.venv/lib/python3.11/site-packages/control_msgs" "$tmp/with/.venv/share/control_msgs" \
        "$tmp/with/.venv/lib"/libcontrol_msgs__* | awk '{s += $1} END {print s}')

# control_msgs from elsewhere: built once into a prefix of its own, first on the paths
MC_VENV="$tmp/with/.venv" bash "$root/scripts/build_interfaces.sh" "$tmp/prefix" >/dev/null 2>&1
git clone -q "$root" "$tmp/without"
site="$tmp/prefix/lib/python3.11/site-packages"
without=$(PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" \
          AMENT_PREFIX_PATH="$tmp/prefix${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" \
          LD_LIBRARY_PATH="$tmp/prefix/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" \
          setup "$tmp/without")
grep -q "using control_msgs from $site" "$tmp/without.log" || { echo "the build was not skipped" >&2; exit 1; }
du_without=$(du -sm "$tmp/without/.venv" | cut -f1)

printf 'fresh clone, source scripts/env.sh (new venv):\n'
printf '  with the control_msgs build:                 %6.1f s (venv %s MB; control_msgs %s kB of it)\n' "$with" "$du_with" "$cm_kb"
printf '  control_msgs from another prefix (no build): %6.1f s (venv %s MB)\n' "$without" "$du_without"
printf '  the build adds %.1f s\n' "$(echo "$with - $without" | bc)"
