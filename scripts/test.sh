#!/usr/bin/env bash
# Runs the whole test suite in the project's pinned environment (created on first use), with
# the firmware toolchain (Debian packages, installed when missing) the firmware tests need.
#   scripts/test.sh [--fast] [PYTEST ARGS]
#   --fast   the ROS-free tier only: no test marked ros, firmware, slow or linter (setup.cfg
#            lists the markers); no firmware toolchain needed
# Extra arguments go to pytest, e.g. scripts/test.sh -k plant -x
# The test files run on two pytest-xdist workers where the machine has two cores or more (each
# file on one worker; every file that starts nodes claims its own ROS domains, test/ros_domains.py);
# SCP_ROS_TEST_WORKERS=N sets the number, 0 runs everything in this one process (e.g. for -s, pdb).
set -euo pipefail
. "$(dirname "$0")/env.sh"
fast=false
if [ "${1:-}" = --fast ]; then
  fast=true
  shift
fi
scp_ensure_venv
scp_ensure_compiled
cd "$SCP_ROS_ROOT"
workers="${SCP_ROS_TEST_WORKERS:-$(( $(nproc) >= 2 ? 2 : 0 ))}"
parallel=(-n "$workers" --dist loadfile)
if [ "$fast" = true ]; then
  exec python -m pytest "${parallel[@]}" -m 'not ros and not firmware and not slow and not linter' "$@"
fi
scp_ensure_firmware_toolchain
# what several test files build on first use, built once here so that no two workers build it
# at the same time: the colcon install tree (in a subshell: the tests' environment stays as it
# was), the firmware and its emulator
(scp_ensure_build)
python - <<'PY'
import sys
from scp_ros.sim.firmware_rig import build
try:
    build()
except RuntimeError as exc:     # make's output
    sys.exit(f'[scp_ros] {exc}')
PY
exec python -m pytest "${parallel[@]}" "$@"
