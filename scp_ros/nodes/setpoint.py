"""
``setpoint``: publishes the joints' setpoints (a constant or a profile) on the node's clock.

Profiles come from :mod:`scp_ros.experiments.profiles`; the clock is sim time with
``use_sim_time``. ``--joints a,b`` serves those of the params file's ``joints`` (default: all,
or the one ``joint_name``) with the same profile: the trajectory carries a column per joint, the
scalar and schedule topics are each joint's (``<joint>/setpoint/...``; without ``joints``
today's names).

- Constant (``--angle-deg 5 --stiffness 0.45`` or ``--temperature-offset 10``): the scalar
  topics ``setpoint/angle`` and ``setpoint/stiffness`` / ``setpoint/temperature_offset``,
  repeated every second for late joiners.
- Profile (``--profile NAME`` with its flags, or ``--profile-file X.yaml``):
  ``setpoint/trajectory`` (the angle [rad]) every ``setpoint.period_s`` covering
  ``setpoint.preview_s`` ahead, one point per sample, and just before it, when the profile has a
  T_s [degC] or stiffness [N m/rad], ``setpoint/schedule`` with the same sample times
  (:class:`scp_ros.layouts.Schedule`; scalar messages would reach the controller at a racy step).
  No scalar angle is published then: it would replace the preview.
  On the wall clock a due trajectory goes out a quarter sample period after a ``joint_states``
  sample (the loop has answered the sample by then, so taking it never delays a command, also
  with the nodes composed in one process; a 0.1 s timer covers a stalled stream); in sim time a
  20 ms wall timer checks.

A callback that raises is reported (ERROR on /diagnostics) and stops the node with exit code 1
(:class:`~scp_ros.nodes.runtime.GuardedNode`, 'exit'); the controller keeps its last reference.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .diagnostics import diagnostic_status, OK, publish_diagnostics, ReadyReporter
from .messages import schedule_message
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, StreamSubscription
from .runtime import GuardedNode
from .stamps import to_seconds, to_stamp
from ..config.spec import ParamError
from ..experiments import profiles as ref
from ..layouts import Schedule, SCHEDULE_TOPIC
from ..units import DEG

PROFILES = (*ref.PAPER_EXPERIMENTS, 'step', 'multi_step', 'sine')


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r} is not a comma-separated list of numbers') from None


def _positive(text: str) -> float:
    """Read a finite number above zero (a stiffness); else argparse's usage error."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'{text} is not a positive number')
    return value


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(',') if x.strip()]


def served_joints(asked: list[str] | None, joints: tuple[str, ...]) -> list[str]:
    """Return the joints to serve: ``asked`` (``--joints``), each one of ``joints``, or all."""
    if asked is None:
        return list(joints)
    unknown = [j for j in asked if j not in joints]
    if unknown or not asked:
        raise ParamError(f'--joints {",".join(asked)}: {unknown or "none"} not among the '
                         f'joints {list(joints)} of the params file')
    return list(asked)


def sample_grid(origin: float, Ts: float, preview_s: float, start: float) -> np.ndarray:
    """
    Return profile times [s] on the sample grid from ``start`` over ``preview_s``.

    The first is after sim time 0 (``origin + t > 0``): rclpy and rclcpp refuse a negative
    stamp, and a stamp of exactly 0 means "start now" (a racy instant in lockstep). So in sim
    time the first trajectory starts at the first sample after 0; the controller holds its first
    point at t = 0 (its horizon starts one sample ahead, so no command changes).
    """
    k0 = int(round(start / Ts))
    while origin + k0 * Ts <= 0.0:
        k0 += 1
    n = int(math.ceil(preview_s / Ts)) + 1
    return Ts * np.arange(k0, k0 + n)


def _absolute_ns(origin: float, times: np.ndarray) -> list[int]:
    """Return the absolute times [integer ns] of profile times, as sample stamps carry them."""
    return [int(round((origin + t) * 1e9)) for t in times]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='setpoint', description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument('--angle-deg', type=float, help='constant angle [deg]')
    g.add_argument('--profile', choices=PROFILES, help='a named profile (the paper experiments, '
                   'or step / multi_step / sine with the flags below)')
    g.add_argument('--profile-file',
                   help='a profile YAML (see scp_ros.experiments.profiles.profile_from_mapping)')
    s = p.add_mutually_exclusive_group()
    s.add_argument('--stiffness', type=_positive, help='joint stiffness [N m/rad], above 0')
    s.add_argument('--temperature-offset', type=float, help="the paper's T_s [degC] (default 10)")
    p.add_argument('--start-deg', type=float, default=5.0,
                   help='step: angle before the step [deg]')
    p.add_argument('--end-deg', type=float, default=10.0, help='step: angle after the step [deg]')
    p.add_argument('--at', type=float, default=10.0, help='step: time of the step [s]')
    p.add_argument('--values-deg', type=_floats, default=[5.0, 10.0, 5.0],
                   help='multi_step: angles [deg], comma-separated')
    p.add_argument('--period', type=float, default=60.0, help='multi_step: time per angle [s]')
    p.add_argument('--offset-deg', type=float, default=7.5, help='sine: offset [deg]')
    p.add_argument('--amplitude-deg', type=float, default=2.0, help='sine: amplitude [deg]')
    p.add_argument('--frequency', type=float, default=0.02, help='sine: frequency [Hz]')
    p.add_argument('--duration', type=float, default=None, help='profile duration [s]')
    p.add_argument('--joints', type=_names, default=None,
                   help='comma-separated joints to serve (default: all of the params file)')
    p.add_argument('--as-scalars', action='store_true',
                   help='profile: publish the angle (and T_s or '
                   'stiffness) as scalar setpoints, one per joint_states sample, instead of a '
                   'trajectory (a streaming script or teleoperation slider)')
    return p


def profile_from_args(a: argparse.Namespace) -> ref.Profile | None:
    """Return the profile the flags describe, or None for a constant setpoint."""
    tail = {'stiffness': a.stiffness, 'temperature_offset': a.temperature_offset}
    if a.profile_file:
        return ref.profile_from_yaml(a.profile_file)
    if a.profile in ref.PAPER_EXPERIMENTS:
        return ref.named_profile(a.profile)
    dur = {} if a.duration is None else {'duration': a.duration}
    if a.profile == 'step':
        return ref.step(a.start_deg * DEG, a.end_deg * DEG, at=a.at, **dur, **tail)
    if a.profile == 'multi_step':
        return ref.multi_step([v * DEG for v in a.values_deg], period=a.period, **tail)
    if a.profile == 'sine':
        return ref.sine(a.offset_deg * DEG, a.amplitude_deg * DEG, a.frequency, **dur, **tail)
    return None


class SetpointNode(GuardedNode):
    ON_CALLBACK_ERROR = 'exit'   # no heating output of its own; a broken run must not look whole

    def __init__(self, options: argparse.Namespace):
        super().__init__('setpoint')
        self.params = SchemaParameters(self, ['', 'setpoint'])
        v = self.params.values
        self.Ts = 1.0 / v['sample_rate']
        self.served = served_joints(options.joints, self.params.joint_names())
        # topic prefix per joint: none on a single-joint graph (today's names)
        self.prefix = {j: f'{j}/' if self.params.joints else '' for j in self.served}
        try:
            self.profile = profile_from_args(options)
        except ref.ProfileError as exc:
            raise ParamError(str(exc)) from None
        self.options = options
        self.published = 0
        self.other_joints = 0     # joint_states messages without these joints (robot-wide)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._diagnostics, clock=wall)
        if self.profile is None:
            for name, value in (('angle', options.angle_deg), ('stiffness', options.stiffness),
                                ('temperature_offset', options.temperature_offset)):
                if value is not None and not math.isfinite(value):
                    raise ParamError(f'--{name.replace("_", "-")}: {value!r} is not a finite '
                                     'number')
            self.pub = self._scalar_publishers()
            self.create_timer(1.0, self._publish_constant, clock=wall)
            self._publish_constant()
        else:
            if self.params['setpoint.preview_s'] <= self.params['setpoint.period_s']:
                raise ParamError("parameter 'setpoint.preview_s' must exceed setpoint.period_s")
            self.kind = ('stiffness' if self.profile.stiffness is not None else
                         'temperature_offset' if self.profile.temperature_offset is not None
                         else None)
            if options.as_scalars:
                self._start_scalars()
                return
            self.pub_traj = self.create_publisher(JointTrajectory, 'setpoint/trajectory',
                                                  COMMAND_QOS)
            self.msg_traj = JointTrajectory()   # filled in place by trajectory()
            self.pub_schedule = {j: self.create_publisher(Float64MultiArray,
                                                          f'{p}{SCHEDULE_TOPIC}', COMMAND_QOS)
                                 for j, p in self.prefix.items()}
            # Profile time 0 is sim time 0 (lockstep: the offline runner's clock), else the stamp
            # of the first joint_states sample.
            sim_time = self.get_parameter('use_sim_time').value
            self.origin = 0.0 if sim_time else None
            self.last_start = None
            self.last_wall = 0.0
            if sim_time:
                # lockstep: the clock runs as fast as the graph; a wall timer checks often enough
                # (an extra joint_states reader would cost every cycle)
                self.create_timer(0.02, self._maybe_publish, clock=wall)
            else:
                StreamSubscription(self, JointState, 'joint_states', self._on_joint)
                self.create_timer(0.1, self._maybe_publish, clock=wall)   # when samples stall
                # a quarter period after each sample: the loop's sample -> command is done by
                # then, in this process too when composed with it (a publish from the sample's
                # callback ran between the controller's command and the bridge's taking it)
                self.after_sample = self.create_timer(0.25 * self.Ts, self._after_sample,
                                                      clock=wall)
                self.after_sample.cancel()
            self._maybe_publish()
            self.get_logger().info(f"profile '{self.profile.name}' ({self.profile.duration:g} s)")
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)

    def _scalar_publishers(self) -> dict[str, dict[str, object]]:
        """Return the scalar setpoint publishers by joint and kind."""
        return {j: {k: self.create_publisher(Float64, f'{p}setpoint/{k}', COMMAND_QOS)
                    for k in ('angle', 'stiffness', 'temperature_offset')}
                for j, p in self.prefix.items()}

    def _serves(self, msg: JointState) -> bool:
        """Tell whether a joint_states message carries a served joint (else count it)."""
        if any(j in msg.name for j in self.served):
            return True
        self.other_joints += 1           # a robot-wide joint_states: other joints only
        return False

    def _start_scalars(self) -> None:
        """``--as-scalars``: the profile's value at each sample's stamp on the scalar topics."""
        self.pub = self._scalar_publishers()
        self.origin = 0.0 if self.get_parameter('use_sim_time').value else None
        self.last_kind_value = None
        self.joint_sub = StreamSubscription(self, JointState, 'joint_states',
                                            self._on_joint_scalars)
        self.get_logger().info(f"profile '{self.profile.name}' ({self.profile.duration:g} s) as "
                               'scalar setpoints')
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)

    def _on_joint_scalars(self, msg: JointState) -> None:
        if not self._serves(msg):
            return
        stamp = to_seconds(msg.header.stamp)
        if self.origin is None:
            self.origin = stamp
        t = stamp - self.origin
        value = None if self.kind is None else float(getattr(self.profile, self.kind)(t))
        angle = Float64(data=float(self.profile.angle(t)))
        for pub in self.pub.values():
            if value is not None and value != self.last_kind_value:
                pub[self.kind].publish(Float64(data=value))
            pub['angle'].publish(angle)
        self.last_kind_value = value
        self.published += 1

    def ready(self) -> bool:
        """Tell whether the setpoint publisher is matched (the controller will hear it)."""
        if self.profile is None or self.options.as_scalars:
            return all(p['angle'].get_subscription_count() > 0 for p in self.pub.values())
        return (self.pub_traj.get_subscription_count() > 0
                and (self.kind is None or all(p.get_subscription_count() > 0
                                              for p in self.pub_schedule.values())))

    def _diagnostics(self) -> None:
        mode = 'constant' if self.profile is None else f"profile '{self.profile.name}'"
        level, message = self.guard_status(OK, mode)
        publish_diagnostics(self, self.pub_diag, [diagnostic_status(
            self, level, message, {'messages': self.published,
                                   'other_joint_messages': self.other_joints,
                                   'ready': self.ready(), 'origin_s': getattr(self, 'origin', 0.0),
                                   **self.guard_values()})])

    def publish_guard_diagnostics(self) -> None:
        self._diagnostics()

    def _publish_constant(self) -> None:
        self.published += 1
        o = self.options
        for pub in self.pub.values():
            pub['angle'].publish(Float64(data=o.angle_deg * DEG))
            if o.stiffness is not None:
                pub['stiffness'].publish(Float64(data=o.stiffness))
            else:
                pub['temperature_offset'].publish(
                    Float64(data=10.0 if o.temperature_offset is None else o.temperature_offset))

    def _on_joint(self, msg: JointState) -> None:
        if not self._serves(msg):
            return
        if self.origin is None:
            self.origin = to_seconds(msg.header.stamp)
            self.get_logger().info(f'profile starts at the first sample, t = {self.origin:.3f} s')
        self.after_sample.reset()

    def _after_sample(self) -> None:
        self.after_sample.cancel()
        self._maybe_publish()

    def _maybe_publish(self) -> None:
        if self.origin is None:
            return
        now = self.get_clock().now().nanoseconds * 1e-9 - self.origin
        # One sample back: a sample stamped just before now may still be on its way.
        start = (math.floor(now / self.Ts + 1e-9) - 1) * self.Ts
        due = (self.last_start is None
               or start - self.last_start >= self.params['setpoint.period_s'] - 1e-9)
        if not due and time.monotonic() - self.last_wall < 0.2:
            return
        self.last_start = start
        self.last_wall = time.monotonic()
        # the schedule first: the trajectory may start the controller (wait_for_setpoint)
        if self.kind is not None:
            schedule = schedule_message(self.schedule(start))
            for pub in self.pub_schedule.values():
                pub.publish(schedule)
        self.pub_traj.publish(self.trajectory(start))
        self.published += 1

    def trajectory(self, start: float) -> JointTrajectory:
        """
        Return the angle [rad] on the sample grid from ``start`` over ``setpoint.preview_s``.

        The same profile for every served joint: a column each. The message is ``msg_traj``
        filled anew in place (every field and point; rclpy serializes it at publish), as building
        a point costs several times filling one.
        """
        times = sample_grid(self.origin, self.Ts, self.params['setpoint.preview_s'], start)
        angles = np.asarray(self.profile.angle(times), dtype=float).tolist()
        stamps = _absolute_ns(self.origin, times)
        msg = self.msg_traj
        msg.joint_names = list(self.served)
        msg.header.stamp = to_stamp(self.origin + times[0])
        points = msg.points
        del points[len(stamps):]
        points.extend(JointTrajectoryPoint() for _ in range(len(stamps) - len(points)))
        for point, angle, ns in zip(points, angles, stamps):
            dt = ns - stamps[0]
            point.positions = [angle] * len(self.served)
            point.time_from_start.sec = dt // 1_000_000_000
            point.time_from_start.nanosec = dt % 1_000_000_000
        return msg

    def schedule(self, start: float) -> Schedule:
        """Return the T_s or stiffness schedule at the sample times of :meth:`trajectory`."""
        times = sample_grid(self.origin, self.Ts, self.params['setpoint.preview_s'], start)
        values = np.asarray(getattr(self.profile, self.kind)(times), dtype=float)
        # integer ns first, as the controller reads sample stamps: the same float per instant
        return Schedule(self.kind, np.array(_absolute_ns(self.origin, times)) * 1e-9, values)


def main(args=None) -> int:
    from .runtime import own_arguments, run
    argv = sys.argv if args is None else args
    options = build_parser().parse_args(own_arguments(argv))
    return run(lambda: SetpointNode(options), argv)


if __name__ == '__main__':
    raise SystemExit(main())
