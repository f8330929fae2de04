"""Time-stamped sensor sample containers shared by the estimators, the simulator and the I/O.

Column arrays, one row per sample; every sample carries its own time in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples in body frame B: ``t_s`` (n,), ``gyro_rad_s`` and ``accel_m_s2`` (n, 3)."""

    t_s: Array
    gyro_rad_s: Array
    accel_m_s2: Array

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.gyro_rad_s.shape != (n, 3) or self.accel_m_s2.shape != (n, 3):
            raise ValueError("ImuSamples: gyro and accel must be (n, 3) with n = len(t_s)")
        if n > 1 and np.any(np.diff(self.t_s) <= 0.0):
            raise ValueError("ImuSamples: timestamps must increase strictly")

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class RtsObservations:
    """RTS polar observations in the RTS frame (see docs/frames.md).

    ``t_s`` is the measurement epoch on the IMU clock (NaN where unknown), ``t_arrival_s`` the
    receive time on the same clock (None when not recorded); ``D_m`` slant distance,
    ``Hz_rad`` clockwise horizontal angle, ``V_rad`` zenith angle.
    """

    t_s: Array
    D_m: Array
    Hz_rad: Array
    V_rad: Array
    t_arrival_s: Array | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("D_m", "Hz_rad", "V_rad"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"RtsObservations: {name} must have {n} rows")
        if self.t_arrival_s is not None and len(self.t_arrival_s) != n:
            raise ValueError(f"RtsObservations: t_arrival_s must have {n} rows")

    def __len__(self) -> int:
        return len(self.t_s)
