"""
The reference firmware's portable C code against scp_ros.hardware.protocol and device_protection.

The firmware's protocol and protection code (firmware/scp_device/scp_protocol.c, scp_protection.c)
is compiled with gcc and checked byte for byte against scp_ros.hardware.protocol and decision for
decision against scp_ros.sim.device_protection.
"""
from pathlib import Path
import random
import subprocess

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from scp_ros.hardware import protocol as p
from scp_ros.sim import device_protection as dp

pytestmark = pytest.mark.firmware
ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / 'firmware'
GCC = 'gcc'  # scripts/test.sh installs it with the AVR toolchain when missing
COUNTERS = (
    'frames',
    'bad_checksum',
    'malformed',
    'truncated',
    'duplicate',
    'out_of_order',
    'lost',
    'resyncs',
    'noise_bytes',
)


@pytest.fixture(scope='module')
def harness(tmp_path_factory):
    exe = tmp_path_factory.mktemp('fw') / 'harness'
    subprocess.run([GCC, '-std=c99', '-Wall', '-Wextra', '-Wpedantic', '-Werror', '-O2',
                    f'-I{FIRMWARE / "scp_device"}', '-o', str(exe),
                    str(FIRMWARE / 'test' / 'protocol_harness.c'),
                    str(FIRMWARE / 'scp_device' / 'scp_protocol.c'),
                    str(FIRMWARE / 'scp_device' / 'scp_protection.c')],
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
            frames.append(
                p.DutyFrame(int(v[0]), int(v[1]) / p.DUTY_SCALE, int(v[2]) / p.DUTY_SCALE)
            )
        elif kind == 'H':
            frames.append(p.HelloFrame(int(v[0])))
        elif kind == 'C':
            frames.append(p.CeilingFrame(int(v[0]) / p.DUTY_SCALE))
        elif kind == 'R':
            frames.append(p.ResetFrame(int(v[0])))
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
        ir1, ir2, flags = rng.randint(-5000, 60000), rng.randint(-5000, 60000), rng.randrange(64)
        lines.append(f'S {seq} {t} {counts} {ir1} {ir2} {flags}')
        expected += p.encode_sample(seq, t, counts, ir1 / 100, ir2 / 100, flags)
    versions = [('scp-uno-1', 40000, 250, 10, 8200, 2833, 2833), ('x', 1, 1, 0, -27315, 0, 10000),
                ('scp-uno-1', 2**32 - 1, 65535, 16, -1, 10000, 10000)]
    for name, period, timeout, bits, trip, ceiling, ceiling_max in versions:
        lines.append(f'V {name} {period} {timeout} {bits} {trip} {ceiling} {ceiling_max}')
        expected += p.encode_version(
            name, period, timeout, bits, trip / 100, ceiling / 1e4, ceiling_max / 1e4
        )
    out = run(harness, 'encode', data=('\n'.join(lines) + '\n').encode())
    assert out == expected
    assert out.endswith(
        b'$V,2,scp-uno-1,4294967295,65535,16,-1,10000,10000*'
        + f'{p.crc16(b"V,2,scp-uno-1,4294967295,65535,16,-1,10000,10000"):04X}'.encode()
        + b'\n'
    )
    parsed = p.FrameParser().feed(out)
    assert len(parsed) == 2003
    assert parsed[-3] == p.VersionFrame(2, 'scp-uno-1', 40000, 250, 10, 82.0, 0.2833, 0.2833)


def corrupted_command_stream(seed: int, n: int) -> bytes:
    """
    Build a seeded stream of duty, hello, ceiling and reset frames, corrupted.

    The corruptions are bit flips, truncations, noise, duplicates and reordering.
    """
    rng = random.Random(seed)
    stream = bytearray()
    sent = []
    for seq in range(n):
        if rng.random() < 0.01:
            stream += p.encode_hello()
        if rng.random() < 0.01:
            stream += p.encode_ceiling(rng.randint(0, 10000) / 1e4)
        if rng.random() < 0.01:
            stream += p.encode_reset(rng.randint(1, 3))
        line = bytearray(
            p.encode_duty(seq % 65536, rng.randint(0, 10000) / 1e4, rng.randint(0, 10000) / 1e4)
        )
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


@given(
    st.lists(
        st.one_of(
            st.binary(max_size=40),
            st.builds(p.encode_duty, st.integers(0, 65535), st.just(0.5), st.just(0.25)),
            st.just(p.encode_hello()),
            st.builds(p.encode_ceiling, st.integers(0, 10000).map(lambda c: c / 1e4)),
            st.builds(p.encode_reset, st.integers(1, 3)),
            st.sampled_from([b'$C,10001*', b'$R,0*', b'$R,4*', b'$C,-1*', b'$C,1,2*', b'$R*']).map(
                lambda h: h + f'{p.crc16(h[1:-1]):04X}\n'.encode()
            ),
        ),
        max_size=30,
    )
)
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


def test_mlx90614_pec_matches_the_datasheet_example_and_python(harness):
    # MLX90614 datasheet SMBus read example: SA 0x5A, RAM 0x07, data 0x3AD2, PEC 0x30
    assert dp.mlx90614_pec(0x5A, 0x07, 0xD2, 0x3A) == 0x30
    assert run(harness, 'mlx', data=b'P 180 7 181 210 58\n') == b'48\n'
    assert dp.mlx90614_decode(0x5A, 0x07, 0xD2, 0x3A, 0x30) == 2801  # 28.01 degC
    assert dp.mlx90614_decode(0x5A, 0x07, 0xD2, 0x3A, 0x31) is None


@given(
    st.lists(
        st.tuples(
            st.sampled_from([0x5A, 0x5B]),
            st.sampled_from([0x06, 0x07]),
            st.integers(0, 255),
            st.integers(0, 255),
            st.one_of(st.none(), st.integers(0, 255)),
        ),
        min_size=1,
        max_size=60,
    )
)
@settings(max_examples=40, deadline=None)
def test_c_thermometer_read_checks_agree_with_python(harness, reads):
    """
    The C thermometer-read checks (PEC, error flag, range) agree with the Python ones.

    The C decoder accepts exactly what the Python one does (``None``: the right PEC, so mostly
    valid reads).
    """
    lines, expected = [], []
    for address, command, lsb, msb, pec in reads:
        pec = dp.mlx90614_pec(address, command, lsb, msb) if pec is None else pec
        lines.append(f'{address} {command} {lsb} {msb} {pec}')
        value = dp.mlx90614_decode(address, command, lsb, msb, pec)
        expected.append('0' if value is None else f'1 {value}')
    out = run(harness, 'mlx', data=('\n'.join(lines) + '\n').encode()).decode().splitlines()
    assert out == expected


def py_protect(args: tuple[int, int, int, int], script: list[str]) -> list[str]:
    """Run the harness's protect mode, step for step, on scp_ros.sim.device_protection."""
    d = dp.DeviceProtection(*args)
    out = []
    for line in script:
        kind, *v = line.split()
        n = [int(x) for x in v]
        if kind == 'O':
            d.observe(n[0], n[2] if n[1] else None)
        elif kind == 'H':
            d.connect()
        elif kind == 'C':
            out.append(f'c {int(d.set_ceiling(n[0]))} {d.ceiling}')
        elif kind == 'R':
            out.append(f'r {d.reset(n[0])} {d.resets_refused}')
        elif kind == 'D':
            out.append(f'd {d.clamp(n[0])} {d.clamp(n[1])}')
        elif kind == 'U':
            out.append('u %d %d' % d.outputs(n[0], n[1]))
        elif kind == 'F':
            out.append(f'f {d.take_flags()}')
    return out


def c_protect(harness, args, script: list[str]) -> list[str]:
    return (
        run(harness, 'protect', *map(str, args), data=('\n'.join(script) + '\n').encode())
        .decode()
        .splitlines()
    )


steps = st.one_of(
    st.builds(lambda b, valid, t: f'O {b} {int(valid)} {t}', st.integers(0, 1), st.booleans(),
              st.integers(6000, 9000)),
    st.just('H'), st.just('F'),
    st.builds('C {}'.format, st.integers(0, 10000)), st.builds('R {}'.format, st.integers(1, 3)),
    st.builds('D {} {}'.format, st.integers(0, 10000), st.integers(0, 10000)),
    st.builds('U {} {}'.format, st.integers(0, 10000), st.integers(0, 10000)))


PROTECTION_ARGS = [(8200, 1000, 2833, 2833), (5000, 0, 1000, 10000), (8000, 500, 9000, 4000)]


@given(st.lists(steps, max_size=80), st.sampled_from(PROTECTION_ARGS))
@settings(max_examples=60, deadline=None)
def test_c_protection_agrees_with_python_step_for_step(harness, script, args):
    assert c_protect(harness, args, script) == py_protect(args, script)


def test_c_protection_trips_latches_and_resets_only_when_cool(harness):
    args = (dp.TRIP_CENTI_C, dp.HYSTERESIS_CENTI_C, dp.CEILING_MAX, dp.CEILING_MAX)
    script = [
        'U 1000 1000',  # no valid read yet: both sensors faulted
        'F',
        'O 0 1 5000',
        'O 1 1 5000',
        'U 1000 1000',
        'F',
        'D 5000 2000',
        'F',
        'F',  # clamped to 2833, flagged once
        'O 0 1 8200',
        'U 1000 1000',
        'F',  # 82.00 degC trips bundle 1: both off
        'O 0 1 7500',
        'R 1',
        'U 1000 1000',  # 75 degC: above 82 - 10, refused
        'O 0 0 0',
        'O 0 1 6000',
        'U 1000 1000',
        'F',  # cooled, still latched
        'O 1 0 0',
        'U 1000 1000',
        'R 3',
        'U 1000 1000',
        'F',  # bundle 2 faulted: only its output off
        'C 9000',
        'C 1000',
        'H',
        'C 1000',
        'D 2000 500',
        'F',
    ]
    out = c_protect(harness, args, script)
    assert out == py_protect(args, script)
    assert out == [
        'u 0 0',
        f'f {p.FLAG_SENSOR_1_FAULT | p.FLAG_SENSOR_2_FAULT}',
        'u 1000 1000',
        'f 0',
        'd 2833 2000',
        f'f {p.FLAG_CLAMPED}',
        'f 0',
        'u 0 0',
        f'f {p.FLAG_TRIP_1}',
        'r 1 1',
        'u 0 0',
        'u 0 0',
        f'f {p.FLAG_TRIP_1}',
        'u 0 0',
        'r 0 1',
        'u 1000 0',
        f'f {p.FLAG_SENSOR_2_FAULT}',
        'c 1 2833',
        'c 0 2833',
        'c 1 1000',
        'd 1000 500',
        f'f {p.FLAG_SENSOR_2_FAULT | p.FLAG_CLAMPED}',
    ]


@pytest.mark.parametrize(
    'script, expected',
    [
        (
            ['O 0 1 2500', 'O 1 1 8199', 'F', 'O 1 1 8200', 'F'],
            ['f 0', f'f {p.FLAG_TRIP_2}'],
        ),  # trip at the limit
        (
            ['O 0 1 2500', 'O 1 1 8300', 'O 1 1 7200', 'R 2', 'O 1 1 7199', 'R 2', 'F'],
            ['r 2 1', 'r 0 1', 'f 0'],
        ),  # 72 degC
        (
            [
                'O 1 1 2500',
                'O 0 1 8300',
                'O 0 1 6000',
                'O 0 0 0',
                'R 1',
                'F',
            ],  # faulted: cause unknown, refused
            ['r 1 1', f'f {p.FLAG_TRIP_1 | p.FLAG_SENSOR_1_FAULT}'],
        ),
        (
            [
                'O 0 1 2500',
                'O 1 1 2500',
                'D 2833 2834',
                'F',
                'C 20000',
                'D 10000 0',
                'F',
            ],  # the maximum holds
            ['d 2833 2833', f'f {p.FLAG_CLAMPED}', 'c 1 2833', 'd 2833 0', f'f {p.FLAG_CLAMPED}'],
        ),
    ],
)
def test_c_protection_limits_at_their_boundaries(harness, script, expected):
    args = (dp.TRIP_CENTI_C, dp.HYSTERESIS_CENTI_C, dp.CEILING_MAX, dp.CEILING_MAX)
    assert c_protect(harness, args, script) == expected == py_protect(args, script)


UNO_FLASH = 32256   # 32 KiB less the Uno's 512-byte Optiboot bootloader
UNO_RAM = 2048


def test_firmware_builds_for_the_uno_with_the_makefile_and_fits(tmp_path):
    """
    Build the firmware for the Uno with firmware/Makefile; flash and static RAM leave room.

    The Makefile (arduino-mk, the IDE's Uno flags, -Werror on the project's sources) builds the
    ELF and hex from a clean object directory; a quarter of the RAM is left for the stack.
    """
    obj = tmp_path / 'build'
    proc = subprocess.run(['make', '-C', str(FIRMWARE), f'OBJDIR={obj}'], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    compiles = [line for line in proc.stdout.splitlines()
                if ' -c ' in line and 'scp_device/' in line]
    assert len(compiles) == 3 and all('-Werror' in line and '-mmcu=atmega328p' in line
                                      for line in compiles)
    assert (obj / 'scp_device.hex').stat().st_size > 0
    size = subprocess.run(['avr-size', '-A', str(obj / 'scp_device.elf')], capture_output=True,
                          text=True, check=True).stdout
    sections = {f[0]: int(f[1]) for f in (line.split() for line in size.splitlines())
                if len(f) >= 2 and f[1].isdigit()}
    flash = sections['.text'] + sections.get('.data', 0)
    ram = sections.get('.data', 0) + sections.get('.bss', 0)
    print(f'firmware: {flash} bytes flash of {UNO_FLASH}, {ram} bytes static RAM of {UNO_RAM}')
    assert flash <= UNO_FLASH and ram <= UNO_RAM * 3 // 4
