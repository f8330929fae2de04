"""Board link streaming decoder: counters, sequence gaps, resync, fuzzing, ImuEvent mapping.

Fuzzing: four properties (random bytes, valid frames after garbage, truncations, bit flips),
derandomized. By default 4 × 1 000 cases; the ``slow``-marked ``*_full`` variants run
4 × 25 000 = 100 000 cases (about 1–3 min, hypothesis' own per-case overhead dominates).
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prism_ecu.sources.board_framing import HEADER, MAX_ENCODED_FRAME, cobs_encode, crc32c
from prism_ecu.sources.board_link import (
    AxisMap,
    BoardLinkDecoder,
    BoardLinkEncoder,
    encode_frame,
    to_imu_event,
)
from prism_ecu.sources.board_messages import (
    Ack,
    Attitude,
    BoardInfo,
    Hello,
    ImuSample,
    RtsLine,
    SetFilter,
    SetYaw,
    StartCalibration,
    Status,
)

FUZZ_FAST_CASES = 1_000  # per property, default run
FUZZ_FULL_CASES = 25_000  # per property, × 4 = 100 000 with -m slow
FAST = settings(max_examples=300, deadline=None, derandomize=True, database=None)

u8, u16 = st.integers(0, 0xFF), st.integers(0, 0xFFFF)
u32, u64 = st.integers(0, 2**32 - 1), st.integers(0, 2**64 - 1)
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
vec = st.tuples(i32, i32, i32)
MESSAGES = st.one_of(
    st.builds(BoardInfo, u8, u8, u8, u8, u8, u32, st.binary(min_size=12, max_size=12), u8, u8,
              u16, u16, u16, u32, u32),
    st.builds(ImuSample, u64, vec, vec, i16, u16),
    st.builds(Attitude, u64, i32, i32, i32, u16, u16),
    st.builds(RtsLine, u64, u32, u8, u8, st.binary(min_size=1, max_size=256)),
    st.builds(Status, u64, u32, u32, u32, u32, u32, u32, u32, u32, u32, u16, u8),
    st.builds(Ack, u8, u8, u8),
    st.builds(Hello, u8, u8),
    st.builds(SetYaw, i32),
    st.builds(SetFilter, u16, u16, u8),
    st.builds(StartCalibration, u8, u16),
)
IMU = ImuSample(1_000_000, (1, 2, 3), (4, 5, 9_810_000), 2500, 0)


def _pool(seed: int = 20240501, n: int = 120) -> list:
    """Deterministic random messages of every type (cheaper to draw than MESSAGES)."""
    rng = random.Random(seed)

    def ints(*bits: int, signed: bool = False) -> list[int]:
        return [rng.randrange(-(2 ** (b - 1)), 2 ** (b - 1)) if signed else rng.randrange(2 ** b)
                for b in bits]

    def vec() -> tuple[int, int, int]:
        a, b, c = ints(32, 32, 32, signed=True)
        return (a, b, c)

    makers: list[Callable[[], object]] = [
        lambda: BoardInfo(*ints(8, 8, 8, 8, 8, 32), rng.randbytes(12), *ints(8, 8, 16, 16, 16,
                                                                              32, 32)),
        lambda: ImuSample(ints(64)[0], vec(), vec(), ints(16, signed=True)[0], ints(16)[0]),
        lambda: Attitude(ints(64)[0], *ints(32, 32, 32, signed=True), *ints(16, 16)),
        lambda: RtsLine(*ints(64, 32, 8, 8), rng.randbytes(rng.randrange(1, 257))),
        lambda: Status(*ints(64, 32, 32, 32, 32, 32, 32, 32, 32, 32, 16, 8)),
        lambda: Ack(*ints(8, 8, 8)),
        lambda: Hello(*ints(8, 8)),
        lambda: SetYaw(*ints(32, signed=True)),
        lambda: SetFilter(*ints(16, 16, 8)),
        lambda: StartCalibration(*ints(8, 16)),
    ]
    return [makers[i % len(makers)]() for i in range(n)]


POOL = _pool()
POOLED = st.lists(st.sampled_from(POOL), min_size=1, max_size=3)


def frame(msg_type: int, seq: int, payload: bytes, version: int = 1,
          length: int | None = None) -> bytes:
    """A hand-made frame, possibly inconsistent (foreign version, wrong length field)."""
    body = HEADER.pack(version, msg_type, seq, len(payload) if length is None else length)
    body += payload
    return b"\x00" + cobs_encode(body + crc32c(body).to_bytes(4, "little")) + b"\x00"


def feed_chunks(dec: BoardLinkDecoder, data: bytes, cuts: list[int]) -> list:
    """Feed ``data`` split at ``cuts``; host time = chunk index."""
    out = []
    bounds = sorted({0, len(data), *(c % (len(data) + 1) for c in cuts)})
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        out += dec.feed(data[a:b], float(k))
    return out


# -- round trips and streaming -----------------------------------------------------------------

@FAST
@given(MESSAGES, u8)
def test_any_message_round_trips_through_decoder(msg, seq):
    assert type(msg).from_bytes(msg.to_bytes()) == msg
    got = BoardLinkDecoder().feed(encode_frame(msg, seq), 3.0)
    assert [(r.msg, r.seq) for r in got] == [(msg, seq)]


@FAST
@given(st.lists(MESSAGES, max_size=20), st.lists(st.integers(0, 10_000), max_size=30),
       st.integers(0, 255))
def test_stream_in_arbitrary_chunks(msgs, cuts, start):
    enc = BoardLinkEncoder(start)
    data = b"".join(enc.encode(m) for m in msgs)
    dec = BoardLinkDecoder()
    got = feed_chunks(dec, data, cuts)
    assert [r.msg for r in got] == msgs
    assert [r.seq for r in got] == [(start + i) & 0xFF for i in range(len(msgs))]
    assert dec.counters.errors == 0 and dec.counters.lost_frames == 0
    assert enc.next_seq == (start + len(msgs)) & 0xFF


def test_host_time_is_that_of_the_chunk_completing_the_frame():
    data = encode_frame(IMU, 0)
    dec = BoardLinkDecoder()
    assert dec.feed(data[:20], 1.0) == []
    (r,) = dec.feed(data[20:], 2.0)
    assert r.host_time_s == 2.0 and r.msg == IMU
    assert dec.counters.bytes_in == len(data) and dec.counters.frames_ok == 1


# -- counters for every kind of bad input ------------------------------------------------------

def test_counters_for_each_kind_of_bad_input():
    dec = BoardLinkDecoder()
    good = encode_frame(IMU, 0)
    corrupt = bytearray(good)
    corrupt[7] ^= 0x01  # a data byte (index 10 would be a COBS code byte)
    cases = [
        (bytes(corrupt), "crc_errors"),
        (b"\x00\x07\x11\x00", "cobs_errors"),
        (b"\x00\x03\x01\x02\x00", "bad_length"),  # shorter than header + CRC
        (frame(0x02, 2, IMU.to_bytes(), length=35), "bad_length"),  # length field wrong
        (frame(0x02, 3, IMU.to_bytes()[:-1]), "bad_length"),  # wrong size for the type
        (frame(0x7E, 4, b"\x01\x02"), "unknown_type"),
        (frame(0x02, 5, IMU.to_bytes(), version=2), "version_mismatch"),
        (b"\x00" + b"\x11" * (MAX_ENCODED_FRAME + 1) + b"\x00", "oversize"),
    ]
    for data, counter in cases:
        before = getattr(dec.counters, counter)
        assert dec.feed(data, 0.0) == []
        assert getattr(dec.counters, counter) == before + 1, counter
    assert dec.counters.errors == len(cases)
    assert dec.counters.last_foreign_version == 2
    assert dec.counters.frames_ok == 0
    (r,) = dec.feed(good, 1.0)  # still decoding afterwards
    assert r.msg == IMU


def test_oversize_partial_frame_is_bounded_and_resyncs():
    dec = BoardLinkDecoder()
    for _ in range(10):
        assert dec.feed(b"\x55" * 200, 0.0) == []
    assert len(dec._buf) <= MAX_ENCODED_FRAME
    assert dec.counters.oversize == 1
    (r,) = dec.feed(encode_frame(IMU, 0), 1.0)
    assert r.msg == IMU
    assert dec.counters.errors == 1  # the discarded tail is not counted a second time


def test_idle_delimiters_are_not_errors():
    dec = BoardLinkDecoder()
    assert dec.feed(b"\x00" * 50, 0.0) == []
    assert dec.counters.errors == 0


# -- sequence counter --------------------------------------------------------------------------

def seqs_fed(seqs: list[int], dec: BoardLinkDecoder | None = None) -> BoardLinkDecoder:
    """Decoder after IMU frames with these sequence numbers."""
    dec = dec or BoardLinkDecoder()
    dec.feed(b"".join(encode_frame(IMU, s) for s in seqs), 0.0)
    return dec


@pytest.mark.parametrize(("seqs", "gaps", "lost"), [
    ([0, 1, 2, 3], 0, 0),
    ([0, 1, 2, 5, 6], 1, 2),
    ([253, 254, 255, 0, 1], 0, 0),
    ([250, 3], 1, 8),
    ([10, 12, 20, 21], 2, 8),
])
def test_sequence_gaps(seqs, gaps, lost):
    c = seqs_fed(seqs).counters
    assert (c.seq_gaps, c.lost_frames, c.duplicates) == (gaps, lost, 0)


def test_duplicate_sequence_number():
    c = seqs_fed([4, 5, 5, 6]).counters
    assert (c.duplicates, c.seq_gaps, c.lost_frames) == (1, 0, 0)


def test_corrupted_frame_shows_as_crc_error_and_lost_frame():
    frames = [bytearray(encode_frame(IMU, s)) for s in range(4)]
    frames[2][7] ^= 0x01
    dec = BoardLinkDecoder()
    got = dec.feed(b"".join(frames), 0.0)
    assert [r.seq for r in got] == [0, 1, 3]
    assert (dec.counters.crc_errors, dec.counters.lost_frames) == (1, 1)


def test_unknown_types_still_advance_the_sequence():
    dec = BoardLinkDecoder()
    dec.feed(encode_frame(IMU, 0) + frame(0x70, 1, b"") + encode_frame(IMU, 2), 0.0)
    assert dec.counters.unknown_type == 1 and dec.counters.lost_frames == 0


def test_board_boot_and_resync_restart_the_sequence():
    info = BoardInfo(1, 0, 0, 1, 0, 0, bytes(12), 1, 1, 10000, 10000, 1000, 115200, 7)
    dec = seqs_fed([100, 101])
    dec.feed(encode_frame(info, 0) + encode_frame(IMU, 1), 0.0)
    assert dec.counters.lost_frames == 0
    dec.resync()
    seqs_fed([77], dec)
    assert dec.counters.lost_frames == 0
    seqs_fed([80], dec)
    assert dec.counters.lost_frames == 2


# -- fuzzing: four properties, fast by default, 100 000 cases with -m slow ---------------------

def _random_bytes_never_raise(garbage: bytes, cuts: list[int]) -> None:
    dec = BoardLinkDecoder()
    got = feed_chunks(dec, garbage, cuts)
    c = dec.counters
    assert c.frames_ok == len(got) and c.bytes_in == len(garbage)
    assert len(dec._buf) <= MAX_ENCODED_FRAME


def _valid_frames_after_garbage(garbage: bytes, msgs: list, garbage2: bytes,
                                cuts: list[int]) -> None:
    enc = BoardLinkEncoder()
    data = garbage + enc.encode(msgs[0]) + garbage2 + b"".join(enc.encode(m) for m in msgs[1:])
    got = feed_chunks(BoardLinkDecoder(), data, cuts)
    assert [r.msg for r in got] == msgs


def _truncated_streams_resync(msgs: list, head_cut: int, tail_cut: int, last: object) -> None:
    stream = b"".join(encode_frame(m, i) for i, m in enumerate(msgs))
    a = head_cut % len(stream)
    b = a + tail_cut % (len(stream) - a + 1)
    dec = BoardLinkDecoder()
    got = dec.feed(stream[a:b], 0.0) + dec.feed(encode_frame(last, 200), 1.0)
    assert got[-1].msg == last
    assert all(r.msg in msgs for r in got[:-1])  # only whole frames, never a fragment


def _bit_flips_never_deliver_a_wrong_message(msgs: list, flips: list[int]) -> None:
    stream = bytearray(b"".join(encode_frame(m, i) for i, m in enumerate(msgs)))
    for f in flips:
        stream[(f // 8) % len(stream)] ^= 1 << (f % 8)
    dec = BoardLinkDecoder()
    got = dec.feed(bytes(stream), 0.0)
    remaining = iter(msgs)
    assert all(any(r.msg == m for m in remaining) for r in got)  # an ordered subsequence
    assert dec.counters.frames_ok == len(got)


_FUZZ_PROPERTIES = {
    "random_bytes_never_raise": (
        _random_bytes_never_raise,
        (st.binary(max_size=700), st.lists(st.integers(0, 700), max_size=4))),
    "valid_frames_after_garbage": (
        _valid_frames_after_garbage,
        (st.binary(max_size=600), POOLED, st.binary(max_size=80),
         st.lists(st.integers(0, 2000), max_size=3))),
    "truncated_streams_resync": (
        _truncated_streams_resync,
        (POOLED, st.integers(0, 2000), st.integers(0, 2000), st.sampled_from(POOL))),
    "bit_flips_never_deliver_a_wrong_message": (
        _bit_flips_never_deliver_a_wrong_message,
        (POOLED, st.lists(st.integers(0, 10**6), min_size=1, max_size=4))),
}


def _fuzz_test(name: str, cases: int) -> Callable[..., None]:
    """A derandomized hypothesis test of one fuzz property with ``cases`` examples."""
    body, strategies = _FUZZ_PROPERTIES[name]
    test = settings(max_examples=cases, deadline=None, derandomize=True, database=None)(
        given(*strategies)(body))
    test.__name__ = f"test_fuzz_{name}"
    return test


test_fuzz_random_bytes_never_raise = _fuzz_test("random_bytes_never_raise", FUZZ_FAST_CASES)
test_fuzz_valid_frames_after_garbage = _fuzz_test("valid_frames_after_garbage", FUZZ_FAST_CASES)
test_fuzz_truncated_streams_resync = _fuzz_test("truncated_streams_resync", FUZZ_FAST_CASES)
test_fuzz_bit_flips = _fuzz_test("bit_flips_never_deliver_a_wrong_message", FUZZ_FAST_CASES)
test_fuzz_random_bytes_never_raise_full = pytest.mark.slow(
    _fuzz_test("random_bytes_never_raise", FUZZ_FULL_CASES))
test_fuzz_valid_frames_after_garbage_full = pytest.mark.slow(
    _fuzz_test("valid_frames_after_garbage", FUZZ_FULL_CASES))
test_fuzz_truncated_streams_resync_full = pytest.mark.slow(
    _fuzz_test("truncated_streams_resync", FUZZ_FULL_CASES))
test_fuzz_bit_flips_full = pytest.mark.slow(
    _fuzz_test("bit_flips_never_deliver_a_wrong_message", FUZZ_FULL_CASES))


def test_fuzz_budget_is_100k_cases():
    assert len(_FUZZ_PROPERTIES) * FUZZ_FULL_CASES == 100_000


# -- IMU sample → ImuEvent ----------------------------------------------------------------------

def test_to_imu_event_default_mapping_and_time():
    s = ImuSample.from_si(2_500_000, (0.1, -0.2, 0.3), (0.0, 0.0, 9.81))
    ev = to_imu_event(s)
    assert ev.t_s == pytest.approx(2.5)
    np.testing.assert_allclose(ev.gyro_rad_s, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(ev.accel_m_s2, [0.0, 0.0, 9.81])
    # level and still: docs/frames.md roll = pitch = 0
    a = ev.accel_m_s2
    assert math.atan2(a[1], a[2]) == 0.0 and math.atan2(-a[0], math.hypot(a[1], a[2])) == 0.0
    assert to_imu_event(s, t_s=100.25).t_s == 100.25


def test_axis_map_rotates_both_vectors():
    amap = AxisMap.from_axes("+y", "-x", "+z")  # sensor turned 90° about z on the board
    s = ImuSample.from_si(0, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    ev = to_imu_event(s, axis_map=amap)
    np.testing.assert_allclose(ev.gyro_rad_s, [2.0, -1.0, 3.0])
    np.testing.assert_allclose(ev.accel_m_s2, [5.0, -4.0, 6.0])


@pytest.mark.parametrize("axes", [("+x", "+y", "-z"), ("+x", "+x", "+z"), ("+x", "+q", "+z")])
def test_axis_map_rejects_reflections_and_bad_specs(axes):
    with pytest.raises(ValueError):
        AxisMap.from_axes(*axes)


def test_axis_map_rejects_non_rotation_matrix():
    with pytest.raises(ValueError):
        AxisMap(np.diag([1.0, 1.0, 2.0]))
