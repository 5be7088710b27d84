"""
The middleware floor: the loop's messages with empty callbacks, in the same run as the graph.

The loop's seven messages (``device/sample`` -> ``bundle_{1,2}/temperature`` + ``joint_states``
-> ``pwm_cmd`` -> ``device/pwm``) go between three processes with the graph's types, QoS and
executor, but with empty callbacks. What the real graph adds on top of this is the package's own
cost.

    python -m benchmarks.middleware_floor plant|bridge|controller [--cycles N] [--rate HZ]
        [--seconds S]

:func:`measure` starts the three roles in their own ROS domain and returns the figures.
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


def _role(args) -> None:
    import numpy as np
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64MultiArray

    from scp_ros.layouts import DeviceSample
    from scp_ros.nodes.qos import SENSOR_QOS, STREAM_PUB_QOS
    rclpy.init()
    node = rclpy.create_node(f'floor_{args.role}')
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        if args.role == 'bridge':
            temps = [node.create_publisher(Temperature, f'bundle_{i}/temperature', STREAM_PUB_QOS)
                     for i in (1, 2)]
            joint = node.create_publisher(JointState, 'joint_states', STREAM_PUB_QOS)
            pwm = node.create_publisher(Float64MultiArray, 'device/pwm', STREAM_PUB_QOS)
            m_t, m_j, m_p = (Temperature(variance=0.0225), JointState(name=['scp_joint']),
                             Float64MultiArray())

            def on_sample(msg):
                frame = DeviceSample.from_array(msg.data)
                for pub in temps:
                    m_t.temperature = frame.ir_1
                    pub.publish(m_t)
                m_j.position, m_j.velocity = [frame.encoder_counts], [0.0]
                joint.publish(m_j)

            def on_cmd(msg):
                m_p.data = list(msg.data)
                pwm.publish(m_p)
            node.create_subscription(Float64MultiArray, 'device/sample', on_sample, SENSOR_QOS)
            node.create_subscription(Float64MultiArray, 'pwm_cmd', on_cmd, SENSOR_QOS)
            _spin_until(executor, lambda: False, args.seconds)
        elif args.role == 'controller':
            cmd = node.create_publisher(Float64MultiArray, 'pwm_cmd', STREAM_PUB_QOS)
            m_c = Float64MultiArray()
            seen = [0]

            def on_input(_msg):
                seen[0] += 1
                if seen[0] == 3:   # a sample is joint_states plus both temperatures
                    seen[0] = 0
                    m_c.data = [0.1, 0.2]
                    cmd.publish(m_c)
            node.create_subscription(JointState, 'joint_states', on_input, SENSOR_QOS)
            for i in (1, 2):
                node.create_subscription(Temperature, f'bundle_{i}/temperature', on_input,
                                         SENSOR_QOS)
            _spin_until(executor, lambda: False, args.seconds)
        else:
            sample = node.create_publisher(Float64MultiArray, 'device/sample', STREAM_PUB_QOS)
            m_s = Float64MultiArray()
            state = {'sent': 0.0, 'k': 0, 'rtt': [], 'paced': False}

            def send():
                state['k'] += 1
                m_s.data = DeviceSample(t=float(state['k']), encoder_counts=0.0, ir_1=40.0,
                                        ir_2=50.0).to_array()
                state['sent'] = time.perf_counter()
                sample.publish(m_s)

            def on_pwm(_msg):
                state['rtt'].append(time.perf_counter() - state['sent'])
                if not state['paced'] and len(state['rtt']) < args.cycles:
                    send()
            node.create_subscription(Float64MultiArray, 'device/pwm', on_pwm, SENSOR_QOS)
            _spin_until(executor, lambda: sample.get_subscription_count() > 0, 30.0)
            time.sleep(1.0)   # let the other matches settle
            send()
            start = time.perf_counter()
            _spin_until(executor, lambda: len(state['rtt']) >= args.cycles, 60.0)
            wall = time.perf_counter() - start
            back_to_back = np.asarray(state['rtt']) * 1e3
            state['paced'], state['rtt'] = True, []
            node.create_timer(1.0 / args.rate, send)
            n_paced = int(args.rate * 10)
            _spin_until(executor, lambda: len(state['rtt']) >= n_paced, 30.0)
            paced = np.asarray(state['rtt'][5:]) * 1e3

            def stats(a):
                return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99)),
                        'max': float(a.max()), 'n': int(a.size)}
            print(json.dumps({'back_to_back_cycle_ms': stats(back_to_back),
                              'back_to_back_cycles_per_s': len(back_to_back) / wall,
                              f'paced_{args.rate:g}Hz_latency_ms': stats(paced),
                              'paced_latencies_ms': [round(x, 4) for x in paced.tolist()]}),
                  flush=True)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


def measure(domain: int, cycles: int = 3000, rate: float = 25.0) -> dict:
    """
    Run the three roles in ROS domain ``domain``; every process is stopped on return.

    ``paced_latencies_ms`` holds every paced cycle's latency, so that several floors' can be
    pooled into one percentile (:mod:`benchmarks.run`).
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    base = [sys.executable, '-m', 'benchmarks.middleware_floor']
    echoes = [subprocess.Popen(base + [role, '--seconds', '120'], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for role in ('bridge', 'controller')]
    try:
        out = subprocess.run(base + ['plant', '--cycles', str(cycles), '--rate', str(rate)],
                             env=env, capture_output=True, text=True, timeout=150)
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
        if not lines:
            return {'error': f'no result (exit {out.returncode}): {out.stderr[-500:]}'}
        result = json.loads(lines[-1])
        result['lockstep_realtime_factor_at_25Hz'] = result['back_to_back_cycles_per_s'] / 25.0
        return result
    finally:
        for p in echoes:
            p.terminate()
        for p in echoes:
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('role', choices=('plant', 'bridge', 'controller'))
    ap.add_argument('--cycles', type=int, default=3000, help='plant: back-to-back cycles')
    ap.add_argument('--rate', type=float, default=25.0, help='plant: paced sample rate [Hz]')
    ap.add_argument('--seconds', type=float, default=120.0,
                    help='bridge/controller: how long to serve')
    _role(ap.parse_args(argv))
    return 0


if __name__ == '__main__':
    sys.exit(main())
