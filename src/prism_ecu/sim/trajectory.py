"""Rigid-body trajectories and the exact kinematics derived from them.

A :class:`Trajectory` gives the attitude ``R_body_to_nav`` and the POI position in N at any
time (analytic, smooth). Everything else is derived here: the IMU and prism points through the
lever arms, the body angular rate ``ω_B`` (``skew(ω_B) = Rᵀ·Ṙ``) and the acceleration of the
IMU point, by high-order central differences of the analytic pose. Step sizes are chosen so that
truncation and rounding errors both stay far below any sensor noise (≲1e-9 rad/s, ≲1e-6 m/s²).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

GYRO_STEP_S = 1e-3
"""Central-difference step for Ṙ (4th order; rounding ~1e-13 rad/s)."""
ACCEL_STEP_S = 2e-3
"""Central-difference step for positions (4th order; rounding ~1e-7 m/s² at 1 km)."""


@runtime_checkable
class Trajectory(Protocol):
    """Truth motion of the rigid body: attitude and POI position at arbitrary times."""

    duration_s: float
    """Nominal length of the run (s); the pose is defined (constant) beyond it as well."""
    idle_end_s: float
    """End of the initial stand-still (s): nothing moves before it."""

    def pose(self, t_s: ArrayLike) -> tuple[Array, Array]:
        """``(R_body_to_nav (n, 3, 3), p_poi_n_m (n, 3))`` at the times ``t_s`` (n,)."""
        ...


# --- batched SO(3) helpers (rotation.py works on single matrices) -----------------------------

def exp_so3(rotvec: ArrayLike) -> Array:
    """Batched SO(3) exponential (Rodrigues) of rotation vectors (n, 3) → (n, 3, 3).

    Uses ``(1 − cos θ)/θ² = 2 sin²(θ/2)/θ²`` and series near zero, so it is accurate and smooth
    for tiny angles (the pole passes through vertical).
    """
    r = np.atleast_2d(np.asarray(rotvec, dtype=float))
    th = np.linalg.norm(r, axis=1)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0 + th**4 / 120.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th**2 / 24.0 + th**4 / 720.0, 2.0 * (np.sin(0.5 * ts) / ts) ** 2)
    K = np.zeros((r.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def rot_z_stack(angle_rad: ArrayLike) -> Array:
    """Right-handed rotations about +z by each angle (n,) → (n, 3, 3)."""
    a = np.asarray(angle_rad, dtype=float).reshape(-1)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, 2, 2] = 1.0
    return out


def frame_from_x_and_y(x_dir: ArrayLike, y_hint: ArrayLike) -> Array:
    """Right-handed orthonormal frames (columns x, y, z) from a forward and a leftward vector.

    ``x`` is ``x_dir`` normalised, ``z = x × y_hint`` normalised, ``y = z × x``: (n, 3, 3).
    """
    x = np.asarray(x_dir, dtype=float)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, np.asarray(y_hint, dtype=float))
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def vee_antisymmetric(W: ArrayLike) -> Array:
    """Vector of the antisymmetric part of (n, 3, 3) matrices: inverse of ``skew``."""
    M = np.asarray(W, dtype=float)
    return 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0],
                           M[:, 1, 0] - M[:, 0, 1]], axis=1)


# --- kinematics ----------------------------------------------------------------------------------

def points_n(R: Array, p_poi_n: Array, lever_arm_imu_to_prism_m: ArrayLike,
             lever_arm_imu_to_poi_m: ArrayLike) -> tuple[Array, Array]:
    """IMU and prism in N: ``p_imu = p_poi − R·L_poi``, ``p_prism = p_imu + R·L_prism``."""
    L_prism = np.asarray(lever_arm_imu_to_prism_m, dtype=float)
    L_poi = np.asarray(lever_arm_imu_to_poi_m, dtype=float)
    p_imu = p_poi_n - R @ L_poi
    return p_imu, p_imu + R @ L_prism


def imu_position_n(traj: Trajectory, t_s: ArrayLike, lever_arm_imu_to_poi_m: ArrayLike) -> Array:
    """Position of the IMU point in N at ``t_s`` (n, 3)."""
    R, p_poi = traj.pose(t_s)
    return p_poi - R @ np.asarray(lever_arm_imu_to_poi_m, dtype=float)


def angular_rate_body(traj: Trajectory, t_s: ArrayLike, h_s: float = GYRO_STEP_S) -> Array:
    """``ω_B`` (rad/s, (n, 3)): vee of ``Rᵀ·Ṙ`` with Ṙ from 4th-order central differences."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    # one pose call per stencil offset: equal poses then round identically (still → exactly 0)
    Rm2, Rm1, R, Rp1, Rp2 = (traj.pose(t + k * h_s)[0] for k in (-2.0, -1.0, 0.0, 1.0, 2.0))
    R_dot = (8.0 * (Rp1 - Rm1) - (Rp2 - Rm2)) / (12.0 * h_s)
    return vee_antisymmetric(np.swapaxes(R, 1, 2) @ R_dot)


def imu_acceleration_n(traj: Trajectory, t_s: ArrayLike, lever_arm_imu_to_poi_m: ArrayLike,
                       h_s: float = ACCEL_STEP_S) -> Array:
    """Acceleration of the IMU point in N (m/s², (n, 3)), 4th-order central second difference."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    pm2, pm1, p0, pp1, pp2 = (imu_position_n(traj, t + k * h_s, lever_arm_imu_to_poi_m)
                              for k in (-2.0, -1.0, 0.0, 1.0, 2.0))
    return (-(pm2 - p0) + 16.0 * (pm1 - p0) + 16.0 * (pp1 - p0) - (pp2 - p0)) / (12.0 * h_s**2)


def specific_force_body(R: Array, a_n: Array, g_m_s2: float) -> Array:
    """Accelerometer specific force ``f_B = Rᵀ·(a_N − g_N)`` with ``g_N = (0, 0, −g)``."""
    f_n = np.asarray(a_n, dtype=float) + np.array([0.0, 0.0, g_m_s2])
    return np.einsum("nji,nj->ni", R, f_n)
