"""
``identify``: fit the ``model`` parameters of one characterisation test from CSV files.

Prints each estimate with its 95 % confidence interval and the fit quality, and writes the
identified keys as a ROS 2 params file and a figure of data against fit.

Known values a test needs (k, c, kappa, T_amb, V_supply, R, the IR lag plant.ir.lag_s) come from
--config; several --config files merge, later ones win (e.g. the lab's config, then the YAML an
earlier identify run wrote).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

from ..config.loader import default_config_path, load_config, read_params_file
from ..config.schema import validate
from ..config.spec import ParamError
from ..identification.dataset import IdentificationError
from ..identification.identify import IDENTIFIERS, identify
from ..identification.output import params_yaml, plot


def known_values(paths: list[str]) -> dict:
    """Flat, validated values of the merged params files (defaults from the first)."""
    paths = paths or [str(default_config_path())]
    values = dict(load_config(paths[0]).values)
    for p in paths[1:]:
        values.update(validate(read_params_file(p), p))
    return values


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='identify', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        'test', choices=sorted(IDENTIFIERS), help='which characterisation test the files hold'
    )
    ap.add_argument(
        'files', nargs='+', metavar='FILE', help='CSV files of that test (header row, SI units)'
    )
    ap.add_argument('--out', help='write the identified model keys to this params file')
    ap.add_argument(
        '--plot', metavar='DIR', help='write identify_<test>.png (data against fit) here'
    )
    ap.add_argument('--config', action='append', default=[], metavar='FILE',
                    help='params file with known values (repeatable; default: the shipped config)')
    args = ap.parse_args(argv)
    try:
        known = known_values(args.config)
        result = identify(args.test, args.files, known)
    except (IdentificationError, ParamError) as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return 2
    print(result.report())
    try:
        if args.out:
            if result.model_keys:
                out = Path(args.out)
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_text(params_yaml(result))
                print(f'model keys {", ".join(result.model_keys)} written to {out}')
            else:
                print(
                    f'identify: a {args.test} test identifies no model keys '
                    f'(it checks the model); {args.out} not written',
                    file=sys.stderr,
                )
        if args.plot:
            print(f'figure: {plot(result, Path(args.plot) / f"identify_{args.test}.png")}')
    except OSError as exc:
        print(f'identify: cannot write {exc.filename}: {exc.strerror}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
