#!/usr/bin/env bash
# Starts the whole simulated joint graph (plant_sim, sensor_bridge, mpc_controller, optionally
# setpoint and recorder) in the background in one namespace, prints how to send setpoints, and
# stops every process it started on exit (Ctrl-C; each node commands zero heating first).
#
#   scripts/start_graph.sh [--ns /scp] [--lockstep] [--composed] [--config F] [--duration S]
#                          [--record DIR] [-p NAME:=VALUE ...] [-- SETPOINT ARGS]
#
#   --lockstep      plant_sim publishes /clock and waits for each command; nodes use sim time
#   --composed      every node in one process (ros2 run scp_ros compose), one executor
#   --duration S    plant_sim stops after S s of sim time (then the script ends); default: forever
#   --record DIR    also run the recorder into the bag directory DIR (must not exist)
#   -p NAME:=VALUE  a parameter for every node (e.g. -p plant.seed:=3 -p mpc.weight_du:=0.1)
#   -- ARGS         start the setpoint node with ARGS (e.g. -- --profile composite_sine)
# Logs: $SCP_ROS_LOGS (default: a new directory under /tmp).
set -euo pipefail
. "$(dirname "$0")/graph_lib.sh"

ns=/scp
lockstep=false
composed=false
config="$SCP_ROS_ROOT/config/scp_joint.yaml"
duration=0
record=''
params=()
setpoint_args=()
while [ $# -gt 0 ]; do
  case "$1" in --ns|--config|--duration|--record|-p) scp_option_value start_graph.sh "$@" ;; esac
  case "$1" in
    --ns) ns="$2"; shift 2 ;;
    --lockstep) lockstep=true; shift ;;
    --composed) composed=true; shift ;;
    --config) config="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --record) record="$2"; shift 2 ;;
    -p) params+=(-p "$2"); shift 2 ;;
    --) shift; setpoint_args=("$@"); break ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "start_graph.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[ -f "$config" ] || { echo "start_graph.sh: config file $config does not exist or is not a file" >&2; exit 2; }
scp_check_ns start_graph.sh "$ns"
[ "$duration" = 0 ] || scp_check_duration start_graph.sh "$duration"
[ -z "$record" ] || [ ! -e "$record" ] || { echo "start_graph.sh: $record exists already" >&2; exit 2; }

scp_ensure_build
logs="${SCP_ROS_LOGS:-$(mktemp -d /tmp/scp_graph.XXXXXX)}"
mkdir -p "$logs"

graph=(--logs "$logs" --ns "$ns" --config "$config" --duration "$duration" "${params[@]}")
[ "$lockstep" = false ] || graph+=(--lockstep)
[ "$composed" = false ] || graph+=(--composed)
[ -z "$record" ] || graph+=(--record "$record")
# With a setpoint node in lockstep, the controller reports ready only once it has a setpoint,
# unless the node serves only some joints (--joints): the others would never have one.
wait_for_setpoint=false
if [ ${#setpoint_args[@]} -gt 0 ] && [ "$lockstep" = true ]; then
  wait_for_setpoint=true
  for a in "${setpoint_args[@]}"; do
    case "$a" in --joints|--joints=*) wait_for_setpoint=false ;; esac
  done
fi
graph+=(--controller "mpc_controller.wait_for_setpoint:=$wait_for_setpoint")

# a robot (joints: [...] in the params file) takes its setpoints per joint, under <joint>/
joints="$(python - "$config" <<'PY'
import sys
from scp_ros.config.loader import load_config
try:
    print(' '.join(load_config(sys.argv[1]).values['joints']))
except (ValueError, OSError) as exc:       # ParamError is a ValueError
    print(f'start_graph.sh: {exc}', file=sys.stderr)
    sys.exit(2)
PY
)"
sp="$ns"
[ -z "$joints" ] || sp="$ns/${joints%% *}"
cat <<EOF
[scp_ros] graph running in namespace $ns ($([ "$lockstep" = true ] && echo lockstep || echo wall clock)); logs in $logs
EOF
[ -z "$joints" ] || echo "Joints: $joints (each has its own setpoints under $ns/<joint>/setpoint/; shown for the first)"
cat <<EOF
Send setpoints (angle in rad, stiffness in N m/rad, T_s in degC):
  ros2 topic pub --once $sp/setpoint/angle std_msgs/msg/Float64 "{data: 0.0873}"
  ros2 topic pub --once $sp/setpoint/stiffness std_msgs/msg/Float64 "{data: 0.45}"
  ros2 topic pub --once $sp/setpoint/temperature_offset std_msgs/msg/Float64 "{data: 10.0}"
Watch and tune:
  ros2 topic echo $ns/joint_states
  ros2 topic echo /diagnostics
  ros2 param set $ns/mpc_controller mpc.weight_du 0.1
Safety (sensor_bridge): disarm / arm heating, clear a latched trip (refused while its cause persists):
  ros2 service call $ns/sensor_bridge/enable std_srvs/srv/SetBool "{data: false}"
  ros2 service call $ns/sensor_bridge/reset std_srvs/srv/Trigger
EOF
[ -z "$joints" ] || echo "  (one joint alone: $ns/sensor_bridge/<joint>/enable and .../<joint>/reset)"
echo 'Ctrl-C stops every node of this graph (zero heating first).'

# Until Ctrl-C, or until plant_sim ends (its --duration).
[ ${#setpoint_args[@]} -eq 0 ] || graph+=(-- "${setpoint_args[@]}")
scp_graph "${graph[@]}"
