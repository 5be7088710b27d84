"""
The hardware path end to end in simulation gives the topic backend's result.

run_experiment.sh with the serial backend (plant_sim as a virtual serial device on a pty,
sensor_bridge speaking protocol v2 to it) gives the topic backend's result within 0.05 deg.
"""
import json
import os
from pathlib import Path
import subprocess

import numpy as np

from scp_ros.metrics import RunLog

ROOT = Path(__file__).resolve().parents[1]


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
    return (json.loads((folder / 'metrics.json').read_text()),
            RunLog.load_npz(folder / f'{name}.npz'))


def test_serial_backend_matches_topic_backend(tmp_path):
    m_topic, log_topic = run(tmp_path, 'topic', 91 + os.getpid() % 4)
    m_serial, log_serial = run(tmp_path, 'serial', 95 + os.getpid() % 4)
    assert len(log_serial.t) == len(log_topic.t) == 200
    assert np.degrees(np.max(np.abs(log_serial.theta - log_topic.theta))) < 0.05
    assert abs(m_serial['max_abs_error_deg'] - m_topic['max_abs_error_deg']) < 0.05
    assert m_serial['temperature_limit_violations'] == 0


def test_firmware_backend_matches_topic_backend_on_angle_steps(tmp_path):
    """
    Run 40 s of angle_steps (the first settle window and a T_s step) on both backends.

    The firmware's real PWM ((OCR1x + 1) / 1024 of the period), its serial latency and its IR
    read instant differ from the topic backend's ideal DAQ by little enough for the same angle
    error.
    """
    m_topic, log_topic = run(tmp_path, 'topic', 91 + os.getpid() % 4, 'angle_steps', 40.0)
    m_fw, log_fw = run(tmp_path, 'firmware', 95 + os.getpid() % 4, 'angle_steps', 40.0)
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
