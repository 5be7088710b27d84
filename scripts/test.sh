#!/usr/bin/env bash
# Runs the whole test suite in the project's pinned environment (created on first use), with
# the firmware toolchain (Debian packages, installed when missing) the firmware tests need.
#   scripts/test.sh [--fast] [PYTEST ARGS]
#   --fast   the ROS-free tier only: no test marked ros, firmware, slow or linter (setup.cfg
#            lists the markers); no firmware toolchain needed
# Extra arguments go to pytest, e.g. scripts/test.sh -k plant -x
set -euo pipefail
. "$(dirname "$0")/env.sh"
fast=false
if [ "${1:-}" = --fast ]; then
  fast=true
  shift
fi
scp_ensure_venv
cd "$SCP_ROS_ROOT"
if [ "$fast" = true ]; then
  exec python -m pytest -m 'not ros and not firmware and not slow and not linter' "$@"
fi
scp_ensure_firmware_toolchain
exec python -m pytest "$@"
