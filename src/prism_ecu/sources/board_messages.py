"""Smart Prism board link messages: typed payloads with exact little-endian layouts.

Every field is a fixed-size little-endian integer with a stated resolution (docs/
serial_protocol.md §3); the dataclasses hold the wire integers so that ``from_bytes(to_bytes())``
is exact, and expose SI values as properties. Board → host types are 0x01–0x7F, host → board
types 0x80–0xFF.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

# Resolutions (value of one LSB), docs/serial_protocol.md §3.
GYRO_LSB_RAD_S = 1e-7  # int32: ±214 rad/s; SCH16T-K01 range ±300 °/s = ±5.24 rad/s
ACCEL_LSB_M_S2 = 1e-6  # int32: ±2147 m/s²; SCH16T-K01 range ±80 m/s²
ANGLE_LSB_RAD = 1e-7  # int32: roll/pitch/yaw in (−π, π]
TEMP_LSB_C = 0.01  # int16, SCH16T native temperature resolution
ALPHA_LSB = 1e-4  # uint16: 0…10000 ↔ 0…1
DELTA_A_LSB_M_S2 = 1e-3  # uint16: up to 65.535 m/s²
RATE_LSB_HZ = 0.01  # uint16 rates in BOARD_INFO
POI_LSB_M = 1e-5  # int64 POI coordinates in N: 10 µm, any projected grid fits
SIGMA_LSB_M = 1e-5  # uint32 POI 1-σ per axis: 10 µm … 42.9 km
SIGMA_UNKNOWN = 0xFFFFFFFF  # σ not available (the ACF has no covariance)
RTS_AGE_UNKNOWN = 0xFFFFFFFF  # no RTS epoch used yet
BOARD_UID_SIZE = 12  # STM32 96-bit unique device ID
MAX_RTS_LINE = 256  # bytes of one forwarded RS-232 line
PI_RAW = round(math.pi / ANGLE_LSB_RAD)  # 31 415 927
# Fusion settings commands (protocol 1.2, docs/serial_protocol.md §3.9)
LEVER_LSB_M = 1e-6  # int32 lever arm components: 1 µm, ±2147 m on the wire
LEVER_ARM_LIMIT_M = 20.0  # |lever arm| the board accepts (as config.model)
HELMERT_SCALE_LSB = 1e-9  # int32 s − 1 in ppb: ±2.1 on the wire
HELMERT_SCALE_LIMIT = 1e-3  # |s − 1| the board accepts
ROTATION_LSB = 1e-9  # int32 elements of the RTS → N rotation matrix
ROTATION_TOLERANCE = 1e-6  # max |R·Rᵀ − I| element the board accepts (det must be > 0)
TRANSLATION_LSB_M = 1e-5  # int64 Helmert translation, as POI coordinates
TRANSLATION_LIMIT_M = 1e7  # |t| per component the board accepts
LATENCY_LIMIT_US = 2_000_000  # RTS latency the board accepts (µs)
PROTOCOL_MINOR = 2  # the minor version this host speaks (HELLO)


class MsgType(IntEnum):
    """Message type byte (header byte 1)."""

    BOARD_INFO = 0x01
    IMU_SAMPLE = 0x02
    ATTITUDE = 0x03
    RTS_LINE = 0x04
    STATUS = 0x05
    ACK = 0x06
    POI = 0x07
    HELLO = 0x81
    SET_YAW = 0x82
    SET_FILTER = 0x83
    START_CALIBRATION = 0x84
    SET_LEVER_ARMS = 0x85
    SET_HELMERT = 0x86
    SET_FUSION = 0x87


class ImuStatus(IntFlag):
    """IMU_SAMPLE.status bits."""

    SENSOR_FAIL = 1 << 0  # SCH16T summary status (STAT_SUM / S_SUM) not OK
    SPI_CRC_ERROR = 1 << 1  # SafeSPI CRC-8 mismatch on a read of this sample
    GYRO_SATURATED = 1 << 2  # |rate| at the calibrated range (±300 °/s) on some axis
    ACCEL_SATURATED = 1 << 3  # |acc| at the calibrated range (±80 m/s²) on some axis
    GYRO_STATUS_FAIL = 1 << 4  # STAT_RATE_* register reports a fault
    ACCEL_STATUS_FAIL = 1 << 5  # STAT_ACC_* register reports a fault
    TEMP_STATUS_FAIL = 1 << 6  # temperature value not valid
    BIAS_CORRECTED = 1 << 8  # the board's gyro bias estimate has been subtracted
    CALIBRATING = 1 << 9  # gyro bias calibration running (keep the board still)


IMU_INVALID = (ImuStatus.SENSOR_FAIL | ImuStatus.SPI_CRC_ERROR | ImuStatus.GYRO_SATURATED
               | ImuStatus.ACCEL_SATURATED | ImuStatus.GYRO_STATUS_FAIL
               | ImuStatus.ACCEL_STATUS_FAIL)


class AttitudeStatus(IntFlag):
    """ATTITUDE.status bits."""

    VALID = 1 << 0  # roll/pitch initialised from the accelerometer
    GYRO_BIAS_VALID = 1 << 1  # a bias calibration succeeded since boot
    ACCEL_REJECTED = 1 << 2  # α_dyn = 1: accelerometer ignored (dynamics)
    IMU_FAULT = 1 << 3  # the last IMU sample was invalid; attitude held
    CALIBRATING = 1 << 4  # bias calibration running
    YAW_SET = 1 << 5  # yaw set by SET_YAW since boot (otherwise it started at 0)


class BoardFlags(IntFlag):
    """STATUS.flags bits."""

    IMU_OK = 1 << 0  # IMU initialised and the last sample valid
    CALIBRATING = 1 << 1
    GYRO_BIAS_VALID = 1 << 2
    RTS_ACTIVE = 1 << 3  # an RTS line received within the last 2 s
    TX_OVERFLOW = 1 << 4  # frames dropped (USB TX full) since the previous STATUS
    HOST_SEEN = 1 << 5  # a valid HELLO received since boot


class RtsLineFlags(IntFlag):
    """RTS_LINE.flags bits."""

    UART_ERROR = 1 << 0  # framing, parity or noise error on a byte of this line
    OVERRUN = 1 << 1  # UART overrun / ring buffer full: bytes of this line were lost
    TRUNCATED = 1 << 2  # MAX_RTS_LINE bytes without LF: the line continues in the next frame
    IDLE_FLUSH = 1 << 3  # sent after 50 ms of RX idle without LF


class ResetCause(IntEnum):
    """STATUS.reset_cause: why the MCU last booted (RCC_RSR)."""

    POWER_ON = 0
    PIN = 1
    SOFTWARE = 2
    WATCHDOG = 3
    BROWNOUT = 4
    UNKNOWN = 255


class ImuType(IntEnum):
    """BOARD_INFO.imu_type."""

    NONE = 0
    SCH16T_K01 = 1
    SCH16T_K10 = 2


class AckResult(IntEnum):
    """ACK.result."""

    OK = 0  # done
    ACCEPTED = 1  # started; a final ACK with the same cmd_seq follows
    UNKNOWN_COMMAND = 2
    BAD_LENGTH = 3
    INVALID_ARGUMENT = 4
    BUSY = 5  # e.g. a calibration is already running
    UNSUPPORTED_VERSION = 6
    FAILED = 7  # e.g. motion detected during calibration
    # protocol 1.2: why a fusion setting was refused (nothing of the command applied)
    LEVER_ARM_OUT_OF_RANGE = 8  # |lever arm| > LEVER_ARM_LIMIT_M
    SCALE_OUT_OF_RANGE = 9  # |s − 1| > HELMERT_SCALE_LIMIT
    NOT_A_ROTATION = 10  # R not orthonormal within ROTATION_TOLERANCE, or det R < 0
    TRANSLATION_OUT_OF_RANGE = 11  # |t_i| > TRANSLATION_LIMIT_M
    UNKNOWN_ESTIMATOR = 12
    UNKNOWN_MODE = 13
    LATENCY_OUT_OF_RANGE = 14  # rts_latency_us > LATENCY_LIMIT_US


class PoiQuality(IntEnum):
    """POI.quality: the board's own grading of its POI (docs/serial_protocol.md §3.8)."""

    NO_SOLUTION = 0  # no POI yet: position, σ and attitude fields are 0
    CONVERGING = 1  # estimator running, not converged (calibrating, heading not observable)
    FLOAT = 2  # converged, horizontal σ > 2 cm
    FIXED = 3  # converged, horizontal σ ≤ 2 cm (the ECU's 129029 "RTK fixed" rule)


class PoiEstimator(IntEnum):
    """POI.estimator: which fusion of the C core produced the POI."""

    ACF = 0  # adaptive complementary filter (paper §3.1): no σ
    ESKF = 1  # error-state Kalman filter (docs/eskf.md)


class PoiFlags(IntFlag):
    """POI.flags bits."""

    RTS_FRESH = 1 << 0  # the newest RTS epoch is younger than the board's stale timeout
    IMU_FAULT = 1 << 1  # the last IMU sample was refused (SCH16T flags): attitude held
    RTS_REJECTED = 1 << 2  # the newest RTS epoch failed the χ² gate (not used)
    HEADING_VALID = 1 << 3  # yaw initialised (set, or observed from motion)
    CALIBRATING = 1 << 4  # gyro bias calibration running
    PROPAGATED = 1 << 5  # t_us is after the newest RTS epoch: POI carried on by the IMU


class FusionMode(IntEnum):
    """SET_FUSION.mode: the ESKF's motion constraint (as ``[attitude] mode``)."""

    POLE = 0
    VEHICLE = 1
    FREE = 2


class CalibrationKind(IntEnum):
    """START_CALIBRATION.kind."""

    GYRO_BIAS = 0  # average N gyro samples at rest, subtract from then on


class _Fixed:
    """Flat fixed-size message: fields in declaration order packed with ``_S``."""

    __slots__ = ()
    TYPE: ClassVar[MsgType]
    _S: ClassVar[struct.Struct]
    __dataclass_fields__: ClassVar[dict[str, Any]]  # every subclass is a dataclass

    def to_bytes(self) -> bytes:
        """Payload bytes; ValueError when a field does not fit its wire type."""
        try:
            return self._S.pack(*(getattr(self, f.name) for f in fields(self)))
        except struct.error as exc:
            raise ValueError(f"{type(self).__name__}: {exc}") from None

    @classmethod
    def from_bytes(cls, payload: bytes) -> Self:
        """Parse a payload; ValueError when its size is not exactly the type's."""
        if len(payload) != cls._S.size:
            raise ValueError(f"{cls.__name__} needs {cls._S.size} bytes, got {len(payload)}")
        return cls(*cls._S.unpack(payload))


@dataclass(frozen=True, slots=True)
class BoardInfo(_Fixed):
    """0x01, reply to HELLO and first frame after boot: versions, identity, IMU, rates."""

    TYPE: ClassVar[MsgType] = MsgType.BOARD_INFO
    _S: ClassVar[struct.Struct] = struct.Struct("<BBBBBI12sBBHHHII")
    protocol_major: int
    protocol_minor: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    fw_build: int  # e.g. the 32-bit short git hash
    board_uid: bytes  # 12 bytes, STM32 UID
    hw_revision: int
    imu_type: int  # ImuType
    imu_rate_raw: int  # 0.01 Hz
    attitude_rate_raw: int  # 0.01 Hz
    status_period_ms: int
    rts_baud: int
    boot_id: int  # random per boot (STM32 RNG): a change means the board was reset

    def __post_init__(self) -> None:
        """Reject a UID that struct would silently pad or cut."""
        if len(self.board_uid) != BOARD_UID_SIZE:
            raise ValueError(f"board_uid must be {BOARD_UID_SIZE} bytes")

    @property
    def imu_rate_hz(self) -> float:
        """Nominal IMU_SAMPLE rate in Hz."""
        return self.imu_rate_raw * RATE_LSB_HZ


@dataclass(frozen=True, slots=True)
class ImuSample:
    """0x02, one SCH16T sample in sensor axes: rates, specific force, temperature, status."""

    TYPE: ClassVar[MsgType] = MsgType.IMU_SAMPLE
    _S: ClassVar[struct.Struct] = struct.Struct("<Q3i3ihH")
    t_us: int  # MCU time of the sample (data-ready / SPI read), µs since boot
    gyro_raw: tuple[int, int, int]  # GYRO_LSB_RAD_S
    accel_raw: tuple[int, int, int]  # ACCEL_LSB_M_S2
    temp_raw: int  # TEMP_LSB_C
    status: int  # ImuStatus

    def to_bytes(self) -> bytes:
        """Payload bytes (36); ValueError when a field does not fit."""
        try:
            return self._S.pack(self.t_us, *self.gyro_raw, *self.accel_raw, self.temp_raw,
                                self.status)
        except struct.error as exc:
            raise ValueError(f"ImuSample: {exc}") from None

    @classmethod
    def from_bytes(cls, payload: bytes) -> ImuSample:
        """Parse a 36-byte payload; ValueError on any other size."""
        if len(payload) != cls._S.size:
            raise ValueError(f"ImuSample needs {cls._S.size} bytes, got {len(payload)}")
        v = cls._S.unpack(payload)
        return cls(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), v[7], v[8])

    @classmethod
    def from_si(cls, t_us: int, gyro_rad_s: NDArray[np.float64] | tuple[float, float, float],
                accel_m_s2: NDArray[np.float64] | tuple[float, float, float],
                temperature_c: float = 25.0, status: int = 0) -> ImuSample:
        """Quantise SI values (sensor axes) to the wire resolution (simulated boards, tests)."""
        g = tuple(round(float(x) / GYRO_LSB_RAD_S) for x in gyro_rad_s)
        a = tuple(round(float(x) / ACCEL_LSB_M_S2) for x in accel_m_s2)
        return cls(int(t_us), (g[0], g[1], g[2]), (a[0], a[1], a[2]),
                   round(temperature_c / TEMP_LSB_C), int(status))

    @property
    def gyro_rad_s(self) -> NDArray[np.float64]:
        """Angular rate in sensor axes, rad/s."""
        return np.array(self.gyro_raw, dtype=np.float64) * GYRO_LSB_RAD_S

    @property
    def accel_m_s2(self) -> NDArray[np.float64]:
        """Specific force in sensor axes, m/s²."""
        return np.array(self.accel_raw, dtype=np.float64) * ACCEL_LSB_M_S2

    @property
    def temperature_c(self) -> float:
        """Sensor temperature, °C."""
        return self.temp_raw * TEMP_LSB_C

    @property
    def valid(self) -> bool:
        """False when a fault or saturation bit makes the values unusable for fusion."""
        return not self.status & IMU_INVALID


@dataclass(frozen=True, slots=True)
class Attitude(_Fixed):
    """0x03, the board's adaptive complementary filter output (paper §3.1) + status."""

    TYPE: ClassVar[MsgType] = MsgType.ATTITUDE
    _S: ClassVar[struct.Struct] = struct.Struct("<Q3iHH")
    t_us: int  # MCU time of the IMU sample this attitude includes
    roll_raw: int  # ANGLE_LSB_RAD
    pitch_raw: int
    yaw_raw: int  # wrapped to (−π, π]
    alpha_dyn_raw: int  # ALPHA_LSB, the α_dyn used for this step
    status: int  # AttitudeStatus

    @property
    def rpy_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad, ZYX as in docs/frames.md."""
        return (self.roll_raw * ANGLE_LSB_RAD, self.pitch_raw * ANGLE_LSB_RAD,
                self.yaw_raw * ANGLE_LSB_RAD)


@dataclass(frozen=True, slots=True)
class RtsLine:
    """0x04, one RS-232 line from the CS20, forwarded raw with the MCU's receive times."""

    TYPE: ClassVar[MsgType] = MsgType.RTS_LINE
    _S: ClassVar[struct.Struct] = struct.Struct("<QIBB")
    t_start_us: int  # MCU time of the line's first byte (RXNE interrupt), µs
    duration_us: int  # first byte → last byte (the LF), µs
    port: int  # 0 = CS20 (DE9), 1 = M12 RS-232
    flags: int  # RtsLineFlags
    line: bytes  # the raw bytes, terminator (CR LF) included, 1…256

    def __post_init__(self) -> None:
        """Reject lines the wire cannot carry."""
        if not 1 <= len(self.line) <= MAX_RTS_LINE:
            raise ValueError(f"RTS line must be 1…{MAX_RTS_LINE} bytes, got {len(self.line)}")

    def to_bytes(self) -> bytes:
        """Payload bytes (14 + len(line))."""
        try:
            return self._S.pack(self.t_start_us, self.duration_us, self.port,
                                self.flags) + bytes(self.line)
        except struct.error as exc:
            raise ValueError(f"RtsLine: {exc}") from None

    @classmethod
    def from_bytes(cls, payload: bytes) -> RtsLine:
        """Parse a 15…270-byte payload; ValueError otherwise."""
        if not cls._S.size < len(payload) <= cls._S.size + MAX_RTS_LINE:
            raise ValueError(f"RtsLine payload of {len(payload)} bytes")
        t, d, port, flags = cls._S.unpack_from(payload)
        return cls(t, d, port, flags, bytes(payload[cls._S.size:]))

    @property
    def t_end_us(self) -> int:
        """MCU time of the line's last byte."""
        return self.t_start_us + self.duration_us


@dataclass(frozen=True, slots=True)
class Status(_Fixed):
    """0x05, periodic heartbeat (1 Hz): uptime, boot id, counters since boot."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    _S: ClassVar[struct.Struct] = struct.Struct("<QIIIIIIIIIHB")
    uptime_us: int  # MCU time when the frame was queued
    boot_id: int
    imu_samples: int  # samples read
    dropped_samples: int  # 100 Hz deadlines missed / samples overwritten before send
    imu_errors: int  # samples with an IMU_INVALID bit
    tx_dropped_frames: int  # frames not sent because the USB TX buffer was full
    rts_lines: int
    rts_errors: int  # lines with UART_ERROR or OVERRUN
    rx_frames: int  # valid host → board frames
    rx_errors: int  # host → board frames failing COBS/CRC/length
    flags: int  # BoardFlags
    reset_cause: int  # ResetCause


@dataclass(frozen=True, slots=True)
class Ack(_Fixed):
    """0x06, answer to every host → board frame (twice for ACCEPTED commands)."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    _S: ClassVar[struct.Struct] = struct.Struct("<BBB")
    cmd_type: int
    cmd_seq: int  # header seq of the command answered
    result: int  # AckResult


@dataclass(frozen=True, slots=True)
class Poi(_Fixed):
    """0x07, the board's own fusion result: POI in N with its 1-σ, attitude, quality."""

    TYPE: ClassVar[MsgType] = MsgType.POI
    _S: ClassVar[struct.Struct] = struct.Struct("<Q3q3I3iIBBH")
    t_us: int  # MCU time the POI refers to, µs since boot
    x_n_raw: int  # POI in the navigation frame N (docs/frames.md), POI_LSB_M
    y_n_raw: int
    z_n_raw: int
    sigma_x_n_raw: int  # 1-σ per axis of N, SIGMA_LSB_M; SIGMA_UNKNOWN without covariance
    sigma_y_n_raw: int
    sigma_z_n_raw: int
    roll_raw: int  # attitude at t_us, ZYX of docs/frames.md, ANGLE_LSB_RAD
    pitch_raw: int
    yaw_raw: int
    rts_age_us: int  # t_us minus the newest RTS epoch used; RTS_AGE_UNKNOWN before the first
    quality: int  # PoiQuality
    estimator: int  # PoiEstimator
    flags: int  # PoiFlags

    @property
    def poi_n_m(self) -> NDArray[np.float64]:
        """POI (x, y, z) in N, metres."""
        return np.array((self.x_n_raw, self.y_n_raw, self.z_n_raw), dtype=np.float64) * POI_LSB_M

    @property
    def sigma_n_m(self) -> tuple[float, float, float] | None:
        """1-σ per axis of N (m); None when the board has no covariance (ACF)."""
        raw = (self.sigma_x_n_raw, self.sigma_y_n_raw, self.sigma_z_n_raw)
        if SIGMA_UNKNOWN in raw:
            return None
        return (raw[0] * SIGMA_LSB_M, raw[1] * SIGMA_LSB_M, raw[2] * SIGMA_LSB_M)

    @property
    def sigma_h_m(self) -> float | None:
        """Horizontal 1-σ √(σx² + σy²) (m), what gates 129029's method 4; None without σ."""
        s = self.sigma_n_m
        return None if s is None else math.hypot(s[0], s[1])

    @property
    def rpy_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad at t_us."""
        return (self.roll_raw * ANGLE_LSB_RAD, self.pitch_raw * ANGLE_LSB_RAD,
                self.yaw_raw * ANGLE_LSB_RAD)

    @property
    def rts_age_s(self) -> float | None:
        """Age of the newest RTS epoch at t_us (s); None before the first."""
        return None if self.rts_age_us == RTS_AGE_UNKNOWN else self.rts_age_us * 1e-6

    @classmethod
    def from_si(cls, t_us: int, poi_n_m: tuple[float, float, float],
                sigma_n_m: tuple[float, float, float] | None,
                rpy_rad: tuple[float, float, float], rts_age_s: float | None,
                quality: int, estimator: int, flags: int = 0) -> Poi:
        """Quantise SI values to the wire resolution (round to nearest)."""
        x, y, z = (round(float(v) / POI_LSB_M) for v in poi_n_m)
        if sigma_n_m is None:
            sx = sy = sz = SIGMA_UNKNOWN
        else:
            sx, sy, sz = (min(round(float(v) / SIGMA_LSB_M), SIGMA_UNKNOWN - 1)
                          for v in sigma_n_m)
        r, p, w = (round(float(v) / ANGLE_LSB_RAD) for v in rpy_rad)
        age = RTS_AGE_UNKNOWN if rts_age_s is None else round(rts_age_s * 1e6)
        return cls(int(t_us), x, y, z, sx, sy, sz, r, p, w, age, int(quality), int(estimator),
                   int(flags))


@dataclass(frozen=True, slots=True)
class Hello(_Fixed):
    """0x81, host handshake: the protocol version the host speaks; answer BOARD_INFO + ACK."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    _S: ClassVar[struct.Struct] = struct.Struct("<BB")
    protocol_major: int = 1
    protocol_minor: int = 0


@dataclass(frozen=True, slots=True)
class SetYaw(_Fixed):
    """0x82, set the board's integrated yaw to ``yaw_raw`` (ANGLE_LSB_RAD, |yaw| ≤ π)."""

    TYPE: ClassVar[MsgType] = MsgType.SET_YAW
    _S: ClassVar[struct.Struct] = struct.Struct("<i")
    yaw_raw: int

    @classmethod
    def from_rad(cls, yaw_rad: float) -> SetYaw:
        """Quantise a yaw in rad."""
        return cls(round(yaw_rad / ANGLE_LSB_RAD))


@dataclass(frozen=True, slots=True)
class SetFilter(_Fixed):
    """0x83, the ACF constants α_base and Δa_threshold (paper eq. 7)."""

    TYPE: ClassVar[MsgType] = MsgType.SET_FILTER
    _S: ClassVar[struct.Struct] = struct.Struct("<HHB")
    alpha_base_raw: int  # ALPHA_LSB, 0…10000
    delta_a_threshold_raw: int  # DELTA_A_LSB_M_S2, 1…65535
    flags: int = 0  # bit 0: persist in flash

    @classmethod
    def from_si(cls, alpha_base: float, delta_a_threshold_m_s2: float,
                persist: bool = False) -> SetFilter:
        """Quantise α_base (0…1) and Δa_threshold (m/s²)."""
        return cls(round(alpha_base / ALPHA_LSB), round(delta_a_threshold_m_s2
                                                        / DELTA_A_LSB_M_S2), int(persist))


@dataclass(frozen=True, slots=True)
class StartCalibration(_Fixed):
    """0x84, start a calibration (ACK ACCEPTED now, ACK OK/FAILED when done)."""

    TYPE: ClassVar[MsgType] = MsgType.START_CALIBRATION
    _S: ClassVar[struct.Struct] = struct.Struct("<BH")
    kind: int = CalibrationKind.GYRO_BIAS
    n_samples: int = 0  # 0: the board's default (1000, paper §4.1)


@dataclass(frozen=True, slots=True)
class SetLeverArms(_Fixed):
    """0x85 (1.2), the board fusion's body-frame lever arms IMU → prism and IMU → POI."""

    TYPE: ClassVar[MsgType] = MsgType.SET_LEVER_ARMS
    _S: ClassVar[struct.Struct] = struct.Struct("<6i")
    prism_x_raw: int  # LEVER_LSB_M, body frame B (docs/frames.md)
    prism_y_raw: int
    prism_z_raw: int
    poi_x_raw: int
    poi_y_raw: int
    poi_z_raw: int

    @classmethod
    def from_si(cls, lever_arm_imu_to_prism_m: tuple[float, float, float],
                lever_arm_imu_to_poi_m: tuple[float, float, float]) -> SetLeverArms:
        """Quantise two lever arms (m) to 1 µm; ValueError when one does not fit the wire."""
        raw = [round(float(v) / LEVER_LSB_M)
               for v in (*lever_arm_imu_to_prism_m, *lever_arm_imu_to_poi_m)]
        if len(raw) != 6 or any(abs(r) > 0x7FFFFFFF for r in raw):
            raise ValueError("SetLeverArms: a lever arm does not fit ±2147 m")
        return cls(*raw)

    @property
    def lever_arm_imu_to_prism_m(self) -> tuple[float, float, float]:
        """IMU → prism (m, body)."""
        return (self.prism_x_raw * LEVER_LSB_M, self.prism_y_raw * LEVER_LSB_M,
                self.prism_z_raw * LEVER_LSB_M)

    @property
    def lever_arm_imu_to_poi_m(self) -> tuple[float, float, float]:
        """IMU → POI (m, body)."""
        return (self.poi_x_raw * LEVER_LSB_M, self.poi_y_raw * LEVER_LSB_M,
                self.poi_z_raw * LEVER_LSB_M)

    def refusal(self) -> AckResult | None:
        """LEVER_ARM_OUT_OF_RANGE when an arm is longer than LEVER_ARM_LIMIT_M, else None."""
        for v in (self.lever_arm_imu_to_prism_m, self.lever_arm_imu_to_poi_m):
            if math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > LEVER_ARM_LIMIT_M:
                return AckResult.LEVER_ARM_OUT_OF_RANGE
        return None


@dataclass(frozen=True, slots=True)
class SetHelmert:
    """0x86 (1.2), the board fusion's RTS → N transform p_N = s·R·p_RTS + t as a matrix (no
    angle convention on the wire: the host resolves it)."""

    TYPE: ClassVar[MsgType] = MsgType.SET_HELMERT
    _S: ClassVar[struct.Struct] = struct.Struct("<10i3q")
    scale_ppb: int  # (s − 1) / HELMERT_SCALE_LSB
    R_raw: tuple[int, int, int, int, int, int, int, int, int]  # row-major, ROTATION_LSB
    t_raw: tuple[int, int, int]  # TRANSLATION_LSB_M

    def to_bytes(self) -> bytes:
        """Payload bytes (64); ValueError when a field does not fit."""
        try:
            return self._S.pack(self.scale_ppb, *self.R_raw, *self.t_raw)
        except struct.error as exc:
            raise ValueError(f"SetHelmert: {exc}") from None

    @classmethod
    def from_bytes(cls, payload: bytes) -> SetHelmert:
        """Parse a 64-byte payload; ValueError on any other size."""
        if len(payload) != cls._S.size:
            raise ValueError(f"SetHelmert needs {cls._S.size} bytes, got {len(payload)}")
        v = cls._S.unpack(payload)
        R = (v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9])
        return cls(v[0], R, (v[10], v[11], v[12]))

    @classmethod
    def from_si(cls, scale: float, R: NDArray[np.float64] | list[list[float]],
                t_m: NDArray[np.float64] | tuple[float, float, float]) -> SetHelmert:
        """Quantise scale, rotation matrix (3×3) and translation (m)."""
        m = [round(float(x) / ROTATION_LSB) for x in np.asarray(R, dtype=np.float64).ravel()]
        if len(m) != 9:
            raise ValueError("SetHelmert: R must be 3×3")
        tt = [round(float(x) / TRANSLATION_LSB_M) for x in np.asarray(t_m, dtype=np.float64)]
        if len(tt) != 3:
            raise ValueError("SetHelmert: t must have 3 components")
        return cls(round((float(scale) - 1.0) / HELMERT_SCALE_LSB),
                   (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]),
                   (tt[0], tt[1], tt[2]))

    @property
    def scale(self) -> float:
        """s."""
        return 1.0 + self.scale_ppb * HELMERT_SCALE_LSB

    @property
    def R(self) -> NDArray[np.float64]:
        """The 3×3 rotation RTS → N."""
        return np.array(self.R_raw, dtype=np.float64).reshape(3, 3) * ROTATION_LSB

    @property
    def t_m(self) -> NDArray[np.float64]:
        """Translation (m)."""
        return np.array(self.t_raw, dtype=np.float64) * TRANSLATION_LSB_M

    def refusal(self) -> AckResult | None:
        """The ACK result a 1.2 board answers when it refuses these values (None: accepted);
        the same arithmetic, in the same order, as the C core's sp_board_command_refusal."""
        if abs(self.scale_ppb * HELMERT_SCALE_LSB) > HELMERT_SCALE_LIMIT:
            return AckResult.SCALE_OUT_OF_RANGE
        R = [v * ROTATION_LSB for v in self.R_raw]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += R[3 * i + k] * R[3 * j + k]
                if abs(acc - (1.0 if i == j else 0.0)) > ROTATION_TOLERANCE:
                    return AckResult.NOT_A_ROTATION
        det = (R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6])
               + R[2] * (R[3] * R[7] - R[4] * R[6]))
        if not det > 0.0:
            return AckResult.NOT_A_ROTATION
        limit = round(TRANSLATION_LIMIT_M / TRANSLATION_LSB_M)
        if any(abs(v) > limit for v in self.t_raw):
            return AckResult.TRANSLATION_OUT_OF_RANGE
        return None


@dataclass(frozen=True, slots=True)
class SetFusion(_Fixed):
    """0x87 (1.2), which fusion the board runs and how: estimator, ESKF mode, RTS latency."""

    TYPE: ClassVar[MsgType] = MsgType.SET_FUSION
    _S: ClassVar[struct.Struct] = struct.Struct("<BBIB")
    estimator: int  # PoiEstimator: 0 ACF, 1 ESKF
    mode: int  # FusionMode
    rts_latency_us: int  # RTS epoch = first byte of its line − this, 0 … LATENCY_LIMIT_US
    flags: int = 0  # none defined: must be 0

    def refusal(self) -> AckResult | None:
        """Why a 1.2 board refuses these values (None: accepted), in the board's order."""
        if self.estimator not in (PoiEstimator.ACF, PoiEstimator.ESKF):
            return AckResult.UNKNOWN_ESTIMATOR
        if self.mode not in tuple(FusionMode):
            return AckResult.UNKNOWN_MODE
        if self.rts_latency_us > LATENCY_LIMIT_US:
            return AckResult.LATENCY_OUT_OF_RANGE
        if self.flags:
            return AckResult.INVALID_ARGUMENT
        return None


BoardMessage = (BoardInfo | ImuSample | Attitude | RtsLine | Status | Ack | Poi | Hello
                | SetYaw | SetFilter | StartCalibration | SetLeverArms | SetHelmert | SetFusion)

MESSAGE_CLASSES: dict[int, type[BoardMessage]] = {
    cls.TYPE: cls for cls in (BoardInfo, ImuSample, Attitude, RtsLine, Status, Ack, Poi,
                              Hello, SetYaw, SetFilter, StartCalibration, SetLeverArms,
                              SetHelmert, SetFusion)
}


FusionCommand = SetLeverArms | SetHelmert | SetFusion


def command_refusal(msg: BoardMessage) -> AckResult | None:
    """The refusal a 1.2 board answers to a fusion settings command (None: it applies it, and
    for every other message)."""
    if isinstance(msg, SetLeverArms | SetHelmert | SetFusion):
        return msg.refusal()
    return None


def decode_payload(msg_type: int, payload: bytes) -> BoardMessage:
    """The typed message of a payload; KeyError for an unknown type, ValueError for a bad size."""
    return MESSAGE_CLASSES[msg_type].from_bytes(payload)
