"""Board link framing: CRC-32C parameters, COBS edge cases, frame checks."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prism_ecu.sources.board_framing import (
    CRC32C_CHECK,
    HEADER,
    MAX_ENCODED_FRAME,
    MAX_PAYLOAD,
    FrameError,
    RawFrame,
    build_frame,
    cobs_decode,
    cobs_encode,
    crc32c,
    parse_frame,
)

FAST = settings(max_examples=300, deadline=None, derandomize=True, database=None)


def crc32c_bitwise(data: bytes) -> int:
    """Independent reference: bit-by-bit CRC-32C from its catalogue parameters."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def test_crc32c_check_value():
    assert crc32c(b"123456789") == CRC32C_CHECK == 0xE3069283


def test_crc32c_known_vectors():
    # RFC 3720 (iSCSI) appendix B.4: 32 bytes of zeros / of 0xFF.
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
    assert crc32c(b"") == 0


@FAST
@given(st.binary(max_size=300), st.integers(0, 300))
def test_crc32c_matches_bitwise_and_chains(data, cut):
    assert crc32c(data) == crc32c_bitwise(data)
    cut = min(cut, len(data))
    assert crc32c(data[cut:], crc32c(data[:cut])) == crc32c(data)


RUN_254 = bytes(range(1, 255))
COBS_VECTORS = [  # (decoded, encoded): Cheshire & Baker 1999 / Wikipedia "COBS" examples
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (RUN_254, b"\xff" + RUN_254),
    (b"\x00" + RUN_254, b"\x01\xff" + RUN_254),
    (bytes(range(1, 256)), b"\xff" + RUN_254 + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
    (b"\x11" * 254 + b"\x00", b"\xff" + b"\x11" * 254 + b"\x01\x01"),
    (b"\x11" * 508, (b"\xff" + b"\x11" * 254) * 2),
    (b"\x11" * 509, (b"\xff" + b"\x11" * 254) * 2 + b"\x02\x11"),
    (bytes(255), b"\x01" * 256),
]


@pytest.mark.parametrize(("raw", "encoded"), COBS_VECTORS)
def test_cobs_vectors(raw, encoded):
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


def test_cobs_decoder_accepts_non_canonical_trailing_code():
    assert cobs_decode(b"\xff" + RUN_254 + b"\x01") == RUN_254


@pytest.mark.parametrize("bad", [b"", b"\x00", b"\x05\x11\x22", b"\x03\x11\x00",
                                 b"\x02\x11\x00\x01", b"\xff" + b"\x11" * 253])
def test_cobs_decode_rejects_invalid(bad):
    assert cobs_decode(bad) is None


@FAST
@given(st.binary(max_size=1200))
def test_cobs_round_trip_without_zeros(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@FAST
@given(st.lists(st.sampled_from([0, 1, 0xFF]), max_size=800))
def test_cobs_round_trip_runs_and_zeros(values):
    data = bytes(values)
    assert cobs_decode(cobs_encode(data)) == data


def test_build_frame_layout():
    frame = build_frame(0x02, 7, b"\x01\x02")
    assert frame[0] == 0 and frame[-1] == 0 and 0 not in frame[1:-1]
    body = cobs_decode(frame[1:-1])
    assert body is not None
    assert body[:5] == HEADER.pack(1, 0x02, 7, 2) == b"\x01\x02\x07\x02\x00"
    assert body[5:7] == b"\x01\x02"
    assert body[7:] == crc32c(body[:7]).to_bytes(4, "little")
    assert parse_frame(frame[1:-1]) == RawFrame(1, 0x02, 7, b"\x01\x02")


def test_build_frame_rejects_oversize_and_bad_fields():
    assert len(build_frame(0x04, 0, bytes(MAX_PAYLOAD))) <= MAX_ENCODED_FRAME + 2
    with pytest.raises(ValueError):
        build_frame(0x04, 0, bytes(MAX_PAYLOAD + 1))
    with pytest.raises(ValueError):
        build_frame(0x04, 256, b"")


def test_parse_frame_error_kinds():
    good = build_frame(0x06, 1, b"\x83\x02\x00")[1:-1]
    body = cobs_decode(good)
    assert body is not None
    assert parse_frame(b"\x05\x01") is FrameError.COBS
    assert parse_frame(cobs_encode(body[:8])) is FrameError.SHORT
    flipped = bytearray(body)
    flipped[6] ^= 0x10
    assert parse_frame(cobs_encode(bytes(flipped))) is FrameError.CRC
    wrong_len = HEADER.pack(1, 0x06, 1, 4) + b"\x83\x02\x00"
    wrong_len += crc32c(wrong_len).to_bytes(4, "little")
    assert parse_frame(cobs_encode(wrong_len)) is FrameError.LENGTH
    foreign = HEADER.pack(2, 0x06, 1, 3) + b"\x83\x02\x00"
    foreign += crc32c(foreign).to_bytes(4, "little")
    parsed = parse_frame(cobs_encode(foreign))
    assert isinstance(parsed, RawFrame) and parsed.version == 2  # the decoder rejects it
