"""The board's own POI as the ECU's fusion (``[attitude] source = "board"``).

The Smart Prism board runs the fusion itself (firmware/core ESKF or ACF, lever arms and Helmert
on the MCU) and sends its POI with σ and quality (board link message POI,
docs/serial_protocol.md §3.8). :class:`BoardPoiFusion` takes those POIs in place of
:class:`~prism_ecu.fusion.online.OnlineFusion` and answers the runtime's questions the same way,
so every output (PGNs, 129542 σ, the fix-type gate, NMEA 0183, status) carries the board's POI:

- each board POI is one epoch; its RTS epoch is ``t_us − rts_age_us`` mapped to the runtime
  clock (the POI message's ``t_us`` is mapped like an IMU sample's), and the freshness of the
  output is judged against that epoch at the send instant, exactly as on the host path;
- between epochs the POI is propagated with a least-squares velocity/acceleration over the
  recent board POIs (the host path's "fit" propagation: the message has no velocity);
- σ per axis and the quality pass through: FIXED only when the board says so, no fix while the
  board is CONVERGING or has no solution, no σ (and no 129542) from the board's ACF.

:func:`board_commands` turns the host configuration into the three settings commands (§3.9) the
source keeps in force on the board; the board's POIs are used only after their ACKs.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from prism_ecu.assembly import fusion_geometry
from prism_ecu.config.model import Config
from prism_ecu.fusion.online import (
    MAX_PROPAGATION_S,
    VELOCITY_WINDOW_S,
    FusionGeometry,
    PoiEpoch,
    PoiState,
)
from prism_ecu.fusion.rotation import R_body_to_nav_zyx
from prism_ecu.sources.board_messages import (
    FusionCommand,
    FusionMode,
    Poi,
    PoiEstimator,
    PoiFlags,
    PoiQuality,
    SetFusion,
    SetHelmert,
    SetLeverArms,
)
from prism_ecu.sources.events import BoardPoiEvent

Array = NDArray[np.float64]
MODES = {"pole": FusionMode.POLE, "vehicle": FusionMode.VEHICLE, "free": FusionMode.FREE}
ESTIMATORS = {"acf": PoiEstimator.ACF, "eskf": PoiEstimator.ESKF}


def board_commands(config: Config) -> list[FusionCommand]:
    """SET_FUSION, SET_LEVER_ARMS, SET_HELMERT for the host's ``config``: the estimator and
    mode of ``[attitude]``, ``[rts] latency_s``, the ``[geometry]`` lever arms and the
    ``[helmert]`` transform as a matrix (its angle convention resolved here)."""
    g = fusion_geometry(config)
    h = g.helmert
    return [SetFusion(ESTIMATORS[config.attitude.estimator], MODES[config.attitude.mode],
                      round(config.rts.latency_s * 1e6)),
            SetLeverArms.from_si(g.lever_arm_imu_to_prism_m, g.lever_arm_imu_to_poi_m),
            SetHelmert.from_si(h.scale, h.R, h.t_m)]


class BoardAttitude:
    """The attitude estimator as the runtime sees it in board mode: the newest board POI's
    attitude; ready while the board reports a usable solution (FLOAT or FIXED)."""

    def __init__(self) -> None:
        self.poi: Poi | None = None

    @property
    def ready(self) -> bool:
        """True while the newest board POI is FLOAT or FIXED."""
        return self.poi is not None and self.poi.quality >= PoiQuality.FLOAT

    def update(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> None:
        """IMU samples are fused on the board: nothing to do here."""

    def attitude_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) of the newest board POI (zeros before the first)."""
        return (0.0, 0.0, 0.0) if self.poi is None else self.poi.rpy_rad

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Refused: the yaw lives in the board's filter (its SET_YAW command)."""
        raise RuntimeError("yaw reset: the board fuses ([attitude] source = \"board\")")

    def diagnostics(self) -> dict[str, float]:
        """The newest board POI's quality and RTS age (s)."""
        if self.poi is None:
            return {}
        age = self.poi.rts_age_s
        return {"board_quality": float(self.poi.quality),
                "board_rts_age_s": float("nan") if age is None else age}


class BoardPoiFusion:
    """The runtime's fusion fed the board's POIs (see the module docstring); no clock."""

    def __init__(self, geometry: FusionGeometry) -> None:
        self.geometry = geometry  # what the host sent the board; places the prism from the POI
        self.estimator = BoardAttitude()
        self.propagation = "fit"
        self.rts_rejected = 0  # the board's χ² gate refusals seen (POI flag RTS_REJECTED)
        self.board_pois = 0
        self._t_imu_s = -np.inf
        self._samples: deque[tuple[float, Array]] = deque()  # (t, POI) of usable board POIs
        self._epochs: deque[PoiEpoch] = deque()
        self._sigma_n_m: tuple[float, float, float] | None = None
        self._fit: tuple[Array, Array] = (np.zeros(3), np.zeros(3))

    # --- inputs ------------------------------------------------------------------------------

    def on_imu(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> list[PoiEpoch]:
        """An IMU sample of the raw stream: only its time (the attitude is as fresh as it)."""
        self._t_imu_s = t_s
        return []

    def on_rts(self, t_epoch_s: float, t_arrival_s: float, D_m: float, Hz_rad: float,
               V_rad: float, *, epoch_from_arrival: bool = False) -> list[PoiEpoch]:
        """An RTS observation of the raw stream: the board has fused it already."""
        return []

    def on_board_poi(self, ev: BoardPoiEvent) -> list[PoiEpoch]:
        """One board POI: a new epoch when it carries a usable solution, else it only makes
        the attitude unusable (no fix until the board reports a solution again)."""
        p = ev.poi
        self.board_pois += 1
        self.estimator.poi = p
        if p.flags & PoiFlags.RTS_REJECTED:
            self.rts_rejected += 1
        age = p.rts_age_s
        if p.quality < PoiQuality.FLOAT or age is None or not np.isfinite(ev.t_s):
            self._sigma_n_m = None
            return []
        poi = p.poi_n_m
        self._samples.append((ev.t_s, poi))
        while self._samples and self._samples[0][0] < ev.t_s - VELOCITY_WINDOW_S:
            self._samples.popleft()
        self._fit = self._fit_samples()
        v, _ = self._fit
        t_epoch = ev.t_s - age
        roll, pitch, yaw = p.rpy_rad
        R = R_body_to_nav_zyx(roll, pitch, yaw)
        poi_epoch = poi - v * age  # the POI at its RTS epoch (t_us is up to a sample later)
        epoch = PoiEpoch(t_s=t_epoch, t_arrival_s=ev.t_s, poi_n_m=poi_epoch,
                         prism_n_m=poi_epoch - R @ self.geometry.lever_arm_prism_to_poi_b_m,
                         roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw)
        self._epochs.append(epoch)
        while len(self._epochs) > 1 and self._epochs[0].t_s < t_epoch - VELOCITY_WINDOW_S:
            self._epochs.popleft()
        self._sigma_n_m = p.sigma_n_m
        return [epoch]

    def _fit_samples(self) -> tuple[Array, Array]:
        """POI velocity and acceleration at the newest board POI (least squares: a quadratic
        with ≥ 4 POIs, a line with 2–3, zeros with fewer) — the host path's fit."""
        n = len(self._samples)
        zero = np.zeros(3)
        if n < 2:
            return zero, zero
        dt = np.array([t for t, _ in self._samples]) - self._samples[-1][0]
        if np.ptp(dt) <= 0.0:
            return zero, zero
        degree = 2 if n >= 4 else 1
        A = np.vander(dt, degree + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(A, np.array([p for _, p in self._samples]), rcond=None)
        return coef[1], (2.0 * coef[2] if degree == 2 else zero)

    # --- what the runtime asks ---------------------------------------------------------------

    @property
    def last_epoch(self) -> PoiEpoch | None:
        """The newest usable board POI as an epoch (at its RTS epoch), if any."""
        return self._epochs[-1] if self._epochs and self.estimator.ready else None

    @property
    def newest_imu_s(self) -> float:
        """Time of the newest raw IMU sample (−inf before the first)."""
        return self._t_imu_s

    @property
    def fixed(self) -> bool:
        """The board's own grading: FIXED (σ_h ≤ 2 cm on the board's ESKF)."""
        p = self.estimator.poi
        return p is not None and p.quality == PoiQuality.FIXED

    def poi_covariance_n_m2(self) -> Array | None:
        """Diagonal 3×3 covariance (m²) from the board's per-axis σ (the message carries no
        cross terms); None without σ (the board's ACF) or without a usable POI."""
        s = self._sigma_n_m
        if s is None or not self.estimator.ready:
            return None
        return np.diag(np.square(np.asarray(s, dtype=np.float64)))

    def poi_sigma_h_m(self) -> float | None:
        """Horizontal 1-σ of the newest board POI (m), None without σ."""
        s = self._sigma_n_m
        if s is None or not self.estimator.ready:
            return None
        return float(np.hypot(s[0], s[1]))

    def state_at(self, t_s: float) -> PoiState | None:
        """The newest board POI propagated to ``t_s`` with the fitted velocity/acceleration;
        None before the first usable POI or past ``MAX_PROPAGATION_S``."""
        last = self.last_epoch
        if last is None or not self._samples:
            return None
        dt = t_s - last.t_s
        if dt > MAX_PROPAGATION_S:
            return None
        t_poi, poi_b = self._samples[-1]
        v, a = self._fit
        h = t_s - t_poi
        hp = max(h, 0.0)
        poi = poi_b + v * h + 0.5 * a * hp * hp
        R = R_body_to_nav_zyx(last.roll_rad, last.pitch_rad, last.yaw_rad)
        return PoiState(t_s=t_s, poi_n_m=poi,
                        prism_n_m=poi - R @ self.geometry.lever_arm_prism_to_poi_b_m,
                        prism_velocity=lambda: v, poi_velocity_n_m_s=v + a * hp,
                        roll_rad=last.roll_rad, pitch_rad=last.pitch_rad, yaw_rad=last.yaw_rad,
                        t_epoch_s=last.t_s, rts_age_s=dt)

    # --- configuration -----------------------------------------------------------------------

    def set_geometry(self, geometry: FusionGeometry) -> None:
        """New lever arms / Helmert (sent to the board by the runtime): POIs of the old
        settings are dropped; until the board's ACK the source drops its POIs."""
        self.geometry = geometry
        self._samples.clear()
        self._epochs.clear()
        self._sigma_n_m = None
        self._fit = (np.zeros(3), np.zeros(3))

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Refused (the board's filter holds the yaw)."""
        self.estimator.reset_yaw(yaw_rad)
