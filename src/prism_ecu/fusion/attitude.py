"""Attitude estimate containers and the estimator interface shared by every attitude filter.

An estimator consumes IMU samples one at a time (each with its own timestamp, seconds) and
holds the ZYX roll/pitch/yaw of the body frame B in the navigation frame N (docs/frames.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.rotation import R_body_to_nav_zyx_batch, euler_zyx_from_R, quat_from_R
from prism_ecu.fusion.samples import ImuSamples

if TYPE_CHECKING:
    from prism_ecu.fusion.helmert import Helmert

Array = NDArray[np.float64]


class AttitudeEstimator(Protocol):
    """What the pipeline and the ECU need from an attitude filter."""

    @property
    def ready(self) -> bool:
        """True once the output is valid (calibration done, filter initialised)."""
        ...

    def update(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> None:
        """Consume one IMU sample (body frame, rad/s and m/s²) taken at ``t_s``."""
        ...

    def attitude_rad(self) -> tuple[float, float, float]:
        """Current ``(roll, pitch, yaw)`` in rad (ZYX, B→N)."""
        ...

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Set the yaw to ``yaw_rad`` (e.g. zero) without touching roll and pitch."""
        ...

    def diagnostics(self) -> dict[str, float]:
        """Intermediate values of the last update, logged to CSV (names carry units)."""
        ...


@runtime_checkable
class RtsAidedEstimator(AttitudeEstimator, Protocol):
    """An attitude filter that also takes the RTS points (``eskf``): delayed updates, its own
    RTS time offset, and the attitude at any recent epoch from its corrected history."""

    def update_rts(self, t_epoch_s: float, t_arrival_s: float, D_m: float, Hz_rad: float,
                   V_rad: float, helmert: Helmert, *, epoch_from_arrival: bool = False) -> bool:
        """Feed one RTS observation when it arrives; True if it was used.
        ``epoch_from_arrival``: the epoch is arrival − latency (it carries the arrival jitter)."""
        ...

    def attitude_at(self, t_s: float) -> Array | None:
        """Quaternion B→N at ``t_s`` (recent past) including every update so far."""
        ...

    @property
    def time_offset_s(self) -> float:
        """Estimated RTS time offset: true epoch = given epoch + this."""
        ...


@runtime_checkable
class ConvergingEstimator(Protocol):
    """An attitude filter with a converging phase between "initialised" and "ready" (``eskf``:
    heading found, σ still shrinking)."""

    @property
    def initialised(self) -> bool:
        """True once the attitude may be used, before it has fully converged."""
        ...


_CONVERGING: dict[type, bool] = {}


def attitude_usable(estimator: AttitudeEstimator) -> bool:
    """True once the attitude may be used at all: ``initialised`` for estimators that have a
    converging phase, else ``ready``. (The protocol check is made once per estimator type: a
    runtime-checkable ``isinstance`` walks the protocol's members on every call, and this runs
    for every output the ECU builds.)"""
    kind = type(estimator)
    converging = _CONVERGING.get(kind)
    if converging is None:
        converging = _CONVERGING[kind] = isinstance(estimator, ConvergingEstimator)
    if converging:
        return bool(estimator.initialised)  # type: ignore[attr-defined]  # checked above
    return estimator.ready


@dataclass(frozen=True)
class AttitudeSeries:
    """Attitude at IMU sample times: ZYX angles (rad), a validity mask and logged extras."""

    t_s: Array
    roll_rad: Array
    pitch_rad: Array
    yaw_rad: Array
    valid: NDArray[np.bool_]
    extras: dict[str, Array] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("roll_rad", "pitch_rad", "yaw_rad", "valid"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"AttitudeSeries: {name} must have {n} rows")
        if n > 1 and np.any(np.diff(self.t_s) <= 0.0):
            raise ValueError("AttitudeSeries: timestamps must increase strictly")

    def __len__(self) -> int:
        return len(self.t_s)

    def quaternions(self) -> Array:
        """Body→nav unit quaternions ``[w, x, y, z]`` at every sample, (n, 4)."""
        return quat_from_R(R_body_to_nav_zyx_batch(self.roll_rad, self.pitch_rad, self.yaw_rad))

    @classmethod
    def from_matrices(cls, t_s: Array, R_body_to_nav: Array) -> AttitudeSeries:
        """Build an always-valid series from a stack of B→N rotation matrices."""
        e = euler_zyx_from_R(R_body_to_nav)
        return cls(t_s=np.asarray(t_s, float), roll_rad=e[:, 0], pitch_rad=e[:, 1],
                   yaw_rad=e[:, 2], valid=np.ones(len(t_s), dtype=bool))


def run_estimator(estimator: AttitudeEstimator, imu: ImuSamples) -> AttitudeSeries:
    """Feed every IMU sample through ``estimator`` and record its attitude after each one."""
    n = len(imu)
    out = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    diag_rows: list[dict[str, float]] = []
    for i in range(n):
        estimator.update(float(imu.t_s[i]), imu.gyro_rad_s[i], imu.accel_m_s2[i])
        diag_rows.append(dict(estimator.diagnostics()))
        if estimator.ready:
            out[i] = estimator.attitude_rad()
            valid[i] = True
    names = list(dict.fromkeys(k for row in diag_rows for k in row))
    extras = {k: np.array([row.get(k, np.nan) for row in diag_rows], float) for k in names}
    return AttitudeSeries(t_s=imu.t_s.astype(float), roll_rad=out[:, 0], pitch_rad=out[:, 1],
                          yaw_rad=out[:, 2], valid=valid, extras=extras)
