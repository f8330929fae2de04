"""Exact truth of a simulated run, evaluated from the analytic trajectory at any times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prism_ecu.fusion.rotation import euler_zyx_from_R
from prism_ecu.sim.trajectory import Trajectory, points_n

Array = NDArray[np.float64]

TRUTH_COLUMNS = ("t", "roll", "pitch", "yaw", "imu_x", "imu_y", "imu_z",
                 "prism_x", "prism_y", "prism_z", "poi_x", "poi_y", "poi_z")


@dataclass(frozen=True, eq=False)
class Truth:
    """True attitude and positions (frame N, rad and m) at the times ``t_s`` (n,).

    ``R_body_to_nav`` is the reference; roll/pitch/yaw are its ZYX angles (reported only).
    """

    t_s: Array
    roll_rad: Array
    pitch_rad: Array
    yaw_rad: Array
    R_body_to_nav: Array
    p_imu_n_m: Array
    p_prism_n_m: Array
    p_poi_n_m: Array

    def __len__(self) -> int:
        """Number of epochs."""
        return len(self.t_s)

    def columns(self) -> dict[str, Array]:
        """The ``truth.csv`` columns (:data:`TRUTH_COLUMNS`) as 1-D arrays."""
        cols = {"t": self.t_s, "roll": self.roll_rad, "pitch": self.pitch_rad,
                "yaw": self.yaw_rad}
        for name, p in (("imu", self.p_imu_n_m), ("prism", self.p_prism_n_m),
                        ("poi", self.p_poi_n_m)):
            for i, axis in enumerate("xyz"):
                cols[f"{name}_{axis}"] = p[:, i]
        return cols


def truth_at(traj: Trajectory, t_s: ArrayLike, lever_arm_imu_to_prism_m: ArrayLike,
             lever_arm_imu_to_poi_m: ArrayLike) -> Truth:
    """Evaluate the exact truth of ``traj`` at ``t_s`` (no interpolation)."""
    t = np.asarray(t_s, dtype=float).reshape(-1).copy()
    R, p_poi = traj.pose(t)
    p_imu, p_prism = points_n(R, p_poi, lever_arm_imu_to_prism_m, lever_arm_imu_to_poi_m)
    rpy = euler_zyx_from_R(R)
    return Truth(t, rpy[:, 0].copy(), rpy[:, 1].copy(), rpy[:, 2].copy(), R, p_imu, p_prism,
                 p_poi)
