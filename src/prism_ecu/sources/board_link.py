"""Smart Prism board link (USB-CDC): frame encoder, streaming decoder, IMU → ImuEvent.

The wire format is docs/serial_protocol.md; framing lives in :mod:`board_framing`, payloads in
:mod:`board_messages`. The decoder never raises on bad input: every rejected byte sequence
lands in exactly one counter of :class:`DecoderCounters`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from prism_ecu.sources.board_framing import (
    MAX_ENCODED_FRAME,
    PROTOCOL_VERSION,
    FrameError,
    build_frame,
    parse_frame,
)
from prism_ecu.sources.board_messages import MESSAGE_CLASSES, BoardMessage, ImuSample, MsgType
from prism_ecu.sources.events import ImuEvent

__all__ = [
    "DEFAULT_AXIS_MAP",
    "AxisMap",
    "BoardLinkDecoder",
    "BoardLinkEncoder",
    "DecoderCounters",
    "Received",
    "encode_frame",
    "to_imu_event",
]


def encode_frame(msg: BoardMessage, seq: int = 0) -> bytes:
    """Wire bytes of ``msg`` with header sequence number ``seq`` (0…255)."""
    return build_frame(msg.TYPE, seq, msg.to_bytes())


class BoardLinkEncoder:
    """Encodes messages with a wrapping per-direction sequence counter (0…255)."""

    def __init__(self, start_seq: int = 0) -> None:
        self._seq = start_seq & 0xFF

    @property
    def next_seq(self) -> int:
        """Sequence number the next frame will carry."""
        return self._seq

    def encode(self, msg: BoardMessage) -> bytes:
        """Wire bytes of ``msg``; advances the counter."""
        out = encode_frame(msg, self._seq)
        self._seq = (self._seq + 1) & 0xFF
        return out


@dataclass(frozen=True, slots=True)
class Received:
    """A decoded message, its header sequence number and the host time its last byte came in."""

    msg: BoardMessage
    seq: int
    host_time_s: float


@dataclass(slots=True)
class DecoderCounters:
    """What the decoder saw; every bad input increments exactly one error counter."""

    bytes_in: int = 0
    frames_ok: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    bad_length: int = 0  # shorter than header + CRC, length field wrong, or wrong size for type
    oversize: int = 0  # more than MAX_ENCODED_FRAME bytes without a delimiter
    unknown_type: int = 0
    version_mismatch: int = 0
    seq_gaps: int = 0  # number of discontinuities in the sequence counter
    lost_frames: int = 0  # frames missing according to the sequence counter (mod 256)
    duplicates: int = 0  # a frame repeating the previous sequence number
    last_foreign_version: int | None = None  # header version of the last mismatching frame

    @property
    def errors(self) -> int:
        """All rejected frames (not counting sequence gaps)."""
        return (self.crc_errors + self.cobs_errors + self.bad_length + self.oversize
                + self.unknown_type + self.version_mismatch)


_FRAME_ERROR_COUNTER = {
    FrameError.COBS: "cobs_errors",
    FrameError.SHORT: "bad_length",
    FrameError.CRC: "crc_errors",
    FrameError.LENGTH: "bad_length",
}


@dataclass
class BoardLinkDecoder:
    """Streaming decoder: feed it bytes as they arrive, get complete messages back.

    Resynchronises on the next 0x00 after any garbage; frames are checked in the order COBS →
    size → CRC → length field → version → type → payload size. Sequence gaps are counted over
    every CRC-valid frame of our version; a BOARD_INFO with seq 0 (a board boot) restarts it.
    """

    max_frame: int = MAX_ENCODED_FRAME
    counters: DecoderCounters = field(default_factory=DecoderCounters)
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _discard: bool = field(default=False, repr=False)
    _last_seq: int | None = field(default=None, repr=False)

    def resync(self) -> None:
        """Forget the sequence counter (after a reconnect) so the next frame counts no gap."""
        self._last_seq = None

    def reset(self) -> None:
        """Drop any partial frame and the sequence state (new connection)."""
        self._buf.clear()
        self._discard = False
        self._last_seq = None

    def feed(self, chunk: bytes | bytearray | memoryview, host_time_s: float) -> list[Received]:
        """Messages completed by ``chunk``, stamped ``host_time_s`` (when the chunk was read)."""
        c = self.counters
        c.bytes_in += len(chunk)
        self._buf += chunk
        if 0 not in chunk:
            self._check_overflow()
            return []
        parts = self._buf.split(b"\x00")
        self._buf = parts.pop()
        out: list[Received] = []
        for part in parts:
            if self._discard:
                self._discard = False  # the tail of an oversize frame
                continue
            if not part:
                continue  # back-to-back delimiters: idle, not an error
            if len(part) > self.max_frame:
                c.oversize += 1
                continue
            self._handle(part, host_time_s, out)
        self._check_overflow()
        return out

    def _check_overflow(self) -> None:
        """Bound memory: drop a partial frame that is already longer than any valid one."""
        if len(self._buf) > self.max_frame:
            self._buf.clear()
            if not self._discard:
                self.counters.oversize += 1
            self._discard = True

    def _handle(self, part: bytearray, host_time_s: float, out: list[Received]) -> None:
        """Check one delimited chunk and append its message, or count why not."""
        c = self.counters
        frame = parse_frame(part)
        if isinstance(frame, FrameError):
            name = _FRAME_ERROR_COUNTER[frame]
            setattr(c, name, getattr(c, name) + 1)
            return
        if frame.version != PROTOCOL_VERSION:
            c.version_mismatch += 1
            c.last_foreign_version = frame.version
            return
        self._track_seq(frame.msg_type, frame.seq)
        cls = MESSAGE_CLASSES.get(frame.msg_type)
        if cls is None:
            c.unknown_type += 1
            return
        try:
            msg = cls.from_bytes(frame.payload)
        except ValueError:
            c.bad_length += 1
            return
        c.frames_ok += 1
        out.append(Received(msg, frame.seq, host_time_s))

    def _track_seq(self, msg_type: int, seq: int) -> None:
        """Count frames missing between the previous sequence number and ``seq``."""
        last = self._last_seq
        self._last_seq = seq
        if last is None or (msg_type == MsgType.BOARD_INFO and seq == 0):
            return
        gap = (seq - last - 1) & 0xFF
        if gap == 0xFF:
            self.counters.duplicates += 1
        elif gap:
            self.counters.seq_gaps += 1
            self.counters.lost_frames += gap


_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class AxisMap:
    """Sensor → body rotation applied to gyro and accelerometer vectors: ``v_B = R·v_S``.

    Must be a proper rotation (orthonormal, det +1) so that a mounting mistake can never
    mirror the frame. Default identity: SCH16T package axes = body axes of docs/frames.md.
    """

    R_sensor_to_body: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        """Validate the matrix once, at configuration time."""
        R = np.asarray(self.R_sensor_to_body, dtype=np.float64)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
            raise ValueError("R_sensor_to_body must be an orthonormal 3×3 matrix")
        if np.linalg.det(R) < 0.0:
            raise ValueError("R_sensor_to_body is a reflection (det −1): check the axis signs")
        object.__setattr__(self, "R_sensor_to_body", R)

    @classmethod
    def from_axes(cls, body_x: str, body_y: str, body_z: str) -> AxisMap:
        """Each body axis as a signed sensor axis, e.g. ``from_axes("+y", "-x", "+z")``."""
        R = np.zeros((3, 3))
        for row, spec in enumerate((body_x, body_y, body_z)):
            s = spec.strip().lower()
            sign = -1.0 if s.startswith("-") else 1.0
            axis = s.lstrip("+-")
            if axis not in _AXES:
                raise ValueError(f"axis spec {spec!r} is not one of ±x, ±y, ±z")
            R[row, _AXES[axis]] = sign
        return cls(R)


DEFAULT_AXIS_MAP = AxisMap()


def to_imu_event(sample: ImuSample, t_s: float | None = None,
                 axis_map: AxisMap = DEFAULT_AXIS_MAP) -> ImuEvent:
    """The runtime's ImuEvent (rad/s, m/s², body frame) of a board sample.

    ``t_s`` defaults to the MCU clock (``t_us`` / 1e6); pass ``ClockSync.to_host(t_us)`` to put
    it on the host clock. Validity (``sample.valid``) is the caller's decision.
    """
    R = axis_map.R_sensor_to_body
    t = sample.t_us * 1e-6 if t_s is None else t_s
    return ImuEvent(t, R @ sample.gyro_rad_s, R @ sample.accel_m_s2)
