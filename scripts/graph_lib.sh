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

# scp_stop_all [GRACE_S]: SIGINT to every started node (reverse start order), SIGKILL after GRACE_S.
scp_stop_all() {
  local grace="${1:-5}" i pid
  for ((i=${#SCP_PIDS[@]}-1; i>=0; i--)); do
    pid="${SCP_PIDS[$i]}"
    kill -INT "$pid" 2>/dev/null || true
  done
  local end=$((SECONDS + grace))
  for pid in "${SCP_PIDS[@]}"; do
    while kill -0 "$pid" 2>/dev/null && [ "$SECONDS" -lt "$end" ]; do sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
      echo "[scp_ros] node pid $pid did not stop in ${grace} s: killing it" >&2
      kill -KILL "$pid" 2>/dev/null || true
    fi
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
      kill -KILL "$pid" 2>/dev/null || true
      wait "$pid" 2>/dev/null || true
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
