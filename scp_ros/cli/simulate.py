"""
``simulate``: an open-loop run of the simulated joint under a duty profile.

The run goes through the truth plant, the DAQ and the bridge core and ends with a figure and a
printed summary: a quick look at the physics, no controller.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import numpy as np

from .arguments import positive_seconds
from ..config.loader import load_config
from ..config.spec import ParamError
from ..control.model import angle_from_temperature_difference, max_duty
from ..hardware.bridge import SampleProcessor
from ..layouts import GroundTruth
from ..sim.rig import SimulatedRig


def duty_profile(t: float, duty_max: float) -> tuple[float, float]:
    """Heat bundle 2 (theta up), then bundle 1 (theta down), then co-contract, then cool."""
    phase = int(t // 30.0)
    table = [(0.0, 0.5), (0.5, 0.0), (0.4, 0.4), (0.0, 0.0)]
    d1, d2 = table[min(phase, 3)]
    return d1 * duty_max, d2 * duty_max


def run(config_path: str | None, duration: float, out: Path) -> dict:
    cfg = load_config(config_path)
    m = cfg.model
    rig = SimulatedRig(cfg)
    proc = SampleProcessor.from_values(cfg.values)
    duty_max = max_duty(m)
    rows = []
    for _ in range(int(round(duration / rig.Ts))):
        s = proc.process(rig.frame())
        truth = GroundTruth.from_array(rig.ground_truth())
        duty = duty_profile(s.t, duty_max)
        rows.append([s.t, s.theta, s.thetadot, s.T1, s.T2, truth.theta, truth.T1, truth.T2, *duty])
        rig.apply(duty)
    data = np.array(rows)
    out.mkdir(parents=True, exist_ok=True)
    figure = out / 'simulate.png'
    _plot(data, m.T_max, figure)
    end = len(data) // 4 - 1 if len(data) >= 4 else len(data) - 1  # end of the first phase
    summary = {
        'duration_s': duration,
        'max_angle_deg': float(np.degrees(data[:, 5].max())),
        'min_angle_deg': float(np.degrees(data[:, 5].min())),
        'max_temperature_c': float(data[:, 6:8].max()),
        'first_phase_end': {
            't_s': float(data[end, 0]),
            'true_angle_deg': float(np.degrees(data[end, 5])),
            'linear_model_angle_deg': float(np.degrees(
                angle_from_temperature_difference(m, data[end, 7] - data[end, 6]))),
        },
        'figure': str(figure),
    }
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    return summary


def _plot(data: np.ndarray, T_max: float, path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = data[:, 0]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, np.degrees(data[:, 5]), label='true angle')
    ax[0].plot(t, np.degrees(data[:, 1]), '.', ms=2, label='encoder (bridge)')
    ax[0].set_ylabel('angle [deg]')
    ax[0].legend()
    ax[1].plot(t, data[:, 6], label='T1 true')
    ax[1].plot(t, data[:, 7], label='T2 true')
    ax[1].plot(t, data[:, 3], ',', label='T1 IR')
    ax[1].plot(t, data[:, 4], ',', label='T2 IR')
    ax[1].axhline(T_max, color='r', ls='--', label='T_max')
    ax[1].set_ylabel('temperature [degC]')
    ax[1].legend(ncol=3, fontsize=8)
    ax[2].plot(t, data[:, 8], label='duty 1')
    ax[2].plot(t, data[:, 9], label='duty 2')
    ax[2].set_ylabel('duty')
    ax[2].set_xlabel('time [s]')
    ax[2].legend()
    fig.suptitle('scp_ros: open-loop run of the simulated SCP joint')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='simulate', description=__doc__)
    ap.add_argument('--config', help='params file (default: the shipped config/scp_joint.yaml)')
    ap.add_argument('--duration', type=positive_seconds, default=120.0, help='simulated seconds')
    ap.add_argument('--out', default='results/simulate', help='output folder')
    args = ap.parse_args(argv)
    try:
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise ParamError(f'--out {args.out} is not a directory')
        summary = run(args.config, args.duration, Path(args.out))
    except ParamError as exc:
        print(f'simulate: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:       # the output folder cannot be made or written
        print(f'simulate: cannot write the results to {args.out}: {exc}', file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
