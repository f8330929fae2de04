"""Pairing RTS epochs with IMU attitude: interpolation at the measurement epoch, or the
paper's "latest attitude on arrival", and the latency model for arrival-only timestamps.

The paper correlates each RTS packet with the most recent attitude when it arrives; with the
rod moving at tens of °/s that attitude is 30–100 ms off and costs centimetres. Interpolating
(slerp) at the RTS measurement epoch removes that error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.choices import EpochSource as EpochSource
from prism_ecu.fusion.choices import Pairing as Pairing
from prism_ecu.fusion.rotation import R_from_quat, euler_zyx_from_R, quat_slerp

Array = NDArray[np.float64]



def rts_epochs_s(t_measured_s: Array, t_arrival_s: Array | None, source: EpochSource,
                 latency_s: float) -> Array:
    """Measurement epochs to pair with attitude (IMU clock, s).

    ``source="measured"`` uses the recorded epoch and falls back to ``t_arrival − latency``
    where it is missing (NaN); ``"arrival"`` always uses ``t_arrival − latency``.
    """
    t = np.asarray(t_measured_s, float)
    from_arrival = (np.asarray(t_arrival_s, float) - latency_s if t_arrival_s is not None
                    else np.full_like(t, np.nan))
    if source == "arrival":
        if t_arrival_s is None:
            raise ValueError("epoch source 'arrival' needs arrival times (t_arrival column)")
        return from_arrival
    if source != "measured":
        raise ValueError(f"unknown epoch source {source!r}")
    return np.where(np.isfinite(t), t, from_arrival)


def epochs_from_arrival(t_measured_s: Array, source: EpochSource) -> NDArray[np.bool_]:
    """True where :func:`rts_epochs_s` derives the epoch from the arrival time (so it carries
    the arrival jitter, which the ``eskf`` models): every row for ``"arrival"``, the rows
    without a recorded epoch for ``"measured"``."""
    t = np.asarray(t_measured_s, float)
    return np.ones(t.shape, bool) if source == "arrival" else ~np.isfinite(t)


@dataclass(frozen=True)
class PairedAttitude:
    """Attitude paired with each RTS epoch; ``valid`` is False where none could be had."""

    t_attitude_s: Array
    roll_rad: Array
    pitch_rad: Array
    yaw_rad: Array
    valid: NDArray[np.bool_]
    extras: dict[str, Array]


def attitude_at(series: AttitudeSeries, t_query_s: Array, pairing: Pairing) -> PairedAttitude:
    """Attitude for each query time.

    ``"interpolate"``: slerp between the IMU samples either side of the query (both valid);
    ``"latest"``: the last valid sample at or before the query (the paper's behaviour, with
    the query being the arrival time). Queries outside the series are invalid.
    """
    tq = np.asarray(t_query_s, float)
    t = series.t_s
    n = len(t)
    m = len(tq)
    nan = np.full(m, np.nan)
    if n == 0:
        return PairedAttitude(nan, nan, nan, nan, np.zeros(m, bool), {})
    finite = np.isfinite(tq)
    idx = np.searchsorted(t, np.where(finite, tq, -np.inf), side="right") - 1  # t[idx] ≤ tq
    extras_out: dict[str, Array] = {}
    if pairing == "latest":
        ok = finite & (idx >= 0)
        i = np.clip(idx, 0, n - 1)
        ok &= series.valid[i]
        e = np.column_stack([series.roll_rad[i], series.pitch_rad[i], series.yaw_rad[i]])
        t_att = t[i]
        for k, v in series.extras.items():
            extras_out[k] = np.where(ok, v[i], np.nan)
    elif pairing == "interpolate":
        i0 = np.clip(idx, 0, n - 1)
        i1 = np.clip(idx + 1, 0, n - 1)
        exact = finite & (idx >= 0) & (t[i0] == tq)
        ok = finite & (idx >= 0) & ((idx + 1 < n) | exact)
        ok &= series.valid[i0] & (series.valid[i1] | exact)
        span = t[i1] - t[i0]
        frac = np.where(span > 0, (tq - t[i0]) / np.where(span > 0, span, 1.0), 0.0)
        frac = np.clip(np.where(ok, frac, 0.0), 0.0, 1.0)
        q = series.quaternions() if np.any(ok) else np.zeros((n, 4))
        e = np.full((m, 3), np.nan)
        if np.any(ok):
            qi = quat_slerp(q[i0[ok]], q[i1[ok]], frac[ok])
            e[ok] = euler_zyx_from_R(R_from_quat(np.atleast_2d(qi)))
        t_att = np.where(ok, tq, np.nan)
        for k, v in series.extras.items():
            extras_out[k] = np.where(ok, v[i0] + frac * (v[i1] - v[i0]), np.nan)
    else:
        raise ValueError(f"unknown pairing {pairing!r}")
    e = np.where(ok[:, None], e, np.nan)
    return PairedAttitude(t_attitude_s=np.where(ok, t_att, np.nan), roll_rad=e[:, 0],
                          pitch_rad=e[:, 1], yaw_rad=e[:, 2], valid=ok, extras=extras_out)
