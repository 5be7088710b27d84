"""
sensor_bridge and mpc_controller are managed (lifecycle) nodes.

Active after a plain start (autostart), zero heating when deactivated, unconfigured until told with
autostart off, and ``lifecycle_msgs`` services as ``ros2 lifecycle get/set`` uses them.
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
DOMAIN = ros_domains.claim(2)   # and DOMAIN + 1 for the second test


def _start(tmp_path, label, module, domain, **params):
    log = open(tmp_path / f'{label}.log', 'w')
    return subprocess.Popen(node_command(module, ns='/scp', params=params), env=ros_env(domain),
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(p):
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            return p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
    return p.wait()


class LifecycleClient:
    def __init__(self, domain):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('tester', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return False

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        assert self.spin(timeout, client.service_is_ready), f'{name} not offered'
        future = client.call_async(request)
        assert self.spin(timeout, future.done), f'{name} did not answer'
        return future.result()

    def state(self, node):
        from lifecycle_msgs.srv import GetState
        response = self.call(GetState, f'/scp/{node}/get_state', GetState.Request())
        return response.current_state.label

    def change(self, node, transition_id):
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        return self.call(ChangeState, f'/scp/{node}/change_state',
                         ChangeState.Request(transition=Transition(id=transition_id))).success

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def test_plain_start_is_active_and_deactivate_means_zero_heating(tmp_path):
    from lifecycle_msgs.msg import Transition
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64, Float64MultiArray, Header

    from scp_ros.nodes.qos import COMMAND_QOS
    procs = [_start(tmp_path, 'controller', 'mpc_controller', DOMAIN),
             _start(tmp_path, 'bridge', 'sensor_bridge', DOMAIN)]
    t = LifecycleClient(DOMAIN)
    try:
        assert t.state('mpc_controller') == 'active', (tmp_path / 'controller.log').read_text()
        assert t.state('sensor_bridge') == 'active', (tmp_path / 'bridge.log').read_text()
        cmds, pwm = [], []
        t.node.create_subscription(Float64MultiArray, '/scp/pwm_cmd',
                                   lambda m: cmds.append(list(m.data)), COMMAND_QOS)
        t.node.create_subscription(Float64MultiArray, '/scp/device/pwm',
                                   lambda m: pwm.append(list(m.data)), COMMAND_QOS)
        js = t.node.create_publisher(JointState, '/scp/joint_states', COMMAND_QOS)
        temps = [t.node.create_publisher(Temperature, f'/scp/bundle_{i}/temperature', COMMAND_QOS)
                 for i in (1, 2)]
        angle = t.node.create_publisher(Float64, '/scp/setpoint/angle', COMMAND_QOS)
        t.spin(10.0, lambda: js.get_subscription_count() and angle.get_subscription_count())
        angle.publish(Float64(data=math.radians(5.0)))

        def feed(n):
            for _ in range(n):
                stamp = t.node.get_clock().now().to_msg()
                js.publish(JointState(header=Header(stamp=stamp), name=['scp_joint'],
                                      position=[0.0], velocity=[0.0]))
                for pub in temps:
                    pub.publish(Temperature(header=Header(stamp=stamp), temperature=30.0))
                t.spin(0.04)
        feed(25)
        assert cmds and max(cmds[-1]) > 0.0, 'an active controller heats toward 5 deg'
        cmds.clear()
        assert t.change('mpc_controller', Transition.TRANSITION_DEACTIVATE)
        assert t.state('mpc_controller') == 'inactive'
        t.spin(0.5)
        assert cmds and cmds[-1] == [0.0, 0.0], cmds        # one zero command on deactivate
        n = len(cmds)
        feed(10)
        assert len(cmds) == n, cmds[n:]                       # then silent: no steps
        assert t.change('mpc_controller', Transition.TRANSITION_ACTIVATE)
        cmds.clear()
        feed(10)
        assert len(cmds) >= 8 and max(cmds[-1]) > 0.0
        # the bridge: deactivated, it sends zero duty whatever is commanded
        assert t.change('sensor_bridge', Transition.TRANSITION_DEACTIVATE)
        pwm.clear()
        t.spin(1.0)
        assert pwm and pwm[-1] == [0.0, 0.0], pwm
        assert t.change('sensor_bridge', Transition.TRANSITION_CLEANUP)
        assert t.state('sensor_bridge') == 'unconfigured'
    finally:
        t.close()
        codes = [_stop(p) for p in procs]
    assert codes == [0, 0], codes


def test_autostart_off_waits_unconfigured_until_told(tmp_path):
    from lifecycle_msgs.msg import Transition
    domain = DOMAIN + 1
    proc = _start(tmp_path, 'controller', 'mpc_controller', domain,
                  **{'mpc_controller.autostart': False})
    t = LifecycleClient(domain)
    try:
        log = tmp_path / 'controller.log'
        assert t.state('mpc_controller') == 'unconfigured', log.read_text()
        assert t.change('mpc_controller', Transition.TRANSITION_CONFIGURE)
        assert t.state('mpc_controller') == 'inactive'
        assert t.change('mpc_controller', Transition.TRANSITION_ACTIVATE)
        assert t.state('mpc_controller') == 'active'
    finally:
        t.close()
        code = _stop(proc)
    assert code == 0
