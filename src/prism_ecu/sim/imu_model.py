"""IMU sensor model (Murata SCH16T-K01-like): ideal outputs plus realistic errors.

Measured = C·ideal + bias + white noise per sensor, with ``C = I + diag(scale errors) +
misalignment`` (small off-diagonal, non-orthogonal) drawn once per run. The gyro bias is a
turn-on offset (constant; removed by the estimator's idle calibration) plus a first-order
Gauss–Markov bias instability; white noise has the datasheet density, per-sample
σ = density·√fs. Not modelled: Earth rotation, g-sensitivity, quantisation, temperature.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.samples import ImuSamples
from prism_ecu.sim.trajectory import (
    Trajectory,
    angular_rate_body,
    imu_acceleration_n,
    specific_force_body,
)

Array = NDArray[np.float64]
DEG = np.pi / 180.0
ALLAN_GM_PEAK = 0.6184
"""Peak Allan deviation of a first-order Gauss–Markov process, in units of its σ."""


@dataclass(frozen=True)
class ImuErrorModel:
    """1-σ magnitudes of the IMU errors (datasheet-like units, see each name)."""

    gyro_noise_density_dps_rthz: float = 0.0005
    gyro_bias_instability_dph: float = 0.3
    """Allan-deviation floor; the Gauss–Markov σ is this / 0.6184."""
    gyro_bias_correlation_s: float = 100.0
    gyro_turn_on_bias_dps: float = 0.05
    gyro_turn_on_bias_limit_dps: float = 0.15
    """Turn-on biases are clipped here: far below motion-detection thresholds."""
    gyro_scale_factor: float = 1e-3
    gyro_misalignment_deg: float = 0.05
    accel_noise_density_m_s2_rthz: float = 0.8e-3
    accel_bias_m_s2: float = 2e-3
    accel_scale_factor: float = 5e-4
    accel_misalignment_deg: float = 0.05


@dataclass(frozen=True)
class ImuErrors:
    """One realisation of the IMU errors, kept so tests and analyses can see the truth."""

    gyro_turn_on_bias_rad_s: Array
    """(3,) constant gyro offset."""
    gyro_bias_drift_rad_s: Array
    """(n, 3) Gauss–Markov bias instability at each sample."""
    gyro_matrix: Array
    """(3, 3) ``I + scale + misalignment`` applied to the true rate."""
    gyro_noise_sigma_rad_s: float
    accel_bias_m_s2: Array
    accel_matrix: Array
    accel_noise_sigma_m_s2: float


def ideal_imu(traj: Trajectory, t_s: Array, lever_arm_imu_to_poi_m: Array,
              g_m_s2: float) -> ImuSamples:
    """Exact gyro ``ω_B`` and specific force ``f_B = Rᵀ(a − g)`` at the IMU point at ``t_s``."""
    omega = angular_rate_body(traj, t_s)
    R, _ = traj.pose(t_s)
    f = specific_force_body(R, imu_acceleration_n(traj, t_s, lever_arm_imu_to_poi_m), g_m_s2)
    return ImuSamples(t_s=np.asarray(t_s, dtype=float), gyro_rad_s=omega, accel_m_s2=f)


def _matrix(rng: np.random.Generator, scale_sigma: float, misalign_rad: float) -> Array:
    M = rng.normal(0.0, misalign_rad, size=(3, 3))
    np.fill_diagonal(M, rng.normal(0.0, scale_sigma, size=3))
    return np.eye(3) + M


def draw_imu_errors(rng: np.random.Generator, model: ImuErrorModel, n: int,
                    rate_hz: float) -> ImuErrors:
    """Draw a realisation of ``model`` for ``n`` samples at ``rate_hz``."""
    lim = model.gyro_turn_on_bias_limit_dps * DEG
    b_on = np.clip(rng.normal(0.0, model.gyro_turn_on_bias_dps * DEG, size=3), -lim, lim)
    sigma_gm = model.gyro_bias_instability_dph * DEG / 3600.0 / ALLAN_GM_PEAK
    phi = np.exp(-1.0 / (rate_hz * model.gyro_bias_correlation_s))
    drive = rng.normal(0.0, sigma_gm * np.sqrt(1.0 - phi * phi), size=(n, 3))
    drift = np.empty((n, 3))
    drift[0] = rng.normal(0.0, sigma_gm, size=3)  # stationary from the start
    for k in range(1, n):  # first-order Gauss–Markov
        drift[k] = phi * drift[k - 1] + drive[k]
    gyro_C = _matrix(rng, model.gyro_scale_factor, model.gyro_misalignment_deg * DEG)
    accel_b = rng.normal(0.0, model.accel_bias_m_s2, size=3)
    accel_C = _matrix(rng, model.accel_scale_factor, model.accel_misalignment_deg * DEG)
    sqrt_fs = np.sqrt(rate_hz)
    return ImuErrors(b_on, drift, gyro_C, model.gyro_noise_density_dps_rthz * DEG * sqrt_fs,
                     accel_b, accel_C, model.accel_noise_density_m_s2_rthz * sqrt_fs)


def corrupt_imu(ideal: ImuSamples, errors: ImuErrors, rng: np.random.Generator) -> ImuSamples:
    """Apply ``errors`` and fresh white noise to ideal samples."""
    n = len(ideal)
    gyro = (ideal.gyro_rad_s @ errors.gyro_matrix.T + errors.gyro_turn_on_bias_rad_s
            + errors.gyro_bias_drift_rad_s
            + rng.normal(0.0, errors.gyro_noise_sigma_rad_s, size=(n, 3)))
    accel = (ideal.accel_m_s2 @ errors.accel_matrix.T + errors.accel_bias_m_s2
             + rng.normal(0.0, errors.accel_noise_sigma_m_s2, size=(n, 3)))
    return ImuSamples(t_s=ideal.t_s.copy(), gyro_rad_s=gyro, accel_m_s2=accel)
