r"""
SCP serial protocol, version 2 (see docs/hardware.md): frames, checksum, streaming parser.

Every frame is one ASCII line ``$<type>,<fields...>*<crc>\n``; ``crc`` is CRC-16/CCITT-FALSE
(poly 0x1021, init 0xFFFF, as ``binascii.crc_hqx(body, 0xFFFF)``) over the bytes between ``$``
and ``*``, as four upper-case hex digits. ``\r`` before ``\n`` is ignored.

=====  =========  ==========================================================================
type   direction  fields
=====  =========  ==========================================================================
``S``  device->   sample: ``seq`` (0..65535, wraps), ``t_ms`` (device clock, 0..2^32-1),
       host       ``counts`` (signed encoder counts), ``ir1``, ``ir2`` (centi-degC, signed),
                  ``flags`` (bit 0 outputs off by the device watchdog, bit 1/2 sensor 1/2
                  fault, bit 3/4 latched over-temperature trip of bundle 1/2, bit 5 a duty
                  was clamped to the ceiling since the last sample)
``D``  host->     duty: ``seq`` (0..65535, wraps), ``d1``, ``d2`` (0..10000 = duty 0..1)
       device
``H``  host->     hello: ``version`` (protocol version the host speaks)
       device
``V``  device->   version: ``version``, ``name`` (no ``,*$``), ``period_us`` (sample period),
       host       ``timeout_ms`` (device watchdog), ``pwm_bits``, ``trip`` (over-temperature
                  trip, centi-degC), ``ceiling`` (duty ceiling in force, 0..10000),
                  ``ceiling_max`` (its compile-time maximum). A ``V`` of another version
                  decodes as :class:`ForeignVersionFrame` (version and name only).
``C``  host->     duty ceiling: ``ceiling`` (0..10000); accepted once per connection, answered
       device     by ``V``
``R``  host->     reset over-temperature trips: ``mask`` (1, 2, 3 = bundle 1, 2, both)
       device
=====  =========  ==========================================================================

The parser never raises: it counts every bad frame by reason and passes the valid frames
between bad ones.
"""
from __future__ import annotations

import binascii
from dataclasses import dataclass
import math

from ..layouts import DeviceSample

PROTOCOL_VERSION = 2
DUTY_SCALE = 10000  # duty 1.0 on the wire
TEMPERATURE_SCALE = 100  # centi-degC on the wire
MAX_FRAME = 96  # bytes between '$' and '\n'; longer is corruption
SEQ_MODULUS = 1 << 16

FLAG_WATCHDOG = 1  # device turned its outputs off: no valid duty frame within its timeout
FLAG_SENSOR_1_FAULT = 2
FLAG_SENSOR_2_FAULT = 4
FLAG_TRIP_1 = 8  # latched over-temperature trip of bundle 1 (device outputs off)
FLAG_TRIP_2 = 16
FLAG_CLAMPED = 32  # the device clamped a duty to its ceiling since the last sample


@dataclass(frozen=True)
class SampleFrame:
    """One DAQ sample from the device; temperatures in degC (nan when the sensor flags a fault)."""

    seq: int
    t_ms: int
    counts: int
    ir1: float
    ir2: float
    flags: int = 0

    @property
    def t(self) -> float:
        return self.t_ms / 1000.0

    def as_list(self) -> list[float]:
        """Return the frame as on ``device/sample`` (:class:`~scp_ros.layouts.DeviceSample`)."""
        return DeviceSample(t=self.t, encoder_counts=float(self.counts), ir_1=self.ir1,
                            ir_2=self.ir2).to_array()


@dataclass(frozen=True)
class DutyFrame:
    seq: int
    d1: float
    d2: float


@dataclass(frozen=True)
class HelloFrame:
    version: int


@dataclass(frozen=True)
class VersionFrame:
    """The device's identity and protections: trip limit in degC, duty ceilings in [0, 1]."""

    version: int
    name: str
    period_us: int
    timeout_ms: int
    pwm_bits: int
    trip_c: float
    ceiling: float
    ceiling_max: float


@dataclass(frozen=True)
class ForeignVersionFrame:
    """A version frame of another protocol version: only its version and name are read."""

    version: int
    name: str


@dataclass(frozen=True)
class CeilingFrame:
    ceiling: float


@dataclass(frozen=True)
class ResetFrame:
    mask: int


Frame = (
    SampleFrame
    | DutyFrame
    | HelloFrame
    | VersionFrame
    | ForeignVersionFrame
    | CeilingFrame
    | ResetFrame
)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


def _wrap(body: str) -> bytes:
    raw = body.encode('ascii')
    return b'$' + raw + b'*' + f'{crc16(raw):04X}'.encode('ascii') + b'\n'


def _check_int(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f'{name} = {value!r} must be an integer in [{lo}, {hi}]')
    return value


def duty_to_wire(duty: float) -> int:
    if not (isinstance(duty, (int, float)) and math.isfinite(duty) and 0.0 <= duty <= 1.0):
        raise ValueError(f'duty {duty!r} must be a finite number in [0, 1]')
    return int(round(duty * DUTY_SCALE))


def temperature_to_wire(value: float) -> int:
    if not math.isfinite(value):
        raise ValueError(
            f'temperature {value!r} is not finite (set the sensor fault flag instead)'
        )
    return int(round(value * TEMPERATURE_SCALE))


def encode_sample(
    seq: int, t_ms: int, counts: int, ir1: float, ir2: float, flags: int = 0
) -> bytes:
    """Sample frame; a non-finite temperature is sent as 0 with its sensor fault flag set."""
    if not math.isfinite(ir1):
        ir1, flags = 0.0, flags | FLAG_SENSOR_1_FAULT
    if not math.isfinite(ir2):
        ir2, flags = 0.0, flags | FLAG_SENSOR_2_FAULT
    return _wrap(
        f'S,{_check_int("seq", seq, 0, SEQ_MODULUS - 1)},{_check_int("t_ms", t_ms, 0, 2**32 - 1)},'
        f'{_check_int("counts", counts, -2**31, 2**31 - 1)},{temperature_to_wire(ir1)},'
        f'{temperature_to_wire(ir2)},{_check_int("flags", flags, 0, 255)}'
    )


def encode_duty(seq: int, d1: float, d2: float) -> bytes:
    return _wrap(
        f'D,{_check_int("seq", seq, 0, SEQ_MODULUS - 1)},{duty_to_wire(d1)},{duty_to_wire(d2)}'
    )


def encode_hello(version: int = PROTOCOL_VERSION) -> bytes:
    return _wrap(f'H,{_check_int("version", version, 0, 65535)}')


def encode_version(name: str, period_us: int, timeout_ms: int, pwm_bits: int, trip_c: float,
                   ceiling: float, ceiling_max: float, version: int = PROTOCOL_VERSION) -> bytes:
    """Version frame; ``trip_c`` in degC, ``ceiling`` and ``ceiling_max`` as duties in [0, 1]."""
    if not name or any(c in name for c in ',*$\r\n') or not name.isascii():
        raise ValueError(
            f'device name {name!r} must be non-empty ASCII without , * $ or line breaks'
        )
    return _wrap(
        f'V,{_check_int("version", version, 0, 65535)},{name},'
        f'{_check_int("period_us", period_us, 1, 2**32 - 1)},'
        f'{_check_int("timeout_ms", timeout_ms, 1, 65535)},'
        f'{_check_int("pwm_bits", pwm_bits, 0, 32)},'
        f'{_check_int("trip", temperature_to_wire(trip_c), -2**31, 2**31 - 1)},'
        f'{duty_to_wire(ceiling)},{duty_to_wire(ceiling_max)}'
    )


def encode_ceiling(ceiling: float) -> bytes:
    """Duty ceiling frame (a duty in [0, 1])."""
    return _wrap(f'C,{duty_to_wire(ceiling)}')


def encode_reset(mask: int) -> bytes:
    """Reset the latched over-temperature trips of the bundles in ``mask`` (1, 2 or 3)."""
    return _wrap(f'R,{_check_int("mask", mask, 1, 3)}')


def encode(frame: Frame) -> bytes:
    if isinstance(frame, SampleFrame):
        return encode_sample(
            frame.seq, frame.t_ms, frame.counts, frame.ir1, frame.ir2, frame.flags
        )
    if isinstance(frame, DutyFrame):
        return encode_duty(frame.seq, frame.d1, frame.d2)
    if isinstance(frame, HelloFrame):
        return encode_hello(frame.version)
    if isinstance(frame, VersionFrame):
        return encode_version(
            frame.name,
            frame.period_us,
            frame.timeout_ms,
            frame.pwm_bits,
            frame.trip_c,
            frame.ceiling,
            frame.ceiling_max,
            frame.version,
        )
    if isinstance(frame, CeilingFrame):
        return encode_ceiling(frame.ceiling)
    if isinstance(frame, ResetFrame):
        return encode_reset(frame.mask)
    raise TypeError(
        f'{type(frame).__name__} is received only, never encoded '
        '(it has no fields beyond its name)'
    )


def _ints(fields: list[str], ranges: list[tuple[int, int]]) -> list[int] | None:
    """Decimal integers within their ranges, or None (no signs other than a leading '-')."""
    out = []
    for text, (lo, hi) in zip(fields, ranges):
        digits = text[1:] if text.startswith('-') else text
        if not digits or not digits.isdigit() or not digits.isascii() or len(digits) > 10:
            return None
        value = int(text)
        if not lo <= value <= hi:
            return None
        out.append(value)
    return out


def decode_body(body: bytes) -> Frame | None:
    """Return the frame in a checksum-verified body (between '$' and '*'), or None if malformed."""
    try:
        text = body.decode('ascii')
    except UnicodeDecodeError:
        return None
    kind, *fields = text.split(',')
    if kind == 'S' and len(fields) == 6:
        v = _ints(fields, [(0, SEQ_MODULUS - 1), (0, 2**32 - 1), (-2**31, 2**31 - 1),
                           (-2**31, 2**31 - 1), (-2**31, 2**31 - 1), (0, 255)])
        if v is None:
            return None
        seq, t_ms, counts, ir1, ir2, flags = v
        T1 = math.nan if flags & FLAG_SENSOR_1_FAULT else ir1 / TEMPERATURE_SCALE
        T2 = math.nan if flags & FLAG_SENSOR_2_FAULT else ir2 / TEMPERATURE_SCALE
        return SampleFrame(seq, t_ms, counts, T1, T2, flags)
    if kind == 'D' and len(fields) == 3:
        v = _ints(fields, [(0, SEQ_MODULUS - 1), (0, DUTY_SCALE), (0, DUTY_SCALE)])
        return None if v is None else DutyFrame(v[0], v[1] / DUTY_SCALE, v[2] / DUTY_SCALE)
    if kind == 'H' and len(fields) == 1:
        v = _ints(fields, [(0, 65535)])
        return None if v is None else HelloFrame(v[0])
    if kind == 'V' and len(fields) >= 2:
        version, name, *rest = fields
        known = _ints([version], [(0, 65535)])
        if known is None or not name:
            return None
        if known[0] != PROTOCOL_VERSION:
            return ForeignVersionFrame(known[0], name)
        v = _ints(rest, [(1, 2**32 - 1), (1, 65535), (0, 32), (-2**31, 2**31 - 1), (0, DUTY_SCALE),
                         (0, DUTY_SCALE)]) if len(rest) == 6 else None
        if v is None:
            return None
        return VersionFrame(
            known[0],
            name,
            v[0],
            v[1],
            v[2],
            v[3] / TEMPERATURE_SCALE,
            v[4] / DUTY_SCALE,
            v[5] / DUTY_SCALE,
        )
    if kind == 'C' and len(fields) == 1:
        v = _ints(fields, [(0, DUTY_SCALE)])
        return None if v is None else CeilingFrame(v[0] / DUTY_SCALE)
    if kind == 'R' and len(fields) == 1:
        v = _ints(fields, [(1, 3)])
        return None if v is None else ResetFrame(v[0])
    return None


BAD_REASONS = ('bad_checksum', 'malformed', 'truncated', 'duplicate', 'out_of_order')


RESYNC_AFTER = 3


class FrameParser:
    """
    Streaming parser: ``feed(bytes) -> frames``; never raises, counts every bad frame.

    Sequence numbers are checked per frame type (``S`` and ``D``): a repeat of the last number is a
    duplicate, a number behind it (modulo 2^16, within half the range) is out of order; both are
    dropped. A jump ahead is accepted and the skipped numbers are counted as ``lost``. A ``V``
    frame of any version (the device (re)started), an ``H`` frame (the host (re)connected) and
    :meth:`reset_sequence` restart the check, and so do ``RESYNC_AFTER`` out-of-order frames in a
    row (a device that restarted silently; counted as ``resyncs``).
    """

    def __init__(self) -> None:
        self.counters = {'frames': 0, **dict.fromkeys(BAD_REASONS, 0), 'lost': 0, 'resyncs': 0,
                         'noise_bytes': 0}
        self._behind: dict[str, int] = {}
        self._buf = bytearray()
        self._in_frame = False
        self._last_seq: dict[str, int] = {}

    @property
    def bad_frames(self) -> int:
        return sum(self.counters[r] for r in BAD_REASONS)

    def reset_sequence(self) -> None:
        self._last_seq.clear()
        self._behind.clear()

    def reset(self) -> None:
        """Forget any partial frame and the sequence history (e.g. after a reconnect)."""
        self._buf.clear()
        self._in_frame = False
        self.reset_sequence()

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        for byte in bytes(data):
            if byte == 0x24:  # '$'
                if self._in_frame:
                    self.counters['truncated'] += 1
                self._buf.clear()
                self._in_frame = True
            elif not self._in_frame:
                if byte not in (0x0A, 0x0D):
                    self.counters['noise_bytes'] += 1
            elif byte == 0x0A:  # '\n'
                self._in_frame = False
                frame = self._finish(bytes(self._buf))
                self._buf.clear()
                if frame is not None:
                    frames.append(frame)
            elif byte == 0x0D:
                continue
            else:
                self._buf.append(byte)
                if len(self._buf) > MAX_FRAME:
                    self.counters['malformed'] += 1
                    self._buf.clear()
                    self._in_frame = False
        return frames

    def _finish(self, line: bytes) -> Frame | None:
        star = line.rfind(b'*')
        if star < 0 or len(line) - star - 1 < 4:
            self.counters['truncated'] += 1
            return None
        body, crc_text = line[:star], line[star + 1:]
        if len(crc_text) != 4 or not all(c in b'0123456789ABCDEF' for c in crc_text) \
                or int(crc_text, 16) != crc16(body):
            self.counters['bad_checksum'] += 1
            return None
        frame = decode_body(body)
        if frame is None:
            self.counters['malformed'] += 1
            return None
        if isinstance(frame, (VersionFrame, ForeignVersionFrame, HelloFrame)):
            self.reset_sequence()
        elif isinstance(frame, (SampleFrame, DutyFrame)):
            kind = 'S' if isinstance(frame, SampleFrame) else 'D'
            last = self._last_seq.get(kind)
            if last is not None:
                ahead = (frame.seq - last) % SEQ_MODULUS
                if ahead == 0:
                    self.counters['duplicate'] += 1
                    return None
                if ahead > SEQ_MODULUS // 2:
                    self._behind[kind] = self._behind.get(kind, 0) + 1
                    if self._behind[kind] < RESYNC_AFTER:
                        self.counters['out_of_order'] += 1
                        return None
                    self.counters['resyncs'] += 1
                else:
                    self.counters['lost'] += ahead - 1
            self._behind[kind] = 0
            self._last_seq[kind] = frame.seq
        self.counters['frames'] += 1
        return frame
