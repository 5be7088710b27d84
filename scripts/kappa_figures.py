#!/usr/bin/env python3
"""
Figures of docs/experiments.md "Stiffening estimate and scalar setpoints".

They are offline runs with and without the kappa estimate (stiffness_hold, plant.kappa 1.5 and 5,
model 3) and with scalar setpoints against the trajectory preview (composite_sine).

    python scripts/kappa_figures.py [OUT_DIR]      # default docs/img
"""
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scp_ros.config.loader import load_config  # noqa: E402
from scp_ros.experiments.plotting import plot_comparison  # noqa: E402
from scp_ros.experiments.profiles import named_profile  # noqa: E402
from scp_ros.experiments.runner import run_profile  # noqa: E402


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else 'docs/img')
    out.mkdir(parents=True, exist_ok=True)
    hold = named_profile('stiffness_hold')
    for kappa in (1.5, 5.0):
        logs = {}
        for est in (False, True):
            cfg = load_config(overrides={'plant.kappa': kappa, 'mpc.kappa_estimation': est})
            r = run_profile(cfg, hold, label=f'estimate {"on" if est else "off"}')
            err = r.metrics['stiffness_error_pct']
            logs[f'estimate {"on" if est else "off"}: K_err {err:.2f} %'] = r.log
        name = f'kappa_stiffness_hold_{str(kappa).replace(".", "_")}.png'
        plot_comparison(logs, out / name, f'stiffness_hold, plant.kappa {kappa:g}, model.kappa 3')
        print(out / name)
    sine = named_profile('composite_sine')
    logs = {}
    for label, kw in (('trajectory', {}),
                      ('scalars, prediction off', {'scalars': True, 'off': True}),
                      ('scalars, prediction on', {'scalars': True})):
        cfg = load_config(overrides={'mpc.reference_prediction': not kw.get('off', False)})
        r = run_profile(cfg, sine, scalars=kw.get('scalars', False), label=label)
        logs[f'{label}: max {r.metrics["max_abs_error_deg"]:.3f} deg'] = r.log
    plot_comparison(logs, out / 'scalar_prediction_composite_sine.png', 'composite_sine, offline')
    print(out / 'scalar_prediction_composite_sine.png')


if __name__ == '__main__':
    main()
