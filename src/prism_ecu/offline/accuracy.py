"""Accuracy statistics in the paper's format (Table 1: mean and σ of ΔX/ΔY/ΔZ, RMSE_3D, n).

RMSE_3D = √(1/n·Σ(ΔX² + ΔY² + ΔZ²)) (paper eq. 15); all figures in millimetres.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.eskf.core import rts_covariance_n
from prism_ecu.fusion.eskf.options import RtsNoiseModel

Array = NDArray[np.float64]


@dataclass(frozen=True)
class AccuracyStats:
    """Error statistics of estimated against true points, in mm."""

    n: int
    mean_mm: tuple[float, float, float]
    std_mm: tuple[float, float, float]
    rmse_3d_mm: float
    max_3d_mm: float


def accuracy_stats(estimate_m: Array, truth_m: Array) -> AccuracyStats:
    """Statistics of ``estimate − truth`` over rows where both are finite ((n, 3) arrays, m)."""
    d = (np.asarray(estimate_m, float) - np.asarray(truth_m, float)) * 1000.0
    d = d[np.isfinite(d).all(axis=1)]
    n = len(d)
    if n == 0:
        nan3 = (float("nan"),) * 3
        return AccuracyStats(0, nan3, nan3, float("nan"), float("nan"))
    mean = d.mean(axis=0)
    std = d.std(axis=0, ddof=1) if n > 1 else np.zeros(3)
    norms = np.linalg.norm(d, axis=1)
    return AccuracyStats(n=n, mean_mm=(float(mean[0]), float(mean[1]), float(mean[2])),
                         std_mm=(float(std[0]), float(std[1]), float(std[2])),
                         rmse_3d_mm=float(np.sqrt(np.mean(norms**2))),
                         max_3d_mm=float(norms.max()))


def interpolate_truth(t_truth_s: Array, values: Array, t_query_s: Array) -> Array:
    """Linear interpolation of truth columns ((n, k) at ``t_truth_s``) at query times.

    Queries outside the truth's time span give NaN rather than an extrapolated value.
    """
    v = np.asarray(values, float)
    tq = np.asarray(t_query_s, float)
    out = np.column_stack([np.interp(tq, t_truth_s, v[:, j]) for j in range(v.shape[1])])
    outside = ~np.isfinite(tq) | (tq < t_truth_s[0]) | (tq > t_truth_s[-1])
    out[outside] = np.nan
    return out


def format_table(rows: Sequence[tuple[str, AccuracyStats]] | Mapping[str, AccuracyStats]) -> str:
    """Render rows like the paper's Table 1 (mm)."""
    items = list(rows.items()) if isinstance(rows, Mapping) else list(rows)
    width = max([len("run")] + [len(label) for label, _ in items])
    head = (f"{'run':<{width}}  {'mean dX':>8} {'mean dY':>8} {'mean dZ':>8}  "
            f"{'sd dX':>7} {'sd dY':>7} {'sd dZ':>7}  {'RMSE_3D':>8} {'max_3D':>8} {'n':>5}")
    lines = [head, "-" * len(head)]
    for label, s in items:
        lines.append(
            f"{label:<{width}}  {s.mean_mm[0]:8.3f} {s.mean_mm[1]:8.3f} {s.mean_mm[2]:8.3f}  "
            f"{s.std_mm[0]:7.3f} {s.std_mm[1]:7.3f} {s.std_mm[2]:7.3f}  "
            f"{s.rmse_3d_mm:8.3f} {s.max_3d_mm:8.3f} {s.n:5d}")
    lines.append("(all values in mm; RMSE_3D as paper eq. 15)")
    return "\n".join(lines)


def poi_variance_m2(cols: Mapping[str, Array], use: Array, helmert_scale: float,
                    helmert_R: Array, noise: RtsNoiseModel) -> Array:
    """Per epoch of ``process_epochs`` columns ``cols`` where ``use``: the reported POI's
    variance σ²_att + tr Σ_RTS (the filter's POI σ from its attitude, and the polar covariance
    of that epoch's point under ``noise`` through the Helmert), NaN elsewhere; the
    denominator of a NEES or a z-score against the truth."""
    var = np.full(len(np.asarray(cols["t"])), np.nan)
    R = np.asarray(helmert_R, float)
    for k in np.flatnonzero(use):
        D = float(cols["D"][k])
        var[k] = float(cols["eskf_poi_attitude_sigma_m"][k]) ** 2 + float(np.trace(
            rts_covariance_n(D, float(cols["Hz"][k]), float(cols["V"][k]), helmert_scale, R,
                             noise.distance_sigma(D), noise.angle_sigma_rad)))
    return var
