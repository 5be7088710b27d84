"""
``characterize``: run the paper's characterisation tests on a simulated bundle bench.

The bench's truth comes from the config's ``model``, ``plant.kappa``, ``plant.ir.*`` and
``bench.*``; one CSV is written per test, plus ``truth.json`` with the values an identification
should recover.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from ..config.loader import load_config
from ..config.spec import ParamError
from ..identification.bench import characterize, TESTS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='characterize', description=__doc__)
    ap.add_argument('test', choices=(*TESTS, 'all'), help='which protocol to run')
    ap.add_argument('--config', help='params file (default: the shipped config/scp_joint.yaml)')
    ap.add_argument(
        '--out', default='results/characterize', help='output folder for the CSV files'
    )
    ap.add_argument('--seed', type=int, help='seed of every noise source (default: plant.seed)')
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config)
        seed = cfg.values['plant.seed'] if args.seed is None else args.seed
        if seed < 0:
            raise ParamError(f'--seed must be a non-negative integer, got {seed}')
        tests = list(TESTS) if args.test == 'all' else [args.test]
        out = Path(args.out)
        result = characterize(cfg, tests, out, seed)
        (out / 'truth.json').write_text(json.dumps(result, indent=2))
    except ParamError as exc:
        print(f'characterize: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'characterize: cannot write {exc.filename}: {exc.strerror}', file=sys.stderr)
        return 2
    for test, path in result['files'].items():
        print(f'{test:<11} {path}')
    print(f'truth      {out / "truth.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
