"""
The hardware path end to end in simulation gives the topic backend's result.

run_experiment.sh with the serial backend (plant_sim as a virtual serial device on a pty,
sensor_bridge speaking protocol v2 to it), or the firmware backend, gives the topic backend's
result within 0.05 deg.

Each test's runs share one ROS domain in 1-9, a range no other test file uses (the others
claim theirs in 10-232 with :mod:`ros_domains`' lock files): the
first free one from the process id on, held with a lock file while the test runs, so a
concurrent pytest session on this machine takes another. A neighbour's graph in the run's
domain and namespace feeds its messages into the run (its ``sim/ground_truth`` rows into the
bag, its ``pwm_cmd`` publisher into the bridge, which then holds zero heating), which is what
made these runs fail under load: :func:`assert_own_graph_only` checks for both, and that the
firmware emulator never ran on after its lockstep hold timed out.
"""
import fcntl
import json
import os
from pathlib import Path
import subprocess
import tempfile

import numpy as np
import pytest

from scp_ros.cli.plot import read_bag
from scp_ros.experiments.metrics import RunLog
from scp_ros.layouts import GroundTruth

ROOT = Path(__file__).resolve().parents[1]
DOMAINS = range(1, 10)


@pytest.fixture
def domain():
    """Hold a ROS domain in :data:`DOMAINS` that no other session on this machine holds."""
    first = os.getpid() % len(DOMAINS)
    order = [DOMAINS[(first + k) % len(DOMAINS)] for k in range(len(DOMAINS))]
    for k, candidate in enumerate(order):
        lock = open(Path(tempfile.gettempdir()) / f'scp_ros_test_domain_{candidate}.lock', 'w')
        try:
            # the last candidate is waited for: a session on every domain is only a matter of time
            fcntl.flock(lock, fcntl.LOCK_EX | (0 if k == len(order) - 1 else fcntl.LOCK_NB))
        except BlockingIOError:
            lock.close()
            continue
        try:
            yield candidate
        finally:
            lock.close()
        return


def assert_own_graph_only(folder: Path) -> None:
    """
    Check that the bag of a lockstep run holds only its own graph.

    ``sim/ground_truth`` stamps rise one sample period at a time, and the bridge never saw a
    second ``pwm_cmd`` publisher; with the firmware, no lockstep hold ran out
    (``firmware.hold_timeout``) before the host's answer.
    """
    topics, values = read_bag(folder / 'run')
    t = GroundTruth.columns([m.data for m in topics['sim/ground_truth']])['t']
    steps = np.round(np.diff(t) * values['sample_rate']).astype(int)
    assert np.all(steps == 1), \
        f'sim/ground_truth stamps out of sequence: {t[1:][steps != 1][:5]} ...'

    def values_of(node: str, key: str) -> list[int]:
        return [int(kv.value) for arr in topics['diagnostics'] for s in arr.status
                if s.name.endswith(node) for kv in s.values if kv.key == key]
    trips = values_of('sensor_bridge', 'safety.trip_commanders')
    assert trips and max(trips) == 0, 'the bridge saw a second publisher on pwm_cmd'
    holds = values_of('plant_sim', 'device.hold_timeouts')
    assert max(holds, default=0) == 0, \
        f'{max(holds)} lockstep holds of the firmware emulator timed out'


def run(tmp_path: Path, backend: str, domain: int, name: str = 'composite_sine',
        duration: float = 8.0) -> tuple[dict, RunLog]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               SCP_ROS_VENV=os.environ.get('SCP_ROS_VENV', str(ROOT / '.venv')))
    out = tmp_path / f'{name}_{backend}'
    proc = subprocess.run([str(ROOT / 'scripts' / 'run_experiment.sh'), name,
                           '--duration', str(duration), '--backend', backend, '--out', str(out)],
                          env=env, capture_output=True, text=True, timeout=600,
                          start_new_session=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    folder = out / name
    assert_own_graph_only(folder)
    return (json.loads((folder / 'metrics.json').read_text()),
            RunLog.load_npz(folder / f'{name}.npz'))


@pytest.mark.ros
@pytest.mark.slow
def test_serial_backend_matches_topic_backend(tmp_path, domain):
    m_topic, log_topic = run(tmp_path, 'topic', domain)
    m_serial, log_serial = run(tmp_path, 'serial', domain)
    assert len(log_serial.t) == len(log_topic.t) == 200
    assert np.degrees(np.max(np.abs(log_serial.theta - log_topic.theta))) < 0.05
    assert abs(m_serial['max_abs_error_deg'] - m_topic['max_abs_error_deg']) < 0.05
    assert m_serial['temperature_limit_violations'] == 0


@pytest.mark.ros
@pytest.mark.firmware
@pytest.mark.slow
def test_firmware_backend_matches_topic_backend_on_angle_steps(tmp_path, domain):
    """
    Run 40 s of angle_steps (the first settle window and a T_s step) on both backends.

    The firmware's real PWM ((OCR1x + 1) / 1024 of the period), its serial latency and its IR
    read instant differ from the topic backend's ideal DAQ by little enough for the same angle
    error.
    """
    m_topic, log_topic = run(tmp_path, 'topic', domain, 'angle_steps', 40.0)
    m_fw, log_fw = run(tmp_path, 'firmware', domain, 'angle_steps', 40.0)
    assert len(log_fw.t) == len(log_topic.t) == 1000
    print(f"max angle error: topic {m_topic['max_abs_error_deg']:.4f} deg, firmware "
          f"{m_fw['max_abs_error_deg']:.4f} deg; "
          f"max true temperature {m_fw['max_temperature_c']:.2f} degC")
    assert abs(m_fw['max_abs_error_deg'] - m_topic['max_abs_error_deg']) < 0.05
    assert m_fw['temperature_limit_violations'] == 0 and m_fw['max_temperature_c'] < log_fw.T_max


def test_unknown_backend_is_refused(tmp_path):
    proc = subprocess.run([str(ROOT / 'scripts' / 'run_experiment.sh'), 'composite_sine',
                           '--backend', 'usb'], capture_output=True, text=True, timeout=60)
    assert (proc.returncode == 2
            and "--backend must be topic, serial or firmware, not 'usb'" in proc.stderr)
