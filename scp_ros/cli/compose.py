"""
``compose``: several of the graph's nodes in one process, on one executor, without launch files.

    ros2 run scp_ros compose --nodes plant_sim,sensor_bridge,mpc_controller[,setpoint,recorder]
        [--namespaces /a,/b] [-- SETPOINT ARGS] --ros-args --params-file F -r __ns:=/scp

The nodes are the same classes as their own executables, with the same parameters and topics:
one context, one events executor (:func:`scp_ros.nodes.runtime.run`). They are built recorder,
setpoint, mpc_controller, sensor_bridge, plant_sim (as the graph starts them) and stopped in the
graph's stop order, the controller first (zero heating), the recorder last; a node that stops
(plant_sim after ``sim.duration``, a node exiting on a callback error) ends the process with its
exit code; Ctrl-C / SIGTERM stops them all.

``--namespaces``: one set of these nodes per namespace (instead of ``-r __ns:=``), e.g. several
single-joint graphs in one process. With more than one namespace each set's ``/clock`` becomes
``<namespace>/clock``: several lockstep plants in one ROS domain would otherwise publish one
``/clock`` between them. Parameters for one node only go in a params file keyed by its full
name (``/a/mpc_controller: ros__parameters: ...``), as scp_ros.experiments.graph writes them.
"""
from __future__ import annotations

import argparse
import sys
from typing import Callable

from ..experiments.graph import STOP_ORDER

# the order the nodes are built in: plant_sim last, as the graph starts it
START_ORDER = ('recorder', 'setpoint', 'mpc_controller', 'sensor_bridge', 'plant_sim')
NODES = frozenset(START_ORDER)


def node_list(text: str) -> list[str]:
    """Parse ``--nodes``: known node names, each once."""
    names = [n.strip() for n in text.split(',') if n.strip()]
    unknown = [n for n in names if n not in NODES]
    if unknown:
        raise argparse.ArgumentTypeError(f'unknown node(s) {", ".join(unknown)}; known: '
                                         f'{", ".join(START_ORDER)}')
    if not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f'want each node once, not {text!r}')
    return names


def namespace_list(text: str) -> list[str]:
    """
    Parse ``--namespaces``: absolute namespaces, each once (a missing leading / is added).

    Each must be a valid ROS namespace (rclpy's rules: e.g. no token starting with a digit).
    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    names = ['/' + n.strip().strip('/') for n in text.split(',') if n.strip().strip('/')]
    if not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f'want each namespace once, not {text!r}')
    for name in names:
        try:
            validate_namespace(name)
        except InvalidNamespaceException as exc:
            raise argparse.ArgumentTypeError(
                f'{name!r} is not a ROS namespace ({str(exc).splitlines()[0]})') from None
    return names


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='compose', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--nodes', type=node_list, required=True,
                    help=f'comma-separated, of {", ".join(START_ORDER)}')
    ap.add_argument('--namespaces', type=namespace_list,
                    help='one set of the nodes per namespace (instead of -r __ns:=...)')
    return ap


def remaps_namespace(ros_args: list[str]) -> bool:
    """Tell whether the ROS arguments remap the namespace (``-r __ns:=`` or ``node:__ns:=``)."""
    return any(a.startswith('__ns:=') or ':__ns:=' in a for a in ros_args)


def factories(names: list[str], namespaces: list[str] | None,
              setpoint_args: list[str]) -> list[Callable]:
    """Return one factory per node and namespace: each kind in START_ORDER, in every namespace."""
    from ..nodes.runtime import node_options
    classes: dict[str, Callable] = {}
    if 'setpoint' in names:
        from ..nodes.setpoint import build_parser as setpoint_parser, SetpointNode
        options = setpoint_parser().parse_args(setpoint_args)
        classes['setpoint'] = lambda: SetpointNode(options)
    elif setpoint_args:
        raise SystemExit('compose: arguments after -- are for the setpoint node, which is not '
                         'in --nodes')
    if 'recorder' in names:
        from ..nodes.recorder import Recorder
        classes['recorder'] = Recorder
    if 'mpc_controller' in names:
        from ..nodes.mpc_controller import MpcController
        classes['mpc_controller'] = MpcController
    if 'sensor_bridge' in names:
        from ..nodes.sensor_bridge import SensorBridge
        classes['sensor_bridge'] = SensorBridge
    if 'plant_sim' in names:
        from ..nodes.plant_sim import PlantSim
        classes['plant_sim'] = PlantSim

    def in_namespace(make: Callable, ns: str | None) -> Callable:
        if ns is None:
            return make
        options = {'namespace': ns}
        if len(namespaces) > 1:
            options['cli_args'] = ['--ros-args', '-r', f'/clock:={ns}/clock']

        def build():
            with node_options(**options):
                return make()
        return build
    return [in_namespace(classes[name], ns)
            for name in START_ORDER if name in names for ns in (namespaces or [None])]


def main(args: list[str] | None = None) -> int:
    from ..nodes import runtime
    argv = sys.argv if args is None else list(args)
    ros_args = argv[argv.index('--ros-args') + 1:] if '--ros-args' in argv else []
    own = runtime.own_arguments(argv)
    split = own.index('--') if '--' in own else len(own)
    options = build_parser().parse_args(own[:split])
    if options.namespaces and remaps_namespace(ros_args):
        raise SystemExit('compose: --namespaces and a namespace remapping (-r __ns:=...) '
                         'exclude each other')
    made = factories(options.nodes, options.namespaces, own[split + 1:])
    # built as the graph starts them, stopped in its stop order (a node's name is its kind)
    return runtime.run(made, argv, stop_rank=lambda node: STOP_ORDER.index(node.get_name()))


if __name__ == '__main__':
    raise SystemExit(main())
