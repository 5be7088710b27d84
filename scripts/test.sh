#!/usr/bin/env bash
# Runs the whole test suite in the project's pinned environment (created on first use), with
# the firmware toolchain (Debian packages, installed when missing) the firmware tests need.
# Extra arguments go to pytest, e.g. scripts/test.sh -k plant -x
set -euo pipefail
. "$(dirname "$0")/env.sh"
scp_ensure_venv
scp_ensure_firmware_toolchain
cd "$SCP_ROS_ROOT"
exec python -m pytest "$@"
