"""
The middleware floor: the loop's messages with empty callbacks, in the same run as the graph.

The loop's messages (``device/sample`` -> a temperature per bundle + ``joint_states`` ->
``pwm_cmd`` -> ``device/pwm``) go between the graph's roles with the graph's types, QoS and
executor, but with empty callbacks. What the real graph adds on top of this is the package's own
cost.

- :func:`measure`: the single joint's seven messages between three processes.
- :func:`measure_composed`: the three roles as nodes of one process on one executor, as
  ``compose`` runs them, for ``joints`` joints with the multi-joint nodes' topics (one
  ``device/sample``, ``joint_states``, ``pwm_cmd`` and ``device/pwm`` for the robot, a
  temperature per bundle under ``j<i>/``) and a ``/clock`` per sample, as a lockstep plant
  publishes it; ``joints`` 0 is the single joint's layout.

    python -m benchmarks.middleware_floor plant|bridge|controller|composed [--cycles N]
        [--rate HZ] [--paced-seconds S] [--seconds S] [--joints N]

Every role runs in its own ROS domain and every process is stopped on return.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]


def _spin_until(executor, done, seconds: float) -> None:
    end = time.monotonic() + seconds
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def _prefixes(joints: int) -> list[str]:
    """Namespace prefix of each joint's bundle topics ('' for the single joint's layout)."""
    return [''] if joints == 0 else [f'j{i}/' for i in range(joints)]


def _bridge(node, joints: int) -> None:
    """On a sample: every bundle's temperature and ``joint_states``; on a command: the pwm."""
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64MultiArray

    from scp_ros.nodes.qos import SENSOR_QOS, STREAM_PUB_QOS
    prefixes = _prefixes(joints)
    temps = [node.create_publisher(Temperature, f'{p}bundle_{i}/temperature', STREAM_PUB_QOS)
             for p in prefixes for i in (1, 2)]
    joint = node.create_publisher(JointState, 'joint_states', STREAM_PUB_QOS)
    pwm = node.create_publisher(Float64MultiArray, 'device/pwm', STREAM_PUB_QOS)
    names = ['scp_joint'] if joints == 0 else [f'j{i}' for i in range(joints)]
    m_t, m_j, m_p = (Temperature(variance=0.0225), JointState(name=names),
                     Float64MultiArray())

    def on_sample(msg):
        data = msg.data
        for pub in temps:
            m_t.temperature = data[2]
            pub.publish(m_t)
        m_j.position = [data[1]] * len(names)
        m_j.velocity = [0.0] * len(names)
        joint.publish(m_j)

    def on_cmd(msg):
        m_p.data = list(msg.data)
        pwm.publish(m_p)
    node.create_subscription(Float64MultiArray, 'device/sample', on_sample, SENSOR_QOS)
    node.create_subscription(Float64MultiArray, 'pwm_cmd', on_cmd, SENSOR_QOS)


def _controller(node, joints: int) -> None:
    """Send a command once a sample's every input (each temperature, ``joint_states``) came."""
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64MultiArray

    from scp_ros.nodes.qos import SENSOR_QOS, STREAM_PUB_QOS
    prefixes = _prefixes(joints)
    cmd = node.create_publisher(Float64MultiArray, 'pwm_cmd', STREAM_PUB_QOS)
    m_c = Float64MultiArray()
    inputs = 2 * len(prefixes) + 1
    duties = [0.1, 0.2] * len(prefixes)
    seen = [0]

    def on_input(_msg):
        seen[0] += 1
        if seen[0] == inputs:
            seen[0] = 0
            m_c.data = duties
            cmd.publish(m_c)
    node.create_subscription(JointState, 'joint_states', on_input, SENSOR_QOS)
    for p in prefixes:
        for i in (1, 2):
            node.create_subscription(Temperature, f'{p}bundle_{i}/temperature', on_input,
                                     SENSOR_QOS)


class _Plant:
    """Sends a sample, times its answer; back to back (lockstep), then paced at ``rate``."""

    def __init__(self, node, joints: int, clock: bool):
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray

        from scp_ros.layouts import DeviceSample
        from scp_ros.nodes.qos import SENSOR_QOS, STREAM_PUB_QOS
        self.node = node
        self.sample = node.create_publisher(Float64MultiArray, 'device/sample', STREAM_PUB_QOS)
        self.clock = node.create_publisher(Clock, '/clock', STREAM_PUB_QOS) if clock else None
        if clock:   # the nodes' shared clock subscription
            node.create_subscription(Clock, '/clock', lambda _msg: None, SENSOR_QOS)
        self.m_s, self.m_clock = Float64MultiArray(), Clock()
        self.rows = max(joints, 1)
        self.layout = DeviceSample
        self.sent, self.k, self.rtt, self.paced, self.cycles = 0.0, 0, [], False, 0
        node.create_subscription(Float64MultiArray, 'device/pwm', self._on_pwm, SENSOR_QOS)

    def send(self) -> None:
        self.k += 1
        row = self.layout(t=float(self.k), encoder_counts=0.0, ir_1=40.0, ir_2=50.0).to_array()
        if self.clock is not None:
            self.m_clock.clock.sec = self.k
            self.clock.publish(self.m_clock)
        self.m_s.data = list(row) * self.rows
        self.sent = time.perf_counter()
        self.sample.publish(self.m_s)

    def _on_pwm(self, _msg) -> None:
        self.rtt.append(time.perf_counter() - self.sent)
        if not self.paced and len(self.rtt) < self.cycles:
            self.send()

    def run(self, executor, cycles: int, rate: float, paced_s: float, ready) -> dict:
        """Wait for ``ready()``, then ``cycles`` back to back and ``paced_s`` paced; figures."""
        import numpy as np
        self.cycles = cycles
        _spin_until(executor, ready, 30.0)
        time.sleep(1.0)   # let the other matches settle
        _spin_until(executor, lambda: False, 0.2)
        self.send()
        start = time.perf_counter()
        _spin_until(executor, lambda: len(self.rtt) >= cycles, 120.0)
        wall = time.perf_counter() - start
        back_to_back = np.asarray(self.rtt) * 1e3
        self.paced, self.rtt = True, []
        self.node.create_timer(1.0 / rate, self.send)
        n_paced = int(rate * paced_s)
        _spin_until(executor, lambda: len(self.rtt) >= n_paced, paced_s + 20.0)
        paced = np.asarray(self.rtt[5:]) * 1e3

        def stats(a):
            return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99)),
                    'max': float(a.max()), 'n': int(a.size)}
        return {'back_to_back_cycle_ms': stats(back_to_back),
                'back_to_back_cycles_per_s': len(back_to_back) / wall,
                f'paced_{rate:g}Hz_latency_ms': stats(paced),
                'paced_latencies_ms': [round(x, 4) for x in paced.tolist()]}


def _role(args) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    rclpy.init()
    roles = ('plant', 'bridge', 'controller') if args.role == 'composed' else (args.role,)
    nodes = {role: rclpy.create_node(f'floor_{role}') for role in roles}
    executor = EventsExecutor()
    for node in nodes.values():
        executor.add_node(node)
    try:
        if 'bridge' in nodes:
            _bridge(nodes['bridge'], args.joints)
        if 'controller' in nodes:
            _controller(nodes['controller'], args.joints)
        if 'plant' in nodes:
            plant = _Plant(nodes['plant'], args.joints, clock=args.role == 'composed')
            result = plant.run(executor, args.cycles, args.rate, args.paced_seconds,
                               lambda: plant.sample.get_subscription_count() > 0)
            print(json.dumps(result), flush=True)
        else:
            _spin_until(executor, lambda: False, args.seconds)
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes.values():
            node.destroy_node()
        rclpy.try_shutdown()


def _env(domain: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))


_BASE = [sys.executable, '-m', 'benchmarks.middleware_floor']


def _result(out: subprocess.CompletedProcess) -> dict:
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if not lines:
        return {'error': f'no result (exit {out.returncode}): {out.stderr[-500:]}'}
    result = json.loads(lines[-1])
    result['lockstep_realtime_factor_at_25Hz'] = result['back_to_back_cycles_per_s'] / 25.0
    return result


def measure(domain: int, cycles: int = 3000, rate: float = 25.0,
            paced_s: float = 10.0) -> dict:
    """
    Run the three roles as three processes in ROS domain ``domain``.

    ``paced_latencies_ms`` holds every paced cycle's latency, so that several floors' can be
    pooled into one percentile (:mod:`benchmarks.run`).
    """
    env = _env(domain)
    echoes = [subprocess.Popen(_BASE + [role, '--seconds', '150'], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for role in ('bridge', 'controller')]
    try:
        return _result(subprocess.run(_BASE + ['plant', '--cycles', str(cycles), '--rate',
                                               str(rate), '--paced-seconds', str(paced_s)],
                                      env=env, capture_output=True, text=True, timeout=180))
    finally:
        for p in echoes:
            p.terminate()
        for p in echoes:
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def measure_composed(domain: int, joints: int = 0, cycles: int = 3000, rate: float = 25.0,
                     paced_s: float = 10.0) -> dict:
    """Run the three roles as nodes of one process (``joints`` 0: the single joint's layout)."""
    return _result(subprocess.run(
        _BASE + ['composed', '--joints', str(joints), '--cycles', str(cycles), '--rate',
                 str(rate), '--paced-seconds', str(paced_s)],
        env=_env(domain), capture_output=True, text=True, timeout=180))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('role', choices=('plant', 'bridge', 'controller', 'composed'))
    ap.add_argument('--cycles', type=int, default=3000, help='plant: back-to-back cycles')
    ap.add_argument('--rate', type=float, default=25.0, help='plant: paced sample rate [Hz]')
    ap.add_argument('--paced-seconds', type=float, default=10.0,
                    help='plant: how long to send paced samples [s]')
    ap.add_argument('--seconds', type=float, default=150.0,
                    help='bridge/controller: how long to serve')
    ap.add_argument('--joints', type=int, default=0,
                    help="composed: joints of the multi-joint topics (0: the single joint's)")
    _role(ap.parse_args(argv))
    return 0


if __name__ == '__main__':
    sys.exit(main())
