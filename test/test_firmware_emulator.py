"""
The shipped firmware (firmware/scp_device, built for the Uno) running in the rig emulator.

The rig emulator (firmware/emulator, libsimavr) is driven from a host on its pty as sensor_bridge
drives the rig.

Every figure here is in emulated time, read from the emulator's own record: the gate duties per
1 ms slice (the fraction of each slice Timer1 held a gate high) and the device's lines with the
emulated time they were sent. The rig runs in lockstep (it holds after each sample frame for
the host's answer, at most HOLD s of wall clock), so a test host that answers is repeatable.
"""
import math
import random

import pytest
from scp_ros.config.loader import load_config
from scp_ros.config.spec import ParamError
from scp_ros.hardware import protocol as p
from scp_ros.layouts import GroundTruth
from scp_ros.sim.firmware_rig import build, FirmwareRig
import serial

pytestmark = pytest.mark.firmware
HOLD = 0.1          # s wall the lockstep rig waits for the host's answer to a sample
Ts = 0.04           # the firmware's sample period
WATCHDOG = 0.25     # the firmware's host watchdog
SLICE = 0.001
LSB = 1.0 / 1024    # one timer clock of the 10-bit PWM period


@pytest.fixture(scope='module')
def firmware():
    return build()


class Host:
    """A host on the rig's pty: reads frames, answers sample frames with duty frames."""

    def __init__(self, rig: FirmwareRig):
        self.rig = rig
        self.port = serial.Serial(rig.path, 115200, timeout=0.01)
        self.parser = p.FrameParser()
        self.seq = 0
        self.frames: list = []
        self.send(p.encode_hello())   # as sensor_bridge does; the lockstep board boots on it

    def send(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def duty(self, d1: float, d2: float) -> None:
        self.send(p.encode_duty(self.seq, d1, d2))
        self.seq = (self.seq + 1) % p.SEQ_MODULUS

    def run(self, samples: int, duty=None, extra: bytes = b'') -> list:
        """
        Read until ``samples`` more sample frames arrived; return the frames read.

        Each sample frame is answered with ``duty`` (and ``extra`` bytes) unless it is None.
        """
        got, seen = [], 0
        while seen < samples:
            self.rig.wait_until(0.0)   # raises if the emulator died
            for frame in self.parser.feed(self.port.read(4096)):
                got.append(frame)
                if isinstance(frame, p.SampleFrame):
                    seen += 1
                    if duty is not None:
                        if extra:
                            self.send(extra)
                        self.duty(*duty)
        self.frames += got
        return got

    def close(self) -> None:
        self.port.close()


@pytest.fixture
def rig(firmware, tmp_path):
    elf, emulator = firmware
    r = FirmwareRig(load_config(None), link=str(tmp_path / 'pty'), mode='lockstep', elf=str(elf),
                    emulator=str(emulator), hold_timeout=HOLD)
    r.start()
    yield r
    r.stop()


@pytest.fixture
def host(rig):
    h = Host(rig)
    yield h
    h.close()


def samples(frames):
    return [f for f in frames if isinstance(f, p.SampleFrame)]


def first_arrival(rig: FirmwareRig, host_bytes: int) -> float:
    """Emulated time by which the emulator had received ``host_bytes`` bytes from the host."""
    return next(t for t, _, _, n in rig.duties() if n >= host_bytes)


def gate_near(d: float, want: float) -> bool:
    return abs(d - want) <= LSB


def test_boot_outputs_off_until_first_valid_duty_frame_and_version_unasked(rig, host):
    frames = host.run(5)                       # no duty frame yet
    versions = [f for f in frames if isinstance(f, p.VersionFrame)]
    assert isinstance(frames[0], p.VersionFrame) and len(versions) == 1   # the boot's, unasked
    v = frames[0]
    assert ((v.version, v.name, v.period_us, v.timeout_ms, v.pwm_bits)
            == (2, 'scp-uno-1', 40000, 250, 10))
    assert v.trip_c == 82.0 and v.ceiling == v.ceiling_max == 0.2833
    assert all(s.flags & p.FLAG_WATCHDOG for s in samples(frames))
    assert rig.resets == 0
    before = rig.host_bytes
    host.run(10, duty=(0.1, 0.2))
    t_first = first_arrival(rig, before + 1)
    log = rig.duties()
    assert all(d1 == 0.0 and d2 == 0.0 for t, d1, d2, _ in log if t <= t_first)
    late = [(d1, d2) for t, d1, d2, _ in log if t > t_first + 0.01]
    assert late and all(gate_near(d1, 0.1) and gate_near(d2, 0.2) for d1, d2 in late)


def test_host_watchdog_turns_both_outputs_off_within_the_timeout_plus_one_sample(rig, host):
    host.run(15, duty=(0.15, 0.25))
    frames = host.run(12)                          # the host stopped answering
    t_last = first_arrival(rig, rig.host_bytes)    # when its last duty frame was in
    t_off = next(t for t, d1, d2, _ in rig.duties(t_last) if d1 == 0.0 and d2 == 0.0)
    assert t_off - t_last <= WATCHDOG + Ts + SLICE
    assert all(gate_near(d1, 0.15) and gate_near(d2, 0.25)
               for t, d1, d2, _ in rig.duties(t_last) if t < t_last + WATCHDOG - 0.01)
    assert all(d1 == d2 == 0.0 for t, d1, d2, _ in rig.duties(t_off))
    assert samples(frames)[-1].flags & p.FLAG_WATCHDOG


def test_a_hung_loop_ends_in_the_avr_watchdog_reset(rig, host):
    host.run(5, duty=(0.2, 0.2))
    t_hang = rig.t
    rig.hang_cpu()                  # no instruction runs; Timer1 keeps the gates' PWM going
    frames = host.run(3)            # the board resets, boots, samples again
    assert rig.resets == 1
    assert isinstance(frames[0], p.VersionFrame)          # unasked: the reboot shows
    t_boot = next(ln.t for ln in rig.frames(p.VersionFrame, since=t_hang))
    assert t_boot - t_hang < 0.25 + 0.05                  # 250 ms watchdog, then setup
    hung = [(d1, d2) for t, d1, d2, _ in rig.duties(t_hang + 0.01) if t < t_hang + 0.2]
    assert hung and all(d1 > 0.19 and d2 > 0.19 for d1, d2 in hung)   # why the watchdog matters
    assert all(d1 == d2 == 0.0 for t, d1, d2, _ in rig.duties(t_boot))
    assert all(s.flags & p.FLAG_WATCHDOG for s in samples(frames))


def test_a_stuck_bus_is_a_sensor_fault_with_outputs_off_not_a_hang(rig, host):
    host.run(5, duty=(0.2, 0.2))
    rig.hang_bus(0)                 # SCL held low: the firmware's Wire timeout must end the wait
    frames = host.run(6, duty=(0.2, 0.2))
    assert rig.resets == 0
    late = samples(frames)[2:]
    assert late and all(s.flags & p.FLAG_SENSOR_1_FAULT for s in late)
    t = rig.frames(p.SampleFrame)[-4].t
    assert all(d1 == 0.0 for _, d1, _, _ in rig.duties(t))


def test_an_emulated_thermometer_at_90c_trips_both_outputs_within_one_sample_latched(rig, host):
    host.run(5, duty=(0.2, 0.1))
    rig.ir_override[0] = 90.0
    frames = host.run(2, duty=(0.2, 0.1))
    tripped = [ln for ln in rig.frames(p.SampleFrame) if ln.frame.flags & p.FLAG_TRIP_1]
    assert (tripped and abs(tripped[0].frame.ir1 - 90.0) <= 0.02
            and samples(frames)[-1].flags & p.FLAG_TRIP_1)
    t_trip = tripped[0].t
    t_off = next(t for t, d1, d2, _ in rig.duties(t_trip - Ts) if d1 == 0.0 and d2 == 0.0)
    assert t_off <= t_trip + SLICE                       # off at the reading, before the frame
    rig.ir_override[0] = None                            # the reading is normal again ...
    frames = host.run(8, duty=(0.2, 0.1))
    assert all(s.flags & p.FLAG_TRIP_1 for s in samples(frames))       # ... the trip holds
    assert all(d1 == d2 == 0.0 for _, d1, d2, _ in rig.duties(t_off))
    t_reset = rig.t
    frames = host.run(6, duty=(0.2, 0.1), extra=p.encode_reset(1))    # an R frame clears it
    assert not samples(frames)[-1].flags & p.FLAG_TRIP_1
    assert any(gate_near(d1, 0.2) and gate_near(d2, 0.1) for _, d1, d2, _ in rig.duties(t_reset))


@pytest.mark.parametrize('fault', ['bad_pec', 'nack', 'error_flag'])
def test_a_faulty_thermometer_sets_its_fault_flag_and_turns_its_output_off(rig, host, fault):
    host.run(5, duty=(0.2, 0.1))
    rig.sensor_faults[1] = fault
    frames = host.run(4, duty=(0.2, 0.1))
    late = samples(frames)[1:]
    assert all(s.flags & p.FLAG_SENSOR_2_FAULT and not s.flags & p.FLAG_SENSOR_1_FAULT
               for s in late)
    t = rig.frames(p.SampleFrame)[-3].t
    assert all(gate_near(d1, 0.2) and d2 == 0.0 for _, d1, d2, _ in rig.duties(t))
    rig.sensor_faults[1] = None                          # a sensor fault lasts while it lasts
    host.run(4, duty=(0.2, 0.1))
    assert gate_near(rig.duty[1], 0.1)


def test_a_duty_above_the_ceiling_is_clamped_at_the_device(rig, host):
    frames = host.run(6, duty=(0.9, 0.2))
    assert samples(frames)[-1].flags & p.FLAG_CLAMPED
    t = rig.frames(p.SampleFrame)[-3].t
    assert all(gate_near(d1, 0.2833) and d1 <= 0.2833 + LSB / 2 and gate_near(d2, 0.2)
               for _, d1, d2, _ in rig.duties(t))
    # one lower ceiling per connection; the device confirms it with a version frame
    frames = host.run(6, duty=(0.9, 0.2), extra=p.encode_ceiling(0.1))
    ceilings = [f.ceiling for f in frames if isinstance(f, p.VersionFrame)]
    assert ceilings and set(ceilings) == {0.1}
    t = rig.frames(p.SampleFrame)[-3].t
    assert all(gate_near(d1, 0.1) and gate_near(d2, 0.1) for _, d1, d2, _ in rig.duties(t))


def garbage(rng: random.Random, seq: int) -> bytes:
    """Duty frames that must be refused: a flipped bit, cut short, far too long, or noise."""
    line = bytearray(p.encode_duty(seq, rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)))
    kind = rng.randrange(4)
    if kind == 0:
        bit = rng.randrange(8, 8 * (len(line) - 1))
        line[bit // 8] ^= 1 << (bit % 8)
    elif kind == 1:
        line = line[:rng.randrange(2, len(line) - 1)]
    elif kind == 2:
        line = bytearray(b'$D,' + b'9' * rng.randint(p.MAX_FRAME, 3 * p.MAX_FRAME) + b'*0000\n')
    else:
        line = bytearray(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    return bytes(line)


def test_corrupted_partial_and_overlong_frames_never_move_an_output(rig, host):
    rng = random.Random(12)
    frames = host.run(8, duty=None, extra=b'')          # nothing valid yet: outputs stay off
    for _ in range(8):
        host.send(b''.join(garbage(rng, rng.randrange(65536)) for _ in range(6)))
        frames += host.run(1)
    assert all(d1 == d2 == 0.0 for _, d1, d2, _ in rig.duties())
    # valid frames hold 0.12 / 0.22; the garbage around them must not change that
    host.run(4, duty=(0.12, 0.22))
    t = rig.t + 0.01
    for _ in range(12):
        junk = b''.join(garbage(rng, host.seq + rng.randrange(3)) for _ in range(5))
        host.run(1, duty=(0.12, 0.22), extra=junk)
    moved = [(d1, d2) for _, d1, d2, _ in rig.duties(t)
             if not (gate_near(d1, 0.12) and gate_near(d2, 0.22))]
    assert not moved


def test_lockstep_runs_repeat_exactly(firmware, tmp_path):
    """
    Two lockstep runs with the same host answers repeat exactly.

    The same host answers give the same device lines at the same emulated instants and the same
    gate duties, whatever the host's speed (emulated time holds while it computes).
    """
    elf, emulator = firmware
    runs = []
    for k in range(2):
        with FirmwareRig(load_config(None), link=str(tmp_path / f'pty{k}'), mode='lockstep',
                         elf=str(elf), emulator=str(emulator), hold_timeout=HOLD) as rig:
            host = Host(rig)
            for i in range(20):
                host.run(1, duty=(0.01 * i, 0.2 - 0.01 * i))
            host.close()
            t_end = rig.frames(p.SampleFrame)[19].t      # the 20th sample, answered in both runs
            runs.append(([(ln.t, ln.text) for ln in rig.frames() if ln.t <= t_end],
                         [d for d in rig.duties() if d[0] <= t_end]))
    assert len(runs[0][0]) >= 21 and runs[0] == runs[1]   # frames carry the plant's counts and IR


def test_a_lockstep_hold_the_host_leaves_unanswered_runs_on_and_is_counted(rig, host):
    """
    Count every lockstep hold the host leaves unanswered; the AVR then runs on.

    A sample frame the host does not answer holds emulated time for ``hold_timeout`` of wall
    clock, then the AVR runs on; each such hold is counted (``hold_timeouts``), since from then
    on the run depends on the host's speed.
    """
    host.run(3, duty=(0.0, 0.0))
    answered = rig.hold_timeouts
    host.run(4)                    # read, never answered: the holds after the first three ran out
    assert rig.counters['hold_timeouts'] == rig.hold_timeouts >= answered + 3


def test_the_firmware_counts_the_encoder_edges_of_the_true_angle(firmware, tmp_path):
    """
    Quadrature edges on D2/D3 from the plant's angle are decoded by the firmware's interrupts.

    Each sample's count is the true angle's (one count of slack: the count is latched a few ms
    before the frame's last byte, when the truth is taken).
    """
    elf, emulator = firmware
    pairs = []

    def on_sample(frame, truth, duty):
        pairs.append((frame.counts, GroundTruth.from_array(truth).theta * 2048 / (2 * math.pi)))

    with FirmwareRig(load_config(None), link=str(tmp_path / 'pty'), mode='lockstep', elf=str(elf),
                     emulator=str(emulator), hold_timeout=HOLD, on_sample=on_sample) as rig:
        host = Host(rig)
        host.run(125, duty=(0.0, 0.25))
        host.close()
    assert max(abs(c) for c, _ in pairs) >= 10                   # the joint moved
    assert all(abs(c - true) <= 1.5 for c, true in pairs)


def test_a_missing_firmware_or_a_dead_emulator_is_an_error_by_name(firmware, tmp_path):
    elf, emulator = firmware
    with pytest.raises(ParamError, match="'firmware.elf'.*nothing.elf does not exist"):
        FirmwareRig(load_config(None), elf=str(tmp_path / 'nothing.elf'), emulator=str(emulator))
    rig = FirmwareRig(load_config(None), link=str(tmp_path / 'pty'), mode='free', elf=str(elf),
                      emulator=str(emulator))
    rig.start()
    try:
        rig.wait_until(0.1)
        rig._proc.kill()                      # the emulator process this rig started
        with pytest.raises(RuntimeError, match='rig emulator ended'):
            rig.wait_until(1e6)
        assert rig.error and 'rig emulator ended' in rig.error
    finally:
        rig.stop()


def test_each_gate_is_high_for_the_commanded_duty_to_the_nearest_timer_clock(rig, host):
    """
    Timer1 drives a gate high for OCR1x + 1 of 1024 clocks.

    The sketch's mapping gives the commanded duty to the nearest clock, and a duty below half a
    clock is no pulse at all.
    """
    for d in (0.0004, 0.001, 0.05, 0.1234, 0.2, 0.2833):
        host.run(3, duty=(d, 0.2833 - d))
        want = (round(d * 1024) / 1024, round((0.2833 - d) * 1024) / 1024)
        assert tuple(rig.duty) == want, (d, tuple(rig.duty), want)
