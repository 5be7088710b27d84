"""Complete a split bag whose recorder was killed (like `ros2 bag reindex`)."""
from __future__ import annotations

import argparse
import sys

from ..experiments.split_bag import finish_bag


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='bag_finish', description='Complete a split bag whose '
                                 'recorder was killed: salvage the unfinished split, rewrite '
                                 'metadata.yaml (like `ros2 bag reindex`).')
    ap.add_argument('bag', help='bag directory written by the recorder node')
    args = ap.parse_args(argv)
    try:
        splits, messages = finish_bag(args.bag)
    except (OSError, ValueError) as exc:
        print(f'bag_finish: {exc}', file=sys.stderr)
        return 1
    print(f'{args.bag}: {splits} splits, {messages} messages')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
