"""The two-way mount calibration: a known mount on a known slope is recovered from two parks at
opposite headings (the ground's plane built here from its normal, independently of the
module's model), a constant accelerometer bias ends up in the mount (the method's stated
limit), and every refusal says why."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from prism_ecu.fusion.mount_calibration import (
    CalibrationLimits,
    MountCalibrationError,
    Park,
    gyro_tilt_from_turn,
    park_from_samples,
    two_way_mount,
)
from prism_ecu.fusion.rotation import R_body_to_nav_zyx
from prism_ecu.sim.imu_model import PESSIMISTIC, draw_imu_errors
from prism_ecu.sim.installation import simulate_installation

G = 9.80665
MOUNT = (math.radians(0.8), math.radians(-0.5), math.radians(0.3))


def _vehicle_on_plane(normal: np.ndarray, heading_rad: float) -> np.ndarray:
    """Vehicle → N rotation of a machine standing on the plane of ``normal`` (N, up) heading
    ``heading_rad``: body z the normal, body x the heading direction laid onto the plane."""
    z = normal / np.linalg.norm(normal)
    h = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    x = h - (h @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _park(R_vehicle: np.ndarray, heading_rad: float, mount=MOUNT, bias=(0.0, 0.0, 0.0),
          n: int = 3000, sigma: float = 0.01, seed: int = 0,
          position=None) -> Park:
    rng = np.random.default_rng(seed)
    f_vehicle = R_vehicle.T @ np.array([0.0, 0.0, G])  # specific force at rest, vehicle axes
    f_imu = R_body_to_nav_zyx(*mount).T @ f_vehicle + np.asarray(bias)
    accel = f_imu + rng.normal(0.0, sigma, size=(n, 3))
    gyro = rng.normal(0.0, 1e-4, size=(n, 3))
    return park_from_samples(np.arange(n) / 100.0, gyro, accel, heading_rad, position)


NORMAL = np.array([math.sin(math.radians(4.0)), -math.sin(math.radians(3.0)), 1.0])


@pytest.mark.parametrize("turn_deg", [180.0, 172.0, 193.0, -176.0])
def test_a_known_mount_and_slope_are_recovered(turn_deg: float) -> None:
    psi1 = math.radians(35.0)
    psi2 = psi1 + math.radians(turn_deg)
    R1, R2 = _vehicle_on_plane(NORMAL, psi1), _vehicle_on_plane(NORMAL, psi2)
    cal = two_way_mount(_park(R1, psi1, seed=1), _park(R2, psi2, seed=2), yaw_rad=MOUNT[2])
    assert abs(cal.roll_rad - MOUNT[0]) < math.radians(0.005), math.degrees(cal.roll_rad)
    assert abs(cal.pitch_rad - MOUNT[1]) < math.radians(0.005), math.degrees(cal.pitch_rad)
    roll1 = math.atan2(R1[2, 1], R1[2, 2])
    pitch1 = math.asin(-R1[2, 0])
    assert abs(cal.terrain_roll_rad - roll1) < math.radians(0.01)
    assert abs(cal.terrain_pitch_rad - pitch1) < math.radians(0.01)
    wrapped = (cal.heading_difference_rad - math.radians(turn_deg) + math.pi) % (2 * math.pi)
    assert abs(wrapped - math.pi) < 1e-9
    assert cal.residual_m_s2 < 0.01 and 0.0 < cal.tilt_sigma_rad < math.radians(0.001)
    assert "vehicle_mount_rpy_rad = [0.0139" in cal.toml_lines()[1]


def test_the_turn_off_180_is_solved_not_averaged() -> None:
    """12° short of 180° on a 5° slope: the plain half-sum of the readings is off by ≈ half the
    turn error × the slope (0.5°); the model with the measured heading change is not."""
    psi1, psi2 = 0.2, 0.2 + math.radians(168.0)
    R1, R2 = _vehicle_on_plane(NORMAL, psi1), _vehicle_on_plane(NORMAL, psi2)
    a, b = _park(R1, psi1, sigma=0.0), _park(R2, psi2, sigma=0.0)
    m = 0.5 * (np.asarray(a.accel_mean_m_s2) + np.asarray(b.accel_mean_m_s2))
    naive = (math.atan2(m[1], m[2]), math.atan2(-m[0], math.hypot(m[1], m[2])))
    cal = two_way_mount(a, b, yaw_rad=MOUNT[2])
    assert max(abs(naive[0] - MOUNT[0]), abs(naive[1] - MOUNT[1])) > math.radians(0.2)
    # 2e-6 rad: the yaw difference given is not exactly the turn about the tilted normal
    assert max(abs(cal.roll_rad - MOUNT[0]), abs(cal.pitch_rad - MOUNT[1])) < 1e-5


def test_a_constant_accelerometer_bias_reads_as_mount() -> None:
    bias = (0.01, -0.02, 0.0)  # x: −b/g of pitch, y: +b/g of roll
    R1, R2 = _vehicle_on_plane(NORMAL, 0.0), _vehicle_on_plane(NORMAL, math.pi)
    cal = two_way_mount(_park(R1, 0.0, bias=bias, sigma=0.0),
                        _park(R2, math.pi, bias=bias, sigma=0.0), yaw_rad=MOUNT[2])
    assert cal.roll_rad - MOUNT[0] == pytest.approx(bias[1] / G, abs=2e-5)
    assert cal.pitch_rad - MOUNT[1] == pytest.approx(-bias[0] / G, abs=2e-5)


def test_refusals_say_why() -> None:
    R1, R2 = _vehicle_on_plane(NORMAL, 0.0), _vehicle_on_plane(NORMAL, math.pi)
    a, b = _park(R1, 0.0, position=(0.0, 0.0, 0.0)), _park(R2, math.pi, position=(0.2, 0.0, 0.1))
    assert two_way_mount(a, b).offset_m == pytest.approx(0.2)
    with pytest.raises(MountCalibrationError, match=r"not turned 180° ± 15°: .* 90.0°"):
        two_way_mount(a, Park(b.accel_mean_m_s2, 0.0, 0.01, 30.0, 3000, math.pi / 2))
    with pytest.raises(MountCalibrationError, match=r"not turned 180° ± 15°: .* -162.0°"):
        two_way_mount(a, Park(b.accel_mean_m_s2, 0.0, 0.01, 30.0, 3000, math.radians(198.0)))
    far = _park(R2, math.pi, position=(0.0, 0.5, 0.0))
    with pytest.raises(MountCalibrationError, match=r"not parked in the same place: 0.50 m"):
        two_way_mount(a, far)
    with pytest.raises(MountCalibrationError, match="different gravity magnitudes"):
        two_way_mount(a, Park((0.0, 0.0, 5.0), 0.0, 0.01, 30.0, 3000, math.pi))
    t = np.arange(3000) / 100.0
    still_g, still_a = np.zeros((3000, 3)), np.tile([0.0, 0.0, G], (3000, 1))
    with pytest.raises(MountCalibrationError, match=r"too short \(500 samples, 5.0 s"):
        park_from_samples(t[:500], still_g[:500], still_a[:500], 0.0)
    rocking = still_g.copy()
    rocking[:, 0] = 0.05 * np.sin(t)
    with pytest.raises(MountCalibrationError, match=r"not still \(gyro σ 0.03"):
        park_from_samples(t, rocking, still_a, 0.0)
    shaking = still_a.copy()
    shaking[:, 1] += 0.2 * np.sin(5 * t)
    with pytest.raises(MountCalibrationError, match=r"not still .* accel σ 0\.14"):
        park_from_samples(t, still_g, shaking, 0.0)
    bad = still_a.copy()
    bad[7, 2] = math.nan
    with pytest.raises(MountCalibrationError, match="finite"):
        park_from_samples(t, still_g, bad, 0.0)
    with pytest.raises(MountCalibrationError, match=r"expected t \(n,\)"):
        park_from_samples(t, still_g[:, :2], still_a, 0.0)
    strict = CalibrationLimits(min_duration_s=40.0)
    with pytest.raises(MountCalibrationError, match="too short"):
        park_from_samples(t, still_g, still_a, 0.0, limits=strict)


def test_a_simulated_installation_session_gives_the_accelerometer_frame_mount() -> None:
    """The simulator's session (the run's IMU draw, own noise): the calibration is the drawn
    mount plus what the accelerometer triad itself adds as tilt: its z → y and z → x cross-axis
    terms and its bias / g (the module's stated limit; the bias averaged over the two parks:
    it warms up in between), within 0.01°."""
    fs, n = 100.0, 12_000
    errors = draw_imu_errors(np.random.default_rng(3), PESSIMISTIC, n, fs,
                             np.random.default_rng(4))
    session = simulate_installation(errors, 7)
    a = park_from_samples(session.first.t_s, session.first.gyro_rad_s,
                          session.first.accel_m_s2, 0.0, session.position_first_n_m)
    b = park_from_samples(session.second.t_s, session.second.gyro_rad_s,
                          session.second.accel_m_s2, session.true_heading_difference_rad,
                          session.position_second_n_m)
    assert errors.R_mount is not None
    Rm = errors.R_mount
    true_roll, true_pitch = math.atan2(Rm[2, 1], Rm[2, 2]), math.asin(-Rm[2, 0])
    cal = two_way_mount(a, b, yaw_rad=math.atan2(Rm[1, 0], Rm[0, 0]))
    assert errors.accel_bias_drift_m_s2 is not None
    drift = errors.accel_bias_drift_m_s2
    C = errors.accel_matrix
    bias = errors.accel_bias_m_s2 + 0.5 * (drift[:3000].mean(axis=0)
                                           + drift[7000:10000].mean(axis=0))
    expected_roll = true_roll + C[1, 2] + bias[1] / G
    expected_pitch = true_pitch - C[0, 2] - bias[0] / G
    assert abs(cal.roll_rad - expected_roll) < math.radians(0.01)
    assert abs(cal.pitch_rad - expected_pitch) < math.radians(0.01)
    assert abs(cal.terrain_roll_rad - session.terrain_roll_rad) < math.radians(0.05)
    assert abs(cal.terrain_pitch_rad - session.terrain_pitch_rad) < math.radians(0.05)
    # the heading change as the gyro measured it (z scale factor, drift): off by δ, it moves
    # the result by up to ½·δ·slope
    measured = two_way_mount(a, dataclasses.replace(b, heading_rad=session.heading_difference_rad),
                             yaw_rad=cal.yaw_rad)
    delta = abs(session.heading_difference_rad - session.true_heading_difference_rad)
    slope = math.hypot(session.terrain_roll_rad, session.terrain_pitch_rad)
    assert 0.0 < delta < math.radians(1.0)
    for got, want in ((measured.roll_rad, cal.roll_rad), (measured.pitch_rad, cal.pitch_rad)):
        assert abs(got - want) < 0.5 * delta * slope + 1e-5


def test_the_turn_gives_the_gyro_axis_and_it_takes_the_yaw_rate_to_the_vehicle_z() -> None:
    """The session's turn: the gyro tilt found makes ``R_mount·Ry(p)·Rx(r)`` map the gyro's
    reading of the vehicle's z axis (its matrix times the mount's) onto z within 0.04° (the
    PESSIMISTIC bias warming up during the 40 s turn: measured 0.027°), where the accelerometer's
    mount alone leaves it 0.1° off or more; a turn too small, or bad samples, are refused."""
    fs, n = 100.0, 12_000
    errors = draw_imu_errors(np.random.default_rng(3), PESSIMISTIC, n, fs,
                             np.random.default_rng(4))
    s = simulate_installation(errors, 7)
    a = park_from_samples(s.first.t_s, s.first.gyro_rad_s, s.first.accel_m_s2, 0.0)
    b = park_from_samples(s.second.t_s, s.second.gyro_rad_s, s.second.accel_m_s2,
                          s.heading_difference_rad)
    cal = gyro_tilt_from_turn(s.turn.t_s, s.turn.gyro_rad_s, s.first.gyro_rad_s.mean(axis=0),
                              two_way_mount(a, b))
    assert errors.R_mount is not None
    u = errors.gyro_matrix @ errors.R_mount.T @ np.array([0.0, 0.0, 1.0])
    R_gyro = (R_body_to_nav_zyx(cal.roll_rad, cal.pitch_rad, cal.yaw_rad)
              @ R_body_to_nav_zyx(cal.gyro_tilt_rad[0], cal.gyro_tilt_rad[1], 0.0))
    z = R_gyro @ (u / np.linalg.norm(u))
    assert math.hypot(z[0], z[1]) < math.radians(0.04), np.degrees(z[:2])
    z0 = R_body_to_nav_zyx(cal.roll_rad, cal.pitch_rad, cal.yaw_rad) @ (u / np.linalg.norm(u))
    assert math.hypot(z0[0], z0[1]) > math.radians(0.1), np.degrees(z0[:2])
    assert max(map(abs, cal.gyro_tilt_rad)) > math.radians(0.05)  # a real correction
    assert "vehicle_gyro_tilt_rad = [" in cal.toml_lines()[2]
    with pytest.raises(MountCalibrationError, match=r"the gyro turned 8\d°, needs ≥ 150°"):
        gyro_tilt_from_turn(s.turn.t_s, s.turn.gyro_rad_s * 0.5, s.first.gyro_rad_s.mean(axis=0)
                            * 0.5, cal)
    bad = s.turn.gyro_rad_s.copy()
    bad[3, 1] = math.inf
    with pytest.raises(MountCalibrationError, match="finite"):
        gyro_tilt_from_turn(s.turn.t_s, bad, np.zeros(3), cal)
