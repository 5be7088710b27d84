"""
One joint's path through ``sensor_bridge``: its calibration, its safety layer, its counts.

The bridge serves a list of joints (one when ``joints`` is empty); each has a
:class:`JointChannel` built from that joint's own values, so a fault, a trip or a refused row of
one joint zeroes that joint's two duties and nothing else. A row that cannot be trusted gives
its joint zero heating at once: a refused device frame row is observed as untrusted temperatures
(the safety layer outputs zero until the next trusted reading), a refused command row is replaced
by a zero command (held until the next accepted row; the safety layer counts both the drop and
the zero it accepted).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from .bridge import FrameError, SampleProcessor
from .protocol import (FLAG_CLAMPED, FLAG_SENSOR_1_FAULT, FLAG_SENSOR_2_FAULT, FLAG_TRIP_1,
                       FLAG_TRIP_2, FLAG_WATCHDOG)
from ..control.joint_sample import JointSample
from ..safety.layer import OK, SafetyLayer, WARN


class JointChannel:
    """Calibration + velocity estimate and the safety layer of one joint, with its counters."""

    def __init__(self, name: str, values: Mapping[str, Any], armed: bool = True):
        self.name = name
        self.values = values
        self.processor = SampleProcessor.from_values(values)
        self.safety = SafetyLayer(values, armed=armed)
        self.frames = 0
        self.dropped_frames = 0
        self.dropped_commands = 0
        self.last_error = ''
        self.device_flags = 0   # a serial device's flags of its newest sample frame
        self.device_counts = dict.fromkeys(
            ('device_watchdog_samples', 'device_trip_samples', 'device_clamp_samples'), 0)

    def process(self, row: Sequence[float] | None, why: str = '') -> JointSample | None:
        """
        Calibrate one device frame row; None (counted, ``last_error`` says why) if refused.

        ``row`` None: the message it came in could not be read (``why``).
        """
        try:
            if row is None:
                raise FrameError(why)
            sample = self.processor.process(row)
        except FrameError as exc:
            self.dropped_frames += 1
            self.last_error = f'dropped device frame: {exc}'
            return None
        self.frames += 1
        return sample

    def device_report(self, flags: int, ir1: float, ir2: float, now: float) -> bool:
        """
        Take the flags of a serial device's sample frame (protocol v2); True if a trip began.

        Outputs held off (its watchdog, a trip): the safety layer's monitor counts on no heating
        over that sample; a sensor fault: the readings (nan) are observed at once, zero heating.
        """
        trips = FLAG_TRIP_1 | FLAG_TRIP_2
        counts = self.device_counts
        counts['device_watchdog_samples'] += bool(flags & FLAG_WATCHDOG)
        counts['device_trip_samples'] += bool(flags & trips)
        counts['device_clamp_samples'] += bool(flags & FLAG_CLAMPED)
        began = bool(flags & trips and not self.device_flags & trips)
        self.device_flags = flags
        if flags & (FLAG_WATCHDOG | trips):
            self.safety.device_held_off()
        if flags & (FLAG_SENSOR_1_FAULT | FLAG_SENSOR_2_FAULT):
            self.safety.observe(ir1, ir2, now)
        return began

    def observe(self, sample: JointSample | None, now: float) -> None:
        """Give the safety layer this sample's readings at ``now`` [s]; None: not trusted."""
        if sample is None:
            self.safety.observe(math.nan, math.nan, now)
        else:
            self.safety.observe(sample.T1, sample.T2, now, sample.theta)

    def command(self, row: Sequence[float] | None, now: float, why: str = '') -> str | None:
        """
        Take this joint's ``pwm_cmd`` row at ``now`` [s]; return why it was refused, else None.

        ``row``: the :class:`~scp_ros.layouts.Duties` values in wire order (``to_array()``).

        ``row`` None: the message could not be read (``why``). A refused row gives the joint
        zero heating until its next accepted row.
        """
        error = why if row is None else self.safety.command(row, now)
        if error is not None:
            self.dropped_commands += 1
            self.last_error = error
            self.safety.command((0.0, 0.0), now)
        return error

    def restart_velocity(self) -> None:
        """Start the velocity filter anew (the device clock restarted)."""
        self.processor = SampleProcessor.from_values(self.values)

    def output(self, now: float, commit: bool = True) -> np.ndarray:
        """Return the duties the safety layer lets through now (``commit`` False: only look)."""
        return self.safety.output(now, commit)

    def status(self, newest_error: str = '') -> tuple[int, str, dict[str, Any]]:
        """
        Return (level, message, values) of this joint for /diagnostics.

        The message is what limits the output now, else the newest error (``newest_error`` if
        given: the bridge's own, which includes this joint's), else 'ok'.
        """
        s_level, s_message, counters = self.safety.status()
        level = max(int(s_level), WARN if (self.dropped_frames or self.dropped_commands) else OK)
        message = s_message if s_level != OK else newest_error or self.last_error or s_message
        values = {'frames': self.frames, 'dropped_frames': self.dropped_frames,
                  'dropped_commands': self.dropped_commands, 'safety': s_message,
                  'armed': self.safety.armed, 'latched': '; '.join(self.safety.latched()),
                  **{f'safety.{k}': c for k, c in counters.items()}}
        return level, message, values


class JointChannels:
    """
    Every joint's :class:`JointChannel`, in the order of ``joints``, and what spans them.

    ``joints`` is the params' ``joints`` (empty: one joint, the single-joint topics and texts);
    texts about one joint carry its name in front when there are several. ``frames``,
    ``dropped_frames`` and ``dropped_commands`` count messages (a message with any refused row is
    dropped; each joint counts its own rows).
    """

    def __init__(self, joints: Sequence[str], channels: Sequence[JointChannel]):
        self.joints = tuple(joints)
        self.members = list(channels)
        self.frames = 0
        self.dropped_frames = 0
        self.dropped_commands = 0

    def named(self, channel: JointChannel, text: str) -> str:
        """Return ``text`` with its joint's name in front when there are several joints."""
        return f'{channel.name}: {text}' if self.joints else text

    def process(self, rows: Sequence[Sequence[float]] | None,
                why: str = '') -> tuple[list[JointSample | None], list[str]]:
        """
        Calibrate a frame row per joint; return the samples (None: refused) and the errors.

        ``rows`` None: the message could not be read (``why``), every joint's row is refused.
        """
        samples = [ch.process(row, why) for ch, row in
                   zip(self.members, rows or [None] * len(self.members))]
        errors = [self.named(ch, ch.last_error) for ch, s in zip(self.members, samples)
                  if s is None]
        self.dropped_frames += bool(errors)
        self.frames += len(errors) < len(samples)
        return samples, errors

    def observe(self, samples: Sequence[JointSample | None], now: float) -> None:
        """Give each joint's safety layer its sample's readings (None: untrusted, zero)."""
        for ch, sample in zip(self.members, samples):
            ch.observe(sample, now)

    def command(self, rows: Sequence[Sequence[float]] | None, commanders: int, now: float,
                why: str = '') -> list[str]:
        """
        Take one ``pwm_cmd`` read as a row per joint, with ``commanders`` publishers; errors.

        ``rows`` None: the message could not be read (``why``): every joint zero heating.
        """
        errors = []
        for ch, row in zip(self.members, rows or [None] * len(self.members)):
            ch.safety.set_commanders(commanders, now)
            error = ch.command(row, now, why)
            if error is not None and rows is not None:
                errors.append(self.named(ch, error))
        if rows is None:
            errors.append(why + ': zero heating')
        self.dropped_commands += bool(errors)
        return errors

    def summary(self, newest_error: str = '', sent: Sequence | None = None
                ) -> tuple[int, str, dict[str, Any], list[tuple[JointChannel, int, str, dict]]]:
        """
        Return the bridge's level, message and values, and (channel, level, message, values).

        ``sent``: the duties last sent, a pair per joint. One joint: its values and message are
        the bridge's (as a single-joint bridge always reported) and no joint statuses. Several:
        the message counts, the worst joint's message named (else ``newest_error``), a status per
        joint in joint order.
        """
        sent = sent or [None] * len(self.members)
        joints = []
        for ch, duty in zip(self.members, sent):
            level, message, values = ch.status('' if self.joints else newest_error)
            joints.append((ch, level, message, {**values, 'duty_sent': duty}))
        worst = max(joints, key=lambda j: j[1])   # the first joint at the highest level
        level = max(worst[1], WARN if (self.dropped_frames or self.dropped_commands) else OK)
        values = {'frames': self.frames, 'dropped_frames': self.dropped_frames,
                  'dropped_commands': self.dropped_commands, 'duty_sent': sent}
        if not self.joints:
            return level, worst[2], {**values, **worst[3]}, []
        message = self.named(worst[0], worst[2]) if worst[1] > OK else newest_error or 'ok'
        return level, message, values, joints

    def set_commanders(self, count: int, now: float) -> None:
        """Tell every joint's safety layer how many publishers ``pwm_cmd`` has now."""
        for ch in self.members:
            ch.safety.set_commanders(count, now)

    def outputs(self, now: float, commit: bool = True) -> list[np.ndarray]:
        """Return every joint's duties its safety layer lets through now (False: only look)."""
        return [ch.output(now, commit) for ch in self.members]

    def at_sample_edge(self, now: float, lead: float = 1.0) -> bool:
        """Tell whether an output now would land at the edge of any joint's next sample."""
        return any(ch.safety.at_sample_edge(now, lead) for ch in self.members)

    def limits(self) -> tuple[tuple[str, ...], ...]:
        """Return what limits each joint's output after its last output."""
        return tuple(ch.safety.active for ch in self.members)

    def pop_messages(self) -> list[tuple[int, str]]:
        """Return every joint's safety messages since the last call, named, with levels."""
        return [(level, self.named(ch, text)) for ch in self.members
                for level, text in ch.safety.pop_messages()]

    def select(self, which: Sequence[int] | None) -> list[JointChannel]:
        """Return the channels at the indices ``which`` (None: every joint)."""
        return [self.members[k] for k in which] if which else self.members

    def reset(self, which: Sequence[int] | None, now: float) -> tuple[bool, str]:
        """Clear the latched trips of some joints (None: all); ok only if every one cleared."""
        results = [(ch, *ch.safety.reset(now)) for ch in self.select(which)]
        return (all(ok for _, ok, _ in results),
                '; '.join(self.named(ch, text) for ch, _, text in results))

    def arm(self, which: Sequence[int] | None, enabled: bool, now: float) -> str:
        """Arm (``enabled``) or disarm some joints (None: all); return what happened."""
        return '; '.join(self.named(ch, ch.safety.arm(enabled, now)) for ch in self.select(which))
