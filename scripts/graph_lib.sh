# Sourced by start_graph.sh and run_experiment.sh: start nodes of one joint in the background,
# remember their pids, and stop exactly those (Ctrl-C first, so each node sends zero heating).
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"

SCP_PIDS=()
SCP_NAMES=()

# scp_start LOGDIR NAME EXE [ARGS...]: one node in the background, output in LOGDIR/NAME.log.
# The command runs directly (not through a shell function) so that $! is the node itself.
scp_start() {
  local logdir="$1" name="$2" exe="$3"; shift 3
  local cmd=("$SCP_ROS_WS/install/scp_ros/lib/scp_ros/$exe")
  if command -v ros2 >/dev/null 2>&1 && [ -z "${SCP_ROS_NO_ROS2:-}" ]; then
    cmd=(ros2 run scp_ros "$exe")
  fi
  RCUTILS_LOGGING_BUFFERED_STREAM=0 PYTHONUNBUFFERED=1 "${cmd[@]}" "$@" >"$logdir/$name.log" 2>&1 &
  SCP_PIDS+=("$!")
  SCP_NAMES+=("$name")
}

# scp_stop_all [GRACE_S]: stop every started node, one after the other: the controller first (its
# last command is zero heating), then the bridge (zero to the device), the plant, the setpoint
# node, the recorder last (so it records all of that); SIGKILL after GRACE_S each.
scp_stop_all() {
  local grace="${1:-5}" name
  for name in mpc_controller sensor_bridge plant_sim setpoint recorder; do
    scp_stop "$name" "$grace"
  done
  local pid
  for pid in "${SCP_PIDS[@]}"; do
    kill -INT "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  SCP_PIDS=()
  SCP_NAMES=()
}

# scp_stop NAME [GRACE_S]: stop one started node by its name.
scp_stop() {
  local name="$1" grace="${2:-5}" i
  for i in "${!SCP_NAMES[@]}"; do
    if [ "${SCP_NAMES[$i]}" = "$name" ]; then
      local pid="${SCP_PIDS[$i]}"
      kill -INT "$pid" 2>/dev/null || true
      local end=$((SECONDS + grace))
      while kill -0 "$pid" 2>/dev/null && [ "$SECONDS" -lt "$end" ]; do sleep 0.1; done
      if kill -0 "$pid" 2>/dev/null; then
        echo "[scp_ros] $name (pid $pid) did not stop in ${grace} s: killing it" >&2
        kill -KILL "$pid" 2>/dev/null || true
      fi
      wait "$pid" 2>/dev/null || true
      unset "SCP_PIDS[$i]" "SCP_NAMES[$i]"
    fi
  done
}

# scp_pid NAME: pid of a started node.
scp_pid() {
  local i
  for i in "${!SCP_NAMES[@]}"; do
    [ "${SCP_NAMES[$i]}" = "$1" ] && echo "${SCP_PIDS[$i]}"
  done
}
