"""
The node graph of a joint as processes: which nodes, how each starts, and how they all stop.

The one description the shell scripts (through ``python -m scp_ros.cli.graph``), the tests and
the benchmarks share. :func:`joint_nodes` lists a joint's nodes: executable, arguments,
namespace, parameters, and plant_sim's readiness list (``sim.wait_for_nodes``: it samples only
once every other node is up). :class:`Graph` starts them as processes with the params file, in
a ROS domain of their own when given one (discovery on localhost only), logs each to
``<label>.log``, and stops every process by its own pid: SIGINT stage by stage in
:data:`STOP_ORDER`, SIGKILL to its process group after a grace period. Composed
(:meth:`Graph.start_composed`): the same nodes, of one joint or several, in one ``compose``
process (:mod:`scp_ros.cli.compose`), each node's own parameters in a params file keyed by its
full name. No ROS import here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import Callable, Iterable, Mapping, Sequence

import yaml

from ..config.loader import default_config_path

PACKAGE = 'scp_ros'
# The controller first (its last command is zero heating), then the bridge (zero to the
# device), the plant, the setpoint node, the recorder last (so it records all of that).
STOP_ORDER = ('mpc_controller', 'sensor_bridge', 'plant_sim', 'setpoint', 'recorder')
# Processes of another kind (a test's device stand-in) stop with plant_sim.
OTHER_STAGE = STOP_ORDER.index('plant_sim')

Launcher = Callable[[str], list[str]]
# executables that are not a node module (scp_ros.nodes.<name>): their module under scp_ros
MODULES = {'compose': 'cli.compose'}


@dataclass(frozen=True)
class Node:
    """One node process: ``executable`` (also the node's name) in ``ns``, logged as ``label``."""

    label: str
    executable: str
    args: tuple[str, ...] = ()
    ns: str = '/scp'
    params: Mapping[str, object] = field(default_factory=dict)
    priority: bool = False


def param_text(value: object) -> str:
    """Write a parameter value as ``-p NAME:=VALUE`` wants it (booleans in lower case)."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def ros_arguments(ns: str, config: Path, params: Mapping[str, object]) -> list[str]:
    """Return ``--ros-args``: the params file, the namespace and ``-p`` overrides in order."""
    out = ['--ros-args', '--params-file', str(config), '-r', f'__ns:={ns}']
    for name, value in params.items():
        out += ['-p', f'{name}:={param_text(value)}']
    return out


def node_params_yaml(nodes: Iterable[Node]) -> str:
    """
    Write each node's own parameters as a params file keyed by its full name (``/ns/name``).

    Values given as text (``NAME:=VALUE`` on a command line) are read as YAML, as ``-p`` reads
    them; dotted names become nested mappings.
    """
    out: dict[str, dict] = {}
    for node in nodes:
        tree: dict = {}
        for name, value in node.params.items():
            if isinstance(value, str):
                value = yaml.safe_load(value) if value.strip() else value
            elif isinstance(value, Path):
                value = str(value)
            *sections, leaf = name.split('.')
            level = tree
            for section in sections:
                level = level.setdefault(section, {})
            level[leaf] = value
        out[f"{node.ns.rstrip('/')}/{node.executable}"] = {'ros__parameters': tree}
    return yaml.safe_dump(out, sort_keys=False)


def module_launcher(executable: str) -> list[str]:
    """Run a node's module with this interpreter (the package this module belongs to)."""
    return [sys.executable, '-m', f"{PACKAGE}.{MODULES.get(executable, 'nodes.' + executable)}"]


def installed_launcher(prefix: Path) -> Launcher:
    """
    Run the installed executables of the package prefix ``prefix`` (e.g. install/scp_ros).

    ``ros2 run scp_ros EXE`` where ros2cli exists and ``SCP_ROS_NO_ROS2`` is unset, else the file
    ``<prefix>/lib/scp_ros/EXE`` that ``ros2 run`` would start.
    """
    def launch(executable: str) -> list[str]:
        if shutil.which('ros2') and not os.environ.get('SCP_ROS_NO_ROS2'):
            return ['ros2', 'run', PACKAGE, executable]
        return [str(Path(prefix) / 'lib' / PACKAGE / executable)]
    return launch


def ros_env(domain: int | None = None, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the environment of node processes: ``base`` (default: this process's environment).

    With ``domain``: that ROS domain, discovery on localhost only, so graphs of other sessions
    on this machine never meet this one. Unbuffered output, so the logs are current.
    """
    env = dict(os.environ if base is None else base)
    if domain is not None:
        env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env.setdefault('MPLBACKEND', 'Agg')
    here = str(Path(__file__).resolve().parents[2])      # where this scp_ros is imported from
    env['PYTHONPATH'] = os.pathsep.join(p for p in (here, env.get('PYTHONPATH', '')) if p)
    env.update(RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1')
    return env


def joint_nodes(
    ns: str = '/scp', *, lockstep: bool, duration: float = 0.0,
    params: Mapping[str, object] | None = None, setpoint: Sequence[str] | None = None,
    record: Path | str | None = None, profile: str | None = None,
    controller: Mapping[str, object] | None = None, bridge: Mapping[str, object] | None = None,
    plant: Mapping[str, object] | None = None,
    setpoint_params: Mapping[str, object] | None = None,
    also_wait_for: Iterable[str] = (), tag: str = '',
) -> list[Node]:
    """
    List the nodes of one joint in start order; plant_sim, last, waits for all the others.

    recorder (with ``record``: the bag directory; ``profile`` names the run), setpoint (with
    ``setpoint``: its arguments), mpc_controller, sensor_bridge, plant_sim (``duration`` s of
    sim time, 0: forever; it also waits for the nodes ``also_wait_for``). ``params`` go to every
    node; ``use_sim_time`` (= ``lockstep``) to all but plant_sim, which publishes /clock itself;
    ``controller``, ``bridge``, ``plant`` and ``setpoint_params`` to that node only. ``tag``
    prefixes the labels (``j0_plant_sim``) when several joints share one :class:`Graph`.
    """
    common = {'use_sim_time': lockstep, **(params or {})}

    def node(executable: str, extra: Mapping[str, object] | None, args: Sequence[str] = ()):
        label = f'{tag}_{executable}' if tag else executable
        return Node(label, executable, tuple(args), ns, {**common, **(extra or {})})
    nodes = []
    if record is not None:
        bag = {'recorder.path': Path(record).resolve()}
        nodes.append(node('recorder', {**bag, **({'recorder.profile': profile} if profile
                                                 else {})}))
    if setpoint is not None:
        nodes.append(node('setpoint', setpoint_params, setpoint))
    nodes += [node('mpc_controller', controller), node('sensor_bridge', bridge)]
    waited = [n for n in ('sensor_bridge', 'mpc_controller', 'setpoint', 'recorder')
              if any(x.executable == n for x in nodes)]
    nodes.append(Node(f'{tag}_plant_sim' if tag else 'plant_sim', 'plant_sim', (), ns, {
        **(params or {}), **(plant or {}), 'sim.lockstep': lockstep, 'sim.duration': duration,
        'sim.wait_for_nodes': ','.join([*waited, *also_wait_for])}))
    return nodes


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
    """Node processes started together; :meth:`stop` ends every one of them by its own pid."""

    def __init__(self, logdir: Path, domain: int | None = None, config: Path | None = None,
                 launcher: Launcher = module_launcher, env: Mapping[str, str] | None = None):
        self.dir = Path(logdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.env = ros_env(domain, env)
        self.config = Path(config) if config is not None else default_config_path()
        self.launcher = launcher
        self.procs: dict[str, subprocess.Popen] = {}
        self.kinds: dict[str, str] = {}

    def command(self, node: Node, config: Path | None = None) -> list[str]:
        """Return the command line of ``node`` (with ``config`` instead of the graph's)."""
        return [*self.launcher(node.executable), *node.args,
                *ros_arguments(node.ns, config or self.config, node.params)]

    def start_node(self, node: Node, config: Path | None = None) -> subprocess.Popen:
        """
        Start ``node`` in a session of its own, its output in ``<label>.log``.

        ``node.priority``: a higher scheduling priority where allowed, as a control loop is
        deployed.
        """
        self._check_label(node.label)
        return self._spawn(node.label, node.executable, self.command(node, config), node.priority)

    def _check_label(self, label: str) -> None:
        if label in self.procs:
            raise ValueError(f"a process labelled '{label}' was started already")

    def _spawn(self, label: str, kind: str, command: list[str], priority: bool):
        with open(self.dir / f'{label}.log', 'w') as log:
            p = subprocess.Popen(command, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True,
                                 preexec_fn=_raise_priority if priority else None)
        self.procs[label] = p
        self.kinds[label] = kind
        return p

    def start(self, label: str, executable: str, *args: str, ns: str = '/scp',
              params: Mapping[str, object] | None = None, priority: bool = False,
              config: Path | None = None) -> subprocess.Popen:
        """Start the node ``executable`` as ``label`` (see :meth:`start_node`)."""
        return self.start_node(Node(label, executable, args, ns, dict(params or {}), priority),
                               config)

    def start_all(self, nodes: Iterable[Node]) -> None:
        """Start ``nodes`` in their order."""
        for node in nodes:
            self.start_node(node)

    def start_composed(self, nodes: Sequence[Node], label: str = 'compose') -> subprocess.Popen:
        """
        Start ``nodes`` in one ``compose`` process labelled ``label``; return it.

        The nodes are those of one namespace or the same set in each of several (e.g. the
        :func:`joint_nodes` of several joints); their parameters go to ``<label>_params.yaml``,
        keyed by node. It stops, its nodes in the graph's stop order, when plant_sim's
        ``sim.duration`` has passed, or on :meth:`stop`.
        """
        self._check_label(label)
        namespaces = list(dict.fromkeys(n.ns for n in nodes))
        kinds = list(dict.fromkeys(n.executable for n in nodes))
        for ns in namespaces:
            here = sorted(n.executable for n in nodes if n.ns == ns)
            if here != sorted(kinds):
                raise ValueError(f'composed nodes: namespace {ns} has {here}, not one of each of '
                                 f'{sorted(kinds)}')
        setpoint_args = {n.args for n in nodes if n.executable == 'setpoint'}
        if len(setpoint_args) > 1 or any(n.args for n in nodes if n.executable != 'setpoint'):
            raise ValueError('composed nodes: only the setpoint node takes arguments, the same '
                             f'in every namespace (got {sorted(setpoint_args)})')
        params = self.dir / f'{label}_params.yaml'
        params.write_text(node_params_yaml(nodes))
        args = ['--nodes', ','.join(kinds)]
        ns_remap = ['-r', f'__ns:={namespaces[0]}']
        if len(namespaces) > 1:
            args += ['--namespaces', ','.join(namespaces)]
            ns_remap = []
        if setpoint_args and next(iter(setpoint_args)):
            args += ['--', *next(iter(setpoint_args))]
        command = [*self.launcher('compose'), *args, '--ros-args', '--params-file',
                   str(self.config), '--params-file', str(params), *ns_remap]
        return self._spawn(label, 'compose', command, any(n.priority for n in nodes))

    def log(self, label: str) -> str:
        return (self.dir / f'{label}.log').read_text()

    def alive(self, label: str) -> bool:
        return self.procs[label].poll() is None

    def labels(self, executable: str) -> list[str]:
        """Return the labels of the started processes of ``executable``."""
        return [label for label, kind in self.kinds.items() if kind == executable]

    def wait(self, label: str, timeout: float | None = None) -> int:
        """Wait for ``label`` to end; its exit code, or TimeoutError with its log's end."""
        try:
            return self.procs[label].wait(timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f'{label} did not finish within {timeout} s:\n'
                               f'{self.log(label)[-3000:]}') from None

    def stop(self, grace: float = 5.0) -> dict[str, int]:
        """
        Stop every process, stage by stage in :data:`STOP_ORDER`; return the exit codes.

        Each stage: SIGINT to each process by its pid (a node then commands zero heating and
        exits), up to ``grace`` s for them to end, then SIGKILL to the process group each one
        leads. Processes that ended before keep their codes; stopping twice is harmless.
        """
        stages: dict[int, list[str]] = {}
        for label in self.procs:
            kind = self.kinds.get(label, '')
            stages.setdefault(STOP_ORDER.index(kind) if kind in STOP_ORDER else OTHER_STAGE,
                              []).append(label)
        codes = {}
        for _, labels in sorted(stages.items()):
            running = [label for label in labels if self.procs[label].poll() is None]
            for label in running:
                self.procs[label].send_signal(signal.SIGINT)
            end = time.monotonic() + grace
            for label in running:
                p = self.procs[label]
                try:
                    p.wait(max(0.1, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    print(f'[scp_ros] {label} (pid {p.pid}) did not stop in {grace} s: killing it',
                          file=sys.stderr, flush=True)
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
            codes.update({label: self.procs[label].returncode for label in labels})
        return {label: codes[label] for label in self.procs}

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
