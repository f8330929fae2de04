"""Another POI of the same rigid body: position from the same prism and attitude, velocity
from a reference point's (checked against a finite difference of a turning body)."""

import numpy as np

from prism_ecu.fusion.poi import poi_of_lever_n_m, poi_velocity_of_lever_n_m_s
from prism_ecu.fusion.rotation import R_body_to_nav_zyx, R_from_rotvec

L_PRISM = np.array([0.0, 0.0, 0.08])
L_REAR = np.array([-0.6, 0.0, -2.9])
L_HITCH = np.array([2.4, 0.3, -2.6])


def test_two_pois_differ_by_the_rotated_difference_of_their_levers():
    R = R_body_to_nav_zyx(0.05, -0.1, 2.3)
    prism = np.array([10.0, -4.0, 1.5])
    a = poi_of_lever_n_m(prism, R, L_PRISM, L_REAR)
    b = poi_of_lever_n_m(prism, R, L_PRISM, L_HITCH)
    np.testing.assert_allclose(a, prism + R @ (L_REAR - L_PRISM), atol=1e-12)
    np.testing.assert_allclose(b - a, R @ (L_HITCH - L_REAR), atol=1e-12)


def test_velocity_of_another_poi_matches_a_turning_body():
    R0 = R_body_to_nav_zyx(0.02, 0.03, 1.0)
    omega_b = np.array([0.1, -0.05, 0.4])
    v_imu = np.array([3.0, 1.0, 0.0])
    dt = 1e-6

    def pose(t):
        R = R0 @ R_from_rotvec(omega_b * t)
        p_imu = v_imu * t
        return R, p_imu + R @ L_REAR, p_imu + R @ L_HITCH

    _, rear0, hitch0 = pose(0.0)
    _, rear1, hitch1 = pose(dt)
    v_rear = (rear1 - rear0) / dt
    v_hitch = (hitch1 - hitch0) / dt
    got = poi_velocity_of_lever_n_m_s(v_rear, R0, omega_b, L_REAR, L_HITCH)
    np.testing.assert_allclose(got, v_hitch, atol=1e-5)
    assert np.linalg.norm(v_hitch - v_rear) > 0.5  # the turn matters at these levers
