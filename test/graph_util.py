"""
Starting real node processes for the graph tests.

Each test its own ROS domain, discovery on localhost only, every process stopped (SIGINT, then
SIGKILL) whatever happens.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'scp_joint.yaml'


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RMW_IMPLEMENTATION=env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'),
               PYTHONPATH=str(ROOT) + os.pathsep + env.get('PYTHONPATH', ''),
               RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1', MPLBACKEND='Agg')
    return env


def node_command(module: str, *args: str, ns: str = '/scp', config: Path = CONFIG,
                 params: dict | None = None) -> list[str]:
    cmd = [sys.executable, '-m', f'scp_ros.nodes.{module}', *args, '--ros-args',
           '--params-file', str(config), '-r', f'__ns:={ns}']
    for k, v in (params or {}).items():
        cmd += ['-p', f'{k}:={str(v).lower() if isinstance(v, bool) else v}']
    return cmd


def _raise_priority() -> None:
    """
    Lower this process's nice value by 10 where allowed.

    Never a real-time class: the middleware's threads could then starve the machine.
    """
    try:
        os.nice(-10)
    except OSError:
        pass


class Graph:
    """Node processes of one test; ``stop()`` always ends all of them."""

    def __init__(self, tmp_path: Path, domain: int):
        assert 10 <= domain <= 159, ('graph tests use ROS domains 10-49 (test_graph), '
                                     '120-159 (test_safety_graph)')
        self.dir = tmp_path
        self.env = ros_env(domain)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(
        self, label: str, module: str, *args: str, priority: bool = False, **kw
    ) -> subprocess.Popen:
        """
        Start the node ``module`` as ``label``, its output logged to ``<label>.log``.

        ``priority``: a higher scheduling priority where allowed, as a control loop is deployed.
        """
        log = open(self.dir / f'{label}.log', 'w')
        p = subprocess.Popen(node_command(module, *args, **kw), env=self.env, stdout=log,
                             stderr=subprocess.STDOUT, start_new_session=True,
                             preexec_fn=_raise_priority if priority else None)
        self.procs[label] = p
        return p

    def log(self, label: str) -> str:
        return (self.dir / f'{label}.log').read_text()

    def wait(self, label: str, timeout: float) -> int:
        try:
            return self.procs[label].wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f'{label} did not finish within {timeout} s:\n{self.log(label)[-3000:]}'
            ) from None

    def alive(self, label: str) -> bool:
        return self.procs[label].poll() is None

    def stop(self, grace: float = 5.0) -> dict[str, int]:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        end = time.monotonic() + grace
        codes = {}
        for label, p in self.procs.items():
            try:
                codes[label] = p.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                codes[label] = p.wait()
        return codes


def lockstep_run(g: Graph, bag: Path, profile: str, duration: float, ns: str = '/scp',
                 params: dict | None = None, timeout: float = 90.0) -> dict[str, int]:
    """Run the whole graph in lockstep for ``duration`` s of ``profile``, recorded into ``bag``."""
    common = {'use_sim_time': True, **(params or {})}
    g.start(
        'recorder',
        'recorder',
        ns=ns,
        params={**common, 'recorder.path': bag, 'recorder.profile': profile},
    )
    g.start('setpoint', 'setpoint', '--profile', profile, ns=ns, params=common)
    g.start('mpc_controller', 'mpc_controller', ns=ns,
            params={**common, 'mpc_controller.pairing_wait': 1.0,
                    'mpc_controller.wait_for_setpoint': True})
    g.start('sensor_bridge', 'sensor_bridge', ns=ns, params=common)
    g.start('plant_sim', 'plant_sim', ns=ns, params={
        **(params or {}), 'sim.lockstep': True, 'sim.duration': duration,
        'sim.wait_for_nodes': 'sensor_bridge,mpc_controller,setpoint,recorder'})
    rc = g.wait('plant_sim', timeout)
    assert rc == 0, g.log('plant_sim')
    time.sleep(1.0)
    return g.stop()
