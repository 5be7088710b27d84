"""
Host side of the serial link (pyserial).

Connect with a hello/version check (and the duty ceiling, if configured), read sample frames, write
duty and reset frames, survive unplug/replug.

The link is polled, never blocks longer than asked, and never raises for I/O trouble: a port
that fails closes, the state becomes ``'disconnected'``, an event says why, and it is reopened
every ``serial.reconnect_period`` s. While not ``'connected'`` :meth:`write_duty` sends
nothing and returns False; the caller treats that as zero heating (the device's own watchdog
turns the outputs off) and reports the state.

A version frame while connected is a device reboot (an AVR watchdog reset boots and announces
itself): an event starting 'device rebooted', counted in ``reboots``. :meth:`read_frames`
returns the frames before the reboot together with that event and holds back the ones after it
for the next call, so the caller can re-sync its clock offset in between.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping

import serial

from . import protocol
from ..config.spec import defaults_of, Spec

SERIAL = [
    Spec('serial.port', str, '/dev/ttyACM0',
         'serial port of the device (a path, or a pyserial URL)'),
    Spec('serial.baud', int, 115200, 'baud rate (ignored by USB CDC and ptys)', 'Bd',
         300, 4_000_000),
    Spec('serial.reconnect_period', float, 1.0, 'time between attempts to (re)open the port', 's',
         0.01, 600.0),
    Spec('serial.hello_timeout', float, 3.0, 'wait this long for the version answer after opening '
         '(Arduino boards reset on open and boot for about 2 s)', 's', 0.01, 60.0),
    Spec('serial.hello_period', float, 0.5, 'repeat the hello this often until answered', 's',
         0.01, 60.0),
    Spec('serial.write_timeout', float, 0.5, 'a write blocked this long means the device stopped '
         'reading: treated as unplugged (pyserial also reports a write as timed out when the '
         'process was descheduled that long, so not too small on a busy machine)',
         's', 0.01, 60.0),
    Spec('serial.stale_timeout', float, 1.0, 'connected but no valid frame for this long -> '
         'treated as unplugged: close and reconnect', 's', 0.01, 600.0),
    Spec('serial.duty_ceiling', float, -1.0, 'duty ceiling sent to the device with a C frame '
         'after each handshake and confirmed from its answer (the device never goes above its '
         "compile-time maximum); -1: keep the device's own default", '', -1.0, 1.0),
]

DISCONNECTED, HANDSHAKE, CONNECTED = 'disconnected', 'handshake', 'connected'


class SerialLink:
    """One device on one serial port; call :meth:`read_frames` at least once per sample."""

    def __init__(self, values: Mapping[str, Any], clock: Callable[[], float] = time.monotonic,
                 open_port: Callable[..., serial.SerialBase] = serial.serial_for_url):
        v = {**defaults_of(SERIAL), **values}
        self.port_name: str = v['serial.port']
        self.baud: int = v['serial.baud']
        self.reconnect_period: float = v['serial.reconnect_period']
        self.hello_timeout: float = v['serial.hello_timeout']
        self.hello_period: float = v['serial.hello_period']
        self.stale_timeout: float = v['serial.stale_timeout']
        self.write_timeout: float = v['serial.write_timeout']
        ceiling = v['serial.duty_ceiling']
        if ceiling != -1.0 and not 0.0 <= ceiling <= 1.0:
            raise ValueError(
                f"serial.duty_ceiling = {ceiling!r}: -1 (the device's own) or a duty in [0, 1]"
            )
        self.duty_ceiling: float | None = None if ceiling == -1.0 else ceiling
        self.clock = clock
        self.open_port = open_port
        self.parser = protocol.FrameParser()
        self.state = DISCONNECTED
        self.device: protocol.VersionFrame | None = None
        self.counters = {
            'connects': 0,
            'disconnects': 0,
            'open_failures': 0,
            'handshake_failures': 0,
            'duty_frames_sent': 0,
            'samples_received': 0,
            'samples_before_hello': 0,
            'ceiling_frames_sent': 0,
            'reset_frames_sent': 0,
            'reboots': 0,
        }
        self._held: list[protocol.SampleFrame] = []   # frames after a reboot, for the next call
        self._port: serial.SerialBase | None = None
        self._events: list[str] = []
        self._next_attempt = -float('inf')
        self._t_open = 0.0
        self._t_hello = 0.0
        self._t_frame = 0.0
        self._seq = 0
        self._last_error = ''
        self._ceiling_sent = False  # a C frame went out since the last hello
        self._asked = 0  # H and C frames sent whose version answer has not arrived
        self._t_asked = -float('inf')

    # -- public ---------------------------------------------------------------------------
    @property
    def dropped_frames(self) -> int:
        """Frames lost or refused: bad frames of every kind plus sequence gaps."""
        return self.parser.bad_frames + self.parser.counters['lost']

    def all_counters(self) -> dict[str, int]:
        """Link and parser counters in one dict (for diagnostics)."""
        return {**self.counters, **{f'frames_{k}': n for k, n in self.parser.counters.items()},
                'dropped_frames': self.dropped_frames}

    @property
    def device_trip_limit(self) -> float | None:
        """Return the device's own over-temperature trip in degC (None before a handshake)."""
        return self.device.trip_c if self.device else None

    @property
    def device_ceiling(self) -> float | None:
        """
        Return the duty ceiling in force on the device, as it last reported it.

        None before a handshake.
        """
        return self.device.ceiling if self.device else None

    def pop_events(self) -> list[str]:
        """State changes and errors since the last call (connected, disconnected: why, ...)."""
        out, self._events = self._events, []
        return out

    def read_frames(self, timeout: float = 0.0) -> list[protocol.SampleFrame]:
        """
        Return the sample frames received since the last call.

        Waits up to ``timeout`` s for the first one when connected. Also drives connecting, the
        handshake and stale detection.
        """
        now = self.clock()
        if self.state == DISCONNECTED:
            if now < self._next_attempt:
                return []
            self._open(now)
            if self.state == DISCONNECTED:
                return []
        out, self._held = self._held, []
        if out:
            return out
        rebooted = False
        deadline = now + max(timeout, 0.0)
        while True:
            data = self._read(max(deadline - self.clock(), 0.0) if timeout > 0.0 else 0.0)
            if data is None:
                return out
            now = self.clock()
            for frame in self.parser.feed(data):
                self._t_frame = now
                if isinstance(frame, (protocol.VersionFrame, protocol.ForeignVersionFrame)):
                    if self._on_version(frame, now):
                        rebooted = True
                    if self.state == DISCONNECTED:
                        return out
                elif isinstance(frame, protocol.SampleFrame):
                    if self.state == CONNECTED:
                        self.counters['samples_received'] += 1
                        (self._held if rebooted else out).append(frame)
                    else:
                        self.counters['samples_before_hello'] += 1
            if out or rebooted or timeout <= 0.0 or self.clock() >= deadline:
                break
        self._check_timeouts(self.clock())
        return out

    def write_duty(self, d1: float, d2: float) -> bool:
        """
        Send one duty frame; False (nothing sent) unless connected.

        ValueError for duties outside [0, 1] or non-finite (the caller's safety layer must never
        produce those).
        """
        frame = protocol.encode_duty(self._seq, d1, d2)
        if self.state != CONNECTED:
            return False
        if not self._write(frame):
            return False
        self._seq = (self._seq + 1) % protocol.SEQ_MODULUS
        self.counters['duty_frames_sent'] += 1
        return True

    def send_reset(self, mask: int) -> bool:
        """
        Ask the device to clear its latched over-temperature trips of the bundles in ``mask``.

        ``mask`` is 1, 2 or 3; the device refuses while a cause persists, and the sample flags show
        the result. False (nothing sent) unless connected; ValueError for another mask.
        """
        frame = protocol.encode_reset(mask)
        if self.state != CONNECTED or not self._write(frame):
            return False
        self.counters['reset_frames_sent'] += 1
        return True

    def close(self) -> None:
        """Close the port for good (the caller is shutting down; send zero duty first)."""
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
        self._port = None
        self.state = DISCONNECTED

    # -- internals ------------------------------------------------------------------------
    def _open(self, now: float) -> None:
        try:
            port = self.open_port(self.port_name, baudrate=self.baud, timeout=0,
                                  write_timeout=self.write_timeout)
            port.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.counters['open_failures'] += 1
            text = f'cannot open {self.port_name}: {exc}'
            if text != self._last_error:  # one event per kind of failure, not one per attempt
                self._events.append(text)
                self._last_error = text
            self._next_attempt = now + self.reconnect_period
            return
        self._port = port
        self.parser.reset()
        self.device = None
        self._asked = 0
        self.state = HANDSHAKE
        self._t_open = now
        self._send_hello(now)

    def _send_hello(self, now: float) -> None:
        self._t_hello = now
        self._ceiling_sent = False
        if self._write(protocol.encode_hello()):
            self._asked_for_version(now)

    def _send_ceiling(self, now: float) -> None:
        self._ceiling_sent = True
        if self._write(protocol.encode_ceiling(self.duty_ceiling)):
            self.counters['ceiling_frames_sent'] += 1
            self._asked_for_version(now)

    def _asked_for_version(self, now: float) -> None:
        self._asked += 1
        self._t_asked = now

    def _answered(self, now: float) -> bool:
        """
        Tell whether a version frame arriving now answers one of our H or C frames.

        Answers come within milliseconds; one outstanding longer than the hello timeout was lost.
        """
        if self._asked > 0 and now - self._t_asked > self.hello_timeout:
            self._asked = 0
        if self._asked == 0:
            return False
        self._asked -= 1
        return True

    def _expected_ceiling(self, frame: protocol.VersionFrame) -> int:
        """Return the ceiling (wire units) the device must report once it took ours."""
        return min(
            protocol.duty_to_wire(self.duty_ceiling), protocol.duty_to_wire(frame.ceiling_max)
        )

    def _on_version(
        self, frame: protocol.VersionFrame | protocol.ForeignVersionFrame, now: float
    ) -> bool:
        """
        Handshake, refusal of unknown versions, and reboot detection.

        True if ``frame`` tells that the connected device rebooted.
        """
        answered = self._answered(now)
        if (
            isinstance(frame, protocol.ForeignVersionFrame)
            or frame.version != protocol.PROTOCOL_VERSION
        ):
            self.counters['handshake_failures'] += 1
            self._drop(now, f'{self.port_name}: device {frame.name!r} speaks protocol version '
                            f'{frame.version}, this host speaks {protocol.PROTOCOL_VERSION} only')
            return False
        if self.state == CONNECTED:
            if answered:
                self.device = frame
                return False
            self._on_unasked_version(frame)
            return True
        self.device = frame
        if (self.duty_ceiling is not None
                and protocol.duty_to_wire(frame.ceiling) != self._expected_ceiling(frame)):
            if not self._ceiling_sent:
                self._send_ceiling(now)
            # a hello's answer or a stale one: wait for the answer to our C (or time out)
            return False
        self.state = CONNECTED
        self.counters['connects'] += 1
        self._last_error = ''
        note = ''
        if (self.duty_ceiling is not None
                and protocol.duty_to_wire(self.duty_ceiling) > self._expected_ceiling(frame)):
            note = (f" (serial.duty_ceiling {self.duty_ceiling:g} is above the device's maximum: "
                    f'{frame.ceiling:g} in force)')
        self._events.append(
            f'connected to {self.port_name}: device {frame.name!r}, protocol v{frame.version}, '
            f'sample period {frame.period_us} us, device watchdog {frame.timeout_ms} ms, '
            f'{frame.pwm_bits}-bit PWM, device over-temperature trip {frame.trip_c:.2f} degC, '
            f'duty ceiling {frame.ceiling:g} (maximum {frame.ceiling_max:g}){note}')
        return False

    # -- a device reboot ------------------------------------------------------------------
    def _on_unasked_version(self, frame: protocol.VersionFrame) -> None:
        """
        Handle a version frame while connected that answers no H or C of ours.

        The device rebooted (outputs off until a duty frame, ceiling back at its default, trips
        cleared).
        """
        self.device = frame
        self.counters['reboots'] += 1
        self._events.append(
            f'device rebooted: {self.port_name}: device {frame.name!r} sent its version '
            f'frame unasked (reboot {self.counters["reboots"]}; its clock and sample '
            f'sequence restarted, duty ceiling now {frame.ceiling:g})'
        )

    def _check_timeouts(self, now: float) -> None:
        if self.state == HANDSHAKE:
            if now - self._t_open > self.hello_timeout:
                self.counters['handshake_failures'] += 1
                if self.device is not None:
                    self._drop(
                        now,
                        f'{self.port_name}: device {self.device.name!r} did not confirm the duty '
                        f'ceiling {self.duty_ceiling:g} within {self.hello_timeout:g} s '
                        f'(it reports {self.device.ceiling:g}, '
                        f'maximum {self.device.ceiling_max:g})',
                    )
                else:
                    self._drop(
                        now,
                        f'{self.port_name}: no version answer to hello within '
                        f'{self.hello_timeout:g} s (not an SCP device, or wrong baud rate?)',
                    )
            elif now - self._t_hello > self.hello_period:
                self._send_hello(now)
        elif self.state == CONNECTED and now - self._t_frame > self.stale_timeout:
            self._drop(now, f'{self.port_name}: no valid frame for {self.stale_timeout:g} s')

    def _read(self, wait: float) -> bytes | None:
        """
        Read the available bytes, waiting up to ``wait`` s for the first.

        Return b'' if none, None if the port failed (then already dropped).
        """
        port = self._port
        if port is None:
            return None
        try:
            if wait > 0.0:
                port.timeout = wait
                data = port.read(1)
                port.timeout = 0
                if data:
                    data += port.read(port.in_waiting or 0)
            else:
                # timeout 0: returns at once; raises if the port hung up (readable, no data)
                data = port.read(port.in_waiting or 1)
            return data
        except (serial.SerialException, OSError, TypeError) as exc:
            self._drop(self.clock(), f'{self.port_name}: read failed ({exc})')
            return None

    def _write(self, data: bytes) -> bool:
        port = self._port
        if port is None:
            return False
        try:
            port.write(data)
            return True
        except (serial.SerialException, OSError, TypeError) as exc:
            self._drop(self.clock(), f'{self.port_name}: write failed ({exc})')
            return False

    def _drop(self, now: float, reason: str) -> None:
        was_connected = self.state == CONNECTED
        self.close()
        self.device = None
        if was_connected:
            self.counters['disconnects'] += 1
        self._events.append(f'disconnected: {reason}; retrying every {self.reconnect_period:g} s')
        self._last_error = ''
        self._next_attempt = now + self.reconnect_period
