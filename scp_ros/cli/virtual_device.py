"""Run the simulated SCP rig on a pseudo-terminal (protocol v2), for the serial bridge."""
from __future__ import annotations

import argparse
import sys
import time

from ..config.loader import load_config
from ..config.spec import ParamError
from ..sim.virtual_device import VirtualDevice


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description='Simulated SCP rig on a pseudo-terminal (protocol v2).'
    )
    ap.add_argument('--config', help='params file (default: the shipped config/scp_joint.yaml)')
    ap.add_argument('--link', default=None, help='symlink path to create for the pty slave')
    ap.add_argument('--lockstep', action='store_true', help='one sample per answered duty frame')
    args = ap.parse_args(argv)
    try:
        device = VirtualDevice(
            load_config(args.config), link=args.link, lockstep=args.lockstep or None
        )
    except ParamError as exc:
        print(f'virtual_device: {exc}', file=sys.stderr)
        return 2
    try:
        where = device.start()
    except OSError as exc:                    # e.g. a --link it cannot make
        device.stop()
        print(f'virtual_device: {exc}', file=sys.stderr)
        return 2
    print(where, flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        device.stop()
    return 0


if __name__ == '__main__':
    sys.exit(main())
