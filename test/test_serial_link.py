"""Host serial link against the virtual device on a pty: handshake, duties, watchdog, unplug."""
import os
import time

import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.hardware import protocol
from scp_ros.hardware.serial_link import CONNECTED, DISCONNECTED, SerialLink
from scp_ros.sim.virtual_device import VirtualDevice

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def config():
    return load_config()


@pytest.fixture
def link_path(tmp_path):
    return str(tmp_path / 'scp0')


def pump(link, seconds, until=None, duty=None):
    """Poll the link for up to ``seconds`` (answering every sample with ``duty``); frames."""
    frames = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        got = link.read_frames(timeout=0.05)
        frames += got
        if duty is not None:
            for _ in got:
                link.write_duty(*duty)
        if until is not None and until(frames):
            break
    return frames


@pytest.mark.slow
def test_connects_streams_and_applies_duty(config, link_path):
    with VirtualDevice(config, link=link_path) as device:
        link = SerialLink({'serial.port': link_path, 'serial.reconnect_period': 0.05})
        frames = pump(link, 10.0, until=lambda f: len(f) >= 30, duty=(0.1, 0.25))
        assert link.state == CONNECTED
        assert any('connected' in e and 'protocol v2' in e for e in link.pop_events())
        assert link.device.period_us == 40000 and link.device.name == 'scp-virtual-1'
        assert len(frames) >= 30
        seqs = [f.seq for f in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert all(np.diff([f.t_ms for f in frames]) > 0)
        assert np.allclose(device.rig.applied_duty, [0.1, 0.25], atol=1e-3)
        assert frames[-1].flags & protocol.FLAG_WATCHDOG == 0
        assert link.dropped_frames == 0 and device.parser.bad_frames == 0
        link.close()


@pytest.mark.slow
def test_unplug_replug_is_survived_with_outputs_off_meanwhile(config, link_path):
    with VirtualDevice(config, link=link_path) as device:
        link = SerialLink({'serial.port': link_path, 'serial.reconnect_period': 0.05})
        pump(link, 10.0, until=lambda f: len(f) >= 10, duty=(0.2, 0.2))
        assert link.state == CONNECTED
        device.disappear()
        pump(link, 5.0, until=lambda f: link.state == DISCONNECTED, duty=(0.2, 0.2))
        assert link.state == DISCONNECTED
        assert not link.write_duty(0.2, 0.2)
        t_gone = device.rig.t
        time.sleep(0.5)  # device keeps simulating; its watchdog turns the outputs off
        assert device.rig.t > t_gone
        assert np.all(device.rig.applied_duty == 0.0)
        assert device.counters['watchdog_trips'] >= 1
        events = link.pop_events()
        assert any(e.startswith('disconnected') for e in events)
        assert not os.path.exists(link_path)
        pump(link, 0.3)  # open attempts fail while the port is gone: no exception
        device.reappear()
        frames = pump(link, 10.0, until=lambda f: len(f) >= 10, duty=(0.2, 0.2))
        assert link.state == CONNECTED and len(frames) >= 10
        assert link.counters['connects'] == 2 and link.counters['disconnects'] == 1
        assert any(e.startswith('connected') for e in link.pop_events())
        assert np.allclose(device.rig.applied_duty, [0.2, 0.2], atol=1e-3)
        link.close()


@pytest.mark.slow
def test_device_watchdog_flags_and_zeroes_without_duty_frames(config, link_path):
    with VirtualDevice(config, link=link_path, timeout=0.1) as device:
        link = SerialLink({'serial.port': link_path})
        pump(link, 10.0, until=lambda f: len(f) >= 5, duty=(0.3, 0.3))
        frames = pump(link, 1.0)  # no more duty frames
        assert frames and frames[-1].flags & protocol.FLAG_WATCHDOG
        assert np.all(device.rig.applied_duty == 0.0)
        link.close()


def test_lockstep_runs_are_repeatable(config, link_path):
    def run():
        with VirtualDevice(config, link=link_path, lockstep=True, timeout=5.0) as device:
            link = SerialLink({'serial.port': link_path})
            frames = []
            k = 0
            end = time.monotonic() + 20.0
            while len(frames) < 60 and time.monotonic() < end:
                for f in link.read_frames(timeout=0.05):
                    frames.append(f)
                    k += 1
                    link.write_duty(0.05 * (k % 5), 0.2)
            link.close()
            assert device.counters['watchdog_trips'] == 0
            return [(f.t_ms, f.counts, f.ir1, f.ir2) for f in frames[:60]]
    first, second = run(), run()
    assert len(first) == 60 and first == second
    assert [t for t, *_ in first] == [40 * i for i in range(60)]


def test_corrupted_host_bytes_are_counted_by_the_device(config, link_path):
    with VirtualDevice(config, link=link_path) as device:
        link = SerialLink({'serial.port': link_path})
        pump(link, 10.0, until=lambda f: len(f) >= 3, duty=(0.1, 0.1))
        bad = bytearray(protocol.encode_duty(999, 0.9, 0.9))
        bad[5] ^= 0x01
        link._port.write(bytes(bad) + b'garbage$D,1')
        # the device reads on its own thread: wait until the next duty frame has cut the
        # unfinished one short
        pump(link, 10.0, until=lambda f: len(f) >= 5 and device.parser.counters['truncated'] >= 1,
             duty=(0.1, 0.1))
        assert device.parser.counters['bad_checksum'] == 1
        assert device.parser.counters['truncated'] == 1
        assert np.allclose(device.rig.applied_duty, [0.1, 0.1], atol=1e-3)
        link.close()


def test_missing_port_and_silent_port_never_raise():
    link = SerialLink({'serial.port': '/nonexistent/scp', 'serial.reconnect_period': 0.05})
    for _ in range(5):
        assert link.read_frames(timeout=0.02) == []
        time.sleep(0.06)
    assert link.state == DISCONNECTED and link.counters['open_failures'] >= 3
    assert len(link.pop_events()) == 1  # the same failure is reported once
    # loop:// echoes our hello back: no version answer -> handshake timeout
    echo = SerialLink({'serial.port': 'loop://', 'serial.hello_timeout': 0.2})
    pump(echo, 1.0, until=lambda f: echo.counters['handshake_failures'] > 0)
    assert echo.counters['handshake_failures'] == 1
    assert any('no version answer' in e for e in echo.pop_events())


class _FakePort:
    """
    A port whose device answers every hello with ``answer`` (a version frame).

    It answers every C frame with ``ceiling_answer`` (None: ignores C frames).
    """

    answer = b''
    ceiling_answer = None

    def __init__(self, *args, **kwargs):
        self.timeout = 0
        self._out = b''
        self.written = []

    def reset_input_buffer(self):
        pass

    def write(self, data):
        self.written.append(data)
        if data.startswith(b'$H'):
            self._out += self.answer
        elif data.startswith(b'$C') and self.ceiling_answer is not None:
            self._out += self.ceiling_answer

    @property
    def in_waiting(self):
        return len(self._out)

    def read(self, n=1):
        out, self._out = self._out[:n], self._out[n:]
        return out

    def close(self):
        pass


def fake_port(answer: bytes, ceiling_answer: bytes | None = None):
    return type('Port', (_FakePort,), {'answer': answer, 'ceiling_answer': ceiling_answer})


V1_DEVICE = b'$V,1,scp-uno-1,40000,250,10*2007\n'  # what the firmware sent before protocol v2


@pytest.mark.parametrize(
    'answer, version, name',
    [
        (V1_DEVICE, 1, 'scp-uno-1'),
        (
            protocol.encode_version('future-dev', 40000, 250, 10, 82.0, 0.2, 0.2, version=3),
            3,
            'future-dev',
        ),
    ],
)
def test_unknown_protocol_versions_are_refused_naming_both_versions_and_the_device(
    answer, version, name
):
    link = SerialLink({'serial.port': 'fake'}, open_port=fake_port(answer))
    link.read_frames()
    assert link.state == DISCONNECTED and link.device is None
    assert link.counters['handshake_failures'] == 1
    events = link.pop_events()
    assert any(
        f'device {name!r} speaks protocol version {version}, this host speaks 2' in e
        for e in events
    ), events


def test_ceiling_handshake_confirms_the_ceiling_in_force():
    v = protocol.encode_version('dev', 40000, 250, 10, 82.0, 0.2833, 0.2833)
    port = fake_port(v, protocol.encode_version('dev', 40000, 250, 10, 82.0, 0.1, 0.2833))
    link = SerialLink({'serial.port': 'fake', 'serial.duty_ceiling': 0.1}, open_port=port)
    link.read_frames()  # the hello's answer: the C frame goes out
    assert link.state == 'handshake'
    link.read_frames()  # the C frame's answer
    assert link.state == CONNECTED
    assert link._port.written[:2] == [protocol.encode_hello(), protocol.encode_ceiling(0.1)]
    assert link.device_ceiling == 0.1 and link.device_trip_limit == 82.0
    assert link.counters['ceiling_frames_sent'] == 1
    assert any('duty ceiling 0.1 (maximum 0.2833)' in e for e in link.pop_events())
    # without a configured ceiling no C frame is sent and the device's default stands
    link = SerialLink({'serial.port': 'fake'}, open_port=port)
    link.read_frames()
    assert link.state == CONNECTED and link.device_ceiling == 0.2833
    assert link._port.written == [protocol.encode_hello()]


def test_a_ceiling_the_device_does_not_confirm_fails_the_handshake():
    v = protocol.encode_version('dev', 40000, 250, 10, 82.0, 0.2833, 0.2833)
    link = SerialLink(
        {'serial.port': 'fake', 'serial.duty_ceiling': 0.1, 'serial.hello_timeout': 0.1},
        open_port=fake_port(v),
    )  # ignores C frames
    pump(link, 1.0, until=lambda f: link.counters['handshake_failures'] > 0)
    assert link.state == DISCONNECTED and link.counters['connects'] == 0
    assert any("device 'dev' did not confirm the duty ceiling 0.1" in e and 'reports 0.2833' in e
               for e in link.pop_events())
    with pytest.raises(ValueError, match='serial.duty_ceiling'):
        SerialLink({'serial.duty_ceiling': -0.5})


def test_an_unasked_version_frame_while_connected_is_a_reboot():
    v = protocol.encode_version('dev', 40000, 250, 10, 82.0, 0.2833, 0.2833)
    link = SerialLink({'serial.port': 'fake'}, open_port=fake_port(v))
    link.read_frames()
    assert link.state == CONNECTED and link.counters['reboots'] == 0
    link.pop_events()
    link._port._out += v + protocol.encode_sample(0, 0, 0, 25.0, 25.0)
    assert link.read_frames() == []           # the frames after a reboot come with the next call
    assert len(link.read_frames()) == 1
    assert link.state == CONNECTED and link.counters['reboots'] == 1
    assert [e for e in link.pop_events() if e.startswith('device rebooted')]


def test_ceiling_clamp_and_trip_reset_against_the_virtual_device(config, link_path):
    config = load_config(
        overrides={'virtual_device.trip_temperature': 27.0, 'virtual_device.trip_hysteresis': 1.0}
    )
    with VirtualDevice(config, link=link_path, lockstep=True, timeout=5.0) as device:
        link = SerialLink({'serial.port': link_path, 'serial.duty_ceiling': 0.15})
        frames = pump(link, 10.0, until=lambda f: len(f) >= 3, duty=(0.25, 0.0))
        assert link.device_ceiling == 0.15 and link.device_trip_limit == 27.0
        assert frames[-1].flags & protocol.FLAG_CLAMPED
        assert np.allclose(device.rig.applied_duty, [0.15, 0.0], atol=1e-3)
        frames = pump(
            link, 20.0, until=lambda f: f and f[-1].flags & protocol.FLAG_TRIP_1, duty=(0.15, 0.1)
        )
        hot = frames[-1]
        assert (
            hot.flags & protocol.FLAG_TRIP_1
            and not hot.flags & protocol.FLAG_TRIP_2
            and hot.ir1 >= 27.0
        )
        pump(link, 5.0, until=lambda f: len(f) >= 2, duty=(0.15, 0.1))
        assert np.all(device.rig.applied_duty == 0.0)  # a trip turns both outputs off
        assert link.send_reset(1)  # still hot: refused
        frames = pump(link, 5.0, until=lambda f: len(f) >= 2, duty=(0.0, 0.0))
        assert frames[-1].flags & protocol.FLAG_TRIP_1 and device.protection.resets_refused == 1
        pump(
            link, 60.0, until=lambda f: f and f[-1].ir1 < 25.5, duty=(0.0, 0.0)
        )  # cools in lockstep
        assert link.send_reset(3)
        frames = pump(link, 5.0, until=lambda f: len(f) >= 3, duty=(0.1, 0.1))
        assert not frames[-1].flags & (protocol.FLAG_TRIP_1 | protocol.FLAG_TRIP_2)
        assert np.allclose(device.rig.applied_duty, [0.1, 0.1], atol=1e-3)
        link.close()
    with pytest.raises(ValueError):
        link.send_reset(4)


def test_virtual_device_sensor_fault_turns_that_output_off(config, link_path):
    with VirtualDevice(config, link=link_path, lockstep=True, timeout=5.0) as device:
        link = SerialLink({'serial.port': link_path})
        pump(link, 10.0, until=lambda f: len(f) >= 3, duty=(0.1, 0.2))
        assert np.allclose(device.rig.applied_duty, [0.1, 0.2], atol=1e-3)
        device.sensor_faults[1] = True
        frames = pump(link, 10.0, until=lambda f: len(f) >= 3, duty=(0.1, 0.2))
        assert frames[-1].flags & protocol.FLAG_SENSOR_2_FAULT and np.isnan(frames[-1].ir2)
        assert np.allclose(device.rig.applied_duty, [0.1, 0.0], atol=1e-3)
        device.sensor_faults[1] = False  # not latched: back as soon as the sensor reads again
        frames = pump(link, 10.0, until=lambda f: len(f) >= 3, duty=(0.1, 0.2))
        assert not frames[-1].flags & protocol.FLAG_SENSOR_2_FAULT
        assert np.allclose(device.rig.applied_duty, [0.1, 0.2], atol=1e-3)
        link.close()


def test_device_protection_status_names_the_tripped_bundle():
    from scp_ros.hardware.serial_status import device_protection_status
    dev = protocol.VersionFrame(2, 'dev', 40000, 250, 10, 82.0, 0.2, 0.2833)
    level, text = device_protection_status(protocol.FLAG_TRIP_2 | protocol.FLAG_CLAMPED, dev)
    assert level == 2 and 'trip of bundle 2 at its 82.00 degC limit' in text
    assert device_protection_status(protocol.FLAG_CLAMPED, dev) == (
        1,
        'device clamped a duty to its ceiling 0.2',
    )
    assert device_protection_status(
        protocol.FLAG_WATCHDOG | protocol.FLAG_SENSOR_1_FAULT, dev
    ) == (0, '')


@pytest.mark.slow
def test_virtual_device_answers_other_versions_and_takes_one_ceiling_per_connection(
    config, link_path
):
    import serial

    def answers(port, data, wait=0.5):
        port.write(data)
        parser, frames, end = protocol.FrameParser(), [], time.monotonic() + wait
        while time.monotonic() < end:
            frames += [
                f for f in parser.feed(port.read(4096)) if not isinstance(f, protocol.SampleFrame)
            ]
        return frames

    with VirtualDevice(config, link=link_path) as device:
        port = serial.serial_for_url(link_path, timeout=0.05)
        assert answers(port, protocol.encode_hello(1)) == [
            protocol.VersionFrame(2, 'scp-virtual-1', 40000, 250, 10, 82.0, 0.2833, 0.2833)]
        assert answers(port, protocol.encode_hello()) == [
            protocol.VersionFrame(2, 'scp-virtual-1', 40000, 250, 10, 82.0, 0.2833, 0.2833)]
        assert [f.ceiling for f in answers(port, protocol.encode_ceiling(0.5))] == [
            0.2833
        ]  # its maximum
        assert answers(port, protocol.encode_ceiling(0.1)) == []  # once per connection
        assert device.protection.ceiling == 2833 and device.protection.ceilings_ignored == 1
        assert [
            f.ceiling
            for f in answers(port, protocol.encode_hello() + protocol.encode_ceiling(0.1))
        ] == [
            0.2833,
            0.1,
        ]  # a new connection starts at the default and may set it again
        port.close()


@pytest.mark.slow
def test_device_reboot_is_an_event_and_splits_the_frames_at_it(config, link_path):
    with VirtualDevice(config, link=link_path) as device:
        link = SerialLink({'serial.port': link_path, 'serial.reconnect_period': 0.05})
        before = pump(link, 10.0, until=lambda f: len(f) >= 20, duty=(0.2, 0.2))
        assert link.state == CONNECTED and before[-1].t_ms > 500
        link.pop_events()
        device.reboot()
        # the call that sees the version frame returns only frames from before it, with the event
        events, batches = [], []
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not events:
            batches.append(link.read_frames(timeout=0.05))
            events = [e for e in link.pop_events() if e.startswith('device rebooted')]
        assert len(events) == 1 and link.counters['reboots'] == 1
        assert all(f.t_ms >= before[-1].t_ms for f in batches[-1])
        after = pump(link, 10.0, until=lambda f: len(f) >= 5, duty=(0.2, 0.2))
        assert after[0].t_ms < before[-1].t_ms        # the device clock restarted
        assert after[0].seq < 5
        assert link.state == CONNECTED and link.counters['connects'] == 1
        assert device.counters['reboots'] == 1
        link.close()
