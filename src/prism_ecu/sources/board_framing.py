"""Smart Prism board link framing: CRC-32C, COBS and the 5-byte frame header.

Layering (docs/serial_protocol.md §2): ``00 | COBS(header | payload | crc32c_le) | 00``. This
module knows nothing of message types; it turns (type, seq, payload) into wire bytes and back.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import Enum

PROTOCOL_VERSION = 1  # header byte 0; a layout change bumps it (docs/serial_protocol.md §2.3)
DELIMITER = 0x00  # COBS frame delimiter, sent before and after every frame
HEADER = struct.Struct("<BBBH")  # version u8, type u8, seq u8, payload length u16
HEADER_SIZE = HEADER.size  # 5 bytes
CRC_SIZE = 4  # CRC-32C, little-endian, over header + payload
MAX_PAYLOAD = 512  # bytes; the largest message (RTS_LINE) is 14 + 256
MAX_RAW_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE  # 521 bytes before COBS
MAX_ENCODED_FRAME = MAX_RAW_FRAME + (MAX_RAW_FRAME + 253) // 254  # COBS worst case: 524 bytes

# CRC-32C (Castagnoli, iSCSI): width 32, poly 0x1EDC6F41 (reflected 0x82F63B78), init
# 0xFFFFFFFF, refin = refout = true, xorout 0xFFFFFFFF, check("123456789") = 0xE3069283.
CRC32C_POLY_REFLECTED = 0x82F63B78
CRC32C_CHECK = 0xE3069283


def _crc32c_table() -> tuple[int, ...]:
    """The 256-entry table of the reflected CRC-32C polynomial."""
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ CRC32C_POLY_REFLECTED if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_CRC32C_TABLE = _crc32c_table()


def crc32c(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-32C of ``data``; pass a previous result as ``crc`` to continue over more bytes."""
    t = _CRC32C_TABLE
    c = crc ^ 0xFFFFFFFF
    for b in bytes(data):
        c = t[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any 0x00, at most 1 byte per 254 more.

    Canonical form (Cheshire & Baker 1999): a final run of exactly 254·k non-zero bytes is not
    followed by a 0x01 code byte, so ``cobs_encode(bytes(range(1, 255))) == ff 01 … fe``.
    """
    out = bytearray()
    blocks = bytes(data).split(b"\x00")
    last = len(blocks) - 1
    for i, block in enumerate(blocks):
        start = 0
        n = len(block)
        while n - start >= 254:
            out.append(0xFF)
            out += block[start:start + 254]
            start += 254
        if i == last and start == n and n > 0:
            break  # ended on a full 254-byte run: no trailing code byte
        out.append(n - start + 1)
        out += block[start:]
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes | None:
    """Inverse of :func:`cobs_encode`; ``None`` when ``data`` is not valid COBS (never raises)."""
    n = len(data)
    if n == 0 or 0 in data:
        return None
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            return None  # a block running past the end
        out += data[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


class FrameError(Enum):
    """Why a delimited chunk of bytes is not a frame (one decoder counter each)."""

    COBS = "cobs"  # invalid COBS code sequence
    SHORT = "short"  # fewer bytes than header + CRC
    CRC = "crc"  # CRC mismatch
    LENGTH = "length"  # header length field disagrees with the bytes received


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A frame whose COBS, CRC and length field checked out; payload not yet parsed.

    ``version`` is not checked here (the header layout is frozen across versions): the caller
    compares it with :data:`PROTOCOL_VERSION` so that it can report a peer's foreign version.
    """

    version: int
    msg_type: int
    seq: int
    payload: bytes


def build_frame(msg_type: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """Wire bytes of one frame: ``00 COBS(header|payload|crc) 00``; ValueError when oversized."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds MAX_PAYLOAD={MAX_PAYLOAD}")
    if not (0 <= msg_type <= 0xFF and 0 <= seq <= 0xFF and 0 <= version <= 0xFF):
        raise ValueError("version, msg_type and seq are one byte each")
    body = HEADER.pack(version, msg_type, seq, len(payload)) + payload
    body += crc32c(body).to_bytes(CRC_SIZE, "little")
    return b"\x00" + cobs_encode(body) + b"\x00"


def parse_frame(encoded: bytes | bytearray) -> RawFrame | FrameError:
    """Check one delimiter-free chunk: COBS, size, CRC, length field (never raises)."""
    body = cobs_decode(encoded)
    if body is None:
        return FrameError.COBS
    if len(body) < HEADER_SIZE + CRC_SIZE:
        return FrameError.SHORT
    if crc32c(body[:-CRC_SIZE]) != int.from_bytes(body[-CRC_SIZE:], "little"):
        return FrameError.CRC
    version, msg_type, seq, length = HEADER.unpack_from(body)
    if length != len(body) - HEADER_SIZE - CRC_SIZE:
        return FrameError.LENGTH
    return RawFrame(version, msg_type, seq, body[HEADER_SIZE:-CRC_SIZE])

