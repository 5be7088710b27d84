"""
The graph tests' use of scp_ros.experiments.graph: real node processes, one ROS domain a test.

The graph itself (nodes, arguments, readiness, stop by pid) is described once in
:mod:`scp_ros.experiments.graph`; here only the tests' domain ranges and their lockstep run.
"""
from __future__ import annotations

from pathlib import Path
import time

import ros_domains
from scp_ros.experiments import graph as description

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'scp_joint.yaml'
ros_env = description.ros_env


def node_command(module: str, *args: str, ns: str = '/scp', config: Path = CONFIG,
                 params: dict | None = None) -> list[str]:
    """Return the command line of the node ``module`` (its module under this python)."""
    return [*description.module_launcher(module), *args,
            *description.ros_arguments(ns, config, params or {})]


class Graph(description.Graph):
    """Node processes of one test in its own ROS domain; ``stop()`` always ends all of them."""

    def __init__(self, tmp_path: Path, domain: int):
        assert ros_domains.FIRST <= domain <= ros_domains.LAST, (
            f'graph tests take their ROS domains from ros_domains.claim, not {domain}')
        super().__init__(tmp_path, domain, CONFIG)


def lockstep_run(g: Graph, bag: Path, profile: str, duration: float, ns: str = '/scp',
                 params: dict | None = None, timeout: float = 90.0,
                 composed: bool = False) -> dict[str, int]:
    """
    Run the whole graph in lockstep for ``duration`` s of ``profile``, recorded into ``bag``.

    ``composed``: every node in one ``compose`` process (labelled ``compose``).
    """
    nodes = description.joint_nodes(
        ns, lockstep=True, duration=duration, params=params, setpoint=('--profile', profile),
        record=bag, profile=profile,
        controller={'mpc_controller.pairing_wait': 1.0, 'mpc_controller.wait_for_setpoint': True})
    if composed:
        g.start_composed(nodes)
    else:
        g.start_all(nodes)
    main = 'compose' if composed else 'plant_sim'
    rc = g.wait(main, timeout)
    assert rc == 0, g.log(main)
    time.sleep(1.0)
    return g.stop()
