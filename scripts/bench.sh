#!/usr/bin/env bash
# Benchmarks (issue 7): prints a table of figures against their targets and writes
# results/bench/bench.json. Figures only, no pass/fail. Options go to benchmarks/run.py:
#   scripts/bench.sh [--quick] [--only mpc,horizon,offline,floor,lockstep,wallclock,rate,multi,scale,soak,firmware]
#                    [--soak-seconds 3600] [--out results/bench]
set -euo pipefail
. "$(dirname "$0")/env.sh"
scp_ensure_venv
scp_ensure_firmware_toolchain   # the firmware section builds and emulates the sketch
cd "$SCP_ROS_ROOT"
exec python -m benchmarks.run "$@"
