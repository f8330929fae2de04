"""The C board link against the Python reference: the byte-exact examples, messages encoded in
C decoding in Python and the reverse (random fields), and both streaming decoders fed the same
random and corrupted byte streams ending with identical messages and identical counters."""

import dataclasses
import random

import pytest

from prism_ecu.native import board as cboard
from prism_ecu.sources.board_link import BoardLinkDecoder, Received, encode_frame
from prism_ecu.sources.board_messages import (
    MESSAGE_CLASSES,
    Ack,
    Attitude,
    BoardInfo,
    Hello,
    ImuSample,
    Poi,
    RtsLine,
    SetFilter,
    SetFusion,
    SetHelmert,
    SetLeverArms,
    SetYaw,
    StartCalibration,
    Status,
    command_refusal,
)


def encode_frame_c(msg, seq=0):
    """The C encoder fed a Python message's wire values."""
    values = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
    return cboard.encode_frame_c(int(msg.TYPE), values, seq)


class CBoardLinkDecoder:
    """The C decoder with the Python decoder's interface (messages as the Python classes)."""

    def __init__(self):
        self._dec = cboard.CBoardLinkDecoder()

    def feed(self, chunk, host_time_s):
        return [Received(MESSAGE_CLASSES[t](**values), seq, host_time_s)
                for t, seq, values in self._dec.feed(chunk)]

    def reset(self):
        self._dec.reset()

    def resync(self):
        self._dec.resync()

    @property
    def counters(self):
        return self._dec.counters


def py_counters(dec):
    return dataclasses.asdict(dec.counters)


EXAMPLES = [
    (0, BoardInfo(1, 0, 0, 3, 1, 0x1A2B3C4D, bytes(range(0x10, 0x1C)), 2, 1, 10000, 10000, 1000,
                  115200, 0xDEADBEEF)),
    (7, ImuSample(1234567, (100000, -200000, 5000000), (100000, -200000, 9810000), 2550, 256)),
    (8, Attitude(1234567, 1000000, -500000, 15000000, 9000, 3)),
    (9, RtsLine(1200000, 13021, 0, 0, b"110001+00000001 21.324+24943030 22.324+08336237 "
                b"31..06+00073493 \r\n")),
    (10, Status(60_000_000, 0xDEADBEEF, 6000, 2, 1, 0, 300, 0, 4, 0, 45, 0)),
    (11, Ack(0x83, 2, 0)),
    (12, Poi(2_000_000, 123456789, -9876543, 4567890, 400, 500, 1200, 1000000, -500000,
             15000000, 30000, 3, 1, 41)),
    (0, Hello(1, 0)),
    (1, SetYaw(-15707963)),
    (2, SetFilter(9000, 1000, 0)),
    (3, StartCalibration(0, 1000)),
    (4, SetLeverArms(12000, -34000, 250000, 0, 0, -1800000)),
    (5, SetHelmert(12, (877582562, -479425539, 0, 479425539, 877582562, 0, 0, 0, 1000000000),
                   (260000000000, 120000000000, 45000000))),
    (6, SetFusion(1, 0, 20000, 0)),
]


def random_message(rng):
    u8, u16, u32 = (lambda: rng.randrange(256)), (lambda: rng.randrange(65536)), (
        lambda: rng.randrange(2**32))
    i32 = lambda: rng.randrange(-2**31, 2**31)  # noqa: E731
    kind = rng.randrange(14)
    if kind >= 11:
        return random_fusion_command(rng, kind - 11)
    if kind == 10:
        i64 = lambda: rng.randrange(-2**63, 2**63)  # noqa: E731
        return Poi(rng.randrange(2**64), i64(), i64(), i64(), u32(), u32(), u32(), i32(), i32(),
                   i32(), u32(), u8(), u8(), u16())
    if kind == 0:
        return BoardInfo(u8(), u8(), u8(), u8(), u8(), u32(), rng.randbytes(12), u8(), u8(),
                         u16(), u16(), u16(), u32(), u32())
    if kind == 1:
        return ImuSample(rng.randrange(2**64), (i32(), i32(), i32()), (i32(), i32(), i32()),
                         rng.randrange(-32768, 32768), u16())
    if kind == 2:
        return Attitude(rng.randrange(2**64), i32(), i32(), i32(), u16(), u16())
    if kind == 3:
        return RtsLine(rng.randrange(2**64), u32(), u8(), u8(),
                       rng.randbytes(rng.randrange(1, 257)))
    if kind == 4:
        return Status(rng.randrange(2**64), *(u32() for _ in range(9)), u16(), u8())
    if kind == 5:
        return Ack(u8(), u8(), u8())
    if kind == 6:
        return Hello(u8(), u8())
    if kind == 7:
        return SetYaw(i32())
    if kind == 8:
        return SetFilter(u16(), u16(), u8())
    return StartCalibration(u8(), u16())


def random_fusion_command(rng, kind):
    """SET_LEVER_ARMS / SET_HELMERT / SET_FUSION with fields near and far from the limits."""
    i32 = lambda: rng.randrange(-2**31, 2**31)  # noqa: E731
    if kind == 0:
        near = lambda: rng.randrange(-12_000_000, 12_000_000)  # noqa: E731  µm, around 20 m
        return SetLeverArms(*((near() if rng.random() < 0.8 else i32()) for _ in range(6)))
    if kind == 1:
        R = [10**9 if i in (0, 4, 8) else 0 for i in range(9)]
        for i in rng.sample(range(9), rng.randrange(4)):  # perturbed: around the 1e-6 tolerance
            R[i] = R[i] + rng.randrange(-3000, 3000) if rng.random() < 0.8 else i32()
        if rng.random() < 0.1:
            R[8] = -R[8]  # a reflection
        lim = 10**12
        t = tuple(rng.choice((rng.randrange(-lim - 5, lim + 5), rng.randrange(-2**63, 2**63)))
                  for _ in range(3))
        scale = rng.choice((rng.randrange(-1_000_002, 1_000_003), i32()))
        return SetHelmert(scale, tuple(R), t)
    return SetFusion(rng.randrange(4), rng.randrange(5),
                     rng.choice((rng.randrange(1_999_990, 2_000_010), rng.randrange(2**32))),
                     rng.choice((0, 0, 0, rng.randrange(256))))


@pytest.mark.parametrize("seed", range(3))
def test_c_and_python_refuse_fusion_commands_alike(sp_core, seed):
    """The board's range checks (C) and the host's (Python) give the same ACK result."""
    rng = random.Random(300 + seed)
    seen = set()
    for _ in range(1500):
        msg = random_fusion_command(rng, rng.randrange(3))
        values = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
        want = command_refusal(msg)
        assert cboard.command_refusal_c(int(msg.TYPE), values) == (0 if want is None
                                                                   else int(want)), msg
        seen.add(want)
    assert len(seen) >= 7  # accepted and every refusal reason were exercised


def test_examples_encode_identically_and_cross_decode(sp_core):
    for seq, msg in EXAMPLES:
        wire = encode_frame(msg, seq)
        assert encode_frame_c(msg, seq) == wire
        (r,) = CBoardLinkDecoder().feed(wire, 1.5)
        assert r.msg == msg and r.seq == seq and r.host_time_s == 1.5


@pytest.mark.parametrize("seed", range(4))
def test_random_messages_both_directions(sp_core, seed):
    rng = random.Random(seed)
    c_dec, py_dec = CBoardLinkDecoder(), BoardLinkDecoder()
    for i in range(500):
        msg = random_message(rng)
        seq = i & 0xFF
        wire_c, wire_py = encode_frame_c(msg, seq), encode_frame(msg, seq)
        assert wire_c == wire_py
        (from_c,) = py_dec.feed(wire_c, 0.0)  # C → Python
        (from_py,) = c_dec.feed(wire_py, 0.0)  # Python → C
        assert from_c.msg == msg == from_py.msg
    assert c_dec.counters == py_counters(py_dec)


def corrupt_stream(rng, n_frames=300):
    """Valid frames interleaved with bit flips, truncations, garbage runs and oversize runs."""
    out = bytearray()
    for i in range(n_frames):
        wire = bytearray(encode_frame(random_message(rng), rng.randrange(256) if i % 50 == 0
                                      else i & 0xFF))
        r = rng.random()
        if r < 0.1:
            wire[rng.randrange(1, len(wire) - 1)] ^= 1 << rng.randrange(8)
        elif r < 0.15:
            wire = wire[: rng.randrange(1, len(wire))]
        elif r < 0.2:
            wire += rng.randbytes(rng.randrange(1, 40))
        elif r < 0.22:
            wire = bytearray(b"\x00" + bytes(rng.randrange(1, 256) for _ in range(700)))
        elif r < 0.25:
            wire[rng.randrange(1, len(wire) - 1)] = 0
        out += wire
    return bytes(out)


@pytest.mark.parametrize("seed", range(6))
def test_both_decoders_agree_on_corrupted_streams_in_any_chunking(sp_core, seed):
    rng = random.Random(100 + seed)
    data = corrupt_stream(rng)
    py_dec, c_dec = BoardLinkDecoder(), CBoardLinkDecoder()
    py_msgs, c_msgs = [], []
    pos = 0
    while pos < len(data):  # the same random chunking for both
        k = rng.randrange(1, 600)
        py_msgs += [(r.msg, r.seq) for r in py_dec.feed(data[pos:pos + k], 0.0)]
        c_msgs += [(r.msg, r.seq) for r in c_dec.feed(data[pos:pos + k], 0.0)]
        pos += k
    assert c_msgs == py_msgs
    assert c_dec.counters == py_counters(py_dec)
    assert py_dec.counters.errors > 10 and py_dec.counters.frames_ok > 150


@pytest.mark.parametrize("seed", range(3))
def test_c_decoder_fed_random_bytes_never_delivers_a_wrong_message(sp_core, seed):
    rng = random.Random(seed)
    sent = [random_message(rng) for _ in range(100)]
    data = bytearray()
    for msg in sent:
        data += bytes(rng.choice([0, rng.randrange(256)]) for _ in range(rng.randrange(0, 300)))
        data += encode_frame(msg, 0)
    got = CBoardLinkDecoder().feed(bytes(data), 0.0)
    py = BoardLinkDecoder().feed(bytes(data), 0.0)
    assert [r.msg for r in got] == [r.msg for r in py]
    assert all(r.msg in sent for r in got)
    assert len(got) >= 95  # a frame is lost only when garbage right before it ends in a frame


def test_decoder_reset_and_resync(sp_core):
    c, py = CBoardLinkDecoder(), BoardLinkDecoder()
    for dec in (c, py):
        dec.feed(encode_frame(Ack(1, 2, 3), 5), 0.0)
        dec.feed(encode_frame(Ack(1, 2, 3), 9)[:10], 0.0)  # partial
        dec.reset()
        dec.feed(encode_frame(Ack(1, 2, 3), 40), 0.0)  # no gap after reset
        dec.resync()
        dec.feed(encode_frame(Ack(1, 2, 3), 90), 0.0)  # no gap after resync
        dec.feed(encode_frame(Ack(1, 2, 3), 92), 0.0)  # gap of 1
    assert c.counters == py_counters(py)
    assert c.counters["seq_gaps"] == 1 and c.counters["lost_frames"] == 1
