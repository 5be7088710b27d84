"""Run the simulated SCP rig on a pseudo-terminal (protocol v2), for the serial bridge."""
from __future__ import annotations

import argparse
import time

from ..config.loader import load_config
from ..sim.virtual_device import VirtualDevice


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        description='Simulated SCP rig on a pseudo-terminal (protocol v2).'
    )
    ap.add_argument('--config', help='params file (default: the shipped config/scp_joint.yaml)')
    ap.add_argument('--link', default=None, help='symlink path to create for the pty slave')
    ap.add_argument('--lockstep', action='store_true', help='one sample per answered duty frame')
    args = ap.parse_args(argv)
    device = VirtualDevice(
        load_config(args.config), link=args.link, lockstep=args.lockstep or None
    )
    print(device.start(), flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        device.stop()


if __name__ == '__main__':
    main()
