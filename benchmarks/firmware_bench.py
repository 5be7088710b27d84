"""
The shipped firmware in the rig emulator: emulation speed and loop time.

How fast the emulation runs (emulated seconds per wall second) and the firmware's loop time
measured in emulation (cycles between consecutive passes of ``loop()``, i.e. between its
``wdt_reset`` instructions). Figures only.
"""
from __future__ import annotations

import select
import tempfile
import time

from scp_ros.hardware import protocol as p
from scp_ros.sim.firmware_rig import build, F_CPU, FirmwareRig
import serial


def _loop_figures(rig: FirmwareRig) -> dict:
    lt = rig.loop_time
    if lt is None:
        return {}
    return {'loop_passes': lt.passes,
            'loop_cycles': {'min': lt.min_cycles, 'median': lt.median_cycles,
                            'max': lt.max_cycles},
            'loop_us': {k: v * 1e6 / F_CPU for k, v in (('min', lt.min_cycles),
                                                        ('median', lt.median_cycles),
                                                        ('max', lt.max_cycles))}}


def _run(cfg, mode: str, seconds: float, answer: bool) -> dict:
    """
    Run ``seconds`` of emulated time with a host on the pty.

    ``answer``: the host answers every sample frame with a duty frame at once (the loop then also
    parses frames and drives PWM).
    """
    with tempfile.TemporaryDirectory(prefix='scp_fw_bench_') as tmp:
        rig = FirmwareRig(cfg, link=f'{tmp}/pty', mode=mode, hold_timeout=1.0)
        rig.start()
        port = serial.Serial(rig.path, 115200, timeout=0)
        parser = p.FrameParser()
        seq = samples = 0
        wall0 = time.monotonic()
        try:
            while rig.t < seconds:
                rig.wait_until(0.0)   # raises if the emulator died
                # a host that waits for bytes, not for a count
                select.select([port.fd], [], [], 0.05)
                for frame in parser.feed(port.read(4096)):
                    if isinstance(frame, p.SampleFrame):
                        samples += 1
                        if answer:
                            port.write(p.encode_duty(seq, 0.2, 0.1))
                            seq = (seq + 1) % p.SEQ_MODULUS
            wall = time.monotonic() - wall0
            emulated = rig.t
        finally:
            port.close()
            rig.stop()
        return {'mode': mode, 'host_answers': answer, 'emulated_s': emulated, 'wall_s': wall,
                'emulated_s_per_wall_s': emulated / wall, 'samples': samples, **_loop_figures(rig)}


def measure(cfg, quick: bool) -> dict:
    build()
    seconds = 3.0 if quick else 20.0
    return {'free_no_answers': _run(cfg, 'free', seconds, answer=False),
            'lockstep_answered': _run(cfg, 'lockstep', seconds, answer=True)}
