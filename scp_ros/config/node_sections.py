"""
Schema of the nodes' own parameters, one section per node.

No ROS imports, so offline tools can validate a whole params file. Defaults are also in
config/scp_joint.yaml under ``/**/<node_name>``.
"""
from __future__ import annotations

from .spec import real, Spec


SIM = [
    Spec('sim.lockstep', bool, False, 'advance one sample only after the command answering the '
         'previous one arrived; publish /clock (the other nodes then use use_sim_time)'),
    Spec('sim.recorder_lag', int, 200, 'lockstep with a recorder in sim.wait_for_nodes: hold '
         'the next sample while the recorder is this many samples behind (0: never hold), at '
         'most sim.lockstep_timeout per sample; so a recording is complete on a loaded machine',
         '', 0, 100000),
    real('sim.lockstep_timeout', 2.0, 's', 0.001, 3600.0, 'lockstep: wall time to wait for the '
         'command answering a sample; then the sample is held with zero heating and counted'),
    real('sim.duration', 0.0, 's', 0.0, 1e7, 'stop after this much sim time (0: run forever)'),
    Spec('sim.device', str, 'topic', 'how the simulated DAQ is offered: device/* topics, a '
         'virtual serial port (serial_pty), or the shipped firmware on an emulated ATmega328P '
         'behind a serial port (firmware)', choices=('topic', 'serial_pty', 'firmware')),
    Spec('sim.wait_for_nodes', str, '', 'comma-separated node names (in this namespace) that '
         'must report ready on /diagnostics before the first sample, e.g. '
         'sensor_bridge,mpc_controller'),
    real('sim.start_delay', 0.5, 's', 0.0, 600.0, 'extra wall time after the graph is ready, '
         'before the first sample'),
    Spec('sim.disturbance', str, 'none', 'additive disturbance on the plant state after each '
         "sample: 'paper' is the d_k of the paper's TDE experiment", choices=('none', 'paper')),
]

SENSOR_BRIDGE = [
    Spec('sensor_bridge.autostart', bool, True, 'configure and activate the lifecycle node at '
         "start (as nav2's lifecycle manager does); false: it waits unconfigured, zero heating, "
         'for `ros2 lifecycle set`'),
    Spec('sensor_bridge.backend', str, 'topic', "device backend: 'topic' (device/* topics, e.g. "
         "plant_sim) or 'serial' (a microcontroller on a serial port)",
         choices=('topic', 'serial')),
    real('sensor_bridge.command_timeout', 0.5, 's', 0.001, 60.0, 'no pwm_cmd for this long (wall '
         'clock; sample clock in sim time): the watchdog sends zero heating'),
    real('sensor_bridge.watchdog_rate', 10.0, 'Hz', 0.1, 1000.0, 'rate of the command watchdog'),
    Spec('sensor_bridge.start_armed', bool, True, 'heating allowed from the start; false: zero '
         'heating until ~/enable (std_srvs/SetBool) arms it'),
]

MPC_CONTROLLER = [
    Spec('mpc_controller.autostart', bool, True, 'configure and activate the lifecycle node at '
         "start (as nav2's lifecycle manager does); false: it waits unconfigured for "
         '`ros2 lifecycle set`'),
    real('mpc_controller.pairing_wait', 0.02, 's', 0.0, 10.0, 'wall time to wait for the '
         'temperatures carrying the stamp of a joint_states sample before using the newest ones'),
    real('mpc_controller.sensor_timeout', 0.5, 's', 0.001, 60.0, 'temperatures older than this '
         '(by stamp) than the joint_states sample, or (wall clock only; in sim time the plant '
         'waits) no joint_states for this long: zero heating and ERROR until fresh data returns'),
    real('mpc_controller.max_sample_gap', 5.0, 'samples', 1.5, 1000.0, 'a joint_states stamp that '
         'is not after the previous one, or more than this many sample periods after it (a device '
         'reboot, lost samples, a second source on the topic), resets the pairing buffers and the '
         'estimators, with a warning'),
    Spec('mpc_controller.wait_for_setpoint', bool, False, 'report ready (which plant_sim waits '
         'for) only once a setpoint has arrived; set when a setpoint node is part of the run'),
    real('mpc_controller.deadline_fraction', 1.0, '', 0.01, 10.0, 'a step whose latency '
         '(joint_states received -> pwm_cmd sent, wall clock) exceeds this fraction of the sample '
         'period counts as a deadline miss', dynamic=True),
]

SIM_DEVICE = [
    real('sim.device_timeout', 0.25, 's', 0.001, 60.0, 'topic device on the wall clock: no '
         "device/pwm for this long -> zero heating, counted (the firmware's watchdog; in lockstep "
         'sim.lockstep_timeout applies instead)'),
]

SETPOINT = [
    real('setpoint.preview_s', 10.0, 's', 0.1, 3600.0, 'length of each published '
         'setpoint/trajectory (must exceed the MPC horizon plus setpoint.period_s)'),
    real('setpoint.period_s', 2.0, 's', 0.01, 3600.0, 'sim/ROS time between trajectory updates'),
]

RECORDER = [
    Spec('recorder.path', str, 'run', 'output bag directory (rosbag2 split layout, MCAP storage: '
         'PATH/PATH_0.mcap, PATH_1.mcap, ... + metadata.yaml); must not exist'),
    Spec('recorder.profile', str, '', "the run's profile (a paper experiment name), kept in the "
         'bag so `plot BAG` finds its steady-state windows'),
    real('recorder.max_bag_duration', 5.0, 's', 0.1, 3600.0, 'log time per split (rosbag2 '
         'max_bag_duration): each finished split is a complete file, so a crash loses at most '
         'this'),
]

NODE_SECTIONS = SIM + SIM_DEVICE + SENSOR_BRIDGE + MPC_CONTROLLER + SETPOINT + RECORDER
