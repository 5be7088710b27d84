#!/usr/bin/env bash
# Runs one of the paper's experiments through the real ROS graph (separate node processes,
# lockstep by default) and writes results/NAME/{run/ (bag: run_N.mcap splits + metadata.yaml),
# metrics.json, NAME.png, NAME.npz}: the same metrics and figure as the offline `experiment`.
#
#   scripts/run_experiment.sh NAME [--realtime] [--composed] [--seed N] [--config F]
#                                  [--out results] [--duration S] [--ns /scp] [-p NAME:=VALUE ...]
#
#   NAME         stiffness_hold | angle_steps | composite_sine | tde_ablation
#                (tde_ablation runs twice, with and without TDE, under the paper's disturbance:
#                 results/tde_ablation/{run, run_without_tde, metrics.json with both})
#   --realtime   wall clock instead of lockstep (takes the experiment's real duration)
#   --composed   every node in one process (ros2 run scp_ros compose), one executor
#   --backend B  topic (default); serial: plant_sim offers the rig as a serial device on a
#                pseudo-terminal (protocol v2) and sensor_bridge talks to it, the rig's path;
#                firmware: as serial, but the device is the shipped firmware on an emulated
#                ATmega328P (simavr) wired to the simulated joint (built here with make)
#   --duration S cut the run to S s (quick checks)
#   --as-scalars the setpoint node streams scalar setpoints (setpoint/angle, ...) per sample
#                instead of a trajectory: the controller's reference prediction at work
set -euo pipefail
. "$(dirname "$0")/graph_lib.sh"

usage() { sed -n '2,20p' "$0"; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
name="$1"; shift
case "$name" in
  stiffness_hold|angle_steps|composite_sine|tde_ablation) ;;
  -h|--help) usage; exit 0 ;;
  *) echo "run_experiment.sh: unknown experiment '$name' (stiffness_hold, angle_steps, composite_sine, tde_ablation)" >&2; exit 2 ;;
esac
realtime=false
composed=false
backend=topic
seed=''
config="$SCP_ROS_ROOT/config/scp_joint.yaml"
out=results
duration=''
ns=/scp
params=()
setpoint_extra=()
while [ $# -gt 0 ]; do
  case "$1" in --backend|--seed|--config|--out|--duration|--ns|-p) scp_option_value run_experiment.sh "$@" ;; esac
  case "$1" in
    --realtime) realtime=true; shift ;;
    --composed) composed=true; shift ;;
    --backend) backend="$2"; shift 2 ;;
    --seed) seed="$2"; shift 2 ;;
    --config) config="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --ns) ns="$2"; shift 2 ;;
    --as-scalars) setpoint_extra+=(--as-scalars); shift ;;
    -p) params+=(-p "$2"); shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "run_experiment.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$backend" in topic|serial|firmware) ;; *) echo "run_experiment.sh: --backend must be topic, serial or firmware, not '$backend'" >&2; exit 2 ;; esac
[ -f "$config" ] || { echo "run_experiment.sh: config file $config does not exist" >&2; exit 2; }
[ -z "$seed" ] || params+=(-p "plant.seed:=$seed")
[ -z "$duration" ] || scp_check_duration run_experiment.sh "$duration"
scp_check_ns run_experiment.sh "$ns"

scp_ensure_build
if [ "$backend" = firmware ]; then
  make -s -C "$SCP_ROS_ROOT/firmware" >/dev/null && make -s -C "$SCP_ROS_ROOT/firmware/emulator" >/dev/null \
    || { echo "run_experiment.sh: building the firmware or its emulator failed (needs gcc-avr avr-libc arduino-core-avr arduino-mk libsimavr-dev)" >&2; exit 1; }
fi
folder="$out/$name"
mkdir -p "$folder"
folder="$(realpath "$folder")"

profile_duration="$(python -c "from scp_ros.experiments.profiles import named_profile; print(named_profile('$name').duration)")"
duration="${duration:-$profile_duration}"

# run_graph LABEL TDE DISTURBANCE: one run into $folder/LABEL (bag), logs in $folder/logs_LABEL.
run_graph() {
  local label="$1" tde="$2" disturbance="$3"
  local bag="$folder/$label" logs="$folder/logs_$label"
  rm -rf "$bag" "$logs"
  mkdir -p "$logs"
  local graph=(--logs "$logs" --ns "$ns" --config "$config" --duration "$duration"
               --record "$bag" --profile "$name" "${params[@]}" -p "mpc.tde:=$tde"
               --plant "sim.disturbance:=$disturbance")
  [ "$realtime" = true ] || graph+=(--lockstep)
  [ "$composed" = false ] || graph+=(--composed)
  echo "[scp_ros] $name ($label): ${duration} s, $([ "$realtime" = true ] && echo 'wall clock' || echo lockstep); logs in $logs" >&2
  # Lockstep: wait up to 1 s for the temperatures of a stamp, so pairing never depends on load,
  # and start only with the setpoint in hand. Wall clock: the profile starts at the first sample
  # (the setpoint node takes its origin from it), so the controller cannot wait for it.
  local ctl=(--controller mpc_controller.wait_for_setpoint:=true --controller mpc_controller.pairing_wait:=1.0)
  [ "$realtime" = true ] && ctl=(--controller mpc_controller.wait_for_setpoint:=false)
  # scalars are sent per joint_states sample, so waiting for one before the first sample deadlocks
  [ ${#setpoint_extra[@]} -gt 0 ] && ctl=(--controller mpc_controller.wait_for_setpoint:=false --controller mpc_controller.pairing_wait:=1.0)
  graph+=("${ctl[@]}")
  if [ "$backend" = serial ]; then
    graph+=(--plant sim.device:=serial_pty --plant "virtual_device.link:=$logs/pty"
            --bridge sensor_bridge.backend:=serial --bridge "serial.port:=$logs/pty" --bridge serial.reconnect_period:=0.1)
  elif [ "$backend" = firmware ]; then
    graph+=(--plant sim.device:=firmware --plant "firmware.link:=$logs/pty"
            --bridge sensor_bridge.backend:=serial --bridge "serial.port:=$logs/pty" --bridge serial.reconnect_period:=0.1)
  fi
  local rc=0 main_log=plant_sim.log
  [ "$composed" = false ] || main_log=compose.log
  scp_graph "${graph[@]}" -- --profile "$name" "${setpoint_extra[@]}" || rc=$?
  if [ "$rc" -ne 0 ]; then
    echo "run_experiment.sh: the graph exited with code $rc; see $logs/$main_log" >&2
    exit "$rc"
  fi
  grep 'plant_sim' "$logs/$main_log" | tail -n 1 >&2
}

if [ "$name" != tde_ablation ]; then
  run_graph run true none
  scp_exe plot "$folder/run" --out "$folder" --name "$name" >/dev/null
else
  run_graph run true paper
  run_graph run_without_tde false paper
  # both runs' figures and npz, and one metrics.json combining them as `experiment` does
  scp_exe plot "$folder/run" --without-tde "$folder/run_without_tde" --out "$folder" --name tde_ablation >/dev/null
fi
echo "[scp_ros] results in $folder: $(cd "$folder" && ls | tr '\n' ' ')" >&2
python -c "import json,sys; m=json.load(open(sys.argv[1])); print(json.dumps({k: v for k, v in m.items() if not isinstance(v, dict)}, indent=1))" "$folder/metrics.json"
