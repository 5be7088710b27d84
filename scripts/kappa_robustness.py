#!/usr/bin/env python3
"""
Stiffness error of the kappa estimate over a spread of truth plants (docs/experiments.md).

Offline runs of one experiment (default ``stiffness_hold``) with the estimate off and on, for
``plant.kappa`` 1.5, 3 and 5 (model 3) and, one change each, truth plants with another damping,
spring, force-per-degC, tip mass and noise seed. Each cell is ``K_err`` off / on, then the on
run's split (the part no controller can reach, the controller's own) and its final kappa.

    python scripts/kappa_robustness.py [EXPERIMENT] [--set NAME=VALUE ...] [--plants a,b]
"""
import argparse
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scp_ros.config.loader import load_config  # noqa: E402
from scp_ros.experiments.runner import run_experiment  # noqa: E402

PLANTS = {
    'default': {},
    'scale.b 1.3': {'plant.scale.b': 1.3},
    'scale.b 0.8': {'plant.scale.b': 0.8},
    'scale.k 1.1': {'plant.scale.k': 1.1},
    'scale.k 0.9': {'plant.scale.k': 0.9},
    'scale.c 0.9': {'plant.scale.c': 0.9},
    'scale.c 1.1': {'plant.scale.c': 1.1},
    'tip_mass 0.03': {'plant.gravity.tip_mass': 0.03},
    'seed 1': {'plant.seed': 1},
    'seed 2': {'plant.seed': 2},
}


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {'true': True, 'false': False}.get(text.lower(), text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('experiment', nargs='?', default='stiffness_hold')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--plants', help='comma-separated rows of the table (default: all)')
    ap.add_argument('--kappas', default='1.5,3,5')
    args = ap.parse_args()
    common = {k: _value(v) for k, v in (s.split('=', 1) for s in args.set)}
    rows = args.plants.split(',') if args.plants else list(PLANTS)
    kappas = [float(k) for k in args.kappas.split(',')]
    print('| truth plant | ' + ' | '.join(f'plant.kappa {k:g}' for k in kappas) + ' |')
    print('|---|' + '---|' * len(kappas))
    for row in rows:
        cells = []
        for kappa in kappas:
            res = {}
            for est in (False, True):
                cfg = load_config(overrides={**common, **PLANTS[row], 'plant.kappa': kappa,
                                             'mpc.kappa_estimation': est})
                res[est] = run_experiment(args.experiment, cfg)['metrics']
            on, off = res[True], res[False]
            cells.append(f"{off['stiffness_error_pct']:.2f} / {on['stiffness_error_pct']:.2f} "
                         f"({on['stiffness_infeasible_pct']:.2f} + "
                         f"{on['stiffness_tracking_error_pct']:.2f}; {on['kappa_final']:.2f}; "
                         f"{on['max_abs_error_deg']:.3f} deg)")
        print(f'| {row} | ' + ' | '.join(cells) + ' |', flush=True)


if __name__ == '__main__':
    main()
