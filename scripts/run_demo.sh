#!/usr/bin/env bash
# The main job: set up (once), build the package with colcon, run the simulated joint and
# leave a figure. Extra arguments go to the run.
set -euo pipefail
. "$(dirname "$0")/env.sh"
scp_ensure_build
cd "$SCP_ROS_ROOT"
scp_exe simulate --out results/simulate "$@"
echo "Figure: $SCP_ROS_ROOT/results/simulate/simulate.png"
