"""The configuration protocol on Proprietary A (PGN 61184): header, commands, reason codes, the
parameter table and the byte codecs of every request and reply.

A message is ``header(2) | command(1) | tid(1) | body``. Codecs make and take whole payloads; the
network stack frames them (one frame up to 8 bytes, padded with 0xFF; ISO 11783-3 TP RTS/CTS
above, docs/transport.md). Stateless: the tool and the ECU share every function here.
Facts and their public sources: docs/config_protocol.md.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any

from prism_ecu.isobus.pgns import PAD_BYTE as PAD_BYTE
from prism_ecu.isobus.pgns import PROPRIETARY_A_PGN as PROPRIETARY_A_PGN

CONFIG_PRIORITY = 6  # J1939 default of proprietary and acknowledgement PGs (network_management.md)
PROTOCOL_VERSION = 1
INDUSTRY_GROUP_AGRICULTURE = 2  # header industry code (docs/network_management.md industry groups)
MANUFACTURER_CODE_NA = 2047  # all ones = not available (network_management.md): never in a header
HEADER_BYTES = 2  # manufacturer 11 bits | reserved 2 bits (1s) | industry 3 bits
PREFIX_BYTES = 4  # header, command, transaction id
RESPONSE_BIT = 0x80  # set in the command byte of every reply
NACK_COMMAND = 0xFF  # the command byte of a NACK
SINGLE_FRAME_BYTES = 8
MAX_PAYLOAD_BYTES = 1785  # ISO 11783-3 TP (docs/transport.md)
NONCE_BYTES = 16
MAC_BYTES = 32  # HMAC-SHA256: the unlock response
UNLOCK_RESPONSE_BYTES = NONCE_BYTES + MAC_BYTES  # tool nonce | response [| flags, 1 byte]
REPLY_TRAILER_BYTES = 12  # freshness u32 + MAC 8 on replies to a tool that asked (§6.6)
MAX_POINTS = 64  # control-point pairs the ECU holds for a fit
NO_DETAIL = 0xFFFF
NO_ADDRESS = 0xFF
# READ_ALL chunk after its 5-byte page head, leaving room for a reply trailer within TP's limit
PAGE_BYTES = MAX_PAYLOAD_BYTES - PREFIX_BYTES - 5 - REPLY_TRAILER_BYTES

Vec3 = tuple[float, float, float]


class Command(IntEnum):
    """Request command bytes (a reply carries ``command | 0x80``)."""

    IDENTIFY = 0x01
    READ_STATUS = 0x02
    READ_ALL = 0x03
    READ_PARAM = 0x04
    SET_PARAM = 0x10
    SET_LEVER_ARMS = 0x11
    YAW_RESET = 0x12
    SET_HELMERT = 0x13
    UPLOAD_POINTS = 0x14
    FIT_HELMERT = 0x15
    BEGIN = 0x20
    COMMIT = 0x21
    ABORT = 0x22
    SAVE = 0x23
    REVERT = 0x24
    UNLOCK_CHALLENGE = 0x30
    UNLOCK_RESPONSE = 0x31
    LOCK = 0x32


NO_UNLOCK_COMMANDS = frozenset({  # every other command needs the unlock (a write)
    Command.IDENTIFY, Command.READ_STATUS, Command.READ_ALL, Command.READ_PARAM,
    Command.UNLOCK_CHALLENGE, Command.UNLOCK_RESPONSE, Command.LOCK})
READ_COMMANDS = frozenset({  # may carry the write trailer to get a sealed reply (§6.6)
    Command.IDENTIFY, Command.READ_STATUS, Command.READ_ALL, Command.READ_PARAM})


class Nack(IntEnum):
    """NACK reason codes (byte 5 of a NACK)."""

    UNKNOWN_COMMAND = 0x01
    BAD_LENGTH = 0x02
    OUT_OF_RANGE = 0x03  # detail: parameter id named by the validator
    LOCKED = 0x04  # a write without a valid unlock
    BUSY = 0x05  # another node holds the unlock or the open transaction
    BAD_SEQUENCE = 0x06  # transaction number/count, unlock order, point upload order
    UNKNOWN_PARAMETER = 0x07
    READ_ONLY = 0x08
    AUTH_FAILED = 0x09  # wrong unlock response (detail 0: the challenge may be answered again)
    RATE_LIMITED = 0x0A  # reserved: no longer sent for unlocks (docs/config_protocol.md §6.3)
    NO_KEY = 0x0B  # no key configured: writes disabled
    FIT_FAILED = 0x0C
    NOT_READY = 0x0D  # the runtime cannot do it now (yaw before attitude, no storage, …)
    APPLY_FAILED = 0x0E  # the runtime refused the new configuration
    SAVE_FAILED = 0x0F
    NOT_SET = 0x10  # an optional parameter without a value
    NOT_AUTHENTIC = 0x11  # a write's authenticator failed: detail 1 MAC, 2 stale freshness


class StatusFlag(IntFlag):
    """Status bits of IDENTIFY and READ_STATUS replies."""

    KEY_CONFIGURED = 0x01
    INSECURE_WRITES = 0x02  # no key, writes allowed by configuration
    UNLOCKED = 0x04  # some node holds the unlock
    UNLOCKED_BY_YOU = 0x08
    TRANSACTION_OPEN = 0x10
    UNSAVED_CHANGES = 0x20  # in force differs from saved
    IDENTIFY_ACTIVE = 0x40
    LOADED_FROM_BACKUP = 0x80  # the primary file was refused at start


class Counter(IntEnum):
    """READ_STATUS counter ids: 0x01.. the service's, 0x40.. filled in by the runtime."""

    REQUESTS = 0x01
    NACKS = 0x02
    RETRANSMISSIONS = 0x03
    UNLOCKS = 0x04
    UNLOCK_FAILURES = 0x05
    COMMITS = 0x06
    SAVES = 0x07
    SAVE_FAILURES = 0x08
    APPLY_FAILURES = 0x09
    MAC_FAILURES = 0x0A  # writes refused for a missing or wrong MAC
    REPLAYS = 0x0B  # writes refused for a stale freshness value
    UNLOCK_FAILURES_MINUTE = 0x0C  # gauge: unlock failures in the last 60 s, all addresses
    FRAMES_RECEIVED = 0x40
    FRAMES_SENT = 0x41
    FRAMES_UNDECODABLE = 0x42
    TP_SEND_ERRORS = 0x43
    SENDS_SUPPRESSED_NO_ADDRESS = 0x44
    IMU_SAMPLES = 0x45
    RTS_SAMPLES = 0x46
    RTS_REJECTED = 0x47
    RTS_AGE_MS = 0x48  # gauge, 0xFFFFFFFF = none yet
    FIX_VALID = 0x49  # gauge 0/1
    POI_SIGMA_H = 0x4A  # gauge, horizontal 1-σ of the POI in 0.1 mm, 0xFFFFFFFF = no σ
    FIX_TYPE = 0x4B  # gauge: 0 no fix, 1 RTK float, 2 RTK fixed (129029's quality gate)
    # address claim under attack and flood bounds (docs/network_management.md)
    CLAIM_STATE = 0x4C  # gauge: 0 not started, 1/2 starting, 3 claiming, 4 claimed, 5 cannot
    ADDRESS_LOSSES = 0x4D  # our address taken by a lower NAME
    DUPLICATE_NAME_CLAIMS = 0x4E  # claims with our exact NAME from another address
    DUPLICATE_NAME_ADDRESS = 0x4F  # gauge: that address, 0xFFFFFFFF = never seen
    ANSWERS_DROPPED = 0x50  # answers to requests over the bus-share budget
    CANNOT_RESPOND_SENT = 0x51  # 59392 Cannot Respond (control 3) sent for a dropped answer
    CANNOT_RESPOND_SUPPRESSED = 0x52  # dropped answers that got no Cannot Respond (its budget)


class ProtocolError(ValueError):
    """A body that does not have the layout its command needs."""


# --- header and envelope -------------------------------------------------------------------

@dataclass(frozen=True)
class Header:
    """The NMEA 2000 proprietary header: manufacturer code, reserved 1s, industry group."""

    manufacturer_code: int
    industry_group: int = INDUSTRY_GROUP_AGRICULTURE

    def __post_init__(self) -> None:
        if not 0 <= self.manufacturer_code < MANUFACTURER_CODE_NA:
            raise ValueError(f"manufacturer code {self.manufacturer_code} not in 0..2046")
        if not 0 <= self.industry_group <= 7:
            raise ValueError(f"industry group {self.industry_group} not in 0..7")

    def to_bytes(self) -> bytes:
        """Two bytes, little-endian: bits 0–10 code, 11–12 reserved (1s), 13–15 industry."""
        return (self.manufacturer_code | 0x1800 | self.industry_group << 13).to_bytes(2, "little")

    def matches(self, payload: bytes) -> bool:
        """True if ``payload`` starts with our code and industry (reserved bits not checked)."""
        if len(payload) < HEADER_BYTES:
            return False
        v = int.from_bytes(payload[:2], "little")
        return v & 0x7FF == self.manufacturer_code and v >> 13 == self.industry_group


@dataclass(frozen=True)
class Request:
    """A decoded request; ``body`` still carries any single-frame padding."""

    command: int
    tid: int
    body: bytes


@dataclass(frozen=True)
class Reply:
    """A decoded reply: an ACK (``nack`` None, ``body``) or a NACK (``nack``, ``detail``)."""

    command: int
    tid: int
    body: bytes = b""
    nack: Nack | int | None = None
    detail: int = NO_DETAIL

    @property
    def ok(self) -> bool:
        """True for an ACK."""
        return self.nack is None


def encode_request(header: Header, command: int, tid: int, body: bytes = b"") -> bytes:
    """A request payload."""
    if not 0 <= command < RESPONSE_BIT or not 0 <= tid <= 0xFF:
        raise ValueError(f"bad command 0x{command:02X} or tid {tid}")
    return _checked(header.to_bytes() + bytes([command, tid]) + body)


def decode_request(header: Header, payload: bytes) -> Request | None:
    """The request in ``payload``; None if it is not one (foreign header, no command, a reply)."""
    if not header.matches(payload) or len(payload) < 3 or payload[2] & RESPONSE_BIT:
        return None
    tid = payload[3] if len(payload) > 3 else NO_ADDRESS
    return Request(payload[2], tid, bytes(payload[4:]))


def encode_ack(header: Header, command: int, tid: int, body: bytes = b"") -> bytes:
    """An ACK payload for ``command``."""
    return _checked(header.to_bytes() + bytes([command | RESPONSE_BIT, tid]) + body)


def encode_nack(header: Header, command: int, tid: int, reason: int,
                detail: int = NO_DETAIL) -> bytes:
    """A NACK payload: one frame, ``FF tid command reason detail(u16)``."""
    return header.to_bytes() + struct.pack("<BBBBH", NACK_COMMAND, tid, command & 0xFF, reason,
                                           detail & 0xFFFF)


def decode_reply(header: Header, payload: bytes) -> Reply | None:
    """The reply in ``payload``; None if it is not one of ours."""
    if not header.matches(payload) or len(payload) < PREFIX_BYTES:
        return None
    cmd, tid = payload[2], payload[3]
    if cmd == NACK_COMMAND:
        if len(payload) < 8:
            return None
        command, reason, detail = struct.unpack_from("<BBH", payload, 4)
        known = reason in Nack._value2member_map_
        return Reply(command, tid, b"", Nack(reason) if known else reason, detail)
    if not cmd & RESPONSE_BIT:
        return None
    return Reply(cmd & ~RESPONSE_BIT, tid, bytes(payload[4:]))


def _checked(payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(payload)} bytes exceeds TP's {MAX_PAYLOAD_BYTES}")
    return payload


def exact(body: bytes, size: int, before: int = 0) -> bytes:
    """``body`` cut to ``size`` bytes: extra bytes are allowed only as single-frame 0xFF padding.

    ``before`` = body bytes in front of this part. Raises :class:`ProtocolError` on a truncated or
    oversized body.
    """
    if len(body) == size:
        return body
    extra = body[size:]
    if (len(body) > size and PREFIX_BYTES + before + len(body) == SINGLE_FRAME_BYTES
            and extra == bytes([PAD_BYTE]) * len(extra)):
        return body[:size]
    raise ProtocolError(f"body of {len(body)} bytes, expected {size}")


# --- value codecs ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Numbers:
    """One or more little-endian integers, each ``value = offset + count / per_unit``."""

    fmt: str  # struct code of one element: B, i, I, q
    per_unit: tuple[int, ...]
    offset: float = 0.0
    integer: bool = False

    @property
    def size(self) -> int:
        """Bytes on the wire."""
        return struct.calcsize("<" + self.fmt * len(self.per_unit))

    def encode(self, value: Any) -> bytes:
        """Pack a scalar (one element) or a sequence; ValueError if it does not fit."""
        values = (value,) if len(self.per_unit) == 1 else tuple(value)
        if len(values) != len(self.per_unit):
            raise ValueError(f"expected {len(self.per_unit)} values, got {len(values)}")
        try:
            counts = [int(v) if self.integer else round((float(v) - self.offset) * u)
                      for v, u in zip(values, self.per_unit, strict=True)]
            return struct.pack("<" + self.fmt * len(counts), *counts)
        except (struct.error, OverflowError, TypeError) as exc:
            raise ValueError(f"{value!r} does not fit the wire format: {exc}") from None

    def decode(self, data: bytes) -> Any:
        """Unpack exactly :attr:`size` bytes."""
        counts = struct.unpack("<" + self.fmt * len(self.per_unit), data)
        values = [c if self.integer else self.offset + c / u
                  for c, u in zip(counts, self.per_unit, strict=True)]
        return values[0] if len(values) == 1 else tuple(values)


@dataclass(frozen=True)
class Choice:
    """A string from a fixed list, sent as its index (uint8; lists only ever grow)."""

    values: tuple[str, ...]
    size: int = 1

    def encode(self, value: Any) -> bytes:
        """The index byte; ValueError for a value not in the list."""
        if value not in self.values:
            raise ValueError(f"{value!r} is not one of {self.values}")
        return bytes([self.values.index(value)])

    def decode(self, data: bytes) -> str:
        """The string; ValueError for an index outside the list."""
        if data[0] >= len(self.values):
            raise ValueError(f"choice index {data[0]} not in 0..{len(self.values) - 1}")
        return self.values[data[0]]


@dataclass(frozen=True)
class Text:
    """ASCII text in a fixed field, NUL-padded."""

    size: int

    def encode(self, value: Any) -> bytes:
        """NUL-padded ASCII; ValueError if too long or not ASCII."""
        raw = str(value).encode("ascii")
        if len(raw) > self.size:
            raise ValueError(f"{value!r} longer than {self.size} characters")
        return raw.ljust(self.size, b"\0")

    def decode(self, data: bytes) -> str:
        """The text without padding; ValueError if not ASCII."""
        try:
            return data.rstrip(b"\0").decode("ascii")
        except UnicodeDecodeError:
            raise ValueError("text is not ASCII") from None


@dataclass(frozen=True)
class Flag:
    """A boolean as one byte, 0 or 1."""

    size: int = 1

    def encode(self, value: Any) -> bytes:
        """0 or 1; ValueError for anything but a bool."""
        if not isinstance(value, bool):
            raise ValueError(f"{value!r} is not true or false")
        return bytes([int(value)])

    def decode(self, data: bytes) -> bool:
        """The bool; ValueError for a byte other than 0 and 1."""
        if data[0] > 1:
            raise ValueError(f"flag byte {data[0]} is neither 0 nor 1")
        return data[0] == 1


Codec = Numbers | Choice | Text | Flag

LENGTH3 = Numbers("i", (10_000,) * 3)  # lever arms, int32 0.1 mm
TRANSLATION3 = Numbers("q", (10_000,) * 3)  # int64 0.1 mm (10 000 km fits easily)
ANGLE3 = Numbers("q", (10**9,) * 3)  # int64 1e-9 rad (±2π needs more than int32)
ANGLE2 = Numbers("q", (10**9,) * 2)
ANGLE = Numbers("q", (10**9,))
SCALE = Numbers("q", (10**12,), offset=1.0)  # int64 (s − 1) in 1e-12 (1e-6 ppm)
YAW = Numbers("i", (10**8,))  # int32 1e-8 rad: ±21 rad covers ±2π in one frame
RATE = Numbers("I", (10_000,))  # uint32 1e-4 Hz
SECONDS = Numbers("I", (1_000_000,))  # uint32 1 µs
FRACTION = Numbers("I", (10**9,))  # uint32 1e-9
ACCEL = Numbers("I", (1_000_000,))  # uint32 1e-6 m/s²
SIGMA_M = Numbers("I", (1_000_000,))  # uint32 1 µm (a 1-σ limit)
UINT = Numbers("I", (1,), integer=True)
ADDRESS_RANGE = Numbers("B", (1, 1), integer=True)
ORIGIN = Numbers("q", (10**9, 10**9, 10_000))  # lat, lon 1e-9 deg; h 0.1 mm
CONVENTION = Choice(("position_vector", "coordinate_frame"))


@dataclass(frozen=True)
class Param:
    """One configuration key on the wire."""

    pid: int
    section: str
    key: str
    codec: Codec
    writable: bool

    @property
    def name(self) -> str:
        """``section.key``."""
        return f"{self.section}.{self.key}"


_W, _R = True, False
_TABLE: tuple[tuple[int, str, str, Codec, bool], ...] = (
    (0x0101, "geometry", "lever_arm_imu_to_prism_m", LENGTH3, _W),
    (0x0102, "geometry", "lever_arm_imu_to_poi_m", LENGTH3, _W),
    (0x0201, "attitude", "estimator", Choice(("acf", "eskf")), _R),
    (0x0202, "attitude", "initial_yaw_rad", ANGLE, _R),
    (0x0203, "attitude", "yaw_mode", Choice(("integrate", "hold")), _R),
    (0x0204, "attitude", "pairing", Choice(("interpolate", "latest")), _R),
    (0x0205, "attitude", "alpha_base", FRACTION, _R),
    (0x0206, "attitude", "delta_a_threshold_m_s2", ACCEL, _R),
    (0x0207, "attitude", "gravity_m_s2", ACCEL, _R),
    (0x0208, "attitude", "calibration_samples", UINT, _R),
    (0x0209, "attitude", "calibration_gyro_threshold_rad_s", FRACTION, _R),
    (0x020A, "attitude", "calibration_accel_threshold_m_s2", ACCEL, _R),
    (0x020B, "attitude", "mode", Choice(("pole", "vehicle", "free")), _R),
    (0x020C, "attitude", "backend", Choice(("c", "python")), _R),
    (0x0210, "attitude", "source", Choice(("host", "board")), _R),
    (0x0211, "attitude", "initial_yaw_sigma_rad", ANGLE, _R),
    (0x0212, "attitude", "yaw_reset_sigma_rad", ANGLE, _R),
    (0x0213, "attitude", "vehicle_mount_states", Flag(), _R),
    (0x0214, "attitude", "vehicle_mount_sigma_rad", ANGLE, _R),
    (0x0215, "attitude", "vehicle_mount_roll_sigma_rad", ANGLE, _R),
    (0x0216, "attitude", "validity_poi_sigma_m", SIGMA_M, _R),
    (0x0217, "attitude", "vehicle_mount_rpy_rad", ANGLE3, _R),
    (0x0218, "attitude", "vehicle_gyro_tilt_rad", ANGLE2, _R),
    (0x0301, "rts", "latency_s", SECONDS, _W),
    (0x0302, "rts", "epoch", Choice(("measured", "arrival")), _W),
    (0x0303, "rts", "latency_jitter_s", SECONDS, _W),
    (0x0401, "helmert", "scale", SCALE, _W),
    (0x0402, "helmert", "rotation_rad", ANGLE3, _W),
    (0x0403, "helmert", "translation_m", TRANSLATION3, _W),
    (0x0404, "helmert", "convention", CONVENTION, _W),
    (0x0501, "ecu", "name_preset", Choice(("nmea2000", "isobus")), _W),
    (0x0502, "ecu", "identity_number", UINT, _W),
    (0x0503, "ecu", "manufacturer_code", UINT, _R),  # also the protocol header: file only
    (0x0504, "ecu", "ecu_instance", UINT, _W),
    (0x0505, "ecu", "function_instance", UINT, _W),
    (0x0506, "ecu", "device_class_instance", UINT, _W),
    (0x0507, "ecu", "industry_group", UINT, _W),
    (0x0508, "ecu", "preferred_address", UINT, _W),
    (0x0509, "ecu", "address_range", ADDRESS_RANGE, _R),
    *((0x0601 + i, "output", f"rate_{pgn}_hz", RATE, _W) for i, pgn in enumerate(
        (129025, 129026, 129029, 127257, 127250, 126992, 129044, 65267, 65256))),
    (0x060A, "output", "stale_timeout_s", SECONDS, _W),
    (0x0701, "geo", "mode", Choice(("enu", "projected")), _R),
    (0x0702, "geo", "origin", ORIGIN, _R),
    (0x0703, "geo", "epsg", UINT, _R),
    (0x0704, "geo", "datum_code", Text(4), _R),
)
PARAMS: dict[int, Param] = {row[0]: Param(*row) for row in _TABLE}
PARAM_BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS.values()}
# never read or written over the bus ([[poi]]: each receiver's lever arm is reached at its address)
HIDDEN_SECTIONS = frozenset({"security", "nmea0183", "poi"})


def config_value(config: Any, param: Param) -> Any:
    """The value of ``param`` in a :class:`~prism_ecu.config.model.Config` (None if unset)."""
    section = getattr(config, param.section, None)
    return None if section is None else getattr(section, param.key)


# --- bodies ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class HelmertParams:
    """The seven Helmert parameters and their rotation convention."""

    scale: float
    rotation_rad: Vec3
    translation_m: Vec3
    convention: str = "position_vector"


@dataclass(frozen=True)
class Status:
    """READ_STATUS reply."""

    flags: StatusFlag
    owner: int | None
    unlock_remaining_s: int
    revision: int
    staged: int
    counters: dict[int, int]


@dataclass(frozen=True)
class Page:
    """One READ_ALL page."""

    fmt: int
    page: int
    pages: int
    revision: int
    chunk: bytes


@dataclass(frozen=True)
class FitReply:
    """FIT_HELMERT reply: the parameters, RMS and each pair's residual norm (0.1 mm)."""

    helmert: HelmertParams
    rms_m: float
    residuals_m: tuple[float, ...]


FORMAT_BINARY, FORMAT_TOML = 0, 1
HELMERT_BYTES = 1 + SCALE.size + ANGLE3.size + TRANSLATION3.size
POINT_PAIR_BYTES = 2 * TRANSLATION3.size
FIT_FIX_SCALE, FIT_DRY_RUN = 0x01, 0x02
_U32_MAX = 0xFFFFFFFF


def pack_param(pid: int, value: Any) -> bytes:
    """``pid(u16) | value``: READ_PARAM/SET_PARAM reply, SET_PARAM request."""
    return struct.pack("<H", pid) + PARAMS[pid].codec.encode(value)


def unpack_param(body: bytes) -> tuple[int, Any]:
    """Inverse of :func:`pack_param` (padding allowed); KeyError for an unknown pid."""
    if len(body) < 2:
        raise ProtocolError("no parameter id")
    pid = struct.unpack_from("<H", body)[0]
    codec = PARAMS[pid].codec
    return pid, codec.decode(exact(body[2:], codec.size, before=2))


def pack_lever_arms(prism_m: Vec3, poi_m: Vec3) -> bytes:
    """IMU→prism and IMU→POI, 3 × int32 0.1 mm each."""
    return LENGTH3.encode(prism_m) + LENGTH3.encode(poi_m)


def unpack_lever_arms(body: bytes) -> tuple[Vec3, Vec3]:
    """Inverse of :func:`pack_lever_arms`."""
    body = exact(body, 2 * LENGTH3.size)
    return LENGTH3.decode(body[:12]), LENGTH3.decode(body[12:])


def pack_helmert(h: HelmertParams) -> bytes:
    """``convention(u8) | (s−1) i64 1e-12 | 3 × i64 1e-9 rad | 3 × i64 0.1 mm``."""
    return (CONVENTION.encode(h.convention) + SCALE.encode(h.scale)
            + ANGLE3.encode(h.rotation_rad) + TRANSLATION3.encode(h.translation_m))


def unpack_helmert(body: bytes) -> HelmertParams:
    """Inverse of :func:`pack_helmert` (exactly 57 bytes)."""
    b = exact(body, HELMERT_BYTES)
    return HelmertParams(SCALE.decode(b[1:9]), ANGLE3.decode(b[9:33]),
                         TRANSLATION3.decode(b[33:57]), CONVENTION.decode(b[:1]))


def pack_points(first: int, pairs: Iterable[tuple[Vec3, Vec3]]) -> bytes:
    """``first(u8) | n(u8) | n × (RTS xyz, N xyz)`` as int64 0.1 mm."""
    pairs = list(pairs)
    return bytes([first, len(pairs)]) + b"".join(
        TRANSLATION3.encode(src) + TRANSLATION3.encode(dst) for src, dst in pairs)


def unpack_points(body: bytes) -> tuple[int, list[tuple[Vec3, Vec3]]]:
    """Inverse of :func:`pack_points`."""
    if len(body) < 2:
        raise ProtocolError("point upload needs first index and count")
    first, n = body[0], body[1]
    data = exact(body[2:], n * POINT_PAIR_BYTES, before=2)
    k = TRANSLATION3.size
    return first, [(TRANSLATION3.decode(data[i:i + k]), TRANSLATION3.decode(data[i + k:i + 2 * k]))
                   for i in range(0, len(data), 2 * k)]


def pack_fit(fit: FitReply) -> bytes:
    """Helmert block, ``rms(u32 0.1 mm) | n(u8) | n × u32 0.1 mm`` (saturating)."""
    def mm10(x: float) -> int:  # 0xFFFFFFFF: not a number
        return min(round(x * 10_000), _U32_MAX - 1) if math.isfinite(x) else _U32_MAX
    norms = [mm10(r) for r in fit.residuals_m]
    return (pack_helmert(fit.helmert) + struct.pack("<IB", mm10(fit.rms_m), len(norms))
            + struct.pack(f"<{len(norms)}I", *norms))


def unpack_fit(body: bytes) -> FitReply:
    """Inverse of :func:`pack_fit`."""
    h = unpack_helmert(body[:HELMERT_BYTES])
    if len(body) < HELMERT_BYTES + 5:
        raise ProtocolError("fit reply truncated")
    rms, n = struct.unpack_from("<IB", body, HELMERT_BYTES)
    norms = struct.unpack(f"<{n}I", exact(body[HELMERT_BYTES + 5:], 4 * n, HELMERT_BYTES + 5))
    return FitReply(h, rms / 10_000, tuple(r / 10_000 for r in norms))


def pack_status(s: Status) -> bytes:
    """``flags owner remaining(u16) revision(u16) staged n | n × (id u8, value u32)``."""
    items = sorted(s.counters.items())
    head = struct.pack("<BBHHBB", int(s.flags), NO_ADDRESS if s.owner is None else s.owner,
                       min(s.unlock_remaining_s, 0xFFFF), s.revision, s.staged, len(items))
    return head + b"".join(struct.pack("<BI", k, min(max(v, 0), _U32_MAX)) for k, v in items)


def unpack_status(body: bytes) -> Status:
    """Inverse of :func:`pack_status`."""
    flags, owner, remaining, revision, staged, n = unpack_fields("BBHHBB", body[:8])
    tail = exact(body[8:], 5 * n, before=8)
    counters = dict(struct.unpack_from("<BI", tail, 5 * i) for i in range(n))
    return Status(StatusFlag(flags), None if owner == NO_ADDRESS else owner, remaining,
                  revision, staged, counters)


def pack_page(p: Page) -> bytes:
    """``format page pages revision(u16) | chunk``."""
    return struct.pack("<BBBH", p.fmt, p.page, p.pages, p.revision) + p.chunk


def unpack_page(body: bytes) -> Page:
    """Inverse of :func:`pack_page`."""
    fmt, page, pages, revision = unpack_fields("BBBH", body[:5])
    return Page(fmt, page, pages, revision, bytes(body[5:]))


def pack_param_list(config: Any) -> bytes:
    """Every bus-visible value as ``pid(u16) len(u8) value``; unset or unencodable ones left out."""
    out = bytearray()
    for p in PARAMS.values():
        value = config_value(config, p)
        if value is None:
            continue
        try:
            raw = p.codec.encode(value)
        except ValueError:
            continue
        out += struct.pack("<HB", p.pid, len(raw)) + raw
    return bytes(out)


def unpack_param_list(blob: bytes) -> dict[str, dict[str, Any]]:
    """Inverse of :func:`pack_param_list` as ``{section: {key: value}}``; unknown ids skipped."""
    out: dict[str, dict[str, Any]] = {}
    i = 0
    while i + 3 <= len(blob):
        pid, n = struct.unpack_from("<HB", blob, i)
        raw, i = blob[i + 3:i + 3 + n], i + 3 + n
        p = PARAMS.get(pid)
        if p is not None and len(raw) == p.codec.size:
            out.setdefault(p.section, {})[p.key] = p.codec.decode(raw)
    if i != len(blob):
        raise ProtocolError("parameter list ends inside an entry")
    return out


def paginate(blob: bytes, fmt: int, revision: int) -> list[Page]:
    """Split a READ_ALL blob into pages of at most :data:`PAGE_BYTES`."""
    chunks = [blob[i:i + PAGE_BYTES] for i in range(0, len(blob), PAGE_BYTES)] or [b""]
    return [Page(fmt, k, len(chunks), revision, c) for k, c in enumerate(chunks)]


def unpack_fields(fmt: str, body: bytes) -> tuple[Any, ...]:
    """A fixed-layout body (``struct`` format without byte order)."""
    return struct.unpack("<" + fmt, exact(body, struct.calcsize("<" + fmt)))


def pack_fields(fmt: str, *values: Any) -> bytes:
    """Inverse of :func:`unpack_fields`."""
    return struct.pack("<" + fmt, *values)


def pack_identify(flags: int, revision: int) -> bytes:
    """IDENTIFY reply: ``protocol version | flags | revision(u16)``."""
    return struct.pack("<BBH", PROTOCOL_VERSION, flags, revision)


# --- status gauges and the SAVE reply (docs/config_protocol.md §3, §5) ----------------------

SIGMA_PER_M = 10_000  # POI_SIGMA_H counts per metre (0.1 mm)
FIX_NONE, FIX_RTK_FLOAT, FIX_RTK_FIXED = 0, 1, 2
FIX_TYPE_NAMES = {FIX_NONE: "NO FIX", FIX_RTK_FLOAT: "RTK float", FIX_RTK_FIXED: "RTK fixed"}
SAVE_PATH_MAX_BYTES = 240  # longest path the SAVE ACK carries (UTF-8 bytes, marker included)
SAVE_PATH_NONE = 0xFF  # length byte: no path (also what an older ECU's 0xFF padding reads as)
TRUNCATION_MARKER = "\u2026"  # "…" in front of a path cut to its last bytes


def sigma_h_count(sigma_m: float | None) -> int:
    """POI_SIGMA_H gauge of a σ in metres: 0.1 mm counts, saturating; 0xFFFFFFFF if none."""
    if sigma_m is None or not math.isfinite(sigma_m) or sigma_m < 0.0:
        return _U32_MAX
    return min(round(sigma_m * SIGMA_PER_M), _U32_MAX - 1)


def sigma_h_m(count: int | None) -> float | None:
    """Inverse of :func:`sigma_h_count` (None for no σ or a missing gauge)."""
    return None if count is None or count >= _U32_MAX else count / SIGMA_PER_M


def fix_type_code(fresh: bool, converged: bool) -> int:
    """FIX_TYPE gauge: no fix unless the output is fresh; fixed only when converged."""
    return FIX_NONE if not fresh else FIX_RTK_FIXED if converged else FIX_RTK_FLOAT


def pack_save_reply(revision: int, path: str | None) -> bytes:
    """SAVE ACK: ``revision(u16) | length(u8) | path UTF-8``; a path longer than
    :data:`SAVE_PATH_MAX_BYTES` keeps its end behind the marker "…"; no path: the revision
    alone, byte for byte the reply of an ECU that predates the path."""
    if path is None:
        return struct.pack("<H", revision)
    raw = path.encode("utf-8")
    if len(raw) > SAVE_PATH_MAX_BYTES:
        marker = TRUNCATION_MARKER.encode("utf-8")
        tail = raw[len(raw) - (SAVE_PATH_MAX_BYTES - len(marker)):]
        while tail and tail[0] & 0xC0 == 0x80:  # never start inside a UTF-8 character
            tail = tail[1:]
        raw = marker + tail
    return struct.pack("<HB", revision, len(raw)) + raw


def unpack_save_reply(body: bytes) -> tuple[int, str | None]:
    """Inverse of :func:`pack_save_reply`; an older ECU's reply (revision only, padded with
    0xFF in its frame) reads as no path."""
    if len(body) < 2:
        raise ProtocolError(f"body of {len(body)} bytes, expected at least 2")
    revision = struct.unpack_from("<H", body)[0]
    if len(body) == 2 or body[2] == SAVE_PATH_NONE:
        exact(body[2:], min(len(body) - 2, 1), before=2)  # only padding may follow
        return revision, None
    n = body[2]
    raw = exact(body[3:], n, before=3)
    try:
        return revision, raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError("save path is not UTF-8") from None
