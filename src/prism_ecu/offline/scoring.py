"""Scoring what the ECU put on the bus against the simulator's truth, and the truth itself as
CSV on the bus-log clock, so that anyone can score a bus log with their own decoder.

Each rapid PGN is compared with the truth at the instant it was sent (it carries the POI
propagated to that instant); 129029 with the truth at its RTS epoch (its time field).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from prism_ecu.nmea2000.geodesy import Geodesy
from prism_ecu.nmea2000.pgn129029 import GnssMethod

if TYPE_CHECKING:
    from prism_ecu.sim import SimResult, Trajectory

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
RAPID_POSITION_RESOLUTION_DEG = 1e-7  # 129025 / 65267 latitude and longitude
VELOCITY_DT_S = 0.005  # central difference of the truth for the true COG/SOG
MIN_COG_SPEED_M_S = 0.3  # COG is compared only above this true speed


def metres_between(lat1: float, lon1: float, lat2: float, lon2: float) -> tuple[float, float]:
    """(north, east) metres from point 2 to point 1 (local radii of curvature; mm-exact at the
    centimetre separations compared here)."""
    phi = math.radians(lat2)
    w = math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    m = WGS84_A_M * (1.0 - WGS84_E2) / w**3
    n = WGS84_A_M / w
    return math.radians(lat1 - lat2) * m, math.radians(lon1 - lon2) * n * math.cos(phi)


def quantization_rms_m(lat_deg: float, resolution_deg: float = RAPID_POSITION_RESOLUTION_DEG,
                       ) -> float:
    """Horizontal RMS error that rounding latitude and longitude to ``resolution_deg`` alone
    causes (uniform rounding error: q/√12 per axis)."""
    dn, _ = metres_between(lat_deg + resolution_deg, 0.0, lat_deg, 0.0)
    _, de = metres_between(lat_deg, resolution_deg, lat_deg, 0.0)
    return math.sqrt(dn**2 + de**2) / math.sqrt(12.0)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class TruthScorer:
    """Collects the decoded outputs with their send times (source clock) and scores them."""

    sim: SimResult
    geo: Geodesy
    source_time_of_utc_s: Callable[[float], float]  # 129029 date/time (s since 1970) → source
    # per quantity, the errors in SI (m, m/s) or degrees, under the label table() prints them
    # with (its unit is 1000× that: mm, mm/s, mdeg): read them as m, m/s, deg
    errors: dict[str, list[float]] = field(default_factory=dict)
    first_fixed_s: float | None = None  # source time of the first 129029 method 4
    beyond_3_sigma: int = 0  # method-4 129029 whose true error exceeded 3σ (σ given)

    def _trajectory(self) -> Trajectory:
        if self.sim.trajectory is None:
            raise ValueError("the simulator run has no trajectory to score against")
        return self.sim.trajectory

    def _truth(self, t_src: float) -> tuple[np.ndarray, float]:
        from prism_ecu.sim import truth_at

        tr = truth_at(self._trajectory(), [t_src], self.sim.lever_arm_imu_to_prism_m,
                      self.sim.lever_arm_imu_to_poi_m)
        return tr.p_poi_n_m[0], float(tr.yaw_rad[0])

    def _truth_velocity(self, t_src: float) -> np.ndarray:
        from prism_ecu.sim import truth_at

        tr = truth_at(self._trajectory(), [t_src - VELOCITY_DT_S, t_src + VELOCITY_DT_S],
                      self.sim.lever_arm_imu_to_prism_m, self.sim.lever_arm_imu_to_poi_m)
        return (tr.p_poi_n_m[1] - tr.p_poi_n_m[0]) / (2.0 * VELOCITY_DT_S)

    def _add(self, key: str, value: float) -> None:
        self.errors.setdefault(key, []).append(value)

    def _horizontal(self, key: str, lat: float, lon: float, t_src: float) -> float:
        p, _ = self._truth(t_src)
        lat_t, lon_t, _ = self.geo.to_geodetic(*map(float, p))
        dn, de = metres_between(lat, lon, lat_t, lon_t)
        err = math.hypot(dn, de)
        self._add(key, err)
        return err

    def add(self, pgn: int, values: dict, t_send_src: float,
            sigma_h_m: float | None = None) -> None:
        """Score one decoded message sent at source time ``t_send_src`` (NA fields skipped).
        ``sigma_h_m``: the σ the ECU reported for a 129029 (checked against 3σ)."""
        if pgn in (129025, 65267):
            if values.get("latitude") is not None and values.get("longitude") is not None:
                self._horizontal(f"{pgn} horizontal (mm)", values["latitude"],
                                 values["longitude"], t_send_src)
        elif pgn == 129029:
            method = values.get("method")
            if values.get("latitude_deg") is None or method not in (GnssMethod.RTK_FIXED,
                                                                    GnssMethod.RTK_FLOAT):
                return
            t_epoch = self.source_time_of_utc_s(values["date_days"] * 86400.0
                                                + values["time_s"])
            name = GnssMethod(method).name
            err = self._horizontal(f"129029 {name} horizontal (mm)", values["latitude_deg"],
                                   values["longitude_deg"], t_epoch)
            if method == GnssMethod.RTK_FIXED:
                if self.first_fixed_s is None:
                    self.first_fixed_s = t_send_src
                if sigma_h_m is not None and err > 3.0 * sigma_h_m:
                    self.beyond_3_sigma += 1
        elif pgn == 129026:
            v = self._truth_velocity(t_send_src)
            speed = float(np.hypot(v[0], v[1]))
            if values.get("sog") is not None:
                self._add("129026 SOG (mm/s)", abs(values["sog"] - speed))
            if values.get("cog") is not None and speed >= MIN_COG_SPEED_M_S:
                p, _ = self._truth(t_send_src)
                cog_t, _ = self.geo.course_over_ground(float(v[0]), float(v[1]), *map(float, p))
                if cog_t is not None:
                    self._add("129026 COG (mdeg)", abs(_wrap_deg(math.degrees(
                        values["cog"] - cog_t))))
        elif pgn == 127250:
            if values.get("heading") is not None:
                p, yaw = self._truth(t_send_src)
                h_t = self.geo.true_heading_rad(yaw, *map(float, p))
                self._add("127250 heading (mdeg)",
                          abs(_wrap_deg(math.degrees(values["heading"] - h_t))))
        elif pgn == 65256 and values.get("navigation_speed") is not None:
            v = self._truth_velocity(t_send_src)
            self._add("65256 speed (mm/s)",
                      abs(values["navigation_speed"] / 3.6 - float(np.hypot(v[0], v[1]))))

    def table(self) -> list[str]:
        """One line per scored quantity: n, RMS, p99, max (in the unit of its name)."""
        lines = []
        for key in sorted(self.errors):
            scale = 1000.0  # m → mm, m/s → mm/s, deg → mdeg
            e = np.asarray(self.errors[key]) * scale
            rms = float(np.sqrt(np.mean(e**2)))
            p99 = float(np.percentile(e, 99))
            lines.append(f"  {key:<34} n={len(e):5d}  RMS {rms:8.1f}  p99 {p99:8.1f}  "
                         f"max {float(e.max()):8.1f}")
        return lines


def write_truth_csv(path: Path, sim: SimResult, geo: Geodesy,
                    log_time_of_source_s: Callable[[float], float], t_end_src_s: float) -> int:
    """The simulator's POI truth at every IMU sample up to ``t_end_src_s`` as CSV
    ``t,lat_deg,lon_deg,h_m`` with ``t`` on the bus-log clock; returns the rows written."""
    t_src = sim.truth.t_s[sim.truth.t_s <= t_end_src_s]
    p = sim.truth.p_poi_n_m[: len(t_src)]
    with open(path, "w") as fh:
        fh.write("t,lat_deg,lon_deg,h_m\n")
        for t, (x, y, z) in zip(t_src, p, strict=True):
            lat, lon, h = geo.to_geodetic(float(x), float(y), float(z))
            fh.write(f"{log_time_of_source_s(float(t)):.6f},{lat:.10f},{lon:.10f},{h:.4f}\n")
    return len(t_src)
