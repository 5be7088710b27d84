"""
Bad references and a broken sample clock sent to a running loop (issue 11, items 5 and 6).

The loop runs as separate node processes on the wall clock: the controller rejects the bad input by
name, keeps one pwm_cmd per sample, reports WARN and never an exception.
"""
from __future__ import annotations

import math

from graph_util import Graph
import numpy as np
import pytest
import ros_domains

pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]
DOMAIN = ros_domains.claim()
JOINT = 'scp_joint'


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path, DOMAIN)
    yield g
    g.stop()


def test_running_controller_rejects_bad_trajectories_and_survives_a_time_jump(graph, monkeypatch):
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from scp_ros.layouts import ControllerState, Schedule
    from scp_ros.nodes.messages import schedule_message
    from scp_ros.nodes.qos import COMMAND_QOS, SENSOR_QOS
    from scp_ros.nodes.stamps import to_stamp

    ns = '/rob'
    graph.start(
        'plant', 'plant_sim', ns=ns, params={'sim.wait_for_nodes': 'sensor_bridge,mpc_controller'}
    )
    graph.start('controller', 'mpc_controller', ns=ns)
    graph.start('bridge', 'sensor_bridge', ns=ns)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node('tester', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin(seconds, until=None):
        import time
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            ex.spin_once(timeout_sec=0.02)

    try:
        state, diags, stamps = [], [], []
        node.create_subscription(Float64MultiArray, f'{ns}/controller/state',
                                 lambda m: state.append(list(m.data)), SENSOR_QOS)
        node.create_subscription(JointState, f'{ns}/joint_states',
                                 lambda m: stamps.append(m.header.stamp), SENSOR_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, COMMAND_QOS)
        pub = node.create_publisher(JointTrajectory, f'{ns}/setpoint/trajectory', COMMAND_QOS)
        pub_schedule = node.create_publisher(Float64MultiArray, f'{ns}/setpoint/schedule',
                                             COMMAND_QOS)
        pub_js = node.create_publisher(JointState, f'{ns}/joint_states', SENSOR_QOS)
        pub_t = [node.create_publisher(Temperature, f'{ns}/bundle_{i}/temperature', SENSOR_QOS)
                 for i in (1, 2)]

        def controller_status():
            for arr in reversed(diags):
                for s in arr.status:
                    if s.name == f'{ns}/mpc_controller':
                        return {'level': s.level[0], 'message': s.message,
                                **{kv.key: kv.value for kv in s.values}}
            return {}

        def trajectory(angle):
            msg = JointTrajectory(joint_names=[JOINT])   # stamp 0: now
            for k in range(100):
                ns_ = k * 40_000_000
                msg.points.append(
                    JointTrajectoryPoint(
                        positions=[float(angle[k])],
                        time_from_start=Duration(
                            sec=ns_ // 1_000_000_000, nanosec=ns_ % 1_000_000_000
                        ),
                    )
                )
            return msg

        def stiffness_schedule(values):
            """From the newest sample on (absolute times), unchecked: the controller checks."""
            t0 = stamps[-1].sec + stamps[-1].nanosec * 1e-9
            msg = schedule_message(Schedule('stiffness', t0 + 0.04 * np.arange(100),
                                            np.full(100, 0.45)))
            msg.data = [x for t, v in zip(msg.data[::2], values) for x in (t, float(v))]
            return msg

        spin(30.0, until=lambda: len(state) > 10 and len(stamps) > 0
             and pub.get_subscription_count() > 0 and pub_schedule.get_subscription_count() > 0)
        assert len(state) > 10 and stamps, graph.log('plant')
        good = math.radians(4.0)
        pub_schedule.publish(stiffness_schedule(np.full(100, 0.45)))
        pub.publish(trajectory(np.full(100, good)))
        spin(1.5)
        n = len(state)
        nan_angles = np.full(100, good)
        nan_angles[50] = math.nan
        pub.publish(trajectory(nan_angles))
        pub_schedule.publish(stiffness_schedule(np.linspace(0.45, -0.1, 100)))
        spin(
            15.0,
            until=lambda: int(controller_status().get('rejected_setpoints', 0)) >= 2
            and len(state) > n + 25,
        )
        d = controller_status()
        assert int(d['rejected_setpoints']) >= 2, d
        assert d['level'] == 1 and d['callback_errors'] == '0', d
        after = np.array(state[n:])
        assert len(after) > 25, 'the controller kept stepping'
        after = ControllerState.columns(after)
        assert np.all(after['status_code'] == 0.0)                        # every step ok
        np.testing.assert_allclose(after['theta_ref'], good)              # previous reference kept
        np.testing.assert_allclose(after['stiffness_cmd'], 0.45, rtol=1e-6)
        log = graph.log('controller')
        assert "non-finite positions in column 'scp_joint'" in log
        assert 'setpoint/schedule (time_s,stiffness_Nm_per_rad): stiffness must be positive' in log

        # A second source stamping its samples 5 s back (a rebooted device, a second graph):
        # time jumps reported, the loop carries on with one answer per sample.
        spin(5.0, until=lambda: len(stamps) > 0)
        back = stamps[-1].sec + stamps[-1].nanosec * 1e-9 - 5.0
        for k in range(3):
            stamp = to_stamp(back + 0.04 * k)
            for p in pub_t:
                m = Temperature(temperature=30.0)
                m.header.stamp = stamp
                p.publish(m)
            js = JointState(name=[JOINT], position=[0.0], velocity=[0.0])
            js.header.stamp = stamp
            pub_js.publish(js)
            spin(0.04)
        m = len(state)
        spin(
            15.0,
            until=lambda: int(controller_status().get('time_jumps', 0)) >= 2
            and len(state) > m + 25,
        )
        d = controller_status()
        assert int(d['time_jumps']) >= 2 and d['level'] == 1, d
        assert len(state) > m + 25 and d['callback_errors'] == '0'
        assert 'pairing buffers and estimators reset' in graph.log('controller')
        for label in ('plant', 'controller', 'bridge'):
            assert graph.alive(label), graph.log(label)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    codes = graph.stop()
    assert all(code == 0 for code in codes.values()), codes
