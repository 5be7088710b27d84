"""
The shipped firmware driving the simulated joint: the rig emulator plus the truth plant.

:class:`FirmwareRig` starts ``firmware/emulator/build/scp_rig_emu`` (the firmware ELF on an
emulated ATmega328P, libsimavr) and is the physics on the other end of its control channel:
the emulator runs the AVR in slices of ``firmware.slice`` s of emulated time and, at each
slice boundary, reports the fraction of the slice each MOSFET gate was high; this side
advances the truth plant by exactly that slice with those duties (true resistances, so PWM
resolution and the timer's real duty are in the result) and answers with the encoder count of
the true angle. When the firmware begins a sample (addresses the first thermometer) it gets
both MLX90614 RAM words from the package's IR sensor model (lag, noise, resolution; one noise
draw per sample, as the other backends' emulated DAQ). The truth plant starts at the device's
first sample frame (the joint is held at ``plant.theta_init`` while the board boots), so
sample k sees the plant k sample periods in, as on the other backends. A run therefore depends on
emulated time only, not on the host's speed.

The host (``sensor_bridge`` with ``backend: serial``, a test) opens the pty at ``path`` as it
opens ``/dev/ttyACM0``. Modes: ``lockstep`` (emulated time stands still after each sample
frame until the host's duty frame arrived, or ``firmware.hold_timeout`` s of wall clock;
repeatable; by default the board boots once the host has opened the port and sent its first
bytes, which are lost, as an Uno resets on DTR and its bootloader swallows them, so the boot's
version frame answers the host's first hello), ``realtime`` (paced to the wall clock), ``free``
(as fast as it goes).

Fault injection for tests: :attr:`sensor_faults` per thermometer (``'nack'``, ``'bad_pec'``,
``'error_flag'``), :attr:`ir_override` (a fixed reading in degC), :meth:`hang_bus` (SCL held
low until the AVR's next reset: the TWI never completes), :meth:`hang_cpu` (no instruction
executes until the AVR's next reset: only the hardware watchdog can end it).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
import socket
import subprocess
import tempfile
import threading
import time
from typing import Any, Callable, Mapping, TYPE_CHECKING

import numpy as np

from .daq import EmulatedDAQ, encoder_counts
from .plant import TruthPlant
from ..config.spec import ParamError, Spec
from ..hardware import protocol
from ..layouts import GroundTruth

if TYPE_CHECKING:  # the config is built above this layer; only its type is used here
    from ..config.loader import JointConfig

F_CPU = 16_000_000
REPO = Path(__file__).resolve().parents[2]
DEFAULT_ELF = REPO / 'firmware' / 'build' / 'scp_device.elf'
DEFAULT_EMULATOR = REPO / 'firmware' / 'emulator' / 'build' / 'scp_rig_emu'
MODES = ('lockstep', 'realtime', 'free')

FIRMWARE = [
    Spec('firmware.elf', str, '', 'firmware ELF the emulated ATmega328P runs; empty: '
         'firmware/build/scp_device.elf of this checkout (make -C firmware)'),
    Spec('firmware.emulator', str, '', 'rig emulator executable; empty: '
         'firmware/emulator/build/scp_rig_emu of this checkout (make -C firmware/emulator)'),
    Spec('firmware.link', str, '', 'symlink to the emulated UART0 pty the host opens; empty: '
         'one in a new temporary directory'),
    Spec('firmware.slice', float, 0.001, 'emulated time between exchanges with the truth '
         'plant (encoder and IR inputs held, gate duties averaged over a slice)', 's', 1e-4, 0.01),
    Spec('firmware.hold_timeout', float, 2.0, 'lockstep: wall time the emulator holds after a '
         "sample frame for the host's duty frame before it runs on", 's', 1e-3, 60.0),
]

FAULT_CODES = {None: 0, 'nack': 1, 'bad_pec': 2, 'error_flag': 0}
HUNG_BUS = 3
MLX_ERROR_FLAG = 0x8000


def mlx_raw(temperature_c: float) -> int:
    """MLX90614 RAM 0x07 word for an object temperature [degC]: 0.02 K per LSB, 15 bits."""
    raw = int(round((temperature_c + 273.15) / 0.02))
    return min(max(raw, 0), 0x7FFF)


def build(quiet: bool = True) -> tuple[Path, Path]:
    """
    Build the firmware and the emulator of this checkout with ``make``; return their paths.

    Quick when up to date; returns ``(elf, emulator)``. Raises RuntimeError with make's output
    when a build fails.
    """
    for folder in (REPO / 'firmware', REPO / 'firmware' / 'emulator'):
        proc = subprocess.run(['make', '-C', str(folder)], capture_output=True, text=True,
                              timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f'make -C {folder} failed:\n'
                               f'{proc.stdout[-3000:]}{proc.stderr[-3000:]}')
    return DEFAULT_ELF, DEFAULT_EMULATOR


@dataclass(frozen=True)
class LoopTime:
    """The firmware's loop time in emulation: cycles between loop passes (WDR to WDR)."""

    passes: int
    min_cycles: int
    median_cycles: int
    max_cycles: int


@dataclass(frozen=True)
class DeviceLine:
    """A line the device sent, at emulated time ``t`` [s], with its frame (None if invalid)."""

    t: float
    text: str
    frame: protocol.Frame | None


class FirmwareRig:
    """
    The emulated board running the firmware, wired to the truth plant.

    ``on_sample(frame, ground_truth, duty)`` is called for each sample frame the device sends,
    before the host can read it (e.g. to publish ``/clock`` and ``sim/ground_truth``);
    ``ground_truth`` is ``[t, theta, thetadot, T1, T2, joint_stiffness]`` stamped with the
    frame's device time. After ``max_samples`` sample frames the emulator stops (the last
    frame is not delivered) and :attr:`finished` is set. With ``record`` (tests) every slice's
    gate duties and every device line are kept (:meth:`duties`, :meth:`frames`; 1000 entries per
    emulated second), else only the newest.
    """

    def __init__(self, config: JointConfig, link: str | None = None, mode: str = 'lockstep',
                 elf: str | None = None, emulator: str | None = None,
                 hold_timeout: float | None = None, slice_s: float | None = None,
                 boot_on_open: bool | None = None,
                 on_sample: Callable[[protocol.SampleFrame, list[float], np.ndarray], None]
                 | None = None,
                 max_samples: int | None = None, log_path: str | None = None, record: bool = True):
        """``log_path``: the emulator's stderr (default: ``<link>.emu.log`` by the pty link)."""
        v: Mapping[str, Any] = config.values
        if mode not in MODES:
            raise ParamError(f"firmware rig mode must be one of {', '.join(MODES)}, not '{mode}'")
        self.mode = mode
        self.elf = Path(elf or v.get('firmware.elf', '') or DEFAULT_ELF)
        self.emulator = Path(emulator or v.get('firmware.emulator', '') or DEFAULT_EMULATOR)
        for name, path in (('firmware.elf', self.elf), ('firmware.emulator', self.emulator)):
            if not path.is_file():
                raise ParamError(f"parameter '{name}': {path} does not exist "
                                 '(build it: make -C firmware && make -C firmware/emulator)')
        self.link = (link if link is not None else v.get('firmware.link', '')) or None
        self.hold_timeout = (hold_timeout if hold_timeout is not None
                             else v.get('firmware.hold_timeout', 2.0))
        self.slice_s = slice_s if slice_s is not None else v.get('firmware.slice', 0.001)
        self.slice_cycles = int(round(self.slice_s * F_CPU))
        self.boot_on_open = mode == 'lockstep' if boot_on_open is None else boot_on_open
        self.on_sample = on_sample
        self.max_samples = max_samples
        self.log_path = log_path
        self.record = record
        self.Ts = config.sample_time
        self.cpr = config.plant.encoder_counts_per_rev
        self.plant = TruthPlant(config.plant, self.slice_cycles / F_CPU, substeps=1)
        self.daq = EmulatedDAQ(config.plant, self.Ts)
        self.sensor_faults: list[str | None] = [None, None]
        self.ir_override: list[float | None] = [None, None]
        self._hang = [False, False]
        self._hang_cpu = False
        self._ir_t: float | None = None     # plant time of the newest IR reading
        self.running = False               # the truth plant runs from the first sample frame on
        self.t = 0.0                       # emulated s since power-on
        self.duty = np.zeros(2)            # gate duties over the newest slice
        self.resets = 0
        self.host_bytes = 0
        self.hold_timeouts = 0   # lockstep holds ended by hold_timeout (run not repeatable)
        self.samples = 0
        # (t, d1, d2, host_bytes) per slice
        self.duty_log: list[tuple[float, float, float, int]] = []
        self.lines: list[DeviceLine] = []
        self.loop_time: LoopTime | None = None
        self.finished = False
        self.error: str | None = None
        self.parser = protocol.FrameParser()   # the device's lines, as the plant side sees them
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self.slave_name: str | None = None

    # -- running --------------------------------------------------------------------------
    @property
    def counters(self) -> dict[str, int]:
        return {'samples_sent': self.samples, 'avr_resets': self.resets,
                'host_bytes': self.host_bytes, 'hold_timeouts': self.hold_timeouts}

    @property
    def path(self) -> str:
        return self.link or ''

    def start(self) -> str:
        """Start the emulator; returns the pty path once it exists."""
        if self.link is None:
            self._tmp = tempfile.TemporaryDirectory(prefix='scp_fw_')
            self.link = f'{self._tmp.name}/pty'
        self.log_path = self.log_path or f'{self.link}.emu.log'
        ours, theirs = socket.socketpair()
        cmd = [str(self.emulator), '--elf', str(self.elf), '--control-fd', str(theirs.fileno()),
               '--mode', self.mode, '--slice-us', str(int(round(self.slice_s * 1e6))),
               '--hold-ms', f'{self.hold_timeout * 1000.0:.3f}']
        Path(self.link).unlink(missing_ok=True)
        cmd += ['--link', self.link]
        if self.boot_on_open:
            cmd.append('--boot-on-open')
        with open(self.log_path, 'ab') as log:
            self._proc = subprocess.Popen(cmd, pass_fds=[theirs.fileno()],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=log)
        theirs.close()
        self._sock = ours
        self._io = ours.makefile('rb')   # buffered reads; replies go out with sendall
        first = self._io.readline()   # the emulator reports cycle 0 once its pty exists
        if not first:
            raise RuntimeError(f'rig emulator exited at start: {self._stderr_tail()}')
        self._on_slice(first)
        self.slave_name = str(Path(self.link).resolve())
        self._thread = threading.Thread(target=self._serve, name='firmware-rig', daemon=True)
        self._thread.start()
        return self.path

    def _stderr_tail(self) -> str:
        try:
            return Path(self.log_path).read_text(errors='replace')[-2000:]
        except OSError:
            return ''

    def stop(self) -> LoopTime | None:
        """End the run (at the next slice boundary); returns the firmware's loop time."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.hold_timeout + 5.0)
        if self._sock is not None:
            # the reader made by makefile holds the socket open too: both, or the emulator never
            # sees the end of its control channel (it waits for it after its loop figures)
            self._io.close()
            self._sock.close()
            self._sock = None
        if self._proc is not None:
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc = None
        if self.link:
            Path(self.link).unlink(missing_ok=True)
        return self.loop_time

    def log_text(self) -> str:
        """Return the emulator's stderr so far."""
        return self._stderr_tail()

    def __enter__(self) -> 'FirmwareRig':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def hang_bus(self, sensor: int) -> None:
        """
        Hold the I2C bus (SCL low) at thermometer ``sensor``'s next transaction.

        It stays held until the AVR's next reset.
        """
        self._hang[sensor] = True

    def hang_cpu(self) -> None:
        """
        Stop the CPU from the next slice on, until the AVR's next reset.

        A hung firmware: Timer1 keeps its PWM, the watchdog runs.
        """
        self._hang_cpu = True

    def wait_until(self, t: float, wall_timeout: float = 60.0) -> None:
        """Block until emulated time reaches ``t`` [s]."""
        deadline = time.monotonic() + wall_timeout
        while self.t < t:
            if self.error or self._thread is None or not self._thread.is_alive():
                raise RuntimeError(self.error or f'rig emulator ended: {self._stderr_tail()}')
            if time.monotonic() > deadline:
                raise TimeoutError(f'emulated time {self.t:.3f} s did not reach {t:.3f} s')
            time.sleep(0.002)

    # -- the plant side of the control channel ---------------------------------------------
    def _serve(self) -> None:
        try:
            while True:
                line = self._io.readline()
                if not line:
                    if not self._stop.is_set():
                        self.error = f'rig emulator ended: {self._stderr_tail()}'
                    return
                if line.startswith(b'L '):
                    self._on_line(line)
                elif line.startswith(b'T '):
                    self._on_thermometers()
                elif line.startswith(b'Q '):
                    self._on_quit(line)
                    return
                else:
                    self._on_slice(line)
        except (OSError, ValueError) as exc:
            if not self._stop.is_set():
                self.error = f'rig emulator ended (control channel: {exc}): {self._stderr_tail()}'

    def _reply(self, text: str) -> None:
        self._sock.sendall(text.encode())

    def _on_quit(self, line: bytes) -> None:
        _, passes, lo, med, hi = line.split()
        self.loop_time = LoopTime(int(passes), int(lo), int(med), int(hi))

    def _on_slice(self, line: bytes) -> None:
        cycle, h1, h2, period, resets, host_bytes, hold_timeouts = (int(x) for x in line.split())
        if self._stop.is_set() or self.finished:
            self._reply('Q\n')
            return
        duty = np.array([h1 / period, h2 / period])
        if cycle > 0 and self.running:
            self.plant.step(duty)
        counts = int(encoder_counts(float(self.plant.x[0]), self.cpr))
        codes = []
        for i in range(2):
            code = FAULT_CODES.get(self.sensor_faults[i])
            if code is None:
                kinds = sorted(k for k in FAULT_CODES if k)
                raise ValueError(f'sensor_faults[{i}] must be one of {kinds}'
                                 f' or None, not {self.sensor_faults[i]!r}')
            if self._hang[i]:
                code, self._hang[i] = HUNG_BUS, False
            codes.append(code)
        hang, self._hang_cpu = self._hang_cpu, False
        with self._lock:
            self.t = cycle / F_CPU
            self.duty = duty
            self.resets = resets
            self.host_bytes = host_bytes
            self.hold_timeouts = hold_timeouts
            if self.record:
                self.duty_log.append((self.t, float(duty[0]), float(duty[1]), host_bytes))
        self._reply(f'{counts} {codes[0]} {codes[1]} {int(hang)}\n')

    def _on_thermometers(self) -> None:
        """
        Answer the firmware starting a sample with both IR readings now.

        The readings come from the package's sensor model, one noise draw per sample as the
        emulated DAQ of the other backends.
        """
        dt = 0.0 if self._ir_t is None else self.plant.t - self._ir_t
        self._ir_t = self.plant.t
        raw = []
        for i, T in enumerate(self.plant.temperatures):
            reading = self.daq.ir[i].read(float(T), dt)
            value = self.ir_override[i] if self.ir_override[i] is not None else reading
            r = mlx_raw(value)
            if self.sensor_faults[i] == 'error_flag':
                r |= MLX_ERROR_FLAG
            raw.append(r)
        self._reply(f'{raw[0]} {raw[1]}\n')

    def _on_line(self, line: bytes) -> None:
        _, cycle, text = line.rstrip(b'\n').split(b' ', 2)
        frames = self.parser.feed(text + b'\n')
        frame = frames[0] if frames else None
        t = int(cycle) / F_CPU
        if self.record:
            with self._lock:
                self.lines.append(DeviceLine(t, text.decode(errors='replace'), frame))
        if isinstance(frame, protocol.SampleFrame):
            self.running = True
            if self.max_samples is not None and self.samples >= self.max_samples:
                self.finished = True
                self._reply('Q\n')
                return
            self.samples += 1
            if self.on_sample is not None:
                truth = GroundTruth.from_array(self.plant.ground_truth())
                self.on_sample(frame, replace(truth, t=frame.t).to_array(), self.duty.copy())
        self._reply('A\n')

    # -- what tests look at -----------------------------------------------------------------
    def frames(self, kind: type | None = None, since: float = 0.0) -> list[DeviceLine]:
        """Device lines from emulated time ``since`` on, optionally only frames of ``kind``."""
        with self._lock:
            return [ln for ln in self.lines
                    if ln.t >= since and (kind is None or isinstance(ln.frame, kind))]

    def duties(self, since: float = 0.0) -> list[tuple[float, float, float, int]]:
        """
        Return ``(t, d1, d2, host_bytes)`` per slice from emulated time ``since`` on.

        The gate duties over the slice ending at ``t`` and the bytes received from the host by
        then.
        """
        with self._lock:
            return [d for d in self.duty_log if d[0] >= since]
