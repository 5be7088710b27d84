"""The reference firmware's portable protocol code (firmware/scp_device/scp_protocol.c), compiled
with gcc and checked byte for byte against scp_ros.protocol."""
import random
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scp_ros import protocol as p

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / 'firmware'
GCC = shutil.which('gcc')
pytestmark = pytest.mark.skipif(GCC is None, reason='gcc is not installed')
COUNTERS = ('frames', 'bad_checksum', 'malformed', 'truncated', 'duplicate', 'out_of_order', 'lost',
            'resyncs', 'noise_bytes')


@pytest.fixture(scope='module')
def harness(tmp_path_factory):
    exe = tmp_path_factory.mktemp('fw') / 'harness'
    subprocess.run([GCC, '-std=c99', '-Wall', '-Wextra', '-Wpedantic', '-Werror', '-O2',
                    f'-I{FIRMWARE / "scp_device"}', '-o', str(exe),
                    str(FIRMWARE / 'test' / 'protocol_harness.c'),
                    str(FIRMWARE / 'scp_device' / 'scp_protocol.c')],
                   check=True, capture_output=True, timeout=60)
    return exe


def run(harness, *args, data: bytes) -> bytes:
    return subprocess.run([str(harness), *args], input=data, capture_output=True, check=True,
                          timeout=30).stdout


def c_parse(harness, data: bytes):
    frames, counters = [], None
    for line in run(harness, 'parse', data=data).decode().splitlines():
        kind, *v = line.split()
        if kind == 'D':
            frames.append(p.DutyFrame(int(v[0]), int(v[1]) / p.DUTY_SCALE, int(v[2]) / p.DUTY_SCALE))
        elif kind == 'H':
            frames.append(p.HelloFrame(int(v[0])))
        else:
            counters = dict(zip(COUNTERS, map(int, v)))
    return frames, counters


def py_parse(data: bytes):
    parser = p.FrameParser()
    return parser.feed(data), dict(parser.counters)


def test_c_encoder_matches_python_byte_for_byte(harness):
    rng = random.Random(5)
    lines, expected = [], b''
    for i in range(2000):
        seq, t, counts = (65000 + i) % 65536, rng.randrange(2**32), rng.randint(-2**31, 2**31 - 1)
        ir1, ir2, flags = rng.randint(-5000, 60000), rng.randint(-5000, 60000), rng.choice([0, 1])
        lines.append(f'S {seq} {t} {counts} {ir1} {ir2} {flags}')
        expected += p.encode_sample(seq, t, counts, ir1 / 100, ir2 / 100, flags)
    lines.append('V scp-uno-1 40000 250 10')
    expected += p.encode_version('scp-uno-1', 40000, 250, 10)
    out = run(harness, 'encode', data=('\n'.join(lines) + '\n').encode())
    assert out == expected
    assert len(p.FrameParser().feed(out)) == 2001


def corrupted_command_stream(seed: int, n: int) -> bytes:
    """Duty and hello frames with bit flips, truncations, noise, duplicates and reordering."""
    rng = random.Random(seed)
    stream = bytearray()
    sent = []
    for seq in range(n):
        if rng.random() < 0.01:
            stream += p.encode_hello()
        line = bytearray(p.encode_duty(seq % 65536, rng.randint(0, 10000) / 1e4, rng.randint(0, 10000) / 1e4))
        roll = rng.random()
        if roll < 0.08:
            for b in rng.sample(range(8 * (len(line) - 1)), rng.randint(1, 3)):
                line[b // 8] ^= 1 << (b % 8)
        elif roll < 0.14:
            line = line[:rng.randrange(1, len(line) - 1)]
        elif roll < 0.17:
            stream += bytes(rng.randrange(256) for _ in range(rng.randint(1, 12)))
        stream += line
        sent.append(bytes(line))
        if rng.random() < 0.03:
            stream += sent[-1]
        elif rng.random() < 0.03 and len(sent) > 10:
            stream += sent[-rng.randint(2, 10)]
    return bytes(stream)


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_c_parser_agrees_with_python_on_corrupted_streams(harness, seed):
    data = corrupted_command_stream(seed, 3000)
    c_frames, c_counters = c_parse(harness, data)
    py_frames, py_counters = py_parse(data)
    assert c_frames == py_frames
    assert c_counters == {k: py_counters[k] for k in COUNTERS}
    assert len(c_frames) > 2000 and c_counters['bad_checksum'] > 0 and c_counters['duplicate'] > 0


@given(st.lists(st.one_of(st.binary(max_size=40),
                          st.builds(p.encode_duty, st.integers(0, 65535), st.just(0.5), st.just(0.25)),
                          st.just(p.encode_hello())), max_size=30))
@settings(max_examples=40, deadline=None)
def test_c_parser_agrees_with_python_on_arbitrary_bytes(harness, chunks):
    data = b''.join(chunks)
    c_frames, c_counters = c_parse(harness, data)
    py_frames, py_counters = py_parse(data)
    assert c_frames == py_frames
    assert c_counters == {k: py_counters[k] for k in COUNTERS}


def test_c_watchdog_turns_outputs_off_after_timeout_and_survives_clock_wrap(harness):
    script = '\n'.join([
        'O 0',                       # nothing received yet: off
        'F 1000 5000 2500', 'O 1000', 'O 1250', 'O 1251',
        f'F {2**32 - 100} 100 200', 'O 50', 'O 151',
    ]) + '\n'
    out = run(harness, 'watchdog', '250', data=script.encode()).decode().split('\n')
    assert out[:6] == ['0 0 1', '5000 2500 0', '5000 2500 0', '0 0 1', '100 200 0', '0 0 1']


AVR_CORE = Path('/usr/share/arduino/hardware/arduino/avr')  # Debian's arduino-core-avr


@pytest.mark.skipif(shutil.which('avr-g++') is None or not (AVR_CORE / 'cores/arduino/Arduino.h').exists(),
                    reason='no AVR toolchain (Debian: gcc-avr avr-libc arduino-core-avr)')
def test_sketch_compiles_for_arduino_uno(tmp_path):
    flags = ['-mmcu=atmega328p', '-DF_CPU=16000000L', '-DARDUINO=10819', '-DARDUINO_AVR_UNO',
             '-DARDUINO_ARCH_AVR', '-Os', '-Wall', '-Wextra', '-Werror',
             f'-I{AVR_CORE / "cores/arduino"}', f'-I{AVR_CORE / "variants/standard"}',
             f'-I{AVR_CORE / "libraries/Wire/src"}', f'-I{FIRMWARE / "scp_device"}']
    subprocess.run(['avr-gcc', *flags, '-std=gnu11', '-c', str(FIRMWARE / 'scp_device' / 'scp_protocol.c'),
                    '-o', str(tmp_path / 'scp_protocol.o')], check=True, capture_output=True, timeout=120)
    subprocess.run(['avr-g++', *flags, '-std=gnu++11', '-fno-exceptions', '-x', 'c++', '-include', 'Arduino.h',
                    '-c', str(FIRMWARE / 'scp_device' / 'scp_device.ino'), '-o', str(tmp_path / 'sketch.o')],
                   check=True, capture_output=True, timeout=120)
