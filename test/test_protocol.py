"""Serial protocol: round trips, checksum, and a streaming parser that survives any byte stream."""
import math
import random

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from scp_ros.hardware import protocol as p

samples = st.builds(
    p.SampleFrame,
    seq=st.integers(0, 65535),
    t_ms=st.integers(0, 2**32 - 1),
    counts=st.integers(-(2**31), 2**31 - 1),
    ir1=st.integers(-5000, 40000).map(lambda c: c / 100),
    ir2=st.integers(-5000, 40000).map(lambda c: c / 100),
    flags=st.sampled_from([0, p.FLAG_WATCHDOG, p.FLAG_TRIP_1 | p.FLAG_CLAMPED, p.FLAG_TRIP_2]),
)
duties = st.builds(
    p.DutyFrame,
    seq=st.integers(0, 65535),
    d1=st.integers(0, 10000).map(lambda d: d / 10000),
    d2=st.integers(0, 10000).map(lambda d: d / 10000),
)
hellos = st.builds(p.HelloFrame, version=st.integers(0, 65535))
versions = st.builds(
    p.VersionFrame,
    version=st.integers(0, 65535),
    name=st.text(
        st.characters(min_codepoint=33, max_codepoint=126, blacklist_characters=',*$'),
        min_size=1,
        max_size=20,
    ),
    period_us=st.integers(1, 2**32 - 1),
    timeout_ms=st.integers(1, 65535),
    pwm_bits=st.integers(0, 32),
    trip_c=st.integers(-(2**31), 2**31 - 1).map(lambda c: c / 100),
    ceiling=st.integers(0, 10000).map(lambda d: d / 10000),
    ceiling_max=st.integers(0, 10000).map(lambda d: d / 10000),
)
ceilings = st.builds(p.CeilingFrame, st.integers(0, 10000).map(lambda d: d / 10000))
resets = st.builds(p.ResetFrame, st.integers(1, 3))
frames = st.one_of(samples, duties, hellos, versions, ceilings, resets)


def test_known_frame_and_checksum():
    # CRC-16/CCITT-FALSE check value: crc("123456789") = 0x29B1
    assert p.crc16(b'123456789') == 0x29B1
    line = p.encode_sample(7, 280, -12, 25.34, 80.0)
    assert (
        line
        == b'$S,7,280,-12,2534,8000,0*'
        + f'{p.crc16(b"S,7,280,-12,2534,8000,0"):04X}'.encode()
        + b'\n'
    )
    assert p.FrameParser().feed(line) == [p.SampleFrame(7, 280, -12, 25.34, 80.0, 0)]


@given(frames)
@settings(deadline=None)
def test_every_frame_round_trips(frame):
    parser = p.FrameParser()
    if isinstance(frame, p.VersionFrame) and frame.version != p.PROTOCOL_VERSION:
        assert parser.feed(p.encode(frame)) == [p.ForeignVersionFrame(frame.version, frame.name)]
    else:
        assert parser.feed(p.encode(frame)) == [frame]
    assert parser.bad_frames == 0


def test_version_2_frames_and_a_version_1_device():
    assert p.PROTOCOL_VERSION == 2
    line = p.encode_version('scp-uno-1', 40000, 250, 10, 82.0, 0.2833, 0.2833)
    assert line.startswith(b'$V,2,scp-uno-1,40000,250,10,8200,2833,2833*')
    assert p.encode_ceiling(0.25) == b'$C,2500*' + f'{p.crc16(b"C,2500"):04X}'.encode() + b'\n'
    assert p.encode_reset(3) == b'$R,3*' + f'{p.crc16(b"R,3"):04X}'.encode() + b'\n'
    # a v1 device's version frame (the firmware's before v2, seen in simavr) is read as foreign,
    # so the host can refuse it by name instead of timing out on a frame it cannot parse
    parser = p.FrameParser()
    assert parser.feed(b'$V,1,scp-uno-1,40000,250,10*2007\n') == [
        p.ForeignVersionFrame(1, 'scp-uno-1')
    ]
    # a v2 version frame with v1's fields (or any other count) is malformed
    body = b'V,2,scp-uno-1,40000,250,10'
    assert parser.feed(b'$' + body + b'*' + f'{p.crc16(body):04X}'.encode() + b'\n') == []
    assert parser.counters['malformed'] == 1
    with pytest.raises(TypeError):
        p.encode(p.ForeignVersionFrame(1, 'x'))


@given(st.binary(max_size=600))
@settings(max_examples=300, deadline=None)
def test_random_bytes_never_raise(data):
    parser = p.FrameParser()
    for frame in parser.feed(data):
        assert isinstance(
            frame,
            (
                p.SampleFrame,
                p.DutyFrame,
                p.HelloFrame,
                p.VersionFrame,
                p.ForeignVersionFrame,
                p.CeilingFrame,
                p.ResetFrame,
            ),
        )


@given(samples, st.integers(0, 10**6), st.integers(0, 7))
@settings(deadline=None)
def test_single_bit_flip_is_never_accepted_and_next_frame_passes(frame, where, bit):
    line = bytearray(p.encode(frame))
    i = where % (len(line) - 1)  # keep the final newline
    line[i] ^= 1 << bit
    follow = p.SampleFrame((frame.seq + 1) % 65536, 1, 2, 3.0, 4.0, 0)
    parser = p.FrameParser()
    out = parser.feed(bytes(line) + p.encode(follow))
    assert out == [follow]
    # counted as a bad frame, or (the start marker flipped) as noise between frames
    assert parser.bad_frames >= 1 or (i == 0 and parser.counters['noise_bytes'] == len(line) - 1)


@given(samples, st.integers(1, 10**6))
@settings(deadline=None)
def test_truncated_frame_is_counted_and_next_frame_passes(frame, cut):
    line = p.encode(frame)
    cut = 1 + cut % (len(line) - 2)
    follow = p.SampleFrame((frame.seq + 1) % 65536, 1, 2, 3.0, 4.0, 0)
    parser = p.FrameParser()
    assert parser.feed(line[:cut] + p.encode(follow)) == [follow]
    assert parser.counters['truncated'] == 1


def test_seeded_corrupted_stream_of_thousands_of_frames():
    """Valid frames pass in order amid bit flips, truncations, noise, duplicates, reorderings."""
    rng = random.Random(20261213)
    stream = bytearray()
    expected = []
    corrupted = 0
    unmarked = 0  # corrupted frames whose '$' was flipped: noise to the parser, not a frame
    reordered = duplicated = 0
    accepted = []  # frames the parser will have accepted, in order
    last_bad_was_order = False
    for seq in range(6000):
        frame = p.SampleFrame(seq % 65536, 40 * seq % 2**32, rng.randint(-5000, 5000),
                              rng.randint(2000, 9000) / 100, rng.randint(2000, 9000) / 100,
                              rng.choice([0, 0, 0, p.FLAG_WATCHDOG]))
        line = bytearray(p.encode(frame))
        roll = rng.random()
        if roll < 0.08:  # bit flips (1 to 3) anywhere but the final newline
            bits = rng.sample(range(8 * (len(line) - 1)), rng.randint(1, 3))  # distinct bits
            flips = [b // 8 for b in bits]
            for b in bits:
                line[b // 8] ^= 1 << (b % 8)
            unmarked += 0 in flips and line[0] != ord('$')
            corrupted += 1
            stream += line
            continue
        if roll < 0.14:  # truncation: the rest of the frame lost
            stream += line[:rng.randrange(1, len(line) - 1)]
            corrupted += 1
            continue
        if roll < 0.17:  # noise between frames
            stream += bytes(rng.choice(b'abcXYZ019 ,*') for _ in range(rng.randint(1, 10)))
        stream += line
        expected.append(frame)
        accepted.append(frame)
        last_bad_was_order = False
        if rng.random() < 0.03:
            stream += line  # duplicate of the last accepted frame
            duplicated += 1
        elif rng.random() < 0.03 and len(accepted) > 10 and not last_bad_was_order:
            stream += p.encode(accepted[-rng.randint(2, 10)])  # an old frame again
            reordered += 1
            last_bad_was_order = True
    parser = p.FrameParser()
    out = []
    i = 0
    while i < len(stream):  # random chunking, as a serial port delivers
        n = rng.randint(1, 200)
        out += parser.feed(bytes(stream[i:i + n]))
        i += n
    assert out == expected
    c = parser.counters
    assert c['duplicate'] == duplicated
    assert c['out_of_order'] == reordered
    assert (
        corrupted - unmarked
        <= c['bad_checksum'] + c['truncated'] + c['malformed']
        <= 4 * corrupted
    )
    assert c['frames'] == len(expected)
    assert len(expected) > 4500


def test_sequence_wraps_and_gaps_count_lost():
    parser = p.FrameParser()
    seqs = [65534, 65535, 0, 3]
    out = parser.feed(b''.join(p.encode_sample(s, 0, 0, 1.0, 1.0) for s in seqs))
    assert [f.seq for f in out] == seqs
    assert parser.counters['lost'] == 2 and parser.bad_frames == 0


def test_silent_device_restart_resyncs_and_version_frame_resets():
    parser = p.FrameParser()
    parser.feed(b''.join(p.encode_sample(s, 0, 0, 1.0, 1.0) for s in range(500, 510)))
    out = parser.feed(b''.join(p.encode_sample(s, 0, 0, 1.0, 1.0) for s in range(0, 5)))
    assert [f.seq for f in out] == [2, 3, 4]
    assert parser.counters['out_of_order'] == 2 and parser.counters['resyncs'] == 1
    out = parser.feed(p.encode_version('dev', 40000, 250, 10, 82.0, 0.2833, 0.2833)
                      + p.encode_sample(0, 0, 0, 1.0, 1.0))
    assert len(out) == 2 and parser.counters['out_of_order'] == 2
    # device side: a new host process starts its duty sequence at 0 after its hello
    parser.feed(b''.join(p.encode_duty(s, 0.0, 0.0) for s in range(100, 103)))
    out = parser.feed(p.encode_hello() + p.encode_duty(0, 0.1, 0.1))
    assert (
        out == [p.HelloFrame(2), p.DutyFrame(0, 0.1, 0.1)] and parser.counters['out_of_order'] == 2
    )


def test_sensor_fault_is_nan_on_the_host():
    frame = p.FrameParser().feed(p.encode_sample(1, 0, 0, math.nan, 30.0))[0]
    assert math.isnan(frame.ir1) and frame.ir2 == 30.0 and frame.flags & p.FLAG_SENSOR_1_FAULT


@pytest.mark.parametrize(
    'call',
    [
        lambda: p.encode_duty(0, 1.5, 0.0),
        lambda: p.encode_duty(0, math.nan, 0.0),
        lambda: p.encode_duty(70000, 0.1, 0.0),
        lambda: p.encode_sample(0, -1, 0, 1.0, 1.0),
        lambda: p.encode_version('a,b', 1, 1, 1, 82.0, 0.1, 0.1),
        lambda: p.encode_sample(0, 0, 1.5, 1.0, 1.0),
        lambda: p.encode_version('a', 1, 1, 1, math.nan, 0.1, 0.1),
        lambda: p.encode_version('a', 1, 1, 1, 82.0, 1.1, 1.0),
        lambda: p.encode_ceiling(-0.1),
        lambda: p.encode_ceiling(math.inf),
        lambda: p.encode_reset(0),
        lambda: p.encode_reset(4),
    ],
)
def test_encoders_refuse_bad_values(call):
    with pytest.raises(ValueError):
        call()


def test_overlong_and_malformed_lines_are_counted():
    parser = p.FrameParser()
    body = b'S,1,2,3'  # valid checksum, wrong field count
    data = b'$' + b'1' * 200 + b'\n' + b'$' + body + b'*' + f'{p.crc16(body):04X}'.encode() + b'\n'
    assert parser.feed(data + p.encode_hello()) == [p.HelloFrame(p.PROTOCOL_VERSION)]
    assert parser.counters['malformed'] == 2
