"""
The layouts of the graph's ``std_msgs/Float64MultiArray`` topics, field by field, with units.

One frozen dataclass per topic (:class:`DeviceSample`, :class:`Duties`, :class:`GroundTruth`,
:class:`ControllerState`): its fields in wire order are the array's elements, so a field has one
name, one unit and one index for every producer and consumer. ``to_array()`` gives the message
data, ``from_array()`` reads it back (its length checked, the error naming the topic and the
fields), ``values_of()`` checks the same and returns the floats alone (the hot path builds no
object per sample), ``columns()`` splits a table of recorded rows into named columns and
``field_table()`` lists the fields for the docs. Several joints in one message:
:func:`pack_rows` / :func:`unpack_rows`, or :func:`pack_values` / :func:`unpack_values` with rows
of field values.

:class:`Schedule` is the ``setpoint/schedule`` layout: a time-tagged stiffness or
temperature-offset schedule as a two-dimensional array, ``dim[0]`` the rows (label
``'samples'``), ``dim[1]`` the two columns, labelled ``'time_s,<quantity>'``; each row is
[absolute time on the node clock in s, value].
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import functools
import operator
from typing import ClassVar, Sequence

import numpy as np


class LayoutError(ValueError):
    """An array that does not have its topic's layout; the message names topic and fields."""


def _field(unit: str, doc: str):
    return field(metadata={'unit': unit, 'doc': doc})


class ArrayLayout:
    """A topic's array: one float per dataclass field, in field order (see the module doc)."""

    TOPIC: ClassVar[str] = ''

    @classmethod
    @functools.cache
    def names(cls) -> tuple[str, ...]:
        """Return the field names in wire order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    @functools.cache
    def _getter(cls) -> operator.attrgetter:
        """Return a getter of every field at once as a tuple, in wire order (for to_array)."""
        if len(cls.names()) < 2:   # attrgetter of one name returns the value, not a tuple
            raise TypeError(f'{cls.__name__}: a layout has two fields or more')
        return operator.attrgetter(*cls.names())

    @classmethod
    def field_table(cls) -> list[tuple[str, str, str]]:
        """Return ``(name, unit, meaning)`` per field, in wire order (for the docs)."""
        return [(f.name, f.metadata['unit'], f.metadata['doc']) for f in fields(cls)]

    @classmethod
    def describe(cls) -> str:
        """Return the layout as ``[name unit, ...]`` for error messages and docs."""
        return '[' + ', '.join(f'{n} {u}'.strip() for n, u, _ in cls.field_table()) + ']'

    @classmethod
    def from_array(cls, data: Sequence[float], topic: str = ''):
        """
        Read one message's data; a wrong length raises :class:`LayoutError`.

        ``topic`` names the topic in the error when the layout has more than one
        (``device/pwm``).
        """
        return cls(*cls.values_of(data, topic))

    @classmethod
    def values_of(cls, data: Sequence[float], topic: str = '') -> list[float]:
        """Return one message's data as floats in wire order, its length checked (from_array)."""
        values = list(map(float, data))
        if len(values) != len(cls.names()):
            raise LayoutError(f'{topic or cls.TOPIC} has {len(values)} values, expected '
                              f'{len(cls.names())}: {cls.describe()}')
        return values

    @classmethod
    def columns(cls, rows) -> dict[str, np.ndarray]:
        """Split recorded rows (one message per row) into ``{field name: column}``."""
        table = np.asarray(rows, dtype=float)
        if table.ndim != 2 or table.shape[1] != len(cls.names()):
            raise LayoutError(f'{cls.TOPIC} rows have shape {table.shape}, expected '
                              f'(n, {len(cls.names())}): {cls.describe()}')
        return {name: table[:, i] for i, name in enumerate(cls.names())}

    def to_array(self) -> list[float]:
        """Return the message data, fields in wire order."""
        return list(map(float, self._getter()(self)))


@dataclass(frozen=True)
class DeviceSample(ArrayLayout):
    """``device/sample``: one raw frame of the device (plant_sim or the rig's microcontroller)."""

    TOPIC: ClassVar[str] = 'device/sample'
    t: float = _field('s', 'sample time (device clock, ROS time on the topic backend)')
    encoder_counts: float = _field('counts', 'raw encoder position')
    ir_1: float = _field('degC', 'raw IR reading of bundle 1 (before calibration)')
    ir_2: float = _field('degC', 'raw IR reading of bundle 2 (before calibration)')


@dataclass(frozen=True)
class Duties(ArrayLayout):
    """``pwm_cmd`` (the controller's command) and ``device/pwm`` (after the safety layer)."""

    TOPIC: ClassVar[str] = 'pwm_cmd'
    duty_1: float = _field('', 'PWM duty of bundle 1 in [0, 1]')
    duty_2: float = _field('', 'PWM duty of bundle 2 in [0, 1]')


@dataclass(frozen=True)
class GroundTruth(ArrayLayout):
    """``sim/ground_truth``: the simulated plant's true state at a sample."""

    TOPIC: ClassVar[str] = 'sim/ground_truth'
    t: float = _field('s', 'sample time (same clock as device/sample)')
    theta: float = _field('rad', 'true joint angle')
    thetadot: float = _field('rad/s', 'true joint velocity')
    T1: float = _field('degC', 'true temperature of bundle 1')
    T2: float = _field('degC', 'true temperature of bundle 2')
    stiffness: float = _field('N m/rad', 'true joint stiffness')


@dataclass(frozen=True)
class ControllerState(ArrayLayout):
    """``controller/state``: what one controller step decided, one per ``pwm_cmd``."""

    TOPIC: ClassVar[str] = 'controller/state'
    t: float = _field('s', 'sample time of the step (joint_states stamp)')
    theta_ref: float = _field('rad', 'angle reference at the step (nan: zero heating)')
    T_sum_target: float = _field('degC', 'temperature-sum target above ambient')
    stiffness_cmd: float = _field('N m/rad', 'stiffness command (nan: none)')
    power_1: float = _field('W', 'heating power of bundle 1')
    power_2: float = _field('W', 'heating power of bundle 2')
    solve_time: float = _field('s', "QP solve time (wall clock; with DAQP's C route, DAQP's own "
                                    'timer of its solve)')
    status_code: float = _field('', '0 ok, 1 fallback, 2 zero heating (invalid input)')
    kappa: float = _field('N/(m degC)', 'stiffening the stiffness map uses')
    kappa_std: float = _field('N/(m degC)', 'standard deviation of its estimate (inf: no fit)')
    kappa_excited: float = _field('', '1 when the data excite the kappa estimate')
    predicting: float = _field('', '1 when scalar angle setpoints are extrapolated')


ARRAY_LAYOUTS = (DeviceSample, Duties, GroundTruth, ControllerState)

# Several joints in one message: rows of one layout, one per joint (module doc of pack_rows).
JOINTS_LABEL = 'joints:'
FIELDS_LABEL = 'fields'


def pack_rows(rows: Sequence[ArrayLayout], joints: Sequence[str]) -> tuple[list, list[float]]:
    """Return ``(dims, data)`` of one message carrying a row per joint (:func:`pack_values`)."""
    return pack_values([row.to_array() for row in rows], joints)


def pack_values(rows: Sequence[Sequence[float]], joints: Sequence[str]
                ) -> tuple[list, list[float]]:
    """
    Return ``(dims, data)`` of one message carrying a row of field values per joint.

    With ``joints`` empty (a single joint, today's topics) the message is that joint's layout
    alone: no dimensions, the fields as data. Otherwise ``dims`` is ``[('joints:elbow,wrist', N,
    N k), ('fields', k, k)]`` and ``data`` the rows one after the other (row-major, k fields per
    joint in the order of ``joints``); ``dims`` entries are ``(label, size, stride)``. A row is
    its layout's fields in wire order (``to_array()``); every row must have the same length.
    """
    if not joints:
        if len(rows) != 1:
            raise LayoutError(f'a single-joint message carries one row, got {len(rows)}')
        return [], list(map(float, rows[0]))
    if len(rows) != len(joints):
        raise LayoutError(f'{len(rows)} rows for the {len(joints)} joints {list(joints)}')
    k = len(rows[0])
    if any(len(row) != k for row in rows):
        raise LayoutError(f'rows of {[len(row) for row in rows]} values: one layout per message')
    data = [float(x) for row in rows for x in row]
    return [(JOINTS_LABEL + ','.join(joints), len(joints), len(joints) * k),
            (FIELDS_LABEL, k, k)], data


def unpack_rows(layout: type, dims: Sequence[tuple[str, int, int]], data: Sequence[float],
                joints: Sequence[str], topic: str = '') -> list:
    """Read a message of :func:`pack_rows`: one ``layout`` per joint (:func:`unpack_values`)."""
    return [layout(*row) for row in unpack_values(layout, dims, data, joints, topic)]


def unpack_values(layout: type, dims: Sequence[tuple[str, int, int]], data: Sequence[float],
                  joints: Sequence[str], topic: str = '') -> list[list[float]]:
    """
    Read a message of :func:`pack_rows`: one row of ``layout``'s field values per joint.

    The rows are in the order of ``joints``, each its fields in wire order as floats. The
    message's joint list must be ``joints`` exactly (a graph whose nodes serve other joints is a
    configuration error, named); every size and stride is checked.
    """
    name = topic or layout.TOPIC
    k = len(layout.names())
    if not joints:
        if dims:
            raise LayoutError(f'{name}: a multi-joint message ({dims[0][0]}) on a single-joint '
                              'graph; set joints in the params file')
        return [layout.values_of(data, name)]
    expected = JOINTS_LABEL + ','.join(joints)
    if not dims:
        raise LayoutError(f'{name}: a single-joint message on a graph of the joints '
                          f'{list(joints)} ({expected!r} expected)')
    if len(dims) != 2 or dims[0][0] != expected or dims[1][0] != FIELDS_LABEL:
        raise LayoutError(f'{name}: dimensions {[d[0] for d in dims]}, expected '
                          f'[{expected!r}, {FIELDS_LABEL!r}]')
    n = len(joints)
    if tuple(dims[0][1:]) != (n, n * k) or tuple(dims[1][1:]) != (k, k) or len(data) != n * k:
        raise LayoutError(f'{name}: sizes {[d[1:] for d in dims]} with {len(data)} values, '
                          f'expected {n} joints x {k} fields: {layout.describe()}')
    values = list(map(float, data))
    return [values[i * k:(i + 1) * k] for i in range(n)]


# std_msgs/UInt64: how many sim/ground_truth messages the recorder has written (every 10th),
# so a lockstep plant_sim can hold instead of outrunning the recording (sim.recorder_lag)
RECORDER_PROGRESS_TOPIC = 'recorder/progress'


def time_series(times, values, what: str) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``times`` [s] and ``values`` as arrays, checked as a setpoint series must be.

    Non-empty, one value per time, everything finite, times strictly increasing; otherwise a
    :class:`LayoutError` (a ValueError) naming ``what``. Trajectories and schedules use it.
    """
    t = np.asarray(times, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.ndim != 1 or v.shape != t.shape or t.size == 0:
        raise LayoutError(f'{what}: times ({t.shape}) and values ({v.shape}) must be non-empty '
                          '1-D sequences of equal length (at least one point)')
    if not np.all(np.isfinite(t)):
        raise LayoutError(f'{what}: non-finite times (times must be finite)')
    if np.any(np.diff(t) <= 0.0):
        raise LayoutError(f'{what}: times must be strictly increasing')
    if not np.all(np.isfinite(v)):
        raise LayoutError(f'{what}: non-finite values')
    return t, v


# setpoint/schedule: the kinds of schedule and the label of their value column
SCHEDULE_TOPIC = 'setpoint/schedule'
SCHEDULE_ROWS_LABEL = 'samples'
SCHEDULE_QUANTITIES = {'stiffness': 'stiffness_Nm_per_rad',
                       'temperature_offset': 'temperature_offset_degC'}


def _label(kind: str) -> str:
    return f'time_s,{SCHEDULE_QUANTITIES[kind]}'


@dataclass(frozen=True, eq=False)   # arrays: compare times and values explicitly
class Schedule:
    """
    A time-tagged stiffness [N m/rad] or temperature-offset (T_s) [degC] schedule.

    ``times`` are absolute [s] on the node clock (sim time with use_sim_time), strictly
    increasing; ``values`` the quantity at those times. Checked on construction: finite, times
    increasing, a stiffness positive.
    """

    kind: str
    times: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        if self.kind not in SCHEDULE_QUANTITIES:
            raise LayoutError(f"{SCHEDULE_TOPIC}: unknown kind '{self.kind}' (one of "
                              f"{', '.join(SCHEDULE_QUANTITIES)})")
        label = _label(self.kind)
        times, values = time_series(self.times, self.values, f'{SCHEDULE_TOPIC} ({label})')
        object.__setattr__(self, 'times', times)
        object.__setattr__(self, 'values', values)
        if self.kind == 'stiffness' and not np.all(values > 0.0):
            raise LayoutError(f'{SCHEDULE_TOPIC} ({label}): stiffness must be positive '
                              f'[N m/rad], got {float(np.min(values))!r}')

    def at(self, t: float) -> float:
        """Return the scheduled value at ``t`` [s]: linear between rows, held at the ends."""
        return float(np.interp(t, self.times, self.values))

    def dims(self) -> list[tuple[str, int, int]]:
        """Return the array's ``(label, size, stride)`` per dimension, row-major."""
        n = int(self.times.size)
        return [(SCHEDULE_ROWS_LABEL, n, 2 * n), (_label(self.kind), 2, 2)]

    def to_array(self) -> list[float]:
        """Return the data: rows ``[time_s, value]``, row after row."""
        return [float(x) for row in zip(self.times, self.values) for x in row]

    @classmethod
    def from_array(cls, dims: Sequence[tuple[str, int, int]], data: Sequence[float],
                   data_offset: int = 0) -> 'Schedule':
        """Read a ``setpoint/schedule`` array; anything off its layout raises LayoutError."""
        labels = {_label(k): k for k in SCHEDULE_QUANTITIES}
        expected = (f"dim[0] '{SCHEDULE_ROWS_LABEL}' (rows), dim[1] one of "
                    f"{', '.join(repr(x) for x in labels)} (size 2)")
        if len(dims) != 2:
            raise LayoutError(f'{SCHEDULE_TOPIC}: {len(dims)} dimensions, expected {expected}')
        (rows_label, rows, rows_stride), (cols_label, cols, cols_stride) = dims
        if rows_label != SCHEDULE_ROWS_LABEL or cols_label not in labels or cols != 2:
            raise LayoutError(f"{SCHEDULE_TOPIC}: dimensions '{rows_label}' x '{cols_label}' "
                              f'(size {cols}), expected {expected}')
        if data_offset != 0 or rows_stride != 2 * rows or cols_stride != 2:
            raise LayoutError(f'{SCHEDULE_TOPIC}: strides ({rows_stride}, {cols_stride}) and '
                              f'data_offset {data_offset}, expected ({2 * rows}, 2) and 0')
        if len(data) != 2 * rows:
            raise LayoutError(f'{SCHEDULE_TOPIC}: {len(data)} values for {rows} rows of 2')
        table = np.asarray(data, dtype=float).reshape(rows, 2)
        return cls(labels[cols_label], table[:, 0], table[:, 1])
