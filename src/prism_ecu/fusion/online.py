"""Streaming fusion for the live ECU: IMU samples and RTS epochs in arrival order, the POI at
each RTS epoch, and the POI propagated to any output time between epochs.

Same maths as the offline pipeline (``pipeline.py``): attitude slerped at the RTS epoch from a
short buffer of recent estimates, Helmert, rotated lever arm. An RTS epoch newer than the newest
IMU sample waits (bounded) for the IMU sample after it, so the attitude is interpolated, not
extrapolated.

Between epochs (:meth:`OnlineFusion.state_at`) the POI is propagated to the output instant.
With an estimator that carries a velocity state (``eskf``) the propagation starts from the
filter's own POI at its newest IMU sample and moves it with the filter's POI velocity
(``v + R·(ω × L_poi)``) for the few ms past that sample ("filter"); otherwise the rigid body's
velocity and acceleration referred to the POI come from a least-squares quadratic over the
recent epochs, evaluated at the newest one ("fit"). benchmarks/output.py measures both.
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.attitude import AttitudeEstimator, RtsAidedEstimator, attitude_usable
from prism_ecu.fusion.eskf.core import rts_covariance_n
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.poi import lever_arm_prism_to_poi_body_m
from prism_ecu.fusion.polar import polar_to_cartesian
from prism_ecu.fusion.rotation import (
    R_body_to_nav_zyx,
    R_from_quat,
    R_from_rotvec,
    euler_zyx_from_R,
    quat_from_R,
    quat_slerp,
)
from prism_ecu.fusion.timealign import Pairing

Array = NDArray[np.float64]

ATTITUDE_BUFFER_S = 2.0  # how far back an RTS epoch may lie and still be interpolated
RTS_MAX_WAIT_S = 0.2  # an epoch ahead of the IMU is paired with the newest attitude after this
VELOCITY_WINDOW_S = 1.0  # span of RTS epochs for the velocity fit (5 epochs at 5 Hz)
MAX_PROPAGATION_S = 1.0  # never propagate a POI further than this past its epoch
MAX_FILTER_EXTRAPOLATION_S = 0.25  # the filter state is moved at most this past its IMU sample
_T = TypeVar("_T")
Propagation = Literal["auto", "fit", "filter"]


@dataclass(frozen=True)
class FusionGeometry:
    """Everything the POI computation needs besides the sensor data; swapped atomically."""

    lever_arm_imu_to_prism_m: tuple[float, float, float]
    lever_arm_imu_to_poi_m: tuple[float, float, float]
    helmert: Helmert
    pairing: Pairing = "interpolate"

    @property
    def lever_arm_prism_to_poi_b_m(self) -> Array:
        """Body-frame prism → POI lever arm."""
        return lever_arm_prism_to_poi_body_m(self.lever_arm_imu_to_prism_m,
                                             self.lever_arm_imu_to_poi_m)


def _frame_or_arms_changed(a: FusionGeometry, b: FusionGeometry) -> bool:
    """True when the Helmert or a lever arm differs (pairing alone does not count)."""
    ha, hb = a.helmert, b.helmert
    same = np.array_equal  # by value: tuples and lists of the same numbers are the same arm
    return (not same(np.asarray(a.lever_arm_imu_to_prism_m, float),
                     np.asarray(b.lever_arm_imu_to_prism_m, float))
            or not same(np.asarray(a.lever_arm_imu_to_poi_m, float),
                        np.asarray(b.lever_arm_imu_to_poi_m, float))
            or float(ha.scale) != float(hb.scale) or not np.array_equal(ha.R, hb.R)
            or not np.array_equal(ha.t_m, hb.t_m))


@dataclass(frozen=True)
class PoiEpoch:
    """The POI at one RTS measurement epoch (frame N, m and rad)."""

    t_s: float
    t_arrival_s: float
    poi_n_m: Array
    prism_n_m: Array
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class PoiState:
    """The POI propagated to an output time, with the data's ages (s)."""

    t_s: float
    poi_n_m: Array
    prism_n_m: Array
    poi_velocity_n_m_s: Array
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    t_epoch_s: float
    rts_age_s: float
    prism_velocity: Callable[[], Array] = field(repr=False, compare=False)
    """The prism velocity's fit, computed only when asked (no output PGN needs it)."""

    @property
    def velocity_n_m_s(self) -> Array:
        """Prism velocity at the newest epoch (least squares over the recent epochs)."""
        return self.prism_velocity()


class OnlineFusion:
    """The fusion core fed sample by sample; holds no clock (times come with the samples)."""

    def __init__(self, estimator: AttitudeEstimator, geometry: FusionGeometry,
                 propagation: Propagation = "auto") -> None:
        self._aided: RtsAidedEstimator | None = None
        self.estimator = estimator
        self.geometry = geometry
        self.propagation: Propagation = propagation
        self._gyro_rad_s = np.zeros(3)  # newest IMU rate (for the filter's POI velocity)
        self._t_imu_s = -np.inf
        self._last_polar: tuple[float, float, float] | None = None  # newest RTS D, Hz, V
        self._att: deque[tuple[float, Array]] = deque()  # (t_s, quaternion B→N)
        self._t_att_s = -np.inf  # newest IMU sample with a usable attitude (since a reset)
        self._pending: deque[tuple[float, float, Array]] = deque()  # (t_epoch, t_arrival, p_N)
        self._epochs: deque[PoiEpoch] = deque()
        self._fit_key: tuple[int, float, float] | None = None
        self._fit_cache: dict[str, tuple[Array, Array]] = {}
        self.rts_rejected = 0
        # The estimator's newest state (its state(), the filter POI) is read several times per
        # output slot but changes only when a sample or a command reaches the estimator:
        # computed once per change (``_changed`` bumps the version).
        self._version = 0
        self._memo: dict[str, tuple[int, object]] = {}

    def set_geometry(self, geometry: FusionGeometry) -> None:
        """Swap lever arms / Helmert / pairing at once (the ECU's atomic configuration commit).

        Epochs computed with the old geometry are dropped, so no velocity fit or propagation
        ever mixes positions of two different frames or lever arms. An estimator that keeps
        position states in N (``eskf``: ``restart``) searches its heading again with the new
        lever arms when the frame or a lever arm changed, instead of fighting the new data."""
        old = self.geometry
        self.geometry = geometry
        self._changed()
        self._epochs.clear()
        self._fit_key = None
        self._pending.clear()
        restart = getattr(self.estimator, "restart", None)
        if restart is not None and _frame_or_arms_changed(old, geometry):
            restart(geometry.lever_arm_imu_to_prism_m, geometry.lever_arm_imu_to_poi_m)
            self._att.clear()
            self._t_att_s = -np.inf

    def update_heading(self, yaw_rad: float, sigma_rad: float) -> bool:
        """A stated heading with its 1-σ for an estimator that takes one (``eskf``: a prior
        before its filter runs, a Kalman update while it runs); False when it takes none or
        refused the values."""
        update = getattr(self.estimator, "update_heading", None)
        if update is None or not update(yaw_rad, sigma_rad):
            return False
        self._changed()
        return True

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Yaw reset; recent attitude history is dropped so no epoch mixes old and new yaw."""
        self.estimator.reset_yaw(yaw_rad)
        self._changed()
        self._att.clear()
        self._t_att_s = -np.inf

    @property
    def last_epoch(self) -> PoiEpoch | None:
        """The newest POI epoch, if any."""
        return self._epochs[-1] if self._epochs else None

    @property
    def estimator(self) -> AttitudeEstimator:
        """The attitude estimator (assignable: the protocol check is made on assignment, not
        per sample — see attitude_usable)."""
        return self._estimator

    @estimator.setter
    def estimator(self, estimator: AttitudeEstimator) -> None:
        self._estimator = estimator
        self._aided = estimator if isinstance(estimator, RtsAidedEstimator) else None
        self._changed()

    def _changed(self) -> None:
        """The estimator or the geometry changed: memoised reads are computed again."""
        if hasattr(self, "_version"):
            self._version += 1

    def _memoised(self, key: str, compute: Callable[[], _T]) -> _T:
        """``compute()`` once per change of the estimator's state (``_changed``)."""
        got = self._memo.get(key)
        if got is not None and got[0] == self._version:
            return got[1]  # type: ignore[return-value]  # stored by this key's compute
        value = compute()
        self._memo[key] = (self._version, value)
        return value

    def _estimator_state(self) -> tuple[Array, Array] | None:
        """The estimator's newest ``(x, P)`` (read-only here), None without one."""
        get: Callable[[], tuple[Array, Array] | None] | None = getattr(
            self.estimator, "state", None)
        if get is None:
            return None
        return self._memoised("state", get)

    def on_imu(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> list[PoiEpoch]:
        """Feed one IMU sample; returns RTS epochs that this sample made computable."""
        self.estimator.update(t_s, gyro_rad_s, accel_m_s2)
        self._changed()
        self._gyro_rad_s = np.asarray(gyro_rad_s, float)
        self._t_imu_s = t_s
        if not attitude_usable(self.estimator):
            return []
        self._t_att_s = t_s
        if self._aided is None:  # an aided estimator keeps its own attitude history
            q = quat_from_R(R_body_to_nav_zyx(*self.estimator.attitude_rad()))
            self._att.append((t_s, q))
            while self._att and self._att[0][0] < t_s - ATTITUDE_BUFFER_S:
                self._att.popleft()
        return self._drain(t_s)

    def on_rts(self, t_epoch_s: float, t_arrival_s: float, D_m: float, Hz_rad: float,
               V_rad: float, *, epoch_from_arrival: bool = False) -> list[PoiEpoch]:
        """Feed one RTS observation (epoch on the IMU clock); returns epochs now computable.

        An RTS-aided estimator (``eskf``) gets the point first: it updates its delayed history
        and its time offset corrects the epoch; the attitude then comes from its history."""
        if not (np.isfinite(t_epoch_s) and np.isfinite(D_m) and D_m > 0.0):
            self.rts_rejected += 1
            return []
        self._last_polar = (D_m, Hz_rad, V_rad)
        if self._aided is not None:
            self._aided.update_rts(t_epoch_s, t_arrival_s, D_m, Hz_rad, V_rad,
                                   self.geometry.helmert, epoch_from_arrival=epoch_from_arrival)
            t_epoch_s += self._aided.time_offset_s
        self._changed()  # after _last_polar (the POI covariance uses it)
        p_n = self.geometry.helmert.apply(polar_to_cartesian(D_m, Hz_rad, V_rad))
        self._pending.append((t_epoch_s, t_arrival_s, p_n))
        return self._drain(self._t_att_s)

    def _drain(self, t_newest_imu_s: float) -> list[PoiEpoch]:
        done = []
        while self._pending:
            t_ep, t_arr, p_n = self._pending[0]
            wait_over = t_newest_imu_s >= t_ep or t_newest_imu_s - t_arr >= RTS_MAX_WAIT_S
            if not wait_over and self.geometry.pairing == "interpolate":
                break
            self._pending.popleft()
            q = self._attitude_for(t_ep, t_arr)
            if q is None:
                self.rts_rejected += 1
                continue
            R = R_from_quat(q)
            roll, pitch, yaw = (float(v) for v in euler_zyx_from_R(R))
            epoch = PoiEpoch(t_s=t_ep, t_arrival_s=t_arr,
                             poi_n_m=p_n + R @ self.geometry.lever_arm_prism_to_poi_b_m,
                             prism_n_m=p_n, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw)
            self._epochs.append(epoch)
            while self._epochs and self._epochs[0].t_s < t_ep - VELOCITY_WINDOW_S:
                self._epochs.popleft()
            done.append(epoch)
        return done

    def _attitude_for(self, t_epoch_s: float, t_arrival_s: float) -> Array | None:
        if self._aided is not None:
            return (self._aided.attitude_at(t_epoch_s)
                    if attitude_usable(self._aided) else None)
        if not self._att:
            return None
        if self.geometry.pairing == "latest":
            return self._att[-1][1]
        times = [t for t, _ in self._att]
        i = int(np.searchsorted(times, t_epoch_s, side="right")) - 1
        if i < 0:
            return None  # older than the buffer
        if i >= len(times) - 1:
            return self._att[-1][1]  # waited RTS_MAX_WAIT_S: newest attitude
        t0, q0 = self._att[i]
        t1, q1 = self._att[i + 1]
        return quat_slerp(q0, q1, (t_epoch_s - t0) / (t1 - t0))

    def prism_velocity_n_m_s(self) -> Array:
        """Prism velocity at the newest epoch (least squares over the recent epochs)."""
        return self._fit_of("prism")[0]

    def _prism_velocity_of(self, epochs: tuple[PoiEpoch, ...]) -> Callable[[], Array]:
        """The prism velocity of these epochs, fitted when first asked."""
        @functools.cache
        def fit() -> Array:
            return self._fit([ep.prism_n_m for ep in epochs], epochs)[0]
        return fit

    def poi_velocity_n_m_s(self) -> Array:
        """POI velocity at the newest epoch: the COG/SOG of the POI."""
        return self._fit_of("poi")[0]

    def _fit_of(self, which: Literal["prism", "poi"]) -> tuple[Array, Array]:
        """:meth:`_fit` of the prism or POI track, computed once per set of epochs (the fit
        changes only when an epoch comes or goes; outputs ask for it many times in between)."""
        e = self._epochs
        key = (len(e), e[0].t_s, e[-1].t_s) if e else (0, 0.0, 0.0)
        if self._fit_key != key:
            self._fit_key = key
            self._fit_cache.clear()
        got = self._fit_cache.get(which)
        if got is None:
            got = self._fit([ep.prism_n_m if which == "prism" else ep.poi_n_m for ep in e])
            self._fit_cache[which] = got
        return got

    def _fit(self, points: list[Array],
             epochs: Sequence[PoiEpoch] | None = None) -> tuple[Array, Array]:
        """Velocity and acceleration at the newest of ``epochs`` (default: the recent epochs),
        ``points`` being theirs: a quadratic with ≥ 4 epochs, a line with 2–3, zeros with
        fewer."""
        e = self._epochs if epochs is None else epochs
        n = len(points)
        zero = np.zeros(3)
        if n < 2:
            return zero, zero
        dt = np.array([ep.t_s for ep in e]) - e[-1].t_s
        if np.ptp(dt) <= 0.0:
            return zero, zero
        degree = 2 if n >= 4 else 1
        A = np.vander(dt, degree + 1, increasing=True)  # columns 1, dt, dt²
        coef, *_ = np.linalg.lstsq(A, np.array(points), rcond=None)
        accel = 2.0 * coef[2] if degree == 2 else zero
        return coef[1], accel

    def filter_state(self) -> tuple[float, Array, Array, Array] | None:
        """``(t, POI, POI velocity, 6×6 covariance of (δθ, δp))`` of the estimator's own state
        at its newest IMU sample, or None for estimators without a position/velocity state."""
        return self._memoised("filter_state", self._filter_state)

    def _filter_state(self) -> tuple[float, Array, Array, Array] | None:
        if not hasattr(self.estimator, "state") or not attitude_usable(self.estimator):
            return None
        got = self._estimator_state()
        if got is None:
            return None
        x, P = got
        R = R_from_quat(x[0:4])
        lever_n = R @ np.asarray(self.geometry.lever_arm_imu_to_poi_m, float)
        poi = x[4:7] + lever_n
        omega_b = self._gyro_rad_s - x[10:13]  # bias-corrected body rate
        v_poi = x[7:10] + R @ np.cross(omega_b, self.geometry.lever_arm_imu_to_poi_m)
        return self._t_imu_s, poi, v_poi, P[0:6, 0:6].copy()

    def poi_covariance_n_m2(self, lever_arm_prism_to_poi_b_m: Array | None = None,
                            ) -> Array | None:
        """3×3 N-frame covariance (m²) of the newest epoch's POI (prism from the RTS plus the
        rotated prism → POI lever, what 129029 carries): the RTS noise model of the estimator
        propagated to N, plus the attitude covariance through the lever,
        δPOI = −[R·L]× δθ. None for estimators without a covariance (``acf``).
        ``lever_arm_prism_to_poi_b_m``: another POI's lever (default: the geometry's)."""
        noise = getattr(getattr(self.estimator, "options", None), "rts_noise", None)
        got = self._estimator_state() if attitude_usable(self.estimator) else None
        if got is None or noise is None or self._last_polar is None:
            return None
        x, P = got
        D, Hz, V = self._last_polar
        h = self.geometry.helmert
        C = rts_covariance_n(D, Hz, V, h.scale, h.R, noise.distance_sigma(D),
                             noise.angle_sigma_rad)
        lever_b = (self.geometry.lever_arm_prism_to_poi_b_m
                   if lever_arm_prism_to_poi_b_m is None else lever_arm_prism_to_poi_b_m)
        lever_n = R_from_quat(x[0:4]) @ lever_b
        lx, ly, lz = (float(v) for v in lever_n)
        S = np.array([[0.0, -lz, ly], [lz, 0.0, -lx], [-ly, lx, 0.0]])
        cov: Array = np.asarray(C, float) + S @ P[0:3, 0:3] @ S.T
        return cov

    def poi_sigma_h_m(self, lever_arm_prism_to_poi_b_m: Array | None = None) -> float | None:
        """Horizontal 1-σ (m, √(σ_E² + σ_N²)) of the newest epoch's POI
        (:meth:`poi_covariance_n_m2`, same ``lever_arm_prism_to_poi_b_m``); None without a
        covariance."""
        cov = self.poi_covariance_n_m2(lever_arm_prism_to_poi_b_m)
        if cov is None:
            return None
        return float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))

    @property
    def newest_imu_s(self) -> float:
        """Time of the newest IMU sample taken (−inf before the first)."""
        return self._t_imu_s

    def _body_rate_rad_s(self) -> Array:
        """The newest IMU rate, less the estimator's gyro bias where it has one (eskf)."""
        got = self._estimator_state()
        return self._gyro_rad_s - (got[0][10:13] if got is not None else 0.0)

    def uses_filter_propagation(self) -> bool:
        """True when :meth:`state_at` propagates from the estimator's own velocity state."""
        if self.propagation == "fit":
            return False
        return hasattr(self.estimator, "state")

    def state_at(self, t_s: float) -> PoiState | None:
        """The POI propagated to ``t_s`` with its velocity and acceleration; the prism placed
        from it with the current attitude. None before the first epoch or past
        ``MAX_PROPAGATION_S``."""
        last = self.last_epoch
        if last is None or not attitude_usable(self.estimator):
            return None
        dt = t_s - last.t_s
        if dt > MAX_PROPAGATION_S:
            return None
        h = max(dt, 0.0)
        fs = self.filter_state() if self.uses_filter_propagation() else None
        if fs is not None and abs(t_s - fs[0]) <= MAX_FILTER_EXTRAPOLATION_S:
            t_f, poi_f, v_f, _ = fs
            poi = poi_f + v_f * (t_s - t_f)
            v_out = v_f
        else:
            v_poi, a_poi = self._fit_of("poi")
            poi = last.poi_n_m + v_poi * h + 0.5 * a_poi * h * h
            v_out = v_poi + a_poi * h
        roll, pitch, yaw = self.estimator.attitude_rad()
        R = R_body_to_nav_zyx(roll, pitch, yaw)
        dt_imu = t_s - self._t_imu_s
        if 0.0 < dt_imu <= MAX_FILTER_EXTRAPOLATION_S:  # turn on to the output instant
            R = R @ R_from_rotvec(self._body_rate_rad_s() * dt_imu)
            roll, pitch, yaw = (float(v) for v in euler_zyx_from_R(R))
        prism = poi - R @ self.geometry.lever_arm_prism_to_poi_b_m
        return PoiState(t_s=t_s, poi_n_m=poi, prism_n_m=prism,
                        prism_velocity=self._prism_velocity_of(tuple(self._epochs)),
                        poi_velocity_n_m_s=v_out, roll_rad=roll,
                        pitch_rad=pitch, yaw_rad=yaw, t_epoch_s=last.t_s, rts_age_s=dt)
