"""
A simulated rig offering itself as a serial device on a pseudo-terminal.

:class:`VirtualDevice` wraps a :class:`~scp_ros.sim.rig.SimulatedRig` and speaks protocol v2
(:mod:`scp_ros.hardware.protocol`) on the master side of a pty; the host opens the slave path (or a
stable symlink to it) with pyserial exactly as it would open a microcontroller's USB port.

- Real time (default): one sample frame every ``1/sample_rate`` s of wall clock; the duty
  applied over a sample is the newest valid duty frame received before the sample ends.
- Lockstep: the first sample frame follows the host's hello; each valid duty frame is applied
  for one sample and answered by the next sample frame, so a run is repeatable.
- Device watchdog, as the firmware's: no valid duty frame for ``virtual_device.timeout`` s of
  wall clock -> both outputs off and ``FLAG_WATCHDOG`` set in the sample frames (in lockstep
  the device then advances one sample with outputs off per timeout).
- The firmware's own protections (:mod:`scp_ros.sim.device_protection`, the same decisions as
  scp_protection.c): a sensor fault turns that output off, a reading at or above
  ``virtual_device.trip_temperature`` latches a trip (both outputs off) until an R frame finds
  the bundle below trip - ``virtual_device.trip_hysteresis``, duties are clamped to the ceiling
  (default and maximum ``virtual_device.duty_ceiling_max``, set once per connection by a C
  frame, answered by a V frame), and the sample flags report all of it.
- :meth:`disappear` / :meth:`reappear` close the pty (the host sees the port vanish, like an
  unplugged USB cable) and offer a new one at the same symlink; :attr:`sensor_faults` makes a
  temperature sensor report a fault (flag set, as the firmware does for a dead sensor).
- :meth:`reboot` restarts the device as an AVR watchdog reset does, with the port kept open:
  outputs off, its clock and sample sequence back to 0, and an unasked version frame (as the
  firmware sends at boot); the simulated physics carries on.

Run it by hand: ``python -m scp_ros.cli.virtual_device --link /tmp/scp0`` (or ``ros2 run scp_ros
virtual_device``) prints the path.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import select
import threading
import time
import tty
from typing import Any, Callable, Mapping, TYPE_CHECKING

import numpy as np

from .device_protection import DeviceProtection
from .rig import SimulatedRig
from ..config.spec import Spec
from ..hardware import protocol

if TYPE_CHECKING:  # the config is built above this layer; only its type is used here
    from ..config.loader import JointConfig

VIRTUAL_DEVICE = [
    Spec('virtual_device.link', str, '', 'symlink to the pty slave the virtual device creates '
         '(stable path across disappear/reappear); empty: none, use the printed /dev/pts path'),
    Spec('virtual_device.timeout', float, 0.25, 'device watchdog: no valid duty frame for this '
         'long (wall clock) -> outputs off', 's', 1e-3, 60.0),
    Spec('virtual_device.lockstep', bool, False, 'one sample frame per answered duty frame '
         '(repeatable runs) instead of frames at the sample rate on the wall clock'),
    Spec('virtual_device.trip_temperature', float, 82.0, "the device's own over-temperature trip "
         "on its readings (the firmware's: model.T_max + 2): both outputs off, latched", 'degC',
         -70.0, 380.0),
    Spec('virtual_device.trip_hysteresis', float, 10.0, 'a reset frame clears a trip only below '
         'trip minus this', 'degC', 0.0, 400.0),
    Spec('virtual_device.duty_ceiling_max', float, 0.2833, "the device's duty ceiling: default "
         "and maximum (the firmware's: 75 W at 30 V on 3.4 ohm)", '', 0.0, 1.0),
]

DEVICE_NAME = 'scp-virtual-1'


class VirtualDevice:
    """
    Simulated rig behind a pty.

    ``on_sample(frame, ground_truth, duty)`` is called (from the device thread) for each sample
    just before its frame is sent, e.g. to publish ``/clock`` and ``sim/ground_truth``. After
    ``max_samples`` samples (if given) the device stops sampling and holds its outputs off
    (:attr:`finished`).
    """

    def __init__(
        self,
        config: JointConfig,
        link: str | None = None,
        lockstep: bool | None = None,
        timeout: float | None = None,
        on_sample: Callable[[protocol.SampleFrame, list[float], np.ndarray], None] | None = None,
        max_samples: int | None = None,
    ):
        v: Mapping[str, Any] = config.values
        self.rig = SimulatedRig(config)
        self.Ts = config.sample_time
        self.link = (link if link is not None else v.get('virtual_device.link', '')) or None
        self.lockstep = v.get('virtual_device.lockstep', False) if lockstep is None else lockstep
        self.timeout = v.get('virtual_device.timeout', 0.25) if timeout is None else timeout
        self.pwm_bits = config.plant.pwm_bits
        self.on_sample = on_sample
        self.max_samples = max_samples
        self.sensor_faults = [
            False,
            False,
        ]  # set True to report that sensor as faulty (rehearsals, tests)
        self.parser = protocol.FrameParser()
        ceiling = protocol.duty_to_wire(v.get('virtual_device.duty_ceiling_max', 0.2833))
        self.protection = DeviceProtection(
            protocol.temperature_to_wire(v.get('virtual_device.trip_temperature', 82.0)),
            protocol.temperature_to_wire(v.get('virtual_device.trip_hysteresis', 10.0)),
            ceiling,
            ceiling,
        )
        self.counters = {'samples_sent': 0, 'duty_frames': 0, 'hellos': 0, 'watchdog_trips': 0,
                         'disappearances': 0, 'ceiling_frames': 0, 'reset_frames': 0, 'reboots': 0}
        self._lock = threading.RLock()
        self._master: int | None = None
        self._slave: int | None = None
        self.slave_name: str | None = None
        self._duty = np.zeros(2)
        self._t_duty: float | None = None  # wall clock of the newest valid duty frame
        self._watchdog = False
        self._seq = 0
        self._t_boot = 0.0  # rig time [s] of the last (re)boot: the device clock counts from it
        self._host_ready = False  # lockstep: a hello arrived since the pty (re)appeared
        self._await_duty_since: float | None = None
        self._got_duty = False
        self._running = False
        self._thread: threading.Thread | None = None

    # -- the pty --------------------------------------------------------------------------
    @property
    def path(self) -> str:
        """Where the host opens the device: the symlink if any, else the pty slave."""
        return self.link or self.slave_name or ''

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no newline translation: a plain byte pipe like USB CDC
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link:
            tmp = f'{self.link}.tmp{os.getpid()}'
            Path(tmp).unlink(missing_ok=True)
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        self.parser.reset()
        self._host_ready = False

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        if self.link:
            Path(self.link).unlink(missing_ok=True)

    def disappear(self) -> None:
        """Unplug: close the pty and remove the symlink; the simulation keeps running."""
        with self._lock:
            self._close_pty()
            self.counters['disappearances'] += 1

    def reappear(self) -> str:
        """Plug back in: a new pty at the same symlink; returns the path."""
        with self._lock:
            if self._master is None:
                self._open_pty()
            return self.path

    def reboot(self) -> None:
        """
        Reboot as a watchdog reset does, with the port kept open.

        Outputs off, clock and sequence restart, the boot's unasked version frame.
        """
        with self._lock:
            self._duty = np.zeros(2)
            self._t_duty = None
            self._watchdog = True
            self._seq = 0
            self._t_boot = self.rig.t
            self.parser.reset()
            p = self.protection   # a power cycle: trips cleared, ceiling back at its default
            self.protection = DeviceProtection(
                p.trip_centi_c, p.hysteresis_centi_c, p.ceiling_default, p.ceiling_max
            )
            self.counters['reboots'] += 1
            self._send_version()

    # -- running --------------------------------------------------------------------------
    def start(self) -> str:
        """Open the pty, start the device thread; returns the path for the host."""
        with self._lock:
            self._open_pty()
        self._running = True
        self._thread = threading.Thread(target=self._run, name='virtual-device', daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()

    def __enter__(self) -> 'VirtualDevice':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        next_tick = time.monotonic()
        first = True
        while self._running:
            now = time.monotonic()
            wait = 0.01 if self.lockstep else min(max(next_tick - now, 0.0), 0.01)
            self._receive(wait)
            now = time.monotonic()
            with self._lock:
                if self.finished:
                    continue
                if self.lockstep:
                    self._lockstep_tick(now)
                elif now >= next_tick:
                    if not first:
                        self.rig.apply(self._effective_duty(now))
                    first = False
                    self._emit(now)
                    next_tick += self.Ts
                    if now - next_tick > 5 * self.Ts:  # fell far behind (machine busy): no burst
                        next_tick = now + self.Ts

    def _lockstep_tick(self, now: float) -> None:
        if self._await_duty_since is None:
            if self._host_ready:
                self._got_duty = False  # only a duty frame after a sample answers it
                self._emit(now)
                self._await_duty_since = now
            return
        if self._got_duty or now - self._await_duty_since > self.timeout:
            self.rig.apply(self._effective_duty(now))
            self._got_duty = False
            self._emit(now)
            self._await_duty_since = now

    def _effective_duty(self, now: float) -> np.ndarray:
        """
        Return the duty the power stage holds now.

        Zero when the device watchdog has expired, and what the device's protections let through.
        """
        expired = self._t_duty is None or now - self._t_duty > self.timeout
        if expired and not self._watchdog and self._t_duty is not None:
            self.counters['watchdog_trips'] += 1
        self._watchdog = expired
        wire = (
            (0, 0)
            if expired
            else (protocol.duty_to_wire(self._duty[0]), protocol.duty_to_wire(self._duty[1]))
        )
        return np.array(self.protection.outputs(*wire), dtype=float) / protocol.DUTY_SCALE

    @property
    def finished(self) -> bool:
        return self.max_samples is not None and self.counters['samples_sent'] >= self.max_samples

    def _emit(self, now: float) -> None:
        if self.finished:
            return
        t, counts, ir1, ir2 = self.rig.frame()
        ir1, ir2 = (math.nan if fault or not math.isfinite(ir) else ir
                    for ir, fault in zip((ir1, ir2), self.sensor_faults))
        for bundle, ir in enumerate((ir1, ir2)):  # the device's own checks on its own readings
            self.protection.observe(
                bundle, protocol.temperature_to_wire(ir) if math.isfinite(ir) else None
            )
        if self._t_duty is None or now - self._t_duty > self.timeout:
            self._watchdog = True
        flags = (protocol.FLAG_WATCHDOG if self._watchdog else 0) | self.protection.take_flags()
        t_device = t - self._t_boot
        frame = protocol.SampleFrame(
            self._seq, int(round(t_device * 1000.0)) % 2**32, int(round(counts)), ir1, ir2, flags
        )
        self._seq = (self._seq + 1) % protocol.SEQ_MODULUS
        if self.on_sample is not None:  # before the host can see the frame (e.g. /clock first)
            self.on_sample(frame, self.rig.ground_truth(), self.rig.applied_duty.copy())
        self._write(protocol.encode(frame))
        self.counters['samples_sent'] += 1

    def _write(self, data: bytes) -> None:
        if self._master is None:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            # nobody reading and the pty buffer full, or the pty just closed: the bytes are lost
            pass

    def _receive(self, wait: float) -> None:
        with self._lock:
            fd = self._master
        if fd is None:
            time.sleep(wait)
            return
        try:
            ready, _, _ = select.select([fd], [], [], wait)
        except (OSError, ValueError):
            ready = []  # the pty was closed meanwhile
        with self._lock:
            if not ready or self._master != fd:  # closed (and its number maybe reused) meanwhile
                return
            try:
                data = os.read(fd, 4096)
            except OSError:
                data = b''
                time.sleep(0.001)  # a pty that keeps failing must not spin this thread
            now = time.monotonic()
            for frame in self.parser.feed(data):
                if isinstance(frame, protocol.DutyFrame):
                    self._duty = (
                        np.array(
                            [
                                self.protection.clamp(protocol.duty_to_wire(d))
                                for d in (frame.d1, frame.d2)
                            ],
                            dtype=float,
                        )
                        / protocol.DUTY_SCALE
                    )
                    self._t_duty = now
                    self._watchdog = False
                    self._got_duty = True
                    self.counters['duty_frames'] += 1
                elif isinstance(frame, protocol.HelloFrame):
                    self.counters['hellos'] += 1
                    if frame.version == protocol.PROTOCOL_VERSION:
                        self.protection.connect()
                    self._send_version()  # another version: the host sees ours and refuses us
                    if self.lockstep and self._host_ready and self._await_duty_since is not None:
                        self._got_duty = True  # a reconnected host: answer it with a fresh sample
                    self._host_ready = True
                elif isinstance(frame, protocol.CeilingFrame):
                    self.counters['ceiling_frames'] += 1
                    if self.protection.set_ceiling(protocol.duty_to_wire(frame.ceiling)):
                        self._send_version()
                        if self.lockstep and self._await_duty_since is not None:
                            self._got_duty = True  # the host ignored the sample before its ceiling
                elif isinstance(frame, protocol.ResetFrame):
                    self.counters['reset_frames'] += 1
                    self.protection.reset(frame.mask)  # the sample flags show the result

    def _send_version(self) -> None:
        period_us = max(1, int(round(self.Ts * 1e6)))
        timeout_ms = max(1, min(65535, int(round(self.timeout * 1000))))
        p = self.protection
        self._write(
            protocol.encode_version(
                DEVICE_NAME,
                period_us,
                timeout_ms,
                self.pwm_bits,
                p.trip_centi_c / protocol.TEMPERATURE_SCALE,
                p.ceiling / protocol.DUTY_SCALE,
                p.ceiling_max / protocol.DUTY_SCALE,
            )
        )
