"""The C core's board link (sp_board) seen from Python: frame encoder and streaming decoder on
plain values, for the parity tests against the Python reference in
``prism_ecu.sources.board_link`` (native/ sits below sources/, so messages cross as dicts of
their wire integers: field names as in ``board_messages``, bytes for ``board_uid``/``line``)."""

from __future__ import annotations

from typing import Any

from prism_ecu.native import core

# message type byte → member of the C union sp_board_msg_t.u
UNION_MEMBER = {0x01: "board_info", 0x02: "imu_sample", 0x03: "attitude", 0x04: "rts_line",
                0x05: "status", 0x06: "ack", 0x07: "poi", 0x81: "hello", 0x82: "set_yaw",
                0x83: "set_filter", 0x84: "start_calibration", 0x85: "set_lever_arms",
                0x86: "set_helmert", 0x87: "set_fusion"}
# field order of every message (as the Python dataclasses of board_messages)
FIELDS = {
    0x01: ("protocol_major", "protocol_minor", "fw_major", "fw_minor", "fw_patch", "fw_build",
           "board_uid", "hw_revision", "imu_type", "imu_rate_raw", "attitude_rate_raw",
           "status_period_ms", "rts_baud", "boot_id"),
    0x02: ("t_us", "gyro_raw", "accel_raw", "temp_raw", "status"),
    0x03: ("t_us", "roll_raw", "pitch_raw", "yaw_raw", "alpha_dyn_raw", "status"),
    0x04: ("t_start_us", "duration_us", "port", "flags", "line"),
    0x05: ("uptime_us", "boot_id", "imu_samples", "dropped_samples", "imu_errors",
           "tx_dropped_frames", "rts_lines", "rts_errors", "rx_frames", "rx_errors", "flags",
           "reset_cause"),
    0x06: ("cmd_type", "cmd_seq", "result"),
    0x07: ("t_us", "x_n_raw", "y_n_raw", "z_n_raw", "sigma_x_n_raw", "sigma_y_n_raw",
           "sigma_z_n_raw", "roll_raw", "pitch_raw", "yaw_raw", "rts_age_us", "quality",
           "estimator", "flags"),
    0x81: ("protocol_major", "protocol_minor"),
    0x82: ("yaw_raw",),
    0x83: ("alpha_base_raw", "delta_a_threshold_raw", "flags"),
    0x84: ("kind", "n_samples"),
    0x85: ("prism_x_raw", "prism_y_raw", "prism_z_raw", "poi_x_raw", "poi_y_raw", "poi_z_raw"),
    0x86: ("scale_ppb", "R_raw", "t_raw"),
    0x87: ("estimator", "mode", "rts_latency_us", "flags"),
}
ARRAY_FIELDS = ("gyro_raw", "accel_raw", "R_raw", "t_raw")  # fixed C arrays ↔ tuples
COUNTER_NAMES = ("bytes_in", "frames_ok", "crc_errors", "cobs_errors", "bad_length", "oversize",
                 "unknown_type", "version_mismatch", "seq_gaps", "lost_frames", "duplicates")


def to_c(msg_type: int, values: dict[str, Any], out: Any) -> None:
    """Fill a ``sp_board_msg_t *`` from a message's wire values."""
    ffi, _ = core()
    out.type = msg_type
    u = getattr(out.u, UNION_MEMBER[msg_type])
    for name in FIELDS[msg_type]:
        v = values[name]
        if name == "line":
            u.line_len = len(v)
            ffi.memmove(u.line, v, len(v))
        elif name == "board_uid":
            ffi.memmove(u.board_uid, v, len(v))
        elif name in ARRAY_FIELDS:
            setattr(u, name, [int(x) for x in v])
        else:
            setattr(u, name, int(v))


def from_c(cmsg: Any) -> tuple[int, dict[str, Any]]:
    """``(type, wire values)`` of a decoded ``sp_board_msg_t``."""
    ffi, _ = core()
    t = int(cmsg.type)
    u = getattr(cmsg.u, UNION_MEMBER[t])
    values: dict[str, Any] = {}
    for name in FIELDS[t]:
        if name == "line":
            values[name] = bytes(ffi.buffer(u.line, u.line_len))
        elif name == "board_uid":
            values[name] = bytes(ffi.buffer(u.board_uid, 12))
        elif name in ARRAY_FIELDS:
            values[name] = tuple(int(x) for x in getattr(u, name))
        else:
            values[name] = int(getattr(u, name))
    return t, values


def encode_frame_c(msg_type: int, values: dict[str, Any], seq: int = 0) -> bytes:
    """Wire bytes of one message as the C encoder writes them."""
    ffi, lib = core()
    m = ffi.new("sp_board_msg_t *")
    to_c(msg_type, values, m)
    out = ffi.new(f"uint8_t[{lib.SP_BOARD_MAX_WIRE_FRAME}]")
    n = ffi.new("size_t *")
    rc = lib.sp_board_encode(m, seq & 0xFF, out, lib.SP_BOARD_MAX_WIRE_FRAME, n)
    if rc != lib.SP_OK:
        raise ValueError(f"sp_board_encode: {ffi.string(lib.sp_status_name(rc)).decode()}")
    return bytes(ffi.buffer(out, n[0]))


def command_refusal_c(msg_type: int, values: dict[str, Any]) -> int:
    """The C core's ACK result for a fusion settings command (0 = it may be applied)."""
    ffi, lib = core()
    m = ffi.new("sp_board_msg_t *")
    to_c(msg_type, values, m)
    return int(lib.sp_board_command_refusal(m))


class CBoardLinkDecoder:
    """The C streaming decoder: ``feed`` returns ``(type, seq, values)`` per message."""

    def __init__(self) -> None:
        self._ffi, self._lib = core()
        self._dec = self._ffi.new("sp_board_decoder_t *")
        self._lib.sp_board_decoder_init(self._dec)
        self._msg = self._ffi.new("sp_board_msg_t *")
        self._used = self._ffi.new("size_t *")

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[tuple[int, int, dict[str, Any]]]:
        """Messages completed by ``chunk``."""
        data = bytes(chunk)
        buf = self._ffi.from_buffer("uint8_t[]", data)
        out = []
        off, n = 0, len(data)
        while off < n:
            got = self._lib.sp_board_decoder_feed(self._dec, buf + off, n - off, self._used,
                                                  self._msg)
            off += self._used[0]
            if got:
                t, values = from_c(self._msg)
                out.append((t, int(self._msg.seq), values))
        return out

    def resync(self) -> None:
        """Forget the sequence counter (the next frame counts no gap)."""
        self._lib.sp_board_decoder_resync(self._dec)

    def reset(self) -> None:
        """Drop any partial frame and the sequence state."""
        self._lib.sp_board_decoder_reset(self._dec)

    @property
    def counters(self) -> dict[str, int | None]:
        """The C counters under the Python decoder's names (``last_foreign_version``: None
        when no foreign version was seen)."""
        c = self._dec.counters
        out: dict[str, int | None] = {name: int(getattr(c, name)) for name in COUNTER_NAMES}
        out["last_foreign_version"] = (None if c.last_foreign_version < 0
                                       else int(c.last_foreign_version))
        return out
