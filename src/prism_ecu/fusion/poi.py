"""Point of interest from the prism position and the attitude (paper eqs. 9–14).

``L_prism→POI,B = L_IMU→POI − L_IMU→prism``; ``P_POI,N = P_prism,N + R_B→N · L_prism→POI,B``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def lever_arm_prism_to_poi_body_m(lever_arm_imu_to_prism_m: ArrayLike,
                                  lever_arm_imu_to_poi_m: ArrayLike) -> Array:
    """Body-frame lever arm from the prism centre to the POI (paper eq. 10)."""
    d: Array = (np.asarray(lever_arm_imu_to_poi_m, float)
                - np.asarray(lever_arm_imu_to_prism_m, float))
    return d


def poi_from_prism_n_m(p_prism_n_m: ArrayLike, R_body_to_nav: ArrayLike,
                       lever_arm_prism_to_poi_b_m: ArrayLike) -> tuple[Array, Array]:
    """POI in N and the rotated lever arm ``R·L`` in N (paper eqs. 11 and 14); vectorised.

    ``p_prism_n_m`` (3,) or (n, 3); ``R_body_to_nav`` (3, 3) or (n, 3, 3).
    """
    R = np.asarray(R_body_to_nav, float)
    lever_n = R @ np.asarray(lever_arm_prism_to_poi_b_m, float)
    return np.asarray(p_prism_n_m, float) + lever_n, lever_n


def poi_of_lever_n_m(p_prism_n_m: ArrayLike, R_body_to_nav: ArrayLike,
                     lever_arm_imu_to_prism_m: ArrayLike,
                     lever_arm_imu_to_poi_m: ArrayLike) -> Array:
    """Another point of interest of the same rigid body from the same prism and attitude:
    ``P_prism,N + R·(L_IMU→POI − L_IMU→prism)`` (eqs. 10–11 with that POI's lever arm)."""
    lever_b = lever_arm_prism_to_poi_body_m(lever_arm_imu_to_prism_m, lever_arm_imu_to_poi_m)
    return poi_from_prism_n_m(p_prism_n_m, R_body_to_nav, lever_b)[0]


def poi_velocity_of_lever_n_m_s(v_ref_n_m_s: ArrayLike, R_body_to_nav: ArrayLike,
                                omega_body_rad_s: ArrayLike, lever_arm_imu_to_ref_m: ArrayLike,
                                lever_arm_imu_to_poi_m: ArrayLike) -> Array:
    """Velocity of another POI from a reference point's: ``v_ref + R·(ω_B × (L_poi − L_ref))``
    (rigid body: the two points differ by the body-fixed vector ``L_poi − L_ref``)."""
    d = np.asarray(lever_arm_imu_to_poi_m, float) - np.asarray(lever_arm_imu_to_ref_m, float)
    dx, dy, dz = d.tolist()
    wx, wy, wz = np.asarray(omega_body_rad_s, float).tolist()  # ω × d by hand: np.cross is slow
    cross = np.array([wy * dz - wz * dy, wz * dx - wx * dz, wx * dy - wy * dx])
    v: Array = np.asarray(v_ref_n_m_s, float) + np.asarray(R_body_to_nav, float) @ cross
    return v
