"""
``python -m scp_ros.cli.graph``: run the node graph of one joint until plant_sim ends.

The graph of scp_ros.experiments.graph (recorder with --record, setpoint with the arguments after
``--``, mpc_controller, sensor_bridge, plant_sim last, waiting for the others), in the foreground:
SIGINT or SIGTERM, or the end of plant_sim (its --duration), stops every process it started by
its pid, the controller first (zero heating), the recorder last. Exit code: plant_sim's, 130 when
interrupted. With ``--composed`` every node runs in one ``compose`` process (same topics and
parameters). What scripts/start_graph.sh and scripts/run_experiment.sh run.

    python -m scp_ros.cli.graph --logs DIR [--prefix install/scp_ros] [--ns /scp] [--config F]
        [--lockstep] [--composed] [--duration S] [--record BAG] [--profile NAME]
        [-p NAME:=VALUE ...] [--controller NAME:=VALUE ...] [--bridge ...] [--plant ...]
        [-- SETPOINT ARGS]
"""
from __future__ import annotations

import argparse
from pathlib import Path
import signal
import sys
import time

from ..config.loader import load_config
from ..config.schema import validate
from ..config.spec import cli_value, ParamError
from ..experiments.graph import Graph, installed_launcher, joint_nodes, module_launcher


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived while the graph ran."""


def assignments(items: list[str], flag: str, joints: tuple[str, ...] = ()) -> dict[str, str]:
    """
    Parse ``NAME:=VALUE`` items; each value, read as the ROS arguments read it, is checked here.

    The values stay text for the nodes' command lines. Checked here as well as in the nodes: a
    value of the wrong type for a key the params file sets was dropped by rcl for the file's.
    ``joints``: the robot's, whose own keys (``elbow.mpc.weight_du``) are names too.
    """
    out = {}
    for item in items:
        name, sep, value = item.partition(':=')
        try:
            if not sep or not name:
                raise ParamError(f"{flag} wants NAME:=VALUE, not '{item}'")
            validate({name: cli_value(value)}, f'{flag} {item}', joints=joints)
        except ParamError as exc:
            print(f'graph: {exc}', file=sys.stderr)
            raise SystemExit(2) from None
        out[name] = value
    return out


def wait_for(graph: Graph, main_label: str, poll_s: float = 0.2) -> tuple[int, str]:
    """
    Wait for ``main_label`` to end; return its exit code and label.

    A process that ends with an error first (a node refusing its arguments or parameters at
    start-up) ends the wait with its code and label: plant_sim would wait for it for ever.
    """
    while True:
        code = graph.procs[main_label].poll()
        if code is not None:
            return code, main_label
        for label, proc in graph.procs.items():
            if label != main_label and proc.poll() not in (None, 0):
                return proc.returncode, label
        time.sleep(poll_s)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='python -m scp_ros.cli.graph', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--logs', type=Path, required=True, help='directory of the logs, one per node')
    ap.add_argument('--prefix', type=Path,
                    help='the installed package (e.g. .ws/install/scp_ros): run its executables '
                         '(ros2 run where it exists); default: the node modules under this python')
    ap.add_argument('--ns', default='/scp', help='namespace of the joint')
    ap.add_argument('--config', type=Path, help='params file (default: the shipped one)')
    ap.add_argument('--lockstep', action='store_true',
                    help='plant_sim publishes /clock and waits for each command; sim time')
    ap.add_argument('--composed', action='store_true',
                    help='all nodes in one process (compose), on one executor')
    ap.add_argument('--duration', type=float, default=0.0,
                    help='s of sim time plant_sim runs (0: until interrupted)')
    ap.add_argument('--record', type=Path, help='also run the recorder into this bag directory')
    ap.add_argument('--profile', help="the recorder's name of the run (recorder.profile)")
    for flag, dest, who in (('-p', 'params', 'every node'),
                            ('--controller', 'controller', 'mpc_controller'),
                            ('--bridge', 'bridge', 'sensor_bridge'),
                            ('--plant', 'plant', 'plant_sim')):
        ap.add_argument(flag, action='append', default=[], dest=dest, metavar='NAME:=VALUE',
                        help=f'a parameter for {who} (repeatable)')
    ap.add_argument('--grace', type=float, default=5.0,
                    help='s each stage of the stop may take before SIGKILL')
    return ap


def last_line(log: Path) -> str:
    """Return the last non-empty line of ``log`` (what a node said last), or where it is."""
    try:
        lines = [ln for ln in log.read_text(errors='replace').splitlines() if ln.strip()]
    except OSError:
        lines = []
    return lines[-1].strip() if lines else f'see {log}'


def _interrupt(signum, frame) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Interrupted()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    setpoint = argv[argv.index('--') + 1:] if '--' in argv else []
    args = build_parser().parse_args(argv[:argv.index('--')] if '--' in argv else argv)
    # Handlers of our own before any node starts: the nodes then start with the default
    # dispositions even when this process was started with SIGINT ignored (a script's `&`).
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        joints = tuple(load_config(args.config).values.get('joints') or ())
    except ParamError as exc:
        print(f'graph: {exc}', file=sys.stderr)
        return 2
    nodes = joint_nodes(args.ns, lockstep=args.lockstep, duration=args.duration,
                        params=assignments(args.params, '-p', joints),
                        setpoint=setpoint or None, record=args.record, profile=args.profile,
                        controller=assignments(args.controller, '--controller', joints),
                        bridge=assignments(args.bridge, '--bridge', joints),
                        plant=assignments(args.plant, '--plant', joints))
    graph = Graph(args.logs, config=args.config,
                  launcher=installed_launcher(args.prefix) if args.prefix else module_launcher)
    rc = 130
    main_label = 'compose' if args.composed else 'plant_sim'
    ended = main_label
    try:
        if args.composed:
            graph.start_composed(nodes, main_label)
        else:
            graph.start_all(nodes)
        rc, ended = wait_for(graph, main_label)
        if ended != main_label:
            print(f'[scp_ros] {ended} exited with code {rc} before {main_label} ended: '
                  f'{last_line(args.logs / f"{ended}.log")}; stopping the graph',
                  file=sys.stderr, flush=True)
        elif rc == 0:
            time.sleep(1.0)     # the last samples reach the recorder
    except Interrupted:
        print('[scp_ros] stopping the graph ...', file=sys.stderr, flush=True)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        codes = graph.stop(args.grace)
    if rc not in (0, 130) and ended == main_label:
        print(f'[scp_ros] {main_label} exited with code {rc}; see '
              f'{args.logs / main_label}.log', file=sys.stderr)
    for label, code in codes.items():
        if label != main_label and code not in (0, None):
            print(f'[scp_ros] {label} exited with code {code}; see {args.logs / label}.log',
                  file=sys.stderr)
    return rc


if __name__ == '__main__':
    sys.exit(main())
