"""
The per-joint cores of plant_sim and sensor_bridge, without ROS.

:class:`scp_ros.sim.robot.SimulatedRobot` (every joint's rig, duties and device watchdog) and
:class:`scp_ros.hardware.joint_channel.JointChannels` (every joint's calibration, safety layer and
counts): a robot of one joint is today's single rig; a refused row, a frozen sensor or a trip of
one joint zeroes that joint only; a message that cannot be read zeroes all.
"""
import math

import numpy as np
import pytest
from scp_ros.config.loader import load_config
from scp_ros.hardware.joint_channel import JointChannel, JointChannels
from scp_ros.layouts import DeviceSample, GroundTruth
from scp_ros.safety.layer import ERROR, OK
from scp_ros.sim.rig import SimulatedRig
from scp_ros.sim.robot import SimulatedRobot

JOINTS = ('elbow', 'wrist')


def robot_config(joints=JOINTS):
    """Return the shipped config serving ``joints``, the wrist with its own seed and kappa."""
    cfg = load_config().with_values(joints=list(joints))
    return cfg.with_values(wrist__plant__seed=7, wrist__plant__kappa=5.0) if 'wrist' in joints \
        else cfg


def channels_for(cfg):
    return JointChannels(cfg.values['joints'], [JointChannel(j, cfg.for_joint(j).values)
                                                for j in cfg.joint_names()])


# -- SimulatedRobot ----------------------------------------------------------------------------

def test_a_robot_of_one_joint_is_the_single_rig():
    cfg = load_config()
    robot = SimulatedRobot(cfg, device_timeout=0.3)
    rig = SimulatedRig(cfg)
    assert robot.joints == () and [j.name for j in robot.members] == [cfg.values['joint_name']]
    for k in range(30):
        assert robot.frames() == [rig.frame()]
        assert robot.ground_truth() == [rig.ground_truth()]
        assert robot.command([[0.4, 0.1]], float(k)) == []
        robot.step()
        rig.apply([0.4, 0.1])
    assert robot.t == pytest.approx(rig.t)


def test_each_joint_integrates_its_own_rig_from_its_own_values():
    robot = SimulatedRobot(robot_config(), device_timeout=0.3)
    elbow, wrist = robot.members
    assert robot.joints == JOINTS
    assert (elbow.rig.config.values['plant.kappa'], wrist.rig.config.values['plant.kappa']) == (
        3.0, 5.0)
    robot.command([[0.6, 0.0], [0.0, 0.0]], 0.0)
    for _ in range(50):
        robot.step()
    truth = [GroundTruth(*row) for row in robot.ground_truth(origin=100.0)]
    assert [g.t for g in truth] == pytest.approx([100.0 + robot.t] * 2)
    assert truth[0].T1 > truth[1].T1 + 1.0           # only the elbow's bundle 1 was heated
    frames = [DeviceSample(*row) for row in robot.frames()]
    assert len(frames) == 2 and frames[0].ir_1 != frames[1].ir_1


def test_a_refused_row_zeroes_only_its_joint_and_an_unreadable_message_all():
    robot = SimulatedRobot(robot_config(), device_timeout=0.3)
    errors = robot.command([[0.5, 0.2], [math.nan, 0.3]], 0.0)
    assert errors == ['wrist: device/pwm must be 2 finite duties, got [nan, 0.3]']
    np.testing.assert_array_equal(robot.members[0].duty, [0.5, 0.2])
    np.testing.assert_array_equal(robot.members[1].duty, [0.0, 0.0])
    assert [j.bad_commands for j in robot.members] == [0, 1] and robot.bad_commands == 1
    assert robot.command(None, 0.1, 'device/pwm: dimensions ...') == ['device/pwm: dimensions ...']
    assert all(np.all(j.duty == 0.0) for j in robot.members)
    assert [j.bad_commands for j in robot.members] == [1, 2] and robot.bad_commands == 2


def test_each_joint_has_its_own_device_watchdog():
    robot = SimulatedRobot(robot_config(), device_timeout=0.3)
    robot.command([[0.5, 0.5], [0.4, 0.4]], 0.0)
    assert robot.hold(0.2) == []
    robot.members[0].command([0.5, 0.5], 0.25)   # only the elbow's command is fresh
    assert robot.hold(0.4) == ['wrist']
    np.testing.assert_array_equal(robot.members[0].duty, [0.5, 0.5])
    np.testing.assert_array_equal(robot.members[1].duty, [0.0, 0.0])
    assert [j.watchdog.trips for j in robot.members] == [0, 1]


# -- JointChannels -----------------------------------------------------------------------------

def closed_loop(robot, channels, seconds, duty=(0.3, 0.3), freeze=None):
    """
    Run frames -> channels -> constant commands -> robot for ``seconds`` of sim time.

    ``freeze``: the index of a joint whose IR readings stay at their first values.
    """
    frozen = None
    out = []
    for _ in range(int(round(seconds / robot.Ts))):
        frames = robot.frames()
        if freeze is not None:
            frozen = frozen or frames[freeze]
            frames[freeze] = frames[freeze][:2] + frozen[2:]   # t, counts; the first IR readings
        samples, errors = channels.process(frames)
        assert errors == []
        now = samples[0].t
        channels.observe(samples, now)
        assert channels.command([list(duty)] * len(robot.members), 1, now) == []
        out = channels.outputs(now)
        robot.command([d.tolist() for d in out], now)
        robot.step()
    return out


def test_a_frozen_sensor_of_one_joint_zeroes_that_joint_only():
    cfg = robot_config()
    robot, channels = SimulatedRobot(cfg, 0.3), channels_for(cfg)
    out = closed_loop(robot, channels, 6.0, freeze=1)
    elbow, wrist = channels.members
    assert min(out[0]) > 0.0 and np.all(out[1] == 0.0)
    assert elbow.safety.latched() == [] and wrist.safety.latched()
    level, message, values, joints = channels.summary(sent=out)
    statuses = {ch.name: (lv, msg, vals) for ch, lv, msg, vals in joints}
    assert list(statuses) == list(JOINTS)
    assert statuses['elbow'][0] == OK and statuses['wrist'][0] == ERROR
    assert statuses['wrist'][1].startswith('sensor ') and statuses['wrist'][2]['latched']
    assert level == ERROR and message == 'wrist: ' + statuses['wrist'][1]
    assert values['frames'] == int(round(6.0 / robot.Ts)) and 'latched' not in values
    ok, text = channels.reset([0], now=robot.t)         # the elbow alone: nothing latched
    assert ok and text == 'elbow: nothing to reset'
    assert wrist.safety.latched()


def test_a_refused_row_gives_its_joint_zero_heating_at_once():
    cfg = robot_config()
    robot, channels = SimulatedRobot(cfg, 0.3), channels_for(cfg)
    closed_loop(robot, channels, 1.0)
    now = robot.t
    frames = robot.frames()
    frames[0][2] = math.inf                                # the elbow's IR 1 reading
    samples, errors = channels.process(frames)
    assert samples[0] is None and samples[1] is not None
    assert errors == ['elbow: dropped device frame: device frame has non-finite values: '
                      f'{frames[0]}']
    channels.observe(samples, now)
    errors = channels.command([[0.3, 0.3], [0.3, math.nan]], 1, now)
    assert errors == ['wrist: pwm_cmd dropped: non-finite duty [0.3, nan]']
    out = channels.outputs(now)
    assert np.all(out[0] == 0.0) and np.all(out[1] == 0.0)  # untrusted frame; refused command
    assert (channels.dropped_frames, channels.dropped_commands) == (1, 1)
    counts = [(ch.dropped_frames, ch.dropped_commands) for ch in channels.members]
    assert counts == [(1, 0), (0, 1)]
    # the next good row heats again, each joint on its own
    now += robot.Ts
    samples, _ = channels.process(robot.frames())
    channels.observe(samples, now)
    channels.command([[0.3, 0.3], [0.3, 0.3]], 1, now)
    assert all(min(d) > 0.0 for d in channels.outputs(now))


def test_an_unreadable_message_zeroes_every_joint():
    cfg = robot_config()
    robot, channels = SimulatedRobot(cfg, 0.3), channels_for(cfg)
    closed_loop(robot, channels, 1.0)
    now = robot.t
    errors = channels.command(None, 1, now, "pwm_cmd dropped: dimensions ['joints:knee']")
    assert errors == ["pwm_cmd dropped: dimensions ['joints:knee']: zero heating"]
    assert all(np.all(d == 0.0) for d in channels.outputs(now))
    samples, errors = channels.process(None, 'device/sample: dimensions ...')
    assert samples == [None, None] and len(errors) == 2
    assert errors[1] == 'wrist: dropped device frame: device/sample: dimensions ...'


def test_enable_and_reset_act_on_the_joints_asked_for():
    cfg = robot_config()
    channels = channels_for(cfg)
    assert channels.arm([1], False, 0.0) == 'wrist: disarmed: zero heating'
    assert [ch.safety.armed for ch in channels.members] == [True, False]
    assert channels.arm(None, True, 0.0) == ('elbow: armed: heating allowed (already); '
                                             'wrist: armed: heating allowed')
    assert channels.reset(None, 0.0) == (True, 'elbow: nothing to reset; '
                                               'wrist: nothing to reset')


def test_one_joint_texts_are_unnamed():
    channels = channels_for(load_config())
    assert channels.joints == ()
    assert channels.arm(None, False, 0.0) == 'disarmed: zero heating'
    assert channels.command(None, 1, 0.0, 'pwm_cmd dropped: x') == [
        'pwm_cmd dropped: x: zero heating']
