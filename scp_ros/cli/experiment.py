"""
``experiment NAME``: run the paper's experiments offline on the simulated rig.

The rig is the truth plant, DAQ, bridge core, controller and the bridge's safety layer (as in
the graph); each experiment writes metrics.json and a paper-style figure and prints a table.

    experiment all --out results            # the four experiments, default config, seed 0
    experiment composite_sine --seed 3 --solver osqp_direct
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import yaml

from .arguments import positive_seconds
from ..config.loader import load_config
from ..config.spec import ParamError
from ..experiments.plotting import plot_run
from ..experiments.profiles import StallingScalars
from ..experiments.runner import EXPERIMENTS, run_experiment

PAPER_MAX_ERROR_DEG = {'stiffness_hold': 0.3, 'angle_steps': 0.5, 'composite_sine': 0.6}


def _row(name: str, m: dict) -> str:
    st = m['solve_time_ms']
    stiff = m['stiffness_error_pct']
    stiff_s = f'{stiff:6.2f}' if stiff is not None else '   n/a'
    unreach = m.get('stiffness_infeasible_pct')
    unreach_s = f'{unreach:7.2f}' if unreach is not None else '    n/a'
    paper = PAPER_MAX_ERROR_DEG.get(name)
    paper_s = f'{paper:5.2f}' if paper is not None else '    -'
    return (f'{name:26s} {m["max_abs_error_deg"]:8.3f} {paper_s} {m["rms_error_deg"]:8.3f} '
            f'{m["max_temperature_c"]:7.2f} {m["temperature_limit_violations"]:5d} {stiff_s} '
            f'{unreach_s} '
            f'{st["median"]:7.3f} {st["p99"]:7.3f} {st["max"]:7.3f} '
            f'{m.get("fallback_count", 0):4d}')


HEADER = (f'{"run":26s} {"max[deg]":>8s} {"paper":>5s} {"rms[deg]":>8s} {"Tmax[C]":>7s} '
          f'{"viol":>5s} {"K_err%":>6s} {"unreach":>7s} {"med[ms]":>7s} {"p99[ms]":>7s} '
          f'{"max[ms]":>7s} {"fb":>4s}')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='experiment', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('name', choices=[*EXPERIMENTS, 'all'])
    ap.add_argument('--config', help='params file (default: the shipped config/scp_joint.yaml)')
    ap.add_argument('--no-tde', action='store_true', help='turn time delay estimation off')
    ap.add_argument('--seed', type=int, help='plant.seed (sensor noise)')
    ap.add_argument('--solver',
                    help='mpc.solver (daqp, osqp_direct, qpsolvers_osqp, quadprog, proxqp, ...)')
    ap.add_argument('--out', default='results', help='output directory (DIR/NAME/...)')
    ap.add_argument('--duration', type=positive_seconds,
                    help='cut each run to this many seconds (quick checks)')
    ap.add_argument('--as-scalars', action='store_true', help='angle setpoints as one scalar per '
                    'sample (as `ros2 topic pub setpoint/angle` would), no trajectory preview')
    ap.add_argument('--stalls', type=int, metavar='SEED',
                    help='with --as-scalars: the scalars come from a publisher that stalls '
                    '(bursts of 5-8 every 3-8 samples, timed at arrival; SEED picks the stalls)')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='override one parameter (YAML value), e.g. --set plant.kappa=5.0')
    ap.add_argument('--save-kappa', metavar='FILE',
                    help="write the last run's kappa estimate as a "
                    'params file (model.kappa) to load with --config / --params-file next time')
    args = ap.parse_args(argv)
    if args.stalls is not None and not args.as_scalars:
        print('experiment: --stalls needs --as-scalars (it models a scalar stream)',
              file=sys.stderr)
        return 2
    try:
        overrides = {}
        if args.no_tde:
            overrides['mpc.tde'] = False
        if args.seed is not None:
            overrides['plant.seed'] = args.seed
        if args.solver is not None:
            overrides['mpc.solver'] = args.solver
        for item in args.set:
            name, sep, text = item.partition('=')
            if not sep:
                raise ParamError(f'--set {item!r}: expected NAME=VALUE')
            try:
                overrides[name.strip()] = yaml.safe_load(text)
            except yaml.YAMLError as exc:
                raise ParamError(f'--set {item!r}: the value is not YAML ({exc.problem})') \
                    from None
        cfg = load_config(args.config, overrides=overrides)
        # where the results go is checked before the runs, not after them
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise ParamError(f'--out {args.out} is not a directory')
        if args.save_kappa and not Path(args.save_kappa).resolve().parent.is_dir():
            raise ParamError(f'--save-kappa {args.save_kappa}: its folder does not exist')
    except ParamError as exc:
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    names = EXPERIMENTS if args.name == 'all' else (args.name,)
    if args.no_tde and 'tde_ablation' in names:
        print('experiment: note: tde_ablation runs with and without TDE regardless of --no-tde',
              file=sys.stderr)
    out = Path(args.out)
    print(HEADER)
    last_kappa = None
    for name in names:
        print(f'running {name} ...', file=sys.stderr, flush=True)
        result = run_experiment(name, cfg, duration=args.duration, progress=True,
                                scalars=(StallingScalars(args.stalls)
                                         if args.as_scalars and args.stalls is not None
                                         else args.as_scalars))
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        (folder / 'metrics.json').write_text(json.dumps(result['metrics'], indent=2))
        for label, run in result['runs'].items():
            stem = name if label in (name, 'with_tde') else f'{name}_{label}'
            plot_run(run.log, folder / f'{stem}.png')
            run.log.save_npz(folder / f'{stem}.npz')
            if run.warnings:
                (folder / f'{stem}_warnings.txt').write_text('\n'.join(run.warnings) + '\n')
            print(_row(run.log.name, run.metrics))
            if run.log.kappa is not None:
                last_kappa = float(run.log.kappa[-1])
        if name == 'tde_ablation':
            print(f'{"":26s} improvement ratio (max error without / with TDE): '
                  f'{result["metrics"]["improvement_ratio"]:.1f}')
    if args.save_kappa and last_kappa is not None:
        Path(args.save_kappa).write_text(yaml.safe_dump(
            {'/**': {'ros__parameters': {'model': {'kappa': round(last_kappa, 4)}}}}))
        print(f'kappa estimate {last_kappa:.4f} N/(m degC) written to {args.save_kappa}',
              file=sys.stderr)
    print(f'results in {out}/', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
