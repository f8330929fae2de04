"""Closed-loop geometry: frames, polar handedness, ZYX order, Helmert and lever arm together."""

import math

import numpy as np
import pytest

from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.poi import lever_arm_prism_to_poi_body_m, poi_from_prism_n_m
from prism_ecu.fusion.polar import cartesian_to_polar, polar_to_cartesian
from prism_ecu.fusion.rotation import (
    R_body_to_nav_zyx,
    R_body_to_nav_zyx_batch,
    R_from_quat,
    euler_zyx_from_R,
    quat_from_axis_angle,
    rot_x,
    rot_y,
    rot_z,
)

L_IMU_TO_PRISM = np.array([0.0, 0.0, 0.0756])
L_IMU_TO_POI = np.array([0.0, 0.0, -0.992])


def rod_attitude(tilt_rad, tilt_azimuth_rad, heading_rad):
    """Physical rod pose: spin about the vertical by heading, then tilt the rod axis by tilt
    about the horizontal axis perpendicular to the tilt azimuth (built from axis–angle, not
    from the ZYX helpers under test)."""
    q_heading = quat_from_axis_angle([0, 0, 1], heading_rad)
    axis = [-math.sin(tilt_azimuth_rad), math.cos(tilt_azimuth_rad), 0.0]  # ⟂ to azimuth
    q_tilt = quat_from_axis_angle(axis, tilt_rad)
    return R_from_quat(q_tilt) @ R_from_quat(q_heading)


def polar_by_definition(p):
    """D, Hz, V from the survey definitions: Hz clockwise from +y seen from above, V from zenith."""
    x, y, z = p
    D = math.sqrt(x * x + y * y + z * z)
    # Clockwise from +y: a point due +x (east of the zero direction) is at +90°.
    Hz = math.atan2(x, y) % (2 * math.pi)
    V = math.acos(z / D)
    return D, Hz, V


def test_hz_runs_clockwise_from_plus_y():
    # Hz = 0 → +y; Hz = 90° → +x; Hz = 180° → −y; V = 90° is horizontal.
    for hz, expected in [(0.0, (0, 1, 0)), (math.pi / 2, (1, 0, 0)), (math.pi, (0, -1, 0)),
                         (3 * math.pi / 2, (-1, 0, 0))]:
        np.testing.assert_allclose(polar_to_cartesian(1.0, hz, math.pi / 2), expected, atol=1e-15)
    np.testing.assert_allclose(polar_to_cartesian(2.0, 0.3, 0.0), (0, 0, 2), atol=1e-15)


def test_polar_frame_is_right_handed():
    ex = polar_to_cartesian(1.0, math.pi / 2, math.pi / 2)
    ey = polar_to_cartesian(1.0, 0.0, math.pi / 2)
    ez = polar_to_cartesian(1.0, 0.0, 0.0)
    np.testing.assert_allclose(np.cross(ex, ey), ez, atol=1e-15)
    # A target turning clockwise seen from above (increasing Hz) turns about −z.
    a, b = polar_to_cartesian(1.0, 0.1, math.pi / 2), polar_to_cartesian(1.0, 0.2, math.pi / 2)
    assert np.cross(a, b)[2] < 0


def test_polar_round_trip():
    rng = np.random.default_rng(1)
    p = rng.uniform(-50, 50, (200, 3))
    D, Hz, V = cartesian_to_polar(p)
    np.testing.assert_allclose(polar_to_cartesian(D, Hz, V), p, atol=1e-12)
    assert np.all((Hz >= 0) & (Hz < 2 * np.pi)) and np.all((V >= 0) & (V <= np.pi))


def test_zyx_order_and_elementary_rotations():
    r, p, y = 0.3, -0.4, 1.1
    np.testing.assert_allclose(R_body_to_nav_zyx(r, p, y), rot_z(y) @ rot_y(p) @ rot_x(r))
    # Right-handed about each axis: +90° about z takes +x to +y, about x takes +y to +z,
    # about y takes +z to +x.
    np.testing.assert_allclose(rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(math.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(math.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    # Body x axis in N for ZYX: (cosψ cosθ, sinψ cosθ, −sinθ).
    np.testing.assert_allclose(R_body_to_nav_zyx(r, p, y)[:, 0],
                               [math.cos(y) * math.cos(p), math.sin(y) * math.cos(p),
                                -math.sin(p)], atol=1e-15)
    batch = R_body_to_nav_zyx_batch([r, 0.0], [p, 0.1], [y, -2.0])
    np.testing.assert_allclose(batch[0], R_body_to_nav_zyx(r, p, y), atol=1e-15)
    np.testing.assert_allclose(batch[1], R_body_to_nav_zyx(0.0, 0.1, -2.0), atol=1e-15)


def test_accelerometer_tilt_formulas_match_zyx():
    """The paper's atan2 formulas invert f_B = Rᵀ(0, 0, g) only for the ZYX order used."""
    rng = np.random.default_rng(2)
    for _ in range(100):
        r, p, y = rng.uniform(-1.3, 1.3), rng.uniform(-1.3, 1.3), rng.uniform(-3, 3)
        f = R_body_to_nav_zyx(r, p, y).T @ [0.0, 0.0, 9.81]
        assert math.atan2(f[1], f[2]) == pytest.approx(r, abs=1e-12)
        assert math.atan2(-f[0], math.hypot(f[1], f[2])) == pytest.approx(p, abs=1e-12)


def test_euler_extraction_round_trip():
    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-3, 3, 100), rng.uniform(-1.5, 1.5, 100),
                         rng.uniform(-3, 3, 100)])
    back = euler_zyx_from_R(R_body_to_nav_zyx_batch(e[:, 0], e[:, 1], e[:, 2]))
    np.testing.assert_allclose(back, e, atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_closed_loop_rod_poi_error_below_1e_6_m(seed):
    """Noise-free rod at any tilt ≤ 80° and any yaw, through RTS polar, Helmert and lever arm."""
    rng = np.random.default_rng(seed)
    poi_true = rng.uniform(-100, 100, 3)
    helmert = Helmert.from_parameters(1.0 + rng.uniform(-5e-6, 5e-6), rng.uniform(-3, 3, 3),
                                      rng.uniform(-500, 500, 3))
    lever_b = lever_arm_prism_to_poi_body_m(L_IMU_TO_PRISM, L_IMU_TO_POI)
    for _ in range(50):
        R_true = rod_attitude(math.radians(rng.uniform(0, 80)), rng.uniform(-np.pi, np.pi),
                              rng.uniform(-np.pi, np.pi))
        prism_n = poi_true - R_true @ lever_b
        prism_rts = helmert.apply_inverse(prism_n)
        D, Hz, V = polar_by_definition(prism_rts)
        roll, pitch, yaw = euler_zyx_from_R(R_true)  # what a perfect estimator reports
        poi, _ = poi_from_prism_n_m(helmert.apply(polar_to_cartesian(D, Hz, V)),
                                    R_body_to_nav_zyx(roll, pitch, yaw), lever_b)
        assert np.linalg.norm(poi - poi_true) < 1e-6


def test_left_handed_polar_would_mirror_the_prism():
    """Guard: the paper's x = R·cosHz, y = R·sinHz swaps x/y and breaks the closed loop."""
    p = np.array([3.0, 7.0, 1.0])
    D, Hz, V = polar_by_definition(p)
    R_h = D * math.sin(V)
    paper = np.array([R_h * math.cos(Hz), R_h * math.sin(Hz), D * math.cos(V)])
    assert np.linalg.norm(paper - p) > 1.0
    np.testing.assert_allclose(polar_to_cartesian(D, Hz, V), p, atol=1e-12)


def test_tilted_rod_moves_prism_towards_tilt_direction():
    """A rod tilted towards +x_N with the POI fixed puts the prism at +x (rotation sign)."""
    lever_b = lever_arm_prism_to_poi_body_m(L_IMU_TO_PRISM, L_IMU_TO_POI)
    R = rod_attitude(math.radians(30), 0.0, 0.0)  # tilt azimuth 0 = towards +x_N
    top = R @ [0, 0, 1]
    assert top[0] > 0.49 and abs(top[1]) < 1e-12
    prism = np.zeros(3) - R @ lever_b
    assert prism[0] == pytest.approx(1.0676 * math.sin(math.radians(30)), rel=1e-9)
    roll, pitch, _ = euler_zyx_from_R(R)
    assert pitch == pytest.approx(math.radians(30)) and roll == pytest.approx(0, abs=1e-12)
