"""A simulated installation session for the two-way mount calibration: the run's own IMU (same
error draw: mount, scale/cross-axis matrices, biases, drifts) parked on a sloped spot, turned
about 180° and parked again in the same wheel tracks, with its own noise seed.

What it gives is what a field engineer's session would: the IMU samples of the two still
windows, the heading difference as the gyro integrates it over the turn (with the IMU's z scale
factor and bias drift), and the two parking positions; the truth is kept for tests.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.rotation import R_body_to_nav_zyx, rot_z
from prism_ecu.fusion.samples import ImuSamples
from prism_ecu.sim.imu_model import ImuErrors, corrupt_imu
from prism_ecu.sim.trajectory import specific_force_body

Array = NDArray[np.float64]


@dataclass(frozen=True)
class InstallationSession:
    """The two parks' IMU samples and what the session measured besides them."""

    first: ImuSamples
    second: ImuSamples
    turn: ImuSamples
    """The IMU samples of the turn in place between the parks."""
    heading_difference_rad: float
    """As the gyro integrates it over the turn (not the truth)."""
    position_first_n_m: tuple[float, float, float]
    position_second_n_m: tuple[float, float, float]
    terrain_roll_rad: float
    """Truth: the vehicle's roll and pitch at the first park."""
    terrain_pitch_rad: float
    true_heading_difference_rad: float


def _slice_errors(errors: ImuErrors, start: int, n: int) -> ImuErrors:
    """The same error draw for samples ``start … start + n`` of the run's drift sequences."""
    def cut(a: Array | None) -> Array | None:
        return None if a is None else a[start:start + n]
    drift = errors.gyro_bias_drift_rad_s[start:start + n]
    return dataclasses.replace(errors, gyro_bias_drift_rad_s=drift,
                               accel_bias_drift_m_s2=cut(errors.accel_bias_drift_m_s2),
                               gyro_temperature_drift_rad_s=cut(errors.gyro_temperature_drift_rad_s))


def simulate_installation(errors: ImuErrors, seed: int, *, rate_hz: float = 100.0,
                          g_m_s2: float = 9.80665, park_s: float = 30.0, turn_s: float = 40.0,
                          max_slope_deg: float = 4.0, max_turn_error_deg: float = 8.0,
                          max_offset_m: float = 0.1) -> InstallationSession:
    """Park on a spot sloped up to ``max_slope_deg`` (random direction), turn by 180° ±
    ``max_turn_error_deg`` about the ground's normal in ``turn_s``, park again up to
    ``max_offset_m`` away; ``errors`` is the run's IMU draw, ``seed`` this session's own."""
    rng = np.random.default_rng(seed)
    slope = math.radians(float(rng.uniform(1.0, max_slope_deg)))
    direction = float(rng.uniform(-math.pi, math.pi))
    roll, pitch = slope * math.sin(direction), slope * math.cos(direction)
    yaw1 = float(rng.uniform(-math.pi, math.pi))
    dpsi = math.pi + math.radians(float(rng.uniform(-max_turn_error_deg, max_turn_error_deg)))
    R1 = R_body_to_nav_zyx(roll, pitch, yaw1)
    R2 = R1 @ rot_z(dpsi)  # turned about the body z, the ground's normal
    n = round(park_s * rate_hz)
    gap = round(turn_s * rate_hz)
    if 2 * n + gap > len(errors.gyro_bias_drift_rad_s):
        raise ValueError("installation session longer than the run's IMU error draw")
    noise = np.random.default_rng(rng.integers(2**63))
    parks = []
    for R, start in ((R1, 0), (R2, n + gap)):
        t = (start + np.arange(n)) / rate_hz
        f = specific_force_body(np.repeat(R[None], n, axis=0), np.zeros((n, 3)), g_m_s2)
        ideal = ImuSamples(t, np.zeros((n, 3)), f)
        parks.append(corrupt_imu(ideal, _slice_errors(errors, start, n), noise))
    # the turn in place about the body z (the ground's normal): a smooth ramp of the heading,
    # ψ(s) = Δψ·(s − sin(2πs)/2π), s = t/turn_s; slow enough that the centripetal and tangential
    # accelerations at the IMU are left out (it sits near the turning axis)
    s_t = np.arange(gap) / gap
    rate = dpsi / turn_s * (1.0 - np.cos(2.0 * np.pi * s_t))
    psi = dpsi * (s_t - np.sin(2.0 * np.pi * s_t) / (2.0 * np.pi))
    R_turn = np.einsum("ij,njk->nik", R1, np.stack([rot_z(float(a)) for a in psi]))
    f_turn = specific_force_body(R_turn, np.zeros((gap, 3)), g_m_s2)
    w_turn = np.column_stack([np.zeros(gap), np.zeros(gap), rate])
    turn = corrupt_imu(ImuSamples((n + np.arange(gap)) / rate_hz, w_turn, f_turn),
                       _slice_errors(errors, n, gap), noise)
    # the gyro's integral over the turn: its z scale factor, and the bias change since the
    # first park (the bias seen there is removed)
    drift = errors.gyro_bias_drift_rad_s[n:n + gap, 2] - errors.gyro_bias_drift_rad_s[:n, 2].mean()
    measured = float(errors.gyro_matrix[2, 2] * dpsi + drift.sum() / rate_hz)
    off = rng.normal(0.0, max_offset_m / 2.0, size=2)
    return InstallationSession(parks[0], parks[1], turn, measured, (0.0, 0.0, 0.0),
                               (float(off[0]), float(off[1]), 0.0), roll, pitch, dpsi)
