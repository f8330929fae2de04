"""The offline fusion pipeline: RTS polar → RTS Cartesian → Helmert → N, attitude at the epoch,
POI = prism + rotated lever arm. Pure: arrays in, a table of columns out (one row per RTS epoch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.poi import lever_arm_prism_to_poi_body_m, poi_from_prism_n_m
from prism_ecu.fusion.polar import polar_to_cartesian
from prism_ecu.fusion.rotation import R_body_to_nav_zyx_batch
from prism_ecu.fusion.samples import RtsObservations
from prism_ecu.fusion.timealign import EpochSource, Pairing, attitude_at, rts_epochs_s

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PipelineOptions:
    """Geometry, RTS→N transform and time pairing used to compute the POI."""

    lever_arm_imu_to_prism_m: tuple[float, float, float]
    lever_arm_imu_to_poi_m: tuple[float, float, float]
    helmert: Helmert
    pairing: Pairing = "interpolate"
    epoch_source: EpochSource = "measured"
    latency_s: float = 0.0


# Column order of poi.csv: the contract's columns first, then every intermediate value.
POI_COLUMNS = (
    "t", "poi_x", "poi_y", "poi_z", "prism_x", "prism_y", "prism_z", "roll", "pitch", "yaw",
    "valid", "t_arrival", "t_attitude", "D", "Hz", "V", "prism_rts_x", "prism_rts_y",
    "prism_rts_z", "lever_n_x", "lever_n_y", "lever_n_z",
)


def process_epochs(rts: RtsObservations, attitude: AttitudeSeries,
                   options: PipelineOptions) -> dict[str, Array]:
    """Compute the POI for every RTS epoch; rows without a valid attitude get NaN and valid=0.

    ``t`` is the measurement epoch used (recorded, or arrival − latency). With
    ``pairing="latest"`` the attitude is the newest one at the arrival time (paper behaviour).
    """
    t_epoch = rts_epochs_s(rts.t_s, rts.t_arrival_s, options.epoch_source, options.latency_s)
    if options.pairing == "latest":
        t_query = rts.t_arrival_s if rts.t_arrival_s is not None else t_epoch
        t_query = np.where(np.isfinite(t_query), t_query, t_epoch)
    else:
        t_query = t_epoch
    paired = attitude_at(attitude, t_query, options.pairing)

    p_rts = polar_to_cartesian(rts.D_m, rts.Hz_rad, rts.V_rad)
    p_prism_n = options.helmert.apply(p_rts)
    lever_b = lever_arm_prism_to_poi_body_m(options.lever_arm_imu_to_prism_m,
                                            options.lever_arm_imu_to_poi_m)
    ok = paired.valid
    R = R_body_to_nav_zyx_batch(np.where(ok, paired.roll_rad, 0.0),
                                np.where(ok, paired.pitch_rad, 0.0),
                                np.where(ok, paired.yaw_rad, 0.0))
    poi_n, lever_n = poi_from_prism_n_m(p_prism_n, R, lever_b)
    poi_n[~ok] = np.nan
    lever_n[~ok] = np.nan
    t_arr = rts.t_arrival_s if rts.t_arrival_s is not None else np.full(len(rts), np.nan)
    cols: dict[str, Array] = {
        "t": t_epoch,
        "poi_x": poi_n[:, 0], "poi_y": poi_n[:, 1], "poi_z": poi_n[:, 2],
        "prism_x": p_prism_n[:, 0], "prism_y": p_prism_n[:, 1], "prism_z": p_prism_n[:, 2],
        "roll": paired.roll_rad, "pitch": paired.pitch_rad, "yaw": paired.yaw_rad,
        "valid": ok.astype(float),
        "t_arrival": t_arr, "t_attitude": paired.t_attitude_s,
        "D": rts.D_m, "Hz": rts.Hz_rad, "V": rts.V_rad,
        "prism_rts_x": p_rts[:, 0], "prism_rts_y": p_rts[:, 1], "prism_rts_z": p_rts[:, 2],
        "lever_n_x": lever_n[:, 0], "lever_n_y": lever_n[:, 1], "lever_n_z": lever_n[:, 2],
    }
    for k, v in paired.extras.items():
        cols[k] = v
    return cols
