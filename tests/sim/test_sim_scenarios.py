"""Scenario truth: determinism, parameters, pole and tractor kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from prism_ecu.sim import SimResult, simulate

DEG = np.pi / 180.0
POLE_SHORT = {"duration_s": 45.0}


# --- determinism and parameters ---------------------------------------------------------------

def test_same_seed_same_output() -> None:
    a = simulate("pole", 7, **POLE_SHORT)
    b = simulate("pole", 7, **POLE_SHORT)
    np.testing.assert_array_equal(a.imu.gyro_rad_s, b.imu.gyro_rad_s)
    np.testing.assert_array_equal(a.imu.accel_m_s2, b.imu.accel_m_s2)
    np.testing.assert_array_equal(a.rts.D_m, b.rts.D_m)
    np.testing.assert_array_equal(a.rts.t_arrival_s, b.rts.t_arrival_s)
    np.testing.assert_array_equal(a.truth.R_body_to_nav, b.truth.R_body_to_nav)
    assert a.config == b.config


def test_different_seeds_differ(pole_noisy: SimResult) -> None:
    other = simulate("pole", 4, **POLE_SHORT)
    assert not np.allclose(other.truth.R_body_to_nav, pole_noisy.truth.R_body_to_nav)
    assert not np.allclose(other.imu.gyro_rad_s, pole_noisy.imu.gyro_rad_s)
    assert other.initial_yaw_rad != pole_noisy.initial_yaw_rad


def test_ideal_switch_keeps_the_truth(pole_noisy: SimResult, pole_ideal: SimResult) -> None:
    np.testing.assert_array_equal(pole_noisy.truth.R_body_to_nav, pole_ideal.truth.R_body_to_nav)
    assert not np.array_equal(pole_noisy.imu.gyro_rad_s, pole_ideal.imu.gyro_rad_s)
    assert pole_ideal.imu_errors is None and pole_noisy.imu_errors is not None


def test_unknown_parameters_are_named() -> None:
    with pytest.raises(ValueError, match=r"bogus.*twist"):
        simulate("pole", 0, bogus=1, twist=2)
    with pytest.raises(ValueError, match="passes"):
        simulate("pole", 0, passes=3)  # a tractor parameter
    with pytest.raises(ValueError, match="scenario"):
        simulate("boat", 0)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [{"rts_rate_hz": 30.0}, {"idle_s": 8.0}, {"motion": "spin"},
                                 {"duration_s": 20.0}])
def test_invalid_values_rejected(bad: dict) -> None:
    with pytest.raises(ValueError):
        simulate("pole", 0, **bad)


def test_tractor_duration_too_short() -> None:
    with pytest.raises(ValueError, match="too short"):
        simulate("tractor", 0, duration_s=60.0, passes=4)


# --- common kinematics ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["pole_ideal", "tractor_ideal"])
def test_idle_start_and_end_are_still(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    t = r.truth.t_s
    idle = t < 12.0
    assert r.trajectory is not None and r.trajectory.idle_end_s >= 12.0
    assert np.all(r.imu.gyro_rad_s[idle] == 0.0)
    assert np.all(r.truth.p_imu_n_m[idle] == r.truth.p_imu_n_m[0])
    f_still = r.truth.R_body_to_nav[0].T @ np.array([0.0, 0.0, 9.80665])
    np.testing.assert_allclose(r.imu.accel_m_s2[idle], np.tile(f_still, (idle.sum(), 1)),
                               atol=1e-12)
    end = t > t[-1] - 2.0
    assert np.all(r.imu.gyro_rad_s[end] == 0.0)
    assert np.max(np.abs(r.imu.gyro_rad_s[~idle])) > 0.05  # it does move in between
    assert r.initial_yaw_rad == pytest.approx(float(r.truth.yaw_rad[0]), abs=1e-15)


@pytest.mark.parametrize("name", ["pole_ideal", "tractor_ideal"])
def test_lever_arm_geometry(name: str, request: pytest.FixtureRequest) -> None:
    r: SimResult = request.getfixturevalue(name)
    R = r.truth.R_body_to_nav
    tr = r.truth
    np.testing.assert_allclose(tr.p_prism_n_m - tr.p_imu_n_m, R @ r.lever_arm_imu_to_prism_m,
                               atol=1e-12)
    np.testing.assert_allclose(tr.p_poi_n_m - tr.p_imu_n_m, R @ r.lever_arm_imu_to_poi_m,
                               atol=1e-12)
    L_prism_poi = r.lever_arm_imu_to_poi_m - r.lever_arm_imu_to_prism_m
    np.testing.assert_allclose(tr.p_poi_n_m, tr.p_prism_n_m + R @ L_prism_poi, atol=1e-12)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)


# --- pole ---------------------------------------------------------------------------------------

def test_pole_poi_fixed_and_tilt_range(pole_ideal: SimResult) -> None:
    tr = pole_ideal.truth
    assert np.all(tr.p_poi_n_m == tr.p_poi_n_m[0])
    assert pole_ideal.helmert.transform().is_identity()
    tilt = np.arccos(np.clip(tr.R_body_to_nav[:, 2, 2], -1.0, 1.0))
    assert 40.0 * DEG <= tilt.max() <= 60.0 * DEG
    horiz = np.hypot(tr.p_prism_n_m[:, 0], tr.p_prism_n_m[:, 1])
    assert np.all((horiz > 8.5) & (horiz < 11.5))  # RTS ≈ 10 m away
    rate = np.linalg.norm(pole_ideal.imu.gyro_rad_s, axis=1)
    assert 20.0 * DEG < rate.max() < 90.0 * DEG


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pole_mixed_reaches_40_deg(seed: int) -> None:
    r = simulate("pole", seed, ideal=True)
    tilt = np.arccos(np.clip(r.truth.R_body_to_nav[:, 2, 2], -1.0, 1.0))
    assert 40.0 * DEG <= tilt.max() <= 60.0 * DEG


@pytest.mark.parametrize("motion", ["mixed", "circling"])
def test_pole_no_twist_means_no_spin_about_rod(motion: str) -> None:
    r = simulate("pole", 2, ideal=True, twist_deg=0.0, motion=motion, duration_s=60.0)
    assert np.max(np.abs(r.imu.gyro_rad_s[:, 2])) < 1e-9  # ω·z_B with z_B the rod axis
    u = r.truth.R_body_to_nav[:, :, 2]
    tilted = u[:, 2] < np.cos(10.0 * DEG)
    assert np.ptp(np.unwrap(np.arctan2(u[tilted, 1], u[tilted, 0]))) > np.pi  # azimuth swept
    # ...although ZYX yaw changes (diagonal tilts, circling): yaw is not the twist
    yaw = np.unwrap(r.truth.yaw_rad)
    assert np.ptp(yaw) > 1.0 * DEG


def test_pole_twist_amplitude() -> None:
    r = simulate("pole", 2, ideal=True, twist_deg=10.0, **POLE_SHORT)
    wz = r.imu.gyro_rad_s[:, 2]
    twist = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * 0.01)])
    assert 3.0 * DEG < np.max(np.abs(twist)) <= 10.0 * DEG + 1e-6


def _rise_and_fall(az: np.ndarray) -> tuple[float, float]:
    return (float(np.max(az - np.minimum.accumulate(az))),
            float(np.max(np.maximum.accumulate(az) - az)))


def test_pole_circling_turns_both_ways() -> None:
    r = simulate("pole", 1, ideal=True, motion="circling", duration_s=60.0)
    u = r.truth.R_body_to_nav[:, :, 2]  # rod axis in N
    tilt = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    tilted = tilt > 5.0 * DEG
    first = np.flatnonzero(tilted)
    run = first[: np.argmax(np.diff(first) > 1) + 1] if np.any(np.diff(first) > 1) else first
    az = np.unwrap(np.arctan2(u[run, 1], u[run, 0]))
    rise, fall = _rise_and_fall(az)
    assert rise >= 2 * np.pi and fall >= 2 * np.pi
    assert 10.0 * DEG <= tilt.max() <= 40.0 * DEG


@pytest.mark.parametrize("motion", ["axes", "diagonal"])
def test_pole_axes_and_diagonal_directions(motion: str) -> None:
    r = simulate("pole", 0, ideal=True, motion=motion, twist_deg=0.0, **POLE_SHORT)
    R = r.truth.R_body_to_nav
    tilted = np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0)) > 10.0 * DEG
    # direction of tilt in the body's own (untwisted) horizontal axes at the start
    x0, y0 = R[0][:, 0], R[0][:, 1]
    u = R[tilted][:, :, 2]
    ang = np.mod(np.arctan2(u @ y0, u @ x0), np.pi / 2.0)
    expected = 0.0 if motion == "axes" else np.pi / 4.0
    err = np.abs((ang - expected + np.pi / 4) % (np.pi / 2) - np.pi / 4)
    assert np.max(err) < 1e-9


# --- tractor ------------------------------------------------------------------------------------

def test_tractor_speed_attitude_and_axes(tractor_ideal: SimResult) -> None:
    tr = tractor_ideal.truth
    v = np.diff(tr.p_poi_n_m, axis=0) / np.diff(tr.t_s)[:, None]
    speed = np.linalg.norm(v, axis=1)
    assert 2.0 < speed.max() <= 3.0
    assert np.max(np.abs(tr.roll_rad)) <= 12.0 * DEG
    assert np.max(np.abs(tr.pitch_rad)) <= 12.0 * DEG
    assert np.max(np.abs(tr.roll_rad)) > 1.0 * DEG  # uneven ground
    moving = speed > 0.5
    x_body = 0.5 * (tr.R_body_to_nav[1:, :, 0] + tr.R_body_to_nav[:-1, :, 0])
    fwd = np.sum(x_body[moving] * v[moving], axis=1) / speed[moving]
    assert fwd.min() > 0.98  # body x is forward
    assert tr.R_body_to_nav[:, 2, 2].min() > np.cos(15.0 * DEG)  # body z up
    yaw = np.unwrap(tr.yaw_rad)
    assert abs(np.ptp(yaw) - np.pi) < 0.2  # one headland turn of 180°


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_tractor_default_envelope(seed: int) -> None:
    r = simulate("tractor", seed, ideal=True)
    tr = r.truth
    speed = np.linalg.norm(np.diff(tr.p_poi_n_m, axis=0), axis=1) / 0.01
    assert speed.max() <= 3.0
    assert max(np.abs(tr.roll_rad).max(), np.abs(tr.pitch_rad).max()) <= 12.0 * DEG
    assert 120.0 <= tr.t_s[-1] <= 180.0
    assert np.ptp(np.unwrap(tr.yaw_rad)) > 2.5  # headland turns


def test_tractor_helmert_and_rts_geometry(tractor_ideal: SimResult) -> None:
    h = tractor_ideal.helmert
    assert np.linalg.norm(h.translation_m[:2]) > 100.0
    assert abs(h.scale - 1.0) < 2e-5 and h.scale != 1.0
    assert np.all(np.abs(h.rotation_rad[:2]) < 1e-4) and np.all(h.rotation_rad[:2] != 0.0)
    D = tractor_ideal.rts.D_m
    assert D.min() > 15.0 and D.max() < 250.0
