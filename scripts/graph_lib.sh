# Sourced by start_graph.sh and run_experiment.sh: runs the nodes of one joint with
# `python -m scp_ros.cli.graph` (the graph's one description: scp_ros/experiments/graph.py), which
# starts them, waits for plant_sim to end and stops exactly the processes it started, by their
# pids (SIGINT first, so each node sends zero heating; the controller first, the recorder last).
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"

# scp_graph ARGS...: the graph (options of scp_ros.cli.graph) in the installed package, until
# plant_sim ends; Ctrl-C or SIGTERM to the script stops it. Returns the graph's exit code.
# It runs in the background so that this shell's traps run at once and hand the signal on.
scp_graph() {
  python -m scp_ros.cli.graph --prefix "$SCP_ROS_WS/install/scp_ros" "$@" &
  local pid=$! rc=0
  # shellcheck disable=SC2064  # the pid is fixed now
  trap "kill -TERM $pid 2>/dev/null || true" INT TERM
  wait "$pid" || rc=$?
  while kill -0 "$pid" 2>/dev/null; do   # a trapped signal ended the wait, not the graph
    rc=0
    wait "$pid" || rc=$?
  done
  trap - INT TERM
  return "$rc"
}
