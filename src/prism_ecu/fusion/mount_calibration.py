"""Two-way installation calibration of the IMU mount's roll and pitch on a vehicle (pure maths).

The roll of the IMU mount about the direction of travel is not observable from the vehicle's
motion (a rigid body rotated about its velocity satisfies the same constraints), so it has to
come from the installation. The procedure is the one of the terrain-compensated agricultural
GNSS receivers' roll calibration: park, note the tilt, turn the machine 180° and park again in
the same wheel tracks, note the tilt again. On the same ground the machine's own roll and
pitch change sign with the turn (it is the same plane seen from the other way), while the
mount (and whatever else is fixed in the IMU: the accelerometer triad's misalignment and
constant bias, seen as tilt) does not: half the sum of the two readings is the mount, half the
difference the terrain.

Geometry, exactly: the vehicle stands on a plane; parked again after a turn by ``Δψ`` about the
plane's normal (its body z), the specific force in vehicle axes is ``f₂ = Rz(Δψ)ᵀ·f₁``. The IMU
reads ``m = R_mountᵀ·f`` (``R_mount = Rz(yaw)·Ry(pitch)·Rx(roll)``, vehicle → IMU axes, the
convention of ``[attitude] vehicle_mount_rpy_rad``). For ``Δψ = π`` the mean of the two readings
is ``R_mountᵀ·(0, 0, f_z)``, whose tilt is exactly the mount's (roll, pitch); for a turn a few
degrees off π the same equations are solved by least squares with the measured ``Δψ`` (the
plain mean would be off by ``½·(Δψ − π)`` × the slope). The mount's yaw is not calibrated here
(the non-holonomic constraint observes it while driving); a known one may be given.

The parks calibrate the *accelerometer* triad: its own cross-axis terms (z into x, y) and a
constant bias ``b`` (as ``b/g``) read as tilt and end up in the calibrated mount (the two
readings cannot tell them apart). The gyro triad is not aligned with it to better than its own
cross-axis terms (0.06–0.2° in the simulator's IMU classes), and a gyro z axis tilted against
the vehicle's leaks the yaw rate of every headland turn into roll and pitch. The turn between
the parks measures that axis: turning about the ground's normal (the vehicle's z), the gyro
integrates ``∫ω = Δψ·u``, ``u`` the vehicle's z axis in gyro axes (the idle bias of the first
park removed); :func:`gyro_tilt_from_turn` gives the gyro's roll and pitch on top of the
accelerometer's mount (``[attitude] vehicle_gyro_tilt_rad``).

Limits: the ground must be the same plane at both parks (same tracks), and firm; the Earth's
rate is not modelled (its horizontal part flips with the turn: ≈ 10°/h × the turn time, about
0.03° on the gyro tilt for a 40 s turn at mid latitudes).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.acf import accel_tilt_rad
from prism_ecu.fusion.rotation import R_body_to_nav_zyx, rot_z

Array = NDArray[np.float64]


class MountCalibrationError(ValueError):
    """The two parks do not make a calibration (the message says why)."""


@dataclass(frozen=True)
class CalibrationLimits:
    """What the two parks must satisfy."""

    min_duration_s: float = 10.0
    """Each still window at least this long (the tilt noise averages down with √n)."""
    max_gyro_std_rad_s: float = 0.005
    """Still: the standard deviation of every gyro axis below this (engine vibration passes)."""
    max_accel_std_m_s2: float = 0.05
    """Still: the standard deviation of every accelerometer axis below this."""
    max_turn_error_rad: float = math.radians(15.0)
    """The heading difference within 180° ± this."""
    max_offset_m: float = 0.3
    """Both parks' positions (when given) within this horizontally: the same wheel tracks."""
    min_samples: int = 20


@dataclass(frozen=True)
class Park:
    """One still window: mean IMU readings in IMU axes and how still it was."""

    accel_mean_m_s2: tuple[float, float, float]
    gyro_std_rad_s: float
    accel_std_m_s2: float
    duration_s: float
    n_samples: int
    heading_rad: float
    """Heading of the vehicle (any reference: only the difference of the two parks is used)."""
    position_n_m: tuple[float, float, float] | None = None
    """The vehicle's position (N frame), to check the two parks are the same spot; optional."""


@dataclass(frozen=True)
class MountCalibration:
    """Result: the mount's roll and pitch (rad, the convention of ``vehicle_mount_rpy_rad``),
    the terrain's roll and pitch under the vehicle at the first park, and the checks' figures."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    """The yaw given to the calibration (not calibrated: observed by the NHC while driving)."""
    terrain_roll_rad: float
    terrain_pitch_rad: float
    heading_difference_rad: float
    residual_m_s2: float
    """RMS misfit of the two readings to the plane model (noise, or ground not the same plane)."""
    tilt_sigma_rad: float
    """1-σ of the calibrated roll and pitch from the readings' noise (``σ_f / (g·√(2n))``)."""
    offset_m: float | None

    gyro_tilt_rad: tuple[float, float] = (0.0, 0.0)
    """The gyro triad's roll and pitch on top of the mount, from the turn (zero without)."""

    def toml_lines(self) -> list[str]:
        """The configuration lines that put this mount into ``[attitude]``."""
        r, p = math.degrees(self.roll_rad), math.degrees(self.pitch_rad)
        gr, gp = self.gyro_tilt_rad
        return ["[attitude]",
                f"vehicle_mount_rpy_rad = [{self.roll_rad:.9f}, {self.pitch_rad:.9f}, "
                f"{self.yaw_rad:.9f}]  # two-way calibration: roll {r:.3f}°, pitch {p:.3f}°",
                f"vehicle_gyro_tilt_rad = [{gr:.9f}, {gp:.9f}]  # the gyro's z axis, from the "
                "turn"]


def park_from_samples(t_s: Array, gyro_rad_s: Array, accel_m_s2: Array, heading_rad: float,
                      position_n_m: tuple[float, float, float] | None = None,
                      limits: CalibrationLimits | None = None) -> Park:
    """A :class:`Park` from the IMU samples of one still window (IMU axes); refused when the
    window is too short or not still."""
    lim = limits or CalibrationLimits()
    t = np.asarray(t_s, float)
    g = np.asarray(gyro_rad_s, float)
    a = np.asarray(accel_m_s2, float)
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape or t.shape != (len(g),):
        raise MountCalibrationError("park: expected t (n,), gyro and accel (n, 3)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(g)) and np.all(np.isfinite(a))
            and math.isfinite(heading_rad)):
        raise MountCalibrationError("park: samples and heading must be finite")
    if len(t) < lim.min_samples or t[-1] - t[0] < lim.min_duration_s:
        dur = float(t[-1] - t[0]) if len(t) else 0.0
        raise MountCalibrationError(f"park: too short ({len(t)} samples, {dur:.1f} s; needs "
                                    f"{lim.min_samples} and {lim.min_duration_s:.0f} s)")
    g_std, a_std = float(np.max(g.std(axis=0))), float(np.max(a.std(axis=0)))
    if g_std > lim.max_gyro_std_rad_s or a_std > lim.max_accel_std_m_s2:
        raise MountCalibrationError(
            f"park: not still (gyro σ {g_std:.4f} rad/s, limit {lim.max_gyro_std_rad_s}; "
            f"accel σ {a_std:.3f} m/s², limit {lim.max_accel_std_m_s2})")
    m = a.mean(axis=0)
    return Park((float(m[0]), float(m[1]), float(m[2])), g_std, a_std, float(t[-1] - t[0]),
                len(t), float(heading_rad), position_n_m)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def two_way_mount(first: Park, second: Park, yaw_rad: float = 0.0,
                  limits: CalibrationLimits | None = None) -> MountCalibration:
    """The mount's roll and pitch from two parks at opposite headings on the same ground
    (module docstring); :class:`MountCalibrationError` when the parks do not qualify."""
    lim = limits or CalibrationLimits()
    dpsi = _wrap(second.heading_rad - first.heading_rad)
    turn_error = abs(abs(dpsi) - math.pi)
    if turn_error > lim.max_turn_error_rad:
        raise MountCalibrationError(
            f"not turned 180° ± {math.degrees(lim.max_turn_error_rad):.0f}°: the heading "
            f"changed by {math.degrees(dpsi):.1f}°")
    offset = None
    if first.position_n_m is not None and second.position_n_m is not None:
        d = np.subtract(second.position_n_m, first.position_n_m)
        offset = float(math.hypot(float(d[0]), float(d[1])))
        if offset > lim.max_offset_m:
            raise MountCalibrationError(
                f"not parked in the same place: {offset:.2f} m apart (limit "
                f"{lim.max_offset_m} m): use the same wheel tracks")
    m1, m2 = np.asarray(first.accel_mean_m_s2), np.asarray(second.accel_mean_m_s2)
    if abs(np.linalg.norm(m1) - np.linalg.norm(m2)) > 0.05 * np.linalg.norm(m1):
        raise MountCalibrationError("the two parks read different gravity magnitudes "
                                    f"({np.linalg.norm(m1):.3f}, {np.linalg.norm(m2):.3f} m/s²)")
    Rz2 = rot_z(dpsi).T

    def residual(th: Array) -> Array:
        M = R_body_to_nav_zyx(float(th[0]), float(th[1]), yaw_rad)
        f = th[2:5]
        return np.concatenate([M.T @ f - m1, M.T @ (Rz2 @ f) - m2])

    # start: the plain half-sum (exact for Δψ = π) and the first reading as the terrain
    r0, p0 = accel_tilt_rad(0.5 * (m1 + m2))
    M0 = R_body_to_nav_zyx(r0, p0, yaw_rad)
    th = np.concatenate([[r0, p0], M0 @ m1])
    for _ in range(20):  # Gauss–Newton, numerical Jacobian (5 unknowns, 6 equations)
        r = residual(th)
        J = np.empty((6, 5))
        for k in range(5):
            d = np.zeros(5)
            d[k] = 1e-7
            J[:, k] = (residual(th + d) - r) / 1e-7
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        th = th + step
        if np.max(np.abs(step[:2])) < 1e-12:
            break
    res = residual(th)
    f1 = th[2:5]
    t_roll, t_pitch = accel_tilt_rad(f1)
    n = min(first.n_samples, second.n_samples)
    sigma_f = max(first.accel_std_m_s2, second.accel_std_m_s2)
    tilt_sigma = sigma_f / (float(np.linalg.norm(m1)) * math.sqrt(2.0 * n))
    return MountCalibration(float(th[0]), float(th[1]), float(yaw_rad), t_roll, t_pitch, dpsi,
                            float(np.sqrt(np.mean(res ** 2))), tilt_sigma, offset)


def gyro_tilt_from_turn(t_s: Array, gyro_rad_s: Array, gyro_bias_rad_s: Array,
                        calibration: MountCalibration, min_turn_rad: float = math.radians(150.0)
                        ) -> MountCalibration:
    """``calibration`` with the gyro triad's roll and pitch on top of its mount, from the gyro
    samples of the turn between the two parks (``gyro_bias_rad_s``: the first park's mean
    rate). The integral ``∫(ω − b)·dt`` points along the vehicle's z axis in gyro axes; the
    returned tilt ``(r, p)`` makes ``R_mount·Ry(p)·Rx(r)`` take it to the vehicle's z."""
    t = np.asarray(t_s, float)
    g = np.asarray(gyro_rad_s, float) - np.asarray(gyro_bias_rad_s, float).reshape(1, 3)
    if g.ndim != 2 or g.shape[1] != 3 or t.shape != (len(g),) or len(t) < 2:
        raise MountCalibrationError("turn: expected t (n,) and gyro (n, 3), n ≥ 2")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(g))) or np.any(np.diff(t) <= 0.0):
        raise MountCalibrationError("turn: samples must be finite, times increasing")
    dt = np.diff(t)
    w = (0.5 * (g[1:] + g[:-1]) * dt[:, None]).sum(axis=0)  # trapezoidal ∫ω
    turned = float(np.linalg.norm(w))
    if turned < min_turn_rad:
        raise MountCalibrationError(f"turn: the gyro turned {math.degrees(turned):.0f}°, "
                                    f"needs ≥ {math.degrees(min_turn_rad):.0f}°")
    u = w / turned * (1.0 if w[2] > 0.0 else -1.0)  # the vehicle's +z in gyro axes
    M = R_body_to_nav_zyx(calibration.roll_rad, calibration.pitch_rad, calibration.yaw_rad)
    target = M.T @ np.array([0.0, 0.0, 1.0])  # the vehicle's z in accelerometer (mount) axes
    # Ry(p)·Rx(r)·u = target: two angles, Gauss–Newton from zero
    th = np.zeros(2)
    for _ in range(20):
        def res(x: Array) -> Array:
            out: Array = R_body_to_nav_zyx(float(x[0]), float(x[1]), 0.0) @ u - target
            return out
        r0 = res(th)
        J = np.column_stack([(res(th + d) - r0) / 1e-7 for d in np.eye(2) * 1e-7])
        step = np.linalg.lstsq(J, -r0, rcond=None)[0]
        th = th + step
        if np.max(np.abs(step)) < 1e-12:
            break
    worst = math.degrees(float(np.max(np.abs(th))))
    if worst > 5.0:
        raise MountCalibrationError(f"turn: the gyro's z axis is {worst:.1f}° off the "
                                    "vehicle's (more than 5°): not a turn in place?")
    return dataclasses.replace(calibration, gyro_tilt_rad=(float(th[0]), float(th[1])))
