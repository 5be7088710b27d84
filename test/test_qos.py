"""
QoS by REP-2003 against ordinary ROS software.

The graph's streams are offered reliable and volatile, a sensor driver that publishes best effort
(SensorDataQoS) drives the controller, and a robot-wide joint_states (other joints too, as
robot_state_publisher expects) is taken by name.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import time

from graph_util import node_command, ros_env
import pytest
import ros_domains

pytestmark = pytest.mark.ros
DOMAIN = ros_domains.claim()


def test_best_effort_driver_drives_the_controller_and_streams_are_volatile(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy, qos_profile_sensor_data
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64, Float64MultiArray, Header

    from scp_ros.nodes.qos import COMMAND_QOS
    log = open(tmp_path / 'controller.log', 'w')
    ctrl = subprocess.Popen(node_command('mpc_controller', ns='/scp'), env=ros_env(DOMAIN),
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node('driver', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        cmds = []
        node.create_subscription(
            Float64MultiArray, '/scp/pwm_cmd', lambda m: cmds.append(list(m.data)), COMMAND_QOS
        )
        js = node.create_publisher(JointState, '/scp/joint_states', qos_profile_sensor_data)
        temps = [
            node.create_publisher(
                Temperature, f'/scp/bundle_{i}/temperature', qos_profile_sensor_data
            )
            for i in (1, 2)
        ]
        angle = node.create_publisher(Float64, '/scp/setpoint/angle', COMMAND_QOS)
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not (
            js.get_subscription_count()
            and temps[1].get_subscription_count()
            and angle.get_subscription_count()
        ):
            ex.spin_once(timeout_sec=0.05)
        assert js.get_subscription_count(), (tmp_path / 'controller.log').read_text()
        angle.publish(Float64(data=math.radians(5.0)))
        k = 0
        end = time.monotonic() + 10.0
        while time.monotonic() < end and len(cmds) < 50:
            stamp = node.get_clock().now().to_msg()
            js.publish(JointState(header=Header(stamp=stamp), name=['scp_joint'],
                                  position=[0.0], velocity=[0.0]))
            for pub in temps:
                pub.publish(Temperature(header=Header(stamp=stamp), temperature=30.0))
            k += 1
            t_next = time.monotonic() + 0.04
            while time.monotonic() < t_next:
                ex.spin_once(timeout_sec=0.005)
        assert len(cmds) >= 50, (len(cmds), k, (tmp_path / 'controller.log').read_text()[-2000:])
        assert any(c[1] > 0.0 for c in cmds), 'a 5 deg setpoint from 0 deg heats bundle 2'
        # A robot-wide joint_states: this joint among others is used, other joints only ignored.
        diags = []
        node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, COMMAND_QOS)
        for names in (['elbow', 'scp_joint'], ['elbow']):
            cmds.clear()
            for _ in range(25):
                stamp = node.get_clock().now().to_msg()
                js.publish(
                    JointState(
                        header=Header(stamp=stamp),
                        name=names,
                        position=[1.0, 0.0][: len(names)],
                        velocity=[0.0, 0.0][: len(names)],
                    )
                )
                for pub in temps:
                    pub.publish(Temperature(header=Header(stamp=stamp), temperature=30.0))
                t_next = time.monotonic() + 0.04
                while time.monotonic() < t_next:
                    ex.spin_once(timeout_sec=0.005)
            if names == ['elbow']:
                assert len(cmds) <= 2, cmds          # a step already under way, nothing more
            else:
                assert len(cmds) >= 15, len(cmds)
        end = time.monotonic() + 3.0
        status = None
        while time.monotonic() < end and status is None:
            ex.spin_once(timeout_sec=0.05)
            status = next(
                (
                    st
                    for arr in diags
                    for st in arr.status
                    if st.name == '/scp/mpc_controller'
                    and any(
                        kv.key == 'other_joint_messages' and int(kv.value) >= 25
                        for kv in st.values
                    )
                ),
                None,
            )
        assert status is not None, diags[-1:] if diags else 'no diagnostics'
        values = {kv.key: kv.value for kv in status.values}
        assert values['invalid_samples'] == '0', status     # other joints are not an error
        offered = node.get_publishers_info_by_topic('/scp/pwm_cmd')
        assert offered and all(
            i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
            and i.qos_profile.durability == DurabilityPolicy.VOLATILE
            for i in offered
        )
    finally:
        if ctrl.poll() is None:
            ctrl.send_signal(signal.SIGINT)
            try:
                ctrl.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(ctrl.pid, signal.SIGKILL)
                ctrl.wait()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
