"""
Graph benchmarks: the real node processes of one or several joints, measured from outside.

A monitor node in this process measures the processes of each joint (plant_sim, sensor_bridge,
mpc_controller, setpoint):

- lockstep real-time factor: simulated seconds per wall second from the first sample to the
  last, as plant_sim reports it on ``/diagnostics`` (an outside subscriber to the streams would
  itself load the 2 cores; the wall-clock figures need one);
- wall-clock latency: from a ``device/sample`` leaving plant_sim to the ``device/pwm`` that
  answers it arriving back (both seen by the monitor, so its own delivery delay cancels);
  a sample whose answer does not arrive before the next sample is a missed deadline;
- resident memory of every process (``/proc/<pid>/status``) and the counters the nodes report
  on ``/diagnostics``.

Each run uses its own ROS domain (discovery on localhost only) and stops every process it started.
Composed (``composed=True``): every joint's nodes in one ``compose`` process (one namespace per
joint, one ROS domain), the joints' figures taken the same way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import gc
import os
from pathlib import Path
import sys
import threading
import time

import numpy as np
from scp_ros.experiments.graph import Graph, joint_nodes
from scp_ros.layouts import DeviceSample

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'scp_joint.yaml'
MONITOR_NAME = 'bench_monitor'
WATCH_NAME = 'bench_watch'     # a gated monitor's subscriptions, before its gate opens
COUNTER_WORDS = ('drop', 'fail', 'fallback', 'trip', 'timeout', 'miss', 'bad', 'reject', 'invalid',
                 'unpaired', 'error')


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


def bench_nodes(ns: str, lockstep: bool, duration: float, sample_rate: float = 25.0,
                profile: str = 'composite_sine') -> list:
    """List the nodes of one joint (no recorder); plant_sim also waits for the monitor."""
    # the same trajectory per sample at every rate: 76 points every 25 samples (the 25 Hz
    # defaults, 3 s every 1 s); one point per sample at 3 s would be 1201 points at 400 Hz
    return joint_nodes(
        ns, lockstep=lockstep, duration=duration, params={'sample_rate': sample_rate},
        setpoint=('--profile', profile),
        setpoint_params={'setpoint.preview_s': 75.0 / sample_rate,
                         'setpoint.period_s': 25.0 / sample_rate},
        also_wait_for=(MONITOR_NAME,), tag=ns.strip('/').replace('/', '_'))


def rss(graph: Graph) -> dict[str, float]:
    """Resident memory [MB] of each running process of ``graph``."""
    return {label: rss_mb(p.pid) for label, p in graph.procs.items() if p.poll() is None}


@dataclass
class JointTrace:
    sample_wall: list[float] = field(default_factory=list)
    sample_t: list[float] = field(default_factory=list)
    pwm_wall: list[float] = field(default_factory=list)


class Monitor:
    """
    A node in this process that timestamps every sample and command of the given joints.

    plant_sim waits for the node :data:`MONITOR_NAME`; ``gated``: that node appears only at
    :meth:`open_gate` (the subscriptions, matched before, are on :data:`WATCH_NAME`).
    """

    def __init__(self, domain: int, namespaces: list[str], watch_streams: bool = True,
                 gated: bool = False):
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from std_msgs.msg import Float64MultiArray

        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from scp_ros.nodes.qos import COMMAND_QOS
        # deep enough that a busy moment in this process loses no timestamp
        watch_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        # in the joint's namespace, so plant_sim can wait for it (sim.wait_for_nodes) and no
        # sample goes out before this monitor's subscriptions are matched
        self.ns = namespaces[0] if len(namespaces) == 1 else '/'
        self.node = rclpy.create_node(WATCH_NAME if gated else MONITOR_NAME, namespace=self.ns,
                                      context=self.context)
        self.gate = None
        self.traces = {ns: JointTrace() for ns in namespaces}
        self.diagnostics: dict[str, dict[str, str]] = {}
        for ns in namespaces if watch_streams else []:
            tr = self.traces[ns]
            self.node.create_subscription(Float64MultiArray, f'{ns}/device/sample',
                                          lambda m, tr=tr: self._sample(tr, m), watch_qos)
            self.node.create_subscription(Float64MultiArray, f'{ns}/device/pwm',
                                          lambda m, tr=tr: tr.pwm_wall.append(time.monotonic()),
                                          watch_qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, COMMAND_QOS)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    @staticmethod
    def _sample(tr: JointTrace, msg) -> None:
        tr.sample_wall.append(time.monotonic())
        # a robot's message has a row per joint, all of one sample time: the first row's
        k = len(DeviceSample.names())
        tr.sample_t.append(DeviceSample.from_array(msg.data[:k]).t)

    def _diag(self, msg) -> None:
        for s in msg.status:
            self.diagnostics[s.name] = {kv.key: kv.value for kv in s.values}

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def joint_ready(self, ns: str) -> bool:
        """Tell whether the nodes plant_sim waits for in ``ns`` have said ready on /diagnostics."""
        return all(self.diagnostics.get(f'{ns}/{name}', {}).get('ready') == 'True'
                   for name in ('sensor_bridge', 'mpc_controller', 'setpoint'))

    def open_gate(self) -> None:
        """Make the node plant_sim waits for (``sim.wait_for_nodes``): the joint may start."""
        self.gate = self.rclpy.create_node(MONITOR_NAME, namespace=self.ns, context=self.context)

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        if self.gate is not None:
            self.gate.destroy_node()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)

    def plant_value(self, ns: str, key: str) -> float:
        """Return a number from ``ns``'s plant_sim diagnostics (nan until reported)."""
        try:
            return float(self.diagnostics.get(f'{ns}/plant_sim', {})[key])
        except (KeyError, ValueError):
            return float('nan')

    def samples_seen(self, ns: str) -> float:
        if self.traces[ns].sample_t:
            return len(self.traces[ns].sample_t)
        return self.plant_value(ns, 'samples')

    def counters(self) -> dict[str, dict[str, float]]:
        out = {}
        for name, values in self.diagnostics.items():
            picked = {}
            for k, v in values.items():
                if any(w in k.lower() for w in COUNTER_WORDS):
                    try:
                        picked[k] = float(v)
                    except ValueError:
                        pass
            out[name] = picked
        return out


def realtime_factor(tr: JointTrace) -> float:
    if len(tr.sample_t) < 10:
        return float('nan')
    return (tr.sample_t[-1] - tr.sample_t[0]) / (tr.sample_wall[-1] - tr.sample_wall[0])


def latencies(tr: JointTrace, Ts: float) -> dict:
    """
    Per sample: the wall time to the first command after it.

    A sample with none before the next sample is due (``Ts`` later) is a missed deadline.
    """
    samples = np.asarray(tr.sample_wall)
    pwm = np.asarray(tr.pwm_wall)
    lat, missed, missed_at_stall = [], 0, 0
    for k in range(len(samples) - 1):
        i = np.searchsorted(pwm, samples[k])
        if i < len(pwm) and pwm[i] < samples[k + 1] and pwm[i] - samples[k] <= Ts:
            lat.append(pwm[i] - samples[k])
        else:
            missed += 1
            # the simulated device itself was held up around this sample (its own period > 2 Ts:
            # the whole VM stalled), which no loop can answer through
            around = samples[max(k - 1, 0):k + 2]
            if np.any(np.diff(around) > 2.0 * Ts):
                missed_at_stall += 1
    a = np.asarray(lat) * 1e3 if lat else np.array([np.nan])
    period = np.diff(samples) if len(samples) > 1 else np.array([np.nan])
    return {'samples': int(len(samples)), 'missed_deadlines': int(missed),
            'missed_next_to_a_device_stall': int(missed_at_stall),
            'latency_ms': {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99)),
                           'max': float(np.max(a))},
            'period_ms': {'median': float(np.median(period) * 1e3),
                          'max': float(np.max(period) * 1e3)}}


def robot_config(n_joints: int, path: Path) -> Path:
    """Write the shipped params file with ``joints: [j0, ...]``, a noise seed per joint."""
    import yaml
    doc = yaml.safe_load(CONFIG.read_text())
    shared = doc['/**']['ros__parameters']
    shared['joints'] = [f'j{i}' for i in range(n_joints)]
    for i in range(n_joints):
        shared[f'j{i}'] = {'plant': {'seed': i}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc))
    return path


def run_graphs(n_joints: int, lockstep: bool, duration: float, domain: int, logdir: Path,
               sample_rate: float = 25.0, rss_every: float = 0.0,
               timeout: float | None = None, composed: bool = False, robot: int = 0) -> dict:
    """
    Run ``n_joints`` independent joints (namespaces /bench/j0 ...) for ``duration`` s of sim time.

    Separate processes: each joint gets its own ROS domain (``domain + i``), since lockstep
    joints each publish their own ``/clock``, which must not reach the other joints' nodes.
    ``composed``: all joints in one ``compose`` process in ``domain`` (it gives each namespace
    its own ``<ns>/clock``), one monitor per joint; it ends with the first plant that ends.
    ``robot``: instead, one graph of multi-joint nodes serving ``robot`` joints in the namespace
    /bench/robot (``n_joints`` must be 1): the robot-wide messages carry every joint.
    """
    namespaces = ['/bench/robot'] if robot else [f'/bench/j{i}' for i in range(n_joints)]
    config = robot_config(robot, logdir / 'robot.yaml') if robot else CONFIG
    if composed:
        graph = Graph(logdir, domain, config)
        groups = [(graph, Monitor(domain, [ns], watch_streams=not lockstep, gated=True))
                  for ns in namespaces]
        graphs = [graph]
    else:
        groups = [(Graph(logdir, domain + i, config),
                   Monitor(domain + i, [ns], watch_streams=not lockstep))
                  for i, ns in enumerate(namespaces)]
        graphs = [g for g, _ in groups]
    rss_log: list[dict[str, float]] = []

    def rss_all() -> dict[str, float]:
        return {k: v for graph in graphs for k, v in rss(graph).items()}

    def plants_done() -> bool:
        return all(not graph.alive(label) for graph in graphs
                   for label in graph.labels('compose') or graph.labels('plant_sim'))
    # This process only timestamps arrivals: keep the collector's full passes (tens of ms with
    # rclpy and numpy loaded) from delaying a timestamp, which would read as a late command.
    gc.collect()
    gc.freeze()
    # One monitor thread per joint: at Python's default 5 ms switch interval a monitor waiting
    # for the GIL stamped arrivals up to 5 ms late (4 joints: p99 6-10 ms, 30 ms max, against
    # 3.4-4.4 ms and 5 ms at 0.2 ms on the same graphs).
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    try:
        if composed:
            graph = graphs[0]
            graph.start_composed([node for ns in namespaces for node in
                                  bench_nodes(ns, lockstep, duration, sample_rate)])
            # every plant waits for the monitor of its namespace: its gate opens only once every
            # other node of every joint has said ready, so the joints start within a moment of
            # each other, not in turn
            t_start = time.monotonic()
            up = t_start + 60.0 + 5.0 * n_joints
            while (not all(mon.joint_ready(ns) for (_, mon), ns in zip(groups, namespaces))
                   and graph.alive('compose') and time.monotonic() < up):
                time.sleep(0.1)
            waiting = [ns for (_, mon), ns in zip(groups, namespaces) if not mon.joint_ready(ns)]
            if waiting:
                print(f'[bench] not ready after {up - t_start:.0f} s: {", ".join(waiting)}; '
                      'opening every gate anyway', file=sys.stderr, flush=True)
            # the nodes repeat their status every second: by then every plant has seen it too
            time.sleep(1.5)
            for _, mon in groups:
                mon.open_gate()
        else:
            for (graph, _), ns in zip(groups, namespaces):
                graph.start_all(bench_nodes(ns, lockstep, duration, sample_rate))
        budget = (timeout if timeout is not None
                  else 60.0 + (duration / 2.0 if lockstep else duration * 1.5))
        end = time.monotonic() + budget
        started = False
        next_rss = 0.0
        while time.monotonic() < end and not plants_done():
            flowing = all(mon.samples_seen(ns) > 5 for (_, mon), ns in zip(groups, namespaces))
            if flowing and (not started or (rss_every and time.monotonic() >= next_rss)):
                started = True
                rss_log.append(rss_all())
                next_rss = time.monotonic() + rss_every
            time.sleep(0.2)
        time.sleep(1.5)  # last diagnostics
        alive = rss_all()
        if alive:
            rss_log.append(alive)
        finished = plants_done()
    finally:
        for graph in graphs:
            graph.stop()
        for _, mon in groups:
            mon.close()
        sys.setswitchinterval(switch)
        gc.unfreeze()
    Ts = 1.0 / sample_rate
    joints, counters = {}, {}
    for (_, mon), ns in zip(groups, namespaces):
        tr = mon.traces[ns]
        if lockstep:
            joints[ns] = {'realtime_factor': mon.plant_value(ns, 'realtime_factor'),
                          'samples': mon.plant_value(ns, 'samples')}
        else:
            joints[ns] = {'realtime_factor': realtime_factor(tr), **latencies(tr, Ts)}
        counters.update(mon.counters())
    return {'joints': joints, 'finished': finished, 'rss_mb': rss_log, 'counters': counters}
