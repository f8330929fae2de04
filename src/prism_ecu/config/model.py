"""The configuration model: typed sections, validated as a whole, never half-applied.

A configuration is parsed from a ``{section: {key: value}}`` mapping (TOML). Unknown sections
or keys, wrong types and out-of-range values raise :class:`ConfigError` naming the key, so a
typo never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any, Literal, get_args

from prism_ecu.fusion.choices import Convention, EpochSource, EskfMode, Pairing, YawMode
from prism_ecu.isobus.name import GnssPreset as NamePreset

Vec3 = tuple[float, float, float]
Estimator = Literal["acf", "eskf"]
Backend = Literal["c", "python"]
AttitudeSource = Literal["host", "board"]
GeoMode = Literal["enu", "projected"]

LEVER_ARM_LIMIT_M = 20.0
HELMERT_SCALE_LIMIT = 1e-3       # |s − 1|
HELMERT_TRANSLATION_LIMIT_M = 1e7  # 10 000 km
LATENCY_LIMIT_S = 2.0
VEHICLE_MOUNT_SIGMA_LIMIT_RAD = 0.0872665  # 5°: beyond it the filter's small-angle model fails
VALIDITY_POI_SIGMA_LIMIT_M = 0.05  # 5 cm: a looser "valid" would not be RTK class (2 cm σ_h)


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    ``key`` is the ``section.key`` at fault (None when the problem is not one key's, e.g. an
    unknown section or an unreadable file), so callers never parse the message."""

    def __init__(self, message: str, key: str | None = None) -> None:
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class GeometryConfig:
    """Body-frame lever arms (m), docs/frames.md."""

    lever_arm_imu_to_prism_m: Vec3
    lever_arm_imu_to_poi_m: Vec3


@dataclass(frozen=True)
class AttitudeConfig:
    """Attitude estimator selection and its constants."""

    estimator: Estimator = "eskf"  # "eskf" (docs/eskf.md) | "acf" (the paper's, as published)
    backend: Backend = "c"  # "c": the C core (firmware/core) | "python": the reference code
    mode: EskfMode = "free"  # eskf constraint: "pole" | "vehicle" | "free" (no assumption)
    initial_yaw_rad: float = 0.0
    yaw_mode: YawMode = "integrate"
    pairing: Pairing = "interpolate"
    alpha_base: float = 0.9
    delta_a_threshold_m_s2: float = 1.0
    gravity_m_s2: float = 9.80665
    calibration_samples: int = 1000
    calibration_gyro_threshold_rad_s: float = 0.01
    calibration_accel_threshold_m_s2: float = 0.1
    # "host": the ECU fuses the board's raw stream; "board": it broadcasts the board's own POI
    # (docs/serial_protocol.md §3.8) and sends the board estimator, mode, [rts] latency_s,
    # [geometry] and [helmert] (§3.9) — the other [attitude] constants are then not used
    source: AttitudeSource = "host"
    # eskf: > 0 makes initial_yaw_rad a heading prior of this 1-σ, starting the filter at rest
    # (a machine that always starts facing one way); 0 = the heading comes from the motion
    initial_yaw_sigma_rad: float = 0.0
    # eskf: 1-σ of a yaw reset given before the heading is known (the operator aligned the
    # machine with a known direction): it starts the filter at rest (docs/pgns.md, start-up)
    yaw_reset_sigma_rad: float = 0.017453293  # 1°, on the config bus's 1e-9 rad steps
    # eskf, mode "vehicle": the IMU mount's pitch and yaw against the configured (vehicle) axes
    # as states, observed through the non-holonomic constraint (docs/eskf.md, States); off by
    # default because their honest POI σ stays above the default 3 mm validity limit
    vehicle_mount_states: bool = False
    vehicle_mount_sigma_rad: float = 0.004363323  # prior σ of that pitch and yaw (0.25°)
    vehicle_mount_roll_sigma_rad: float = 0.000174533  # the held (unobservable) roll (0.01°)
    # eskf, mode "vehicle": the IMU axes' rotation against the configured vehicle axes,
    # [roll, pitch, yaw] rad (ZYX, R_mount = Rz·Ry·Rx: configured → IMU, v_imu = R_mountᵀ·v),
    # e.g. from the two-way installation calibration (docs/eskf.md, Installation); the filter
    # takes it as the mount's mean (docs/eskf.md, States); each |angle| ≤ 5°
    vehicle_mount_rpy_rad: Vec3 = (0.0, 0.0, 0.0)
    # the gyro triad's own [roll, pitch] on top of that mount (R_gyro = R_mount·Ry·Rx): the yaw
    # rate's axis as the turn of the two-way calibration measures it; each |angle| ≤ 5°
    vehicle_gyro_tilt_rad: tuple[float, float] = (0.0, 0.0)
    # eskf: the output is valid once the POI σ its attitude causes is below this (docs/eskf.md)
    validity_poi_sigma_m: float = 0.003


@dataclass(frozen=True)
class RtsConfig:
    """RTS timing: configured latency (s) and which timestamp gives the measurement epoch."""

    latency_s: float = 0.0
    # ± half-width of the arrival jitter; the eskf models it for every epoch derived from an
    # arrival time (all of them with epoch = "arrival"; with "measured", those the input lacks)
    latency_jitter_s: float = 0.0
    epoch: EpochSource = "measured"


@dataclass(frozen=True)
class HelmertConfig:
    """RTS → N similarity transform: P_N = s·R·P_RTS + t (docs/frames.md)."""

    scale: float = 1.0
    rotation_rad: Vec3 = (0.0, 0.0, 0.0)
    translation_m: Vec3 = (0.0, 0.0, 0.0)
    convention: Convention = "position_vector"


@dataclass(frozen=True)
class EcuConfig:
    """The ECU on the bus: its ISO 11783 NAME and address (docs/network_management.md)."""

    name_preset: NamePreset = "nmea2000"  # "nmea2000": class 60 / function 145; "isobus": 0 / 23
    identity_number: int = 1
    manufacturer_code: int = 0  # 0 = experimental use (never 2047, the NA value)
    ecu_instance: int = 0
    function_instance: int = 0
    device_class_instance: int = 0
    industry_group: int = 2
    preferred_address: int = 128
    address_range: tuple[int, int] = (128, 235)


@dataclass(frozen=True)
class OutputConfig:
    """Broadcast rates (Hz, 0 = off) and data-quality rules of the position PGNs."""

    rate_129025_hz: float = 10.0
    rate_129026_hz: float = 10.0
    rate_129029_hz: float = 1.0
    rate_127257_hz: float = 1.0
    rate_127250_hz: float = 10.0
    rate_126992_hz: float = 1.0
    rate_129044_hz: float = 0.2
    rate_65267_hz: float = 5.0
    rate_65256_hz: float = 5.0
    stale_timeout_s: float = 0.5


@dataclass(frozen=True)
class GeoConfig:
    """How N is tied to the Earth (``prism_ecu.nmea2000.geodesy.GeoReference``)."""

    mode: GeoMode = "enu"
    origin: Vec3 | None = None  # lat_deg, lon_deg, ellipsoidal h_m (enu mode)
    epsg: int | None = None
    datum_code: str | None = None


@dataclass(frozen=True)
class SecurityConfig:
    """Unlock of configuration writes over CAN (docs/config_protocol.md §6).

    Only the path of the key lives here: this file is what the ECU saves and never holds the
    secret; ``[security]`` is neither readable nor writable over the bus.
    """

    key_file: str | None = None  # hex key, ≥ 16 bytes; relative to the configuration file
    unlock_timeout_s: float = 60.0
    insecure_allow_writes: bool = False  # no key: let every node write (bench use only)


@dataclass(frozen=True)
class Nmea0183Config:
    """NMEA 0183 output beside CAN (docs/nmea0183.md): where, which talker, rates (Hz, 0 = off).

    Configured in the file only: ``[nmea0183]`` is not on the configuration bus.
    """

    destination: str | None = None  # udp://HOST:PORT, tcp://[HOST]:PORT, serial URL; None = off
    talker: str = "GP"
    rate_gga_hz: float = 10.0
    rate_rmc_hz: float = 1.0
    rate_vtg_hz: float = 10.0
    rate_gst_hz: float = 1.0
    rate_hdt_hz: float = 10.0
    rate_zda_hz: float = 1.0

    def rates_hz(self) -> dict[str, float]:
        """``{"GGA": 10.0, …}`` for the sentence stream."""
        return {k.upper(): getattr(self, f"rate_{k}_hz")
                for k in ("gga", "rmc", "vtg", "gst", "hdt", "zda")}


@dataclass(frozen=True)
class PoiConfig:
    """One point of interest broadcast as its own virtual receiver (docs/multi_poi.md).

    ``[[poi]]`` entries are file-only (not on the configuration bus as a section): each
    receiver's lever arm is read and written over CAN as ``geometry.lever_arm_imu_to_poi_m``
    at that receiver's address. The first entry is the ECU's own receiver (``[ecu]`` NAME and
    address): its lever arm is ``geometry.lever_arm_imu_to_poi_m``.
    """

    name: str
    lever_arm_imu_to_poi_m: Vec3  # body frame B, same conventions as [geometry] (frames.md)
    preferred_address: int | None = None  # None: [ecu] preferred_address + the entry's index
    nmea0183_destination: str | None = None  # this POI's NMEA 0183 stream; None = none
    nmea0183_talker: str | None = None  # None: [nmea0183] talker


@dataclass(frozen=True)
class Config:
    """The whole configuration."""

    geometry: GeometryConfig
    attitude: AttitudeConfig = AttitudeConfig()
    rts: RtsConfig = RtsConfig()
    helmert: HelmertConfig = HelmertConfig()
    ecu: EcuConfig = EcuConfig()
    output: OutputConfig = OutputConfig()
    geo: GeoConfig | None = None
    security: SecurityConfig = SecurityConfig()
    nmea0183: Nmea0183Config = Nmea0183Config()
    poi: tuple[PoiConfig, ...] = ()  # [[poi]]: empty = one receiver, today's behaviour


# --- value checkers -------------------------------------------------------------------------

def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{key}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be finite, got {v!r}")
    return float(v)


def _vec3(key: str, v: Any) -> Vec3:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise ConfigError(f"{key}: expected a list of 3 numbers, got {v!r}")
    x, y, z = (_number(f"{key}[{i}]", c) for i, c in enumerate(v))
    return (x, y, z)


def _choice(choices: Any) -> Callable[[str, Any], str]:
    """A checker accepting exactly the values of the ``Literal`` type ``choices``."""
    allowed: tuple[str, ...] = get_args(choices)

    def check(key: str, v: Any) -> str:
        if v not in allowed:
            raise ConfigError(f"{key}: must be one of {', '.join(map(repr, allowed))}, got {v!r}")
        return str(v)
    return check


def _ranged(lo: float, hi: float, *, lo_open: bool = False) -> Callable[[str, Any], float]:
    def check(key: str, v: Any) -> float:
        x = _number(key, v)
        if x < lo or x > hi or (lo_open and x == lo):
            raise ConfigError(f"{key}: {x!r} out of range {'(' if lo_open else '['}{lo}, {hi}]")
        return x
    return check


def _integer(lo: int, hi: int) -> Callable[[str, Any], int]:
    def check(key: str, v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{key}: expected an integer, got {v!r}")
        if not lo <= v <= hi:
            raise ConfigError(f"{key}: {v} out of range [{lo}, {hi}]")
        return v
    return check


def _lever_arm(key: str, v: Any) -> Vec3:
    vec = _vec3(key, v)
    norm = math.sqrt(sum(c * c for c in vec))
    if norm > LEVER_ARM_LIMIT_M:
        raise ConfigError(f"{key}: |{norm:.3f}| m exceeds {LEVER_ARM_LIMIT_M} m")
    return vec


def _rotation(key: str, v: Any) -> Vec3:
    vec = _vec3(key, v)
    if any(abs(c) > 2.0 * math.pi for c in vec):
        raise ConfigError(f"{key}: each angle must be within ±2π rad, got {vec}")
    return vec


def _translation(key: str, v: Any) -> Vec3:
    vec = _vec3(key, v)
    if any(abs(c) > HELMERT_TRANSLATION_LIMIT_M for c in vec):
        raise ConfigError(f"{key}: each component must be within ±{HELMERT_TRANSLATION_LIMIT_M} m")
    return vec


def _scale(key: str, v: Any) -> float:
    s = _number(key, v)
    if abs(s - 1.0) > HELMERT_SCALE_LIMIT:
        raise ConfigError(f"{key}: |s − 1| = {abs(s - 1.0):.3g} exceeds {HELMERT_SCALE_LIMIT}")
    return s


def _mount_rpy(key: str, v: Any) -> Vec3:
    """Three finite angles, each within ±5° (the filter's small-angle mount model)."""
    vec = _vec3(key, v)
    if any(not math.isfinite(c) or abs(c) > VEHICLE_MOUNT_SIGMA_LIMIT_RAD for c in vec):
        raise ConfigError(f"{key}: expected [roll, pitch, yaw], each finite and within "
                          f"±{VEHICLE_MOUNT_SIGMA_LIMIT_RAD} rad (5°), got {list(vec)}")
    return vec


def _gyro_tilt(key: str, v: Any) -> tuple[float, float]:
    """Two finite angles, each within ±5°."""
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise ConfigError(f"{key}: expected [roll, pitch], got {v!r}")
    r, p = (_number(f"{key}[{i}]", c) for i, c in enumerate(v))
    if abs(r) > VEHICLE_MOUNT_SIGMA_LIMIT_RAD or abs(p) > VEHICLE_MOUNT_SIGMA_LIMIT_RAD:
        raise ConfigError(f"{key}: expected [roll, pitch], each within "
                          f"±{VEHICLE_MOUNT_SIGMA_LIMIT_RAD} rad (5°), got {[r, p]}")
    return (r, p)


def _boolean(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: expected true or false, got {v!r}")
    return v


def _address_range(key: str, v: Any) -> tuple[int, int]:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise ConfigError(f"{key}: expected [first, last], got {v!r}")
    lo, hi = (_integer(0, 253)(f"{key}[{i}]", x) for i, x in enumerate(v))
    if lo > hi:
        raise ConfigError(f"{key}: first {lo} > last {hi}")
    return (lo, hi)


def _rate(max_hz: float) -> Callable[[str, Any], float]:
    return _ranged(0.0, max_hz)


def _text(max_len: int) -> Callable[[str, Any], str]:
    def check(key: str, v: Any) -> str:
        if not isinstance(v, str) or not 0 < len(v) <= max_len:
            raise ConfigError(f"{key}: expected a string of 1..{max_len} characters, got {v!r}")
        return v
    return check


RAPID_MAX_HZ = 50.0  # up to 50 Hz for the rapid PGNs (docs/pgns.md)
SLOW_MAX_HZ = 10.0
NMEA0183_MAX_HZ = 20.0  # guidance software reads ≤ 10 Hz; a serial line carries little more


def _talker(key: str, v: Any) -> str:
    if not isinstance(v, str) or len(v) != 2 or not v.isascii() or not v.isupper():
        raise ConfigError(f"{key}: expected two upper-case letters (GP, GN, …), got {v!r}")
    return v

SCHEMA: dict[str, tuple[type, dict[str, Callable[[str, Any], Any]]]] = {
    "geometry": (GeometryConfig, {
        "lever_arm_imu_to_prism_m": _lever_arm,
        "lever_arm_imu_to_poi_m": _lever_arm,
    }),
    "attitude": (AttitudeConfig, {
        "estimator": _choice(Estimator),
        "backend": _choice(Backend),
        "mode": _choice(EskfMode),
        "initial_yaw_rad": _ranged(-2.0 * math.pi, 2.0 * math.pi),
        "yaw_mode": _choice(YawMode),
        "pairing": _choice(Pairing),
        "alpha_base": _ranged(0.0, 1.0),
        "delta_a_threshold_m_s2": _ranged(0.0, 100.0, lo_open=True),
        "gravity_m_s2": _ranged(9.7, 9.9),
        "calibration_samples": _integer(1, 1_000_000),
        "calibration_gyro_threshold_rad_s": _ranged(0.0, 1.0, lo_open=True),
        "calibration_accel_threshold_m_s2": _ranged(0.0, 10.0, lo_open=True),
        "source": _choice(AttitudeSource),
        "initial_yaw_sigma_rad": _ranged(0.0, math.pi),
        "yaw_reset_sigma_rad": _ranged(0.0, math.pi, lo_open=True),
        "vehicle_mount_states": _boolean,
        "vehicle_mount_sigma_rad": _ranged(0.0, VEHICLE_MOUNT_SIGMA_LIMIT_RAD, lo_open=True),
        "vehicle_mount_roll_sigma_rad": _ranged(0.0, VEHICLE_MOUNT_SIGMA_LIMIT_RAD,
                                                lo_open=True),
        "validity_poi_sigma_m": _ranged(0.0, VALIDITY_POI_SIGMA_LIMIT_M, lo_open=True),
        "vehicle_mount_rpy_rad": _mount_rpy,
        "vehicle_gyro_tilt_rad": _gyro_tilt,
    }),
    "rts": (RtsConfig, {
        "latency_s": _ranged(0.0, LATENCY_LIMIT_S),
        "latency_jitter_s": _ranged(0.0, LATENCY_LIMIT_S),
        "epoch": _choice(EpochSource),
    }),
    "helmert": (HelmertConfig, {
        "scale": _scale,
        "rotation_rad": _rotation,
        "translation_m": _translation,
        "convention": _choice(Convention),
    }),
    "ecu": (EcuConfig, {
        "name_preset": _choice(NamePreset),
        "identity_number": _integer(0, (1 << 21) - 1),
        "manufacturer_code": _integer(0, 2046),
        "ecu_instance": _integer(0, 7),
        "function_instance": _integer(0, 31),
        "device_class_instance": _integer(0, 15),
        "industry_group": _integer(0, 7),
        "preferred_address": _integer(0, 253),
        "address_range": _address_range,
    }),
    "output": (OutputConfig, {
        "rate_129025_hz": _rate(RAPID_MAX_HZ),
        "rate_129026_hz": _rate(RAPID_MAX_HZ),
        "rate_129029_hz": _rate(SLOW_MAX_HZ),
        "rate_127257_hz": _rate(RAPID_MAX_HZ),
        "rate_127250_hz": _rate(RAPID_MAX_HZ),
        "rate_126992_hz": _rate(SLOW_MAX_HZ),
        "rate_129044_hz": _rate(SLOW_MAX_HZ),
        "rate_65267_hz": _rate(RAPID_MAX_HZ),
        "rate_65256_hz": _rate(RAPID_MAX_HZ),
        "stale_timeout_s": _ranged(0.05, 10.0),
    }),
    "geo": (GeoConfig, {
        "mode": _choice(GeoMode),
        "origin": _vec3,
        "epsg": _integer(1024, 999_999),
        "datum_code": _text(4),
    }),
    "security": (SecurityConfig, {
        "key_file": _text(4096),
        "unlock_timeout_s": _ranged(5.0, 3600.0),
        "insecure_allow_writes": _boolean,
    }),
    "nmea0183": (Nmea0183Config, {
        "destination": _text(4096),
        "talker": _talker,
        **{f"rate_{k}_hz": _rate(NMEA0183_MAX_HZ)
           for k in ("gga", "rmc", "vtg", "gst", "hdt", "zda")},
    }),
}

MAX_POIS = 8  # receivers one ECU announces (function instance + index must stay ≤ 31)
POI_NAME_MAX = 32
POI_SCHEMA: dict[str, Callable[[str, Any], Any]] = {
    "name": _text(POI_NAME_MAX),
    "lever_arm_imu_to_poi_m": _lever_arm,
    "preferred_address": _integer(0, 253),
    "nmea0183_destination": _text(4096),
    "nmea0183_talker": _talker,
}

OPTIONAL_SECTIONS = ("geo",)  # absent → None (offline processing needs no geo-reference)


def _checked(check: Callable[[str, Any], Any], key: str, value: Any) -> Any:
    """``check(key, value)``; its error carries ``key``."""
    try:
        return check(key, value)
    except ConfigError as exc:
        raise ConfigError(str(exc), key=key) from None


def parse_config(data: Mapping[str, Any]) -> Config:
    """Validate a ``{section: {key: value}}`` mapping into a :class:`Config` (all or nothing)."""
    unknown = sorted(set(data) - set(SCHEMA) - {"poi"})
    if unknown:
        raise ConfigError(f"unknown section(s): {', '.join(unknown)}; "
                          f"known: {', '.join(SCHEMA)}, poi")
    pois = _parse_pois(data.get("poi", []))
    if pois:
        data = _poi_geometry(data, pois[0])
    sections: dict[str, Any] = {}
    for name, (cls, checks) in SCHEMA.items():
        if name in OPTIONAL_SECTIONS and data.get(name) is None:
            sections[name] = None
            continue
        raw = data.get(name, {})
        if not isinstance(raw, Mapping):
            raise ConfigError(f"[{name}]: expected a table")
        bad = sorted(set(raw) - set(checks))
        if bad:
            raise ConfigError(f"[{name}]: unknown key(s) {', '.join(bad)}; "
                              f"known: {', '.join(checks)}")
        values = {k: _checked(checks[k], f"{name}.{k}", v) for k, v in raw.items()}
        required = [f.name for f in fields(cls)
                    if f.default is MISSING and f.default_factory is MISSING]
        missing = [k for k in required if k not in values]
        if missing:
            raise ConfigError(f"[{name}]: missing required key(s) "
                              f"{', '.join(f'{name}.{k}' for k in missing)}",
                              key=f"{name}.{missing[0]}")
        sections[name] = cls(**values)
    if sections["geo"] is not None:
        _check_geo(sections["geo"])
    att, rts = sections["attitude"], sections["rts"]
    if att.source == "board" and (rts.epoch != "measured" or rts.latency_jitter_s != 0.0):
        raise ConfigError('rts.epoch / rts.latency_jitter_s: with attitude.source = "board" the '
                          "board takes each RTS epoch as its line's first byte minus "
                          'rts.latency_s; set epoch = "measured" and latency_jitter_s = 0',
                          key="rts.epoch" if rts.epoch != "measured" else "rts.latency_jitter_s")
    _check_vehicle_mount(att)
    sec = sections["security"]
    if sec.key_file is not None and sec.insecure_allow_writes:
        raise ConfigError("security.insecure_allow_writes: contradicts security.key_file "
                          "(a key means writes need the unlock)",
                          key="security.insecure_allow_writes")
    if pois:
        _check_poi_room(pois, sections["ecu"])
        if len(pois) > 1 and sections["attitude"].source == "board":
            raise ConfigError("[[poi]]: several points of interest need the ECU's own fusion "
                              "(attitude.source = \"host\"); the board sends one POI",
                              key="poi")
    return Config(**sections, poi=pois)


def _check_vehicle_mount(att: AttitudeConfig) -> None:
    """The vehicle mount states exist only in the host's ``eskf`` in mode "vehicle": refused
    elsewhere rather than silently ignored."""
    if att.vehicle_mount_states and (att.estimator != "eskf" or att.mode != "vehicle"
                                     or att.source != "host"):
        raise ConfigError('attitude.vehicle_mount_states: needs estimator = "eskf", '
                          'mode = "vehicle" and source = "host", got estimator = '
                          f'{att.estimator!r}, mode = {att.mode!r}, source = {att.source!r}',
                          key="attitude.vehicle_mount_states")
    for key in ("vehicle_mount_rpy_rad", "vehicle_gyro_tilt_rad"):
        if any(c != 0.0 for c in getattr(att, key)) and (
                att.estimator != "eskf" or att.mode != "vehicle" or att.source != "host"):
            raise ConfigError(f'attitude.{key}: a mount other than zero needs '
                              'estimator = "eskf", mode = "vehicle" and source = "host", got '
                              f'estimator = {att.estimator!r}, mode = {att.mode!r}, '
                              f'source = {att.source!r}', key=f"attitude.{key}")


def _parse_pois(raw: Any) -> tuple[PoiConfig, ...]:
    """The ``[[poi]]`` array of tables: each entry checked, then names and addresses unique."""
    if not isinstance(raw, list | tuple) or not all(isinstance(e, Mapping) for e in raw):
        raise ConfigError("[[poi]]: expected an array of tables", key="poi")
    if len(raw) > MAX_POIS:
        raise ConfigError(f"[[poi]]: {len(raw)} entries, at most {MAX_POIS}", key="poi")
    out: list[PoiConfig] = []
    for i, entry in enumerate(raw):
        bad = sorted(set(entry) - set(POI_SCHEMA))
        if bad:
            raise ConfigError(f"poi[{i}]: unknown key(s) {', '.join(bad)}; "
                              f"known: {', '.join(POI_SCHEMA)}", key=f"poi[{i}].{bad[0]}")
        for k in ("name", "lever_arm_imu_to_poi_m"):
            if k not in entry:
                raise ConfigError(f"poi[{i}]: missing required key poi[{i}].{k}",
                                  key=f"poi[{i}].{k}")
        out.append(PoiConfig(**{k: _checked(POI_SCHEMA[k], f"poi[{i}].{k}", v)
                                for k, v in entry.items()}))
    names = [p.name for p in out]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ConfigError(f"poi[{i}].name: {n!r} is already poi[{names.index(n)}]'s",
                              key=f"poi[{i}].name")
    return tuple(out)


def _poi_geometry(data: Mapping[str, Any], first: PoiConfig) -> Mapping[str, Any]:
    """``data`` whose ``geometry.lever_arm_imu_to_poi_m`` is the first POI's lever arm (filled
    in when left out; a different value is a contradiction, not silently overridden)."""
    geometry = data.get("geometry", {})
    if not isinstance(geometry, Mapping):
        return data  # the section check reports it
    arm = list(first.lever_arm_imu_to_poi_m)
    given = geometry.get("lever_arm_imu_to_poi_m")
    if given is not None and list(_lever_arm("geometry.lever_arm_imu_to_poi_m", given)) != arm:
        raise ConfigError("geometry.lever_arm_imu_to_poi_m: contradicts poi[0]."
                          "lever_arm_imu_to_poi_m (with [[poi]] the first entry is the ECU's "
                          "POI: leave this key out)", key="geometry.lever_arm_imu_to_poi_m")
    return {**data, "geometry": {**geometry, "lever_arm_imu_to_poi_m": arm}}


def poi_addresses(pois: tuple[PoiConfig, ...], ecu: EcuConfig) -> list[int]:
    """Each receiver's preferred address: its own, else ``[ecu]`` preferred + its index
    (the first receiver always prefers ``[ecu] preferred_address``)."""
    return [ecu.preferred_address if i == 0 else
            ecu.preferred_address + i if p.preferred_address is None else p.preferred_address
            for i, p in enumerate(pois)]


def _check_poi_room(pois: tuple[PoiConfig, ...], ecu: EcuConfig) -> None:
    """Every receiver gets its own function instance and a distinct preferred address."""
    if ecu.function_instance + len(pois) - 1 > 31:
        raise ConfigError(f"[[poi]]: {len(pois)} receivers need function instances "
                          f"{ecu.function_instance}..{ecu.function_instance + len(pois) - 1}, "
                          "at most 31 (lower ecu.function_instance)", key="poi")
    if pois[0].preferred_address not in (None, ecu.preferred_address):
        raise ConfigError("poi[0].preferred_address: the first POI is the ECU's receiver: "
                          "set ecu.preferred_address instead", key="poi[0].preferred_address")
    seen: dict[int, int] = {}
    for i, a in enumerate(poi_addresses(pois, ecu)):
        if a > 253:
            raise ConfigError(f"poi[{i}].preferred_address: {a} out of range [0, 253]",
                              key=f"poi[{i}].preferred_address")
        if a in seen:
            raise ConfigError(f"poi[{i}].preferred_address: {a} is also poi[{seen[a]}]'s",
                              key=f"poi[{i}].preferred_address")
        seen[a] = i


def _check_geo(geo: GeoConfig) -> None:
    """Full geo-reference validation (pyproj knows the EPSG codes); errors name the key."""
    from prism_ecu.nmea2000.geodesy import GeoReference, GeoReferenceError

    try:
        GeoReference(mode=geo.mode, origin=geo.origin, epsg=geo.epsg, datum_code=geo.datum_code)
    except GeoReferenceError as exc:
        raise ConfigError(str(exc), key=exc.key) from None


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    try:
        return parse_config(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def config_to_dict(config: Config) -> dict[str, Any]:
    """The configuration as ``{section: {key: value}}`` (TOML-ready; unset optionals left out)
    and, when there are ``[[poi]]`` entries, ``"poi"``: a list of tables (an array of tables)."""
    out: dict[str, Any] = {}
    for name in SCHEMA:
        section = getattr(config, name)
        if section is None:
            continue
        out[name] = {f.name: list(v) if isinstance(v, tuple) else v
                     for f in fields(section) if (v := getattr(section, f.name)) is not None}
    if config.poi:
        out["poi"] = pois_to_list(config)
    return out


def pois_to_list(config: Config) -> list[dict[str, Any]]:
    """The ``[[poi]]`` entries as TOML-ready tables (unset optionals left out)."""
    return [{f.name: list(v) if isinstance(v, tuple) else v
             for f in fields(p) if (v := getattr(p, f.name)) is not None} for p in config.poi]


def with_overrides(config: Config, overrides: Mapping[str, Mapping[str, Any]]) -> Config:
    """A new config with some ``{section: {key: value}}`` replaced, validated as a whole."""
    merged: dict[str, Any] = dict(config_to_dict(config))
    for name, keys in overrides.items():
        if name not in SCHEMA:
            raise ConfigError(f"unknown section {name!r}")
        merged[name] = {**merged.get(name, {}), **keys}
    if config.poi:
        pois = merged["poi"]
        arm = merged["geometry"].get("lever_arm_imu_to_poi_m")
        if arm is not None:  # the ECU's own POI is poi[0]: a new lever arm moves both
            pois[0]["lever_arm_imu_to_poi_m"] = arm
    return parse_config(merged)


__all__ = ["Config", "ConfigError", "PoiConfig", "config_to_dict", "load_config",
           "parse_config", "poi_addresses", "pois_to_list", "with_overrides"]
