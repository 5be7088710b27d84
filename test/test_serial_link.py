"""Host serial link against the virtual device on a pty: handshake, duties, watchdog, unplug."""
import os
import time

import numpy as np
import pytest

from scp_ros import protocol
from scp_ros.params import load_config
from scp_ros.serial_link import CONNECTED, DISCONNECTED, SerialLink
from scp_ros.virtual_device import VirtualDevice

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


def test_connects_streams_and_applies_duty(config, link_path):
    with VirtualDevice(config, link=link_path) as device:
        link = SerialLink({'serial.port': link_path, 'serial.reconnect_period': 0.05})
        frames = pump(link, 10.0, until=lambda f: len(f) >= 30, duty=(0.1, 0.25))
        assert link.state == CONNECTED
        assert any('connected' in e and 'protocol v1' in e for e in link.pop_events())
        assert link.device.period_us == 40000 and link.device.name == 'scp-virtual-1'
        assert len(frames) >= 30
        seqs = [f.seq for f in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert all(np.diff([f.t_ms for f in frames]) > 0)
        assert np.allclose(device.rig.applied_duty, [0.1, 0.25], atol=1e-3)
        assert frames[-1].flags & protocol.FLAG_WATCHDOG == 0
        assert link.dropped_frames == 0 and device.parser.bad_frames == 0
        link.close()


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
    """A port whose device answers the hello with another protocol version."""

    def __init__(self, *args, **kwargs):
        self.timeout = 0
        self._out = b''

    def reset_input_buffer(self):
        pass

    def write(self, data):
        if data.startswith(b'$H'):
            self._out += protocol.encode_version('future-dev', 40000, 250, 10, version=2)

    @property
    def in_waiting(self):
        return len(self._out)

    def read(self, n=1):
        out, self._out = self._out[:n], self._out[n:]
        return out

    def close(self):
        pass


def test_protocol_version_mismatch_is_refused():
    link = SerialLink({'serial.port': 'fake'}, open_port=_FakePort)
    link.read_frames()
    assert link.state == DISCONNECTED
    assert link.counters['handshake_failures'] == 1
    assert any('protocol version 2' in e for e in link.pop_events())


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
