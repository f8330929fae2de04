"""Sensor streams: the ideal IMU is exact, the noisy models have the stated statistics, and the
RTS observations are the prism truth seen through the inverse Helmert and the polar model."""

from __future__ import annotations

import numpy as np
import pytest

from prism_ecu.fusion.polar import cartesian_to_polar
from prism_ecu.fusion.rotation import rotvec_from_R
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sim.imu_model import ImuErrorModel, draw_imu_errors
from prism_ecu.sim.trajectory import exp_so3, imu_position_n

DEG = np.pi / 180.0
ARCSEC = DEG / 3600.0
G = 9.80665


def integrate_gyro(gyro: np.ndarray, dt: float, R0: np.ndarray) -> np.ndarray:
    """4th-order Magnus (two Gauss points, cubic interpolation of the 100 Hz samples)."""
    n = len(gyro)
    k = np.arange(n - 1)
    w = [gyro[np.clip(k + j, 0, n - 1)] for j in (-1, 0, 1, 2)]

    def at(x: float) -> np.ndarray:  # Lagrange cubic through nodes −1, 0, 1, 2
        c = [-x * (x - 1) * (x - 2) / 6, (x + 1) * (x - 1) * (x - 2) / 2,
             -(x + 1) * x * (x - 2) / 2, (x + 1) * x * (x - 1) / 6]
        return sum(ci * wi for ci, wi in zip(c, w, strict=True))

    g1, g2 = at(0.5 - np.sqrt(3) / 6), at(0.5 + np.sqrt(3) / 6)
    step = exp_so3(0.5 * dt * (g1 + g2) + np.sqrt(3) / 12 * dt * dt * np.cross(g1, g2))
    R = np.empty((n, 3, 3))
    R[0] = R0
    for i in range(n - 1):
        R[i + 1] = R[i] @ step[i]
    return R


# --- ideal IMU ----------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario,params", [
    ("pole", {"duration_s": 45.0, "twist_deg": 10.0}),
    ("tractor", {"duration_s": 80.0, "passes": 2}),
])
def test_ideal_gyro_integrates_back_to_truth(scenario: str, params: dict) -> None:
    r = simulate(scenario, 1, ideal=True, **params)
    R_true = r.truth.R_body_to_nav
    R_int = integrate_gyro(r.imu.gyro_rad_s, 0.01, R_true[0])
    err = max(np.linalg.norm(rotvec_from_R(R_true[k].T @ R_int[k]))
              for k in range(0, len(R_true), 5))
    assert err < 1e-5  # requirement 1e-4 rad; achieved ~1e-8
    # and it is not trivially satisfied: dropping one axis breaks it
    bad = r.imu.gyro_rad_s.copy()
    bad[:, 0] = 0.0
    R_bad = integrate_gyro(bad, 0.01, R_true[0])
    bad_err = max(np.linalg.norm(rotvec_from_R(R_true[k].T @ R_bad[k]))
                  for k in range(0, len(R_true), 50))
    assert bad_err > 1e-3


@pytest.mark.parametrize("name", ["pole_ideal", "tractor_ideal"])
def test_ideal_accel_is_specific_force(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    assert r.trajectory is not None
    t, h = r.truth.t_s, 5e-3  # independent 6th-order second difference of the IMU position
    coef = np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0
    p = [imu_position_n(r.trajectory, t + k * h, r.lever_arm_imu_to_poi_m) for k in range(-3, 4)]
    a = sum(c * (pk - p[3]) for c, pk in zip(coef, p, strict=True)) / h**2
    f = np.einsum("nji,nj->ni", r.truth.R_body_to_nav, a - np.array([0.0, 0.0, -G]))
    np.testing.assert_allclose(r.imu.accel_m_s2, f, rtol=0, atol=2e-5)
    assert np.max(np.abs(a)) > 0.2  # real dynamics were compared


# --- noisy IMU ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["pole_noisy", "tractor_noisy"])
def test_idle_noise_and_bias(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    e = r.imu_errors
    assert e is not None
    idle = r.truth.t_s < 12.0
    g = r.imu.gyro_rad_s[idle]
    sigma_g = 0.0005 * DEG * np.sqrt(100.0)
    np.testing.assert_allclose(g.std(axis=0), sigma_g, rtol=0.10)
    n = idle.sum()
    expected_mean = e.gyro_turn_on_bias_rad_s + e.gyro_bias_drift_rad_s[idle].mean(axis=0)
    np.testing.assert_allclose(g.mean(axis=0), expected_mean, rtol=0, atol=5 * sigma_g / n**0.5)
    sigma_gm = 0.3 * DEG / 3600.0 / 0.6184
    np.testing.assert_allclose(g.mean(axis=0), e.gyro_turn_on_bias_rad_s, rtol=0,
                               atol=5 * sigma_g / n**0.5 + 5 * sigma_gm)
    a = r.imu.accel_m_s2[idle]
    np.testing.assert_allclose(a.std(axis=0), 0.8e-3 * 10.0, rtol=0.10)
    f_true = r.truth.R_body_to_nav[0].T @ np.array([0.0, 0.0, G])
    np.testing.assert_allclose(a.mean(axis=0), e.accel_matrix @ f_true + e.accel_bias_m_s2,
                               rtol=0, atol=5 * 8e-3 / n**0.5)


def test_turn_on_bias_stays_small() -> None:
    model = ImuErrorModel()
    b = np.array([draw_imu_errors(np.random.default_rng(s), model, 2, 100.0)
                  .gyro_turn_on_bias_rad_s for s in range(300)])
    assert np.max(np.abs(b)) < 0.2 * DEG
    assert np.std(b) == pytest.approx(0.05 * DEG, rel=0.15)


def test_scale_and_misalignment_applied(pole_noisy: SimResult, pole_ideal: SimResult) -> None:
    e = pole_noisy.imu_errors
    assert e is not None
    moving = np.linalg.norm(pole_ideal.imu.gyro_rad_s, axis=1) > 0.1
    X = np.column_stack([pole_ideal.imu.gyro_rad_s[moving], np.ones(moving.sum())])
    Y = pole_noisy.imu.gyro_rad_s[moving] - e.gyro_bias_drift_rad_s[moving]
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    np.testing.assert_allclose(coef[:3].T, e.gyro_matrix, atol=2e-4)
    assert np.max(np.abs(e.gyro_matrix - np.eye(3))) > 2e-4  # the errors are not negligible


# --- RTS ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["pole_ideal", "tractor_ideal"])
def test_ideal_rts_is_exact(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    p_rts = r.helmert.transform().apply_inverse(r.truth_at_rts.p_prism_n_m)
    D, Hz, V = cartesian_to_polar(p_rts)
    np.testing.assert_array_equal(r.rts.D_m, D)
    np.testing.assert_array_equal(r.rts.Hz_rad, Hz)
    np.testing.assert_array_equal(r.rts.V_rad, V)
    assert r.rts.t_arrival_s is not None
    np.testing.assert_array_equal(r.rts.t_arrival_s, r.rts.t_s)
    assert np.all(np.isin(r.rts.t_s, r.imu.t_s))  # epochs on IMU samples
    assert np.diff(r.rts.t_s) == pytest.approx(0.2)
    # truth at the epochs is evaluated, and equals the IMU-rate truth there
    idx = np.searchsorted(r.truth.t_s, r.rts.t_s)
    np.testing.assert_array_equal(r.truth.p_prism_n_m[idx], r.truth_at_rts.p_prism_n_m)


@pytest.mark.parametrize("name", ["pole_noisy", "tractor_noisy"])
def test_noisy_rts_statistics(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    p_rts = r.helmert.transform().apply_inverse(r.truth_at_rts.p_prism_n_m)
    D, Hz, V = cartesian_to_polar(p_rts)
    dD = r.rts.D_m - D
    sigma_D = 1e-3 + 1.5e-6 * D
    assert np.std(dD / sigma_D) == pytest.approx(1.0, rel=0.15)
    assert abs(np.mean(dD / sigma_D)) < 4.0 / np.sqrt(len(D))
    dHz = (r.rts.Hz_rad - Hz + np.pi) % (2 * np.pi) - np.pi
    assert np.std(dHz) == pytest.approx(ARCSEC, rel=0.15)
    assert np.std(r.rts.V_rad - V) == pytest.approx(ARCSEC, rel=0.15)
    assert np.all((r.rts.Hz_rad >= 0.0) & (r.rts.Hz_rad < 2 * np.pi))


def test_rts_timing(pole_noisy: SimResult) -> None:
    rts = pole_noisy.rts
    assert rts.t_arrival_s is not None
    lag = rts.t_arrival_s - rts.t_s
    assert np.all((lag >= 0.020) & (lag <= 0.040))
    assert np.mean(lag) == pytest.approx(0.030, abs=0.002)
    assert np.std(lag) > 0.003  # the ±10 ms jitter is there
    dt = np.diff(rts.t_s)
    assert np.all(np.abs(dt - 0.2) <= 0.004 + 1e-12) and np.std(dt) > 1e-4
    assert rts.t_s[0] >= pole_noisy.imu.t_s[0] and rts.t_s[-1] <= pole_noisy.imu.t_s[-1]
    assert pole_noisy.config["rts"]["latency_s"] == 0.030


def test_rts_rate_and_latency_parameters() -> None:
    r = simulate("pole", 0, rts_rate_hz=20.0, latency_s=0.1, latency_jitter_s=0.0,
                 duration_s=40.0)
    assert len(r.rts) == pytest.approx(20.0 * 40.0, abs=2)
    assert r.rts.t_arrival_s is not None
    np.testing.assert_allclose(r.rts.t_arrival_s - r.rts.t_s, 0.1, atol=1e-12)
    assert r.config["rts"]["latency_s"] == 0.1
