#!/usr/bin/env bash
# The main job: set up (once), build the package with colcon, run the paper's composite-sine
# experiment (Fig. 10) through the real ROS 2 graph (separate node processes, lockstep) on the
# simulated joint, then print the figure's path and the errors against the paper's.
# Extra arguments go to run_experiment.sh (e.g. --seed 3, --realtime, --config my.yaml).
set -euo pipefail
for a in "$@"; do
  case "$a" in
    -h|--help)
      sed -n '2,5p' "$0"
      echo "#"
      "$(dirname "$0")/run_experiment.sh" --help
      exit 0 ;;
  esac
done
. "$(dirname "$0")/env.sh"
scp_ensure_build
cd "$SCP_ROS_ROOT"
"$SCP_ROS_ROOT/scripts/run_experiment.sh" composite_sine --out results "$@" >/dev/null
python - results/composite_sine/metrics.json <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
rows = [('max |angle error| [deg]', m['max_abs_error_deg'], 0.30, 0.6),
        ('RMS angle error [deg]', m['rms_error_deg'], 0.13, None)]
print('composite_sine through the ROS 2 graph (lockstep, truth plant, seed %s, solver %s)'
      % (m['seed'], m['solver']))
print(f"{'':26s}{'measured':>10s}{'target':>9s}{'paper':>8s}")
for name, value, target, paper in rows:
    print(f"{name:26s}{value:10.3f}{target:9.2f}{(f'{paper:.1f}' if paper else '-'):>8s}")
print(f"{'hottest bundle [degC]':26s}{m['max_temperature_c']:10.2f}{80.0:9.1f}{'80':>8s}")
print(f"{'samples above T_max':26s}{m['temperature_limit_violations']:10d}{0:9d}")
print(f"{'stiffness error [%]':26s}{m['stiffness_error_pct']:10.2f}")
print(f"{'solve time median [ms]':26s}{m['solve_time_ms']['median']:10.3f}")
print(f"{'samples recorded':26s}{m['samples']:10d}{m['samples'] + m['samples_missing']:9d}")
if m['samples_missing']:
    print(f"INCOMPLETE: the bag misses {m['samples_missing']} samples (the recorder fell behind); "
          'the figures above cover only the recorded ones', file=sys.stderr)
    sys.exit(1)
PY
echo "Figure:  $SCP_ROS_ROOT/results/composite_sine/composite_sine.png"
echo "Bag:     $SCP_ROS_ROOT/results/composite_sine/run (split run_N.mcap files + metadata.yaml; ros2 bag info, Foxglove, PlotJuggler)"
