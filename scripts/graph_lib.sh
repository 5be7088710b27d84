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

# scp_option_value SCRIPT ARGS...: a usage error (exit 2) when the option $2 has no value after
# it (set -u would stop the script with a bash error instead).
scp_option_value() {
  [ $# -ge 3 ] || { echo "$1: option $2 needs a value (see --help)" >&2; exit 2; }
}

# scp_check_ns SCRIPT NS: a usage error (exit 2) unless NS is an absolute ROS namespace.
scp_check_ns() {
  [[ "$2" =~ ^(/[A-Za-z_][A-Za-z0-9_]*)+$ ]] || {
    echo "$1: --ns '$2' is not a ROS namespace (/name[/name...], each name [A-Za-z_][A-Za-z0-9_]*, no trailing /)" >&2
    exit 2
  }
}

# scp_check_duration SCRIPT S: a usage error (exit 2) unless S is a positive number of seconds.
scp_check_duration() {
  [[ "$2" =~ ^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$ ]] && awk -v d="$2" 'BEGIN { exit !(d + 0 > 0) }' || {
    echo "$1: --duration must be a positive number of seconds, not '$2'" >&2
    exit 2
  }
}
