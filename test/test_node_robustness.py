"""
The nodes themselves, in this process, against bad inputs and device trouble.

Their callbacks are called as the executor would and their publishers recorded: guarded callbacks
(zero heating, ERROR, recover or exit), inputs validated where they arrive, sample-time jumps,
device reboots, plant_sim's device watchdog.
"""
import copy
import math
import time

from builtin_interfaces.msg import Duration
import numpy as np
import pytest
import rclpy
import ros_domains
from scp_ros.layouts import ControllerState, Schedule
from scp_ros.nodes import runtime
from scp_ros.nodes.diagnostics import ERROR, WARN
from scp_ros.nodes.messages import schedule_message
from scp_ros.nodes.stamps import to_stamp
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
# This file's own ROS domain (test/ros_domains.py). The nodes here publish, but no test listens
# over DDS: every output is recorded in-process.
DOMAIN = ros_domains.claim()
JOINT = 'scp_joint'


class Recorded:
    """
    Stands in for a publisher's ``publish`` and, unless ``subscribed`` is false, a subscriber.

    Keeps copies of the messages (the nodes fill one message in place per sample). The nodes
    send what only a subscriber needs (truth, controller/state) only while there is one.
    """

    def __init__(self, publisher, subscribed: bool = True):
        self.messages = []
        self.publisher = publisher
        publisher.publish = lambda msg: self.messages.append(copy.deepcopy(msg))
        if subscribed:
            matched = publisher.get_subscription_count
            publisher.get_subscription_count = lambda: max(1, matched())

    @property
    def data(self):
        return [list(m.data) for m in self.messages]

    def last_state(self):
        """Return the newest message read as a controller/state record."""
        return ControllerState.from_array(self.messages[-1].data)


@pytest.fixture
def ros(monkeypatch):
    """Yield a node factory: rclpy on the default context, ``params`` as command-line overrides."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setattr(runtime, '_exit_code', 0)
    made = []

    def make(cls, params=None, *args):
        overrides = [a for k, v in (params or {}).items() for a in ('-p', f'{k}:={v}')]
        rclpy.init(args=['node', '--ros-args', *overrides], domain_id=DOMAIN)
        node = cls(*args)
        made.append(node)
        if isinstance(node, runtime.ManagedNode):
            node.autostart()      # what run() does: configure + activate
        return node
    yield make
    for node in made:
        node.destroy_node()
    rclpy.try_shutdown()
    runtime._stop_requested.clear()


def diagnostics_of(node):
    """Return the node's newest /diagnostics status as a dict (level, message, values)."""
    rec = Recorded(node.pub_diag)
    (node.diagnostics.now if hasattr(node, 'diagnostics') else node._diagnostics)()
    status = rec.messages[-1].status[0]
    return {'level': status.level[0], 'message': status.message,
            **{kv.key: kv.value for kv in status.values}}


# -- mpc_controller -----------------------------------------------------------------------------

def feed(node, t, theta=0.0, T=(30.0, 30.0), temps_first=True):
    """One sample on joint_states and both temperatures, through the guarded callbacks."""
    js = JointState(name=[JOINT], position=[theta], velocity=[0.0])
    js.header.stamp = to_stamp(t)
    temps = []
    for i in (0, 1):
        m = Temperature(temperature=float(T[i]))
        m.header.stamp = to_stamp(t)
        temps.append(m)
    if not temps_first:
        node.joint_sub.callback(js)
    for sub, m in zip(node.temp_subs, temps):
        sub.callback(m)
    if temps_first:
        node.joint_sub.callback(js)


@pytest.fixture
def controller(ros):
    from scp_ros.nodes.mpc_controller import MpcController
    node = ros(MpcController, {'mpc_controller.pairing_wait': 5.0})
    node.cmd = Recorded(node.pub_cmd)
    node.state = Recorded(node.pub_state)
    node.scalar = {
        s.topic_name.rsplit('/', 1)[-1]: s
        for s in node.subscriptions
        if s.topic_name.rsplit('/', 1)[-1] in ('angle', 'stiffness', 'temperature_offset')
    }
    node.traj_sub = next(
        s for s in node.subscriptions if s.topic_name.endswith('setpoint/trajectory')
    )
    node.schedule_sub = next(
        s for s in node.subscriptions if s.topic_name.endswith('setpoint/schedule')
    )
    return node


def test_a_stopped_controller_does_not_step_on_a_sample_queued_before_its_stop(controller):
    """
    The stop halts a node before its last zero: a queued sample cannot send heating after it.

    The events executor may run an event that was queued before the node left it; before the
    halt, a composed graph stopped by Ctrl-C recorded a heating pwm_cmd 1.2 ms after the zero
    (test_compose, about 1 run in 5).
    """
    controller.scalar['angle'].callback(_float(math.radians(5.0)))
    feed(controller, 100.0)
    assert controller.cmd.data[-1] != [0.0, 0.0]

    class Executor:
        def remove_node(self, node):
            pass

        def spin_once(self, timeout_sec=None):
            feed(controller, 100.04)      # the queued sample, delivered during the drain

        def shutdown(self, timeout_sec=None):
            pass
    runtime._stop_nodes(Executor(), [[controller], []], drain=0.01)
    assert controller.halted and controller.cmd.data[-1] == [0.0, 0.0]


def test_controller_state_goes_out_only_with_a_subscriber(ros):
    from scp_ros.nodes.mpc_controller import MpcController
    node = ros(MpcController, {'mpc_controller.pairing_wait': 5.0})
    cmd, state = Recorded(node.pub_cmd), Recorded(node.pub_state, subscribed=False)
    feed(node, 100.0)
    assert len(cmd.messages) == 1 and not state.messages     # nobody subscribes to the state
    Recorded.__init__(state, node.pub_state)                  # now one does
    feed(node, 100.04)
    assert len(cmd.messages) == 2 and len(state.messages) == 1
    assert state.last_state().t == pytest.approx(100.04)


def test_plant_truth_goes_out_only_with_a_subscriber(ros):
    from scp_ros.nodes.plant_sim import PlantSim
    plant = ros(PlantSim)
    frames, truth = Recorded(plant.pub_sample), Recorded(plant.pub_truth, subscribed=False)
    plant._advance()
    assert len(frames.messages) == 1 and not truth.messages
    Recorded.__init__(truth, plant.pub_truth)
    plant._advance()
    assert len(frames.messages) == 2 and len(truth.messages) == 1


def trajectory(t0, angles, column=None):
    """
    Build a JointTrajectory from ``t0`` [s] at the sample period.

    ``column`` is (name, values): a second joint's positions.
    """
    names = [JOINT] + ([column[0]] if column else [])
    msg = JointTrajectory(joint_names=names)
    msg.header.stamp = to_stamp(t0)
    for k, a in enumerate(angles):
        ns = int(round(k * 0.04e9))
        pos = [float(a)] + ([float(column[1][k])] if column else [])
        msg.points.append(JointTrajectoryPoint(positions=pos, time_from_start=Duration(
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))
    return msg


def schedule(t0, kind, values, label=None):
    """
    Build a setpoint/schedule message from ``t0`` [s] at the sample period, unchecked.

    ``label`` replaces the value column's label.
    """
    n = len(values)
    cols = label or f"time_s,{kind}_{'Nm_per_rad' if kind == 'stiffness' else 'degC'}"
    # times as the setpoint node makes them: integer ns first, the floats of the sample stamps
    times = [int(round((t0 + 0.04 * k) * 1e9)) * 1e-9 for k in range(n)]
    msg = Float64MultiArray(data=[x for t, v in zip(times, values) for x in (t, float(v))])
    msg.layout.dim = [MultiArrayDimension(label='samples', size=n, stride=2 * n),
                      MultiArrayDimension(label=cols, size=2, stride=2)]
    return msg


def test_controller_callback_exception_gives_zero_heating_error_and_recovers(
    controller, monkeypatch
):
    controller.scalar['temperature_offset'].callback(_float(10.0))
    controller.scalar['angle'].callback(_float(math.radians(5.0)))
    for k in range(5):
        feed(controller, 100.0 + 0.04 * k)
    assert len(controller.cmd.messages) == 5 and max(controller.cmd.data[-1]) > 0.0   # heating
    real_step = controller.controller.step

    def broken(sample):
        raise RuntimeError('solver library crashed')
    monkeypatch.setattr(controller.controller, 'step', broken)
    feed(controller, 100.2)
    assert controller.cmd.data[-1] == [0.0, 0.0]                 # zero heating at once
    d = diagnostics_of(controller)
    assert d['level'] == ERROR and 'RuntimeError: solver library crashed' in d['message']
    assert d['callback_errors'] == '1' and d['on_callback_error'] == 'recover'
    monkeypatch.setattr(controller.controller, 'step', real_step)
    n = len(controller.cmd.messages)
    for k in range(6, 10):
        feed(controller, 100.0 + 0.04 * k)
    assert len(controller.cmd.messages) == n + 4  # recovered: one command per sample
    assert max(controller.cmd.data[-1]) > 0.0
    assert runtime._exit_code == 0 and not runtime._stop_requested.is_set()


def _float(x):
    from std_msgs.msg import Float64
    return Float64(data=float(x))


@pytest.mark.parametrize(
    'bad, named',
    [
        (trajectory(100.0, [0.1, math.nan, 0.1]), "non-finite positions in column 'scp_joint'"),
        (trajectory(100.0, [0.1, math.inf, 0.1]), 'non-finite positions'),
        (   # the old encoding: a schedule as a fake joint is refused, not silently ignored
            trajectory(100.0, [0.1, 0.1, 0.1], ('scp_joint/stiffness', [0.4, 0.4, 0.4])),
            "column 'scp_joint/stiffness': a stiffness or T_s schedule goes on setpoint/schedule",
        ),
        (schedule(100.0, 'stiffness', [0.4, 0.0, 0.4]), 'stiffness must be positive'),
        (schedule(100.0, 'stiffness', [-0.4, -0.4, -0.4]), 'stiffness must be positive'),
        (schedule(100.0, 'temperature_offset', [10.0, math.nan, 10.0]), 'non-finite values'),
        (schedule(100.0, 'stiffness', [0.4, 0.4], label='time_s,stiffness'),
         "'time_s,stiffness'"),
    ],
)
def test_bad_trajectory_or_schedule_is_rejected_by_name_and_the_previous_reference_kept(
    controller, bad, named
):
    controller.traj_sub.callback(trajectory(99.0, np.full(200, math.radians(5.0))))
    controller.schedule_sub.callback(schedule_message(
        Schedule('stiffness', 99.0 + 0.04 * np.arange(200), np.full(200, 0.45))))
    for k in range(3):
        feed(controller, 100.0 + 0.04 * k)
    before = controller.state.last_state()
    assert before.stiffness_cmd == pytest.approx(0.45, rel=1e-6)   # the schedule took effect
    sub = controller.schedule_sub if isinstance(bad, Float64MultiArray) else controller.traj_sub
    sub.callback(bad)
    d = diagnostics_of(controller)
    assert d['rejected_setpoints'] == '1' and d['level'] == WARN and named in d['message']
    assert 'previous setpoint kept' in d['message']
    for k in range(3, 8):
        feed(controller, 100.0 + 0.04 * k)
    after = controller.state.last_state()
    assert len(controller.cmd.messages) == 8                       # still one pwm_cmd per sample
    assert after.status_code == 0.0                                 # status ok
    assert after.theta_ref == pytest.approx(before.theta_ref) == pytest.approx(math.radians(5.0))
    assert after.stiffness_cmd == pytest.approx(0.45, rel=1e-6)     # stiffness command kept
    assert diagnostics_of(controller)['callback_errors'] == '0'


def test_a_schedule_is_followed_at_its_absolute_times(controller):
    """T_s 6 degC until t = 100.08 s, then 12: each sample takes the value of its stamp."""
    controller.traj_sub.callback(trajectory(99.0, np.full(200, math.radians(5.0))))
    values = np.where(99.0 + 0.04 * np.arange(200) < 100.1, 6.0, 12.0)
    controller.schedule_sub.callback(schedule(99.0, 'temperature_offset', values))
    sums = []
    for k in range(5):
        feed(controller, 100.0 + 0.04 * k)
        sums.append(controller.state.last_state().T_sum_target)
    # the sum target is K |theta_d| + T_s: the schedule's step shows as a 6 degC step
    np.testing.assert_allclose(np.diff(sums), [0.0, 0.0, 6.0, 0.0], atol=1e-9)
    controller.scalar['temperature_offset'].callback(_float(8.0))   # a scalar replaces it
    feed(controller, 100.2)
    assert controller.controller.reference.schedule is None
    assert controller.state.last_state().T_sum_target == pytest.approx(sums[0] + 2.0, abs=1e-9)


def test_non_increasing_trajectory_times_are_rejected(controller):
    msg = trajectory(100.0, [0.1, 0.1, 0.1])
    msg.points[2].time_from_start = msg.points[1].time_from_start
    feed(controller, 100.0)
    controller.traj_sub.callback(msg)
    d = diagnostics_of(controller)
    assert 'strictly increasing' in d['message'] and d['rejected_setpoints'] == '1'


def test_device_clock_going_back_resets_pairing_and_estimators(controller):
    """
    Reproduce the issue: a device reboot that keeps the clock offset sends stamps back.

    The controller kept stepping on the old 70 degC reading and threw each new one away.
    """
    controller.scalar['temperature_offset'].callback(_float(10.0))
    for k in range(25):
        feed(controller, 500.0 + 0.04 * k, T=(70.0, 70.0))
    assert len(controller.cmd.messages) == 25
    for k in range(10):   # the rebooted device: its clock restarted at 0; the bundles cooled
        feed(controller, 0.04 * k, T=(31.0, 33.0), temps_first=(k % 2 == 0))
    d = diagnostics_of(controller)
    assert d['time_jumps'] == '1' and 'went back' in d['message'] and d['level'] == WARN
    assert d['unpaired_samples'] == '0'                           # every new sample paired
    assert len(controller.cmd.messages) == 35
    assert controller.state.last_state().status_code == 0.0
    # the controller acts on the new readings: its observer sits at them, not at 70 degC
    np.testing.assert_allclose(
        controller.controller.observer.estimate + 25.0, [31.0, 33.0], atol=1.0
    )
    assert controller.pairing.buffers[0] and max(controller.pairing.buffers[0]) < 1e9


def test_sample_time_jump_ahead_resets_and_counts(controller):
    controller.scalar['temperature_offset'].callback(_float(10.0))
    for k in range(5):
        feed(controller, 10.0 + 0.04 * k)
    feed(controller, 12.0)                                       # 45 periods later
    d = diagnostics_of(controller)
    assert d['time_jumps'] == '1' and 'jumped ahead' in d['message']
    assert controller.controller.tde.x_prev is not None          # restarted from this sample


def test_runaway_estimates_are_reset_and_reported(controller):
    """Two graphs on one namespace (the issue: a TDE estimate of 3.7e128)."""
    controller.scalar['temperature_offset'].callback(_float(10.0))
    for k in range(60):
        if k % 2:
            feed(controller, 20.0 + 0.04 * k, theta=0.15, T=(74.0, 40.0))
        else:
            feed(controller, 20.0 + 0.04 * k + 0.001, theta=0.0, T=(26.0, 26.0))
    assert np.all(np.abs(controller.controller.tde.estimate) < 10.0)
    d = diagnostics_of(controller)
    assert int(d['tde_resets']) > 5 and d['level'] == WARN
    assert len(controller.cmd.messages) == 60
    assert all(
        np.isfinite(c).all() and 0.0 <= min(c) and max(c) <= 1.0 for c in controller.cmd.data
    )


# -- sensor_bridge ------------------------------------------------------------------------------

def test_bridge_callback_exception_sends_zero_reports_error_and_recovers(ros, monkeypatch):
    from scp_ros.nodes.sensor_bridge import SensorBridge
    bridge = ros(SensorBridge)
    pwm = Recorded(bridge.pub_pwm)
    frame_sub = bridge.sub_frame
    cmd_sub = next(s for s in bridge.subscriptions if s.topic_name.endswith('pwm_cmd'))
    for k in range(12):      # readings with a little noise, as a real IR sensor gives
        T = 30.0 + 0.1 * ((k * 7) % 5)
        frame_sub.callback(Float64MultiArray(data=[0.04 * k, 0.0, T, T - 0.05]))
        cmd_sub.callback(Float64MultiArray(data=[0.3, 0.3]))
    heating = pwm.data[-1]
    assert min(heating) > 0.0
    safety = bridge.channels.members[0].safety
    real = safety.command

    def broken(*a):
        raise KeyError('corrupted safety state')
    monkeypatch.setattr(safety, 'command', broken)
    cmd_sub.callback(Float64MultiArray(data=[0.3, 0.3]))
    assert pwm.data[-1] == [0.0, 0.0]
    d = diagnostics_of(bridge)
    assert d['level'] == ERROR and "KeyError: 'corrupted safety state'" in d['message']
    monkeypatch.setattr(safety, 'command', real)
    frame_sub.callback(Float64MultiArray(data=[0.48, 0.0, 30.2, 30.15]))
    cmd_sub.callback(Float64MultiArray(data=[0.3, 0.3]))
    assert pwm.data[-1] == pytest.approx(heating)                   # recovered
    assert runtime._exit_code == 0 and not runtime._stop_requested.is_set()


def test_bridge_resyncs_the_device_clock_after_a_reboot(ros, tmp_path):
    from scp_ros.nodes.sensor_bridge import SensorBridge
    from scp_ros.config.loader import load_config
    from scp_ros.sim.virtual_device import VirtualDevice
    link = str(tmp_path / 'scp0')
    with VirtualDevice(load_config(), link=link) as device:
        bridge = ros(SensorBridge, {'sensor_bridge.backend': 'serial', 'serial.port': link,
                                    'serial.reconnect_period': 0.05})
        joints = Recorded(bridge.pub_joint)
        warnings = []
        real_logger = bridge.get_logger()

        class Logger:
            def __getattr__(self, name):
                return getattr(real_logger, name)

            def warn(self, text, **kw):
                warnings.append(text)
        bridge.get_logger = lambda: Logger()

        def poll(seconds, until):
            end = time.monotonic() + seconds
            while time.monotonic() < end and not until():
                bridge._poll_serial()
                time.sleep(0.005)
        poll(10.0, lambda: len(joints.messages) >= 40)              # 1.6 s of device uptime
        n = len(joints.messages)
        filter_before = bridge.channels.members[0].processor
        device.reboot()
        poll(10.0, lambda: len(joints.messages) >= n + 10)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in joints.messages]
        assert all(
            np.diff(stamps) > 0.0
        ), f'stamps went backwards across the reboot: {np.diff(stamps)}'
        assert max(np.diff(stamps)) < 0.5                           # re-synced to ROS time
        assert bridge.link.counters['reboots'] == 1
        assert any(w.startswith('device rebooted') and 're-synced' in w for w in warnings)
        assert bridge.channels.members[0].processor is not filter_before   # filter restarted
        bridge.link.close()


# -- plant_sim ----------------------------------------------------------------------------------

def test_plant_sim_topic_device_watchdog_zeroes_heating_on_the_wall_clock(ros, monkeypatch):
    from scp_ros.nodes import plant_sim
    node = ros(plant_sim.PlantSim)
    now = [1000.0]
    monkeypatch.setattr(plant_sim.time, 'monotonic', lambda: now[0])
    Recorded(node.pub_sample), Recorded(node.pub_truth)
    pwm_sub = next(s for s in node.subscriptions if s.topic_name.endswith('device/pwm'))
    pwm_sub.callback(Float64MultiArray(data=[0.7, 0.2]))
    for _ in range(5):                                            # 0.2 s: duties held
        now[0] += 0.04
        node._tick_wall()
    np.testing.assert_allclose(node.robot.members[0].rig.applied_duty, [0.7, 0.2], atol=1e-3)
    for _ in range(3):                                            # 0.32 s without device/pwm
        now[0] += 0.04
        node._tick_wall()
    np.testing.assert_array_equal(node.robot.members[0].rig.applied_duty, [0.0, 0.0])
    d = diagnostics_of(node)
    assert d['device_watchdog_trips'] == '1' and d['device_watchdog'].startswith('expired')
    assert d['level'] == WARN
    pwm_sub.callback(Float64MultiArray(data=[0.5, 0.5]))
    now[0] += 0.04
    node._tick_wall()
    np.testing.assert_allclose(node.robot.members[0].rig.applied_duty, [0.5, 0.5], atol=1e-3)
    assert diagnostics_of(node)['device_watchdog'] == 'ok'


def test_plant_sim_callback_exception_applies_zero_reports_error_and_exits_1(ros, monkeypatch):
    from scp_ros.nodes import plant_sim
    node = ros(plant_sim.PlantSim)
    Recorded(node.pub_sample), Recorded(node.pub_truth)
    pwm_sub = next(s for s in node.subscriptions if s.topic_name.endswith('device/pwm'))
    pwm_sub.callback(Float64MultiArray(data=[0.7, 0.2]))
    joint = node.robot.members[0]
    monkeypatch.setattr(joint.rig, 'frame', lambda: 1 / 0)
    # the wall-clock timer starts once the graph is ready: its callback, guarded as
    # create_timer does
    node.guard(node._tick_wall, 'timer PlantSim._tick_wall')()
    np.testing.assert_array_equal(joint.duty, [0.0, 0.0])
    np.testing.assert_array_equal(joint.watchdog.duty(time.monotonic()), [0.0, 0.0])
    assert runtime._stop_requested.is_set() and runtime._exit_code == 1
    d = diagnostics_of(node)
    assert (
        d['level'] == ERROR
        and 'ZeroDivisionError' in d['message']
        and d['on_callback_error'] == 'exit'
    )


def test_setpoint_callback_exception_reports_error_and_exits_1(ros, monkeypatch):
    from scp_ros.nodes.setpoint import build_parser, SetpointNode
    options = build_parser().parse_args(['--profile', 'composite_sine'])
    node = ros(SetpointNode, None, options)
    diag = Recorded(node.pub_diag)
    monkeypatch.setattr(node, 'trajectory', lambda start: 1 / 0)
    node.origin = 0.0
    js_sub = next(s for s in node.subscriptions if s.topic_name.endswith('joint_states'))
    js = JointState(name=[JOINT], position=[0.0], velocity=[0.0])
    js_sub.callback(js)
    # the sample arms the publish a quarter period later, off the loop's sample -> command path
    assert not node.after_sample.is_canceled()
    node.after_sample.callback()
    status = diag.messages[-1].status[0]
    assert status.level[0] == ERROR and 'ZeroDivisionError' in status.message
    assert runtime._stop_requested.is_set() and runtime._exit_code == 1


def test_setpoint_sends_its_trajectory_a_quarter_period_after_the_sample(ros):
    """
    On the wall clock a due trajectory goes out after the loop has answered the sample.

    Sent from the sample's own callback, it ran, composed in one process, between the
    controller's command and the bridge's taking it (1.5-2 ms of each such sample's latency).
    """
    from scp_ros.nodes.setpoint import build_parser, SetpointNode
    node = ros(SetpointNode, None, build_parser().parse_args(['--profile', 'composite_sine']))
    trajectories = Recorded(node.pub_traj)
    js_sub = next(s for s in node.subscriptions if s.topic_name.endswith('joint_states'))
    js_sub.callback(JointState(name=[JOINT], position=[0.0], velocity=[0.0]))
    assert trajectories.messages == []
    assert node.after_sample.timer_period_ns == round(0.25 * node.Ts * 1e9)
    node.after_sample.callback()
    assert len(trajectories.messages) == 1 and node.after_sample.is_canceled()


def test_run_returns_the_exit_code_a_guarded_node_asked_for(monkeypatch):
    """nodes/runtime.run: a node that stops with request_stop(1) makes the process exit 1."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setattr(runtime, '_exit_code', 0)
    monkeypatch.setattr(runtime.signal, 'signal', lambda *a: None)

    class Failing(runtime.GuardedNode):
        ON_CALLBACK_ERROR = 'exit'
        zeroed = False

        def __init__(self):
            super().__init__('failing')
            self.create_timer(0.01, self._tick)

        def _tick(self):
            raise ValueError('bad state')

        def fault_output(self):
            Failing.zeroed = True
    try:
        code = runtime.run(Failing, args=['failing', '--ros-args'])
    finally:
        runtime._stop_requested.clear()
    assert code == 1 and Failing.zeroed


def test_bridge_temperatures_name_the_joint_in_frame_id(ros):
    """The temperature messages say which joint's bundle they measure (robot-wide tools)."""
    from scp_ros.nodes.sensor_bridge import SensorBridge
    bridge = ros(SensorBridge)
    temps = [Recorded(p) for p in bridge.pub_temp]
    bridge.sub_frame.callback(Float64MultiArray(data=[0.04, 0.0, 30.1, 30.2]))
    assert [r.messages[-1].header.frame_id for r in temps] == [f'{JOINT}/bundle_1',
                                                               f'{JOINT}/bundle_2']
