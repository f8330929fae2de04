"""The ``eskf`` estimator: quaternion strapdown + error-state Kalman filter fusing the IMU with
RTS prism positions through the lever arm, with scenario constraints (pole / vehicle / free),
automatic initial heading, online RTS time-offset estimation and a validity flag.

Same code live and offline, fed in arrival order: IMU samples through ``update`` (the
:class:`~prism_ecu.fusion.attitude.AttitudeEstimator` protocol), RTS observations through
``update_rts`` when they arrive, 20–50 ms after their epoch. Delayed measurements: the filter
keeps the last ``history_s`` of nominal states, covariances and raw IMU samples; an RTS update is
applied at the stored sample nearest its (time-offset corrected) epoch and the states after it
are re-propagated from the stored IMU samples: the result equals on-time processing.
``prism_ecu.fusion.eskf.run.run_eskf`` is the offline driver (it feeds recorded streams in
arrival order).
Equations, tuning and reasons: docs/eskf.md.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.acf import (
    SAMPLE_NAN,
    SAMPLE_OK,
    SAMPLE_SATURATED,
    SAMPLE_TIME_BACKWARDS,
    SAMPLE_TIME_JUMP,
    GyroBiasCalibrator,
    accel_tilt_rad,
    check_imu_sample,
)
from prism_ecu.fusion.eskf.core import (
    BG_,
    C_,
    MU_,
    NX,
    P_,
    PP,
    Q_,
    TAU_,
    V_,
    ErrorLayout,
    cross3,
    kalman_update,
    mount_jr,
    mount_matrix,
    nhc_model,
    output_quat,
    pole_model,
    propagate,
    quat_times_exp,
    rot_of_quat,
    rts_covariance_n,
    rts_model,
    skew3,
)
from prism_ecu.fusion.eskf.heading_init import HeadingInitialiser, HeadingSolution
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.polar import polar_to_cartesian
from prism_ecu.fusion.rotation import (
    R_body_to_nav_zyx,
    euler_zyx_from_R,
    quat_from_R,
    quat_slerp,
    rot_z,
)

Array = NDArray[np.float64]


@dataclass(eq=False)
class RtsRecord:
    """One RTS observation as the filter used it (N frame), and what became of it."""

    index: int
    t_given_s: float
    t_arrival_s: float
    z_n_m: Array
    cov_n_m2: Array
    nis: float = math.nan
    accepted: bool = False
    used_for_heading: bool = False
    epoch_from_arrival: bool = False  # arrival − latency: ``epoch_jitter_s`` applies
    reset: bool = False  # a forced pull (vehicle): position variance reset before the update


@dataclass(eq=False)
class Slot:
    """One IMU sample in the history: raw sample, nominal state and covariance after it."""

    k: int
    t_s: float
    gyro: Array
    accel: Array
    x: Array
    P: Array
    rts: list[RtsRecord] = field(default_factory=list)
    suspect: bool = False
    """In a run of RTS rejections (any with ``pole_reseed`` in pole mode, else from
    ``max_consecutive_rejections`` on) or after a forced pull in vehicle mode: not valid."""


RESEED_TILT_FACTOR = 10.0
"""After a ``pole_reseed`` the filter starts with this × the initial tilt σ."""
RESEED_WAIT_SPANS = 5.0
"""``pole_reseed``: rejections too large for the attitude are not forced in while the tip may
be being carried, for up to this many ``rejection_span_s`` (a 5 m walk and setting the pole
down take ≈ 7 s); then, not seen set down anywhere, the filter is pulled back as without it."""
FORCED_PULL_MIN_VAR_M2 = 1e-4
"""Vehicle mode, a forced pull: the position variance is reset to the innovation's square, at
least this (10 mm σ), before the update: a pulled filter is lost in position, and without the
reset the update spread metres of innovation into the attitude and biases (after a wrong prism
tracked 3 s the filter never found its way back; docs/eskf.md, Validity flag)."""


class ErrorStateKalmanFilter:
    """IMU/RTS error-state Kalman filter (module docstring); an ``AttitudeEstimator``.

    Phases: gyro-bias calibration (the paper's, shared with ``acf``) → closed-form heading from
    the first motion (:mod:`heading_init`) → filtering. ``ready`` is True only once heading,
    tilt and biases have converged (:class:`~prism_ecu.fusion.eskf.options.ValidityThresholds`).
    """

    def __init__(self, lever_arm_imu_to_prism_m: tuple[float, float, float] | Array,
                 lever_arm_imu_to_poi_m: tuple[float, float, float] | Array,
                 options: EskfOptions | None = None) -> None:
        """Lever arms in the body frame (m); see docs/frames.md."""
        self.options = options or EskfOptions()
        self.L_prism = np.asarray(lever_arm_imu_to_prism_m, float).reshape(3)
        self.L_poi = np.asarray(lever_arm_imu_to_poi_m, float).reshape(3)
        self.layout = ErrorLayout(pole=self.options.mode == "pole",
                                  time_offset=self.options.estimate_time_offset,
                                  mount=(self.options.estimate_mount_misalignment
                                         and (self.options.mode == "pole"
                                              or (self.options.mode == "vehicle"
                                                  and self.options.vehicle_mount_states))))
        rpy, tilt = self.options.vehicle_mount_rpy_rad, self.options.vehicle_gyro_tilt_rad
        self._R_mount_cfg: Array | None = None
        """The configured mount ``R_mount`` (configured → IMU axes), None when zero."""
        self._R_gyro_cfg: Array | None = None
        """``R_mount·Ry(pitch)·Rx(roll)`` of the gyro triad (``vehicle_gyro_tilt_rad``)."""
        if any(rpy) or any(tilt):
            self._R_mount_cfg = R_body_to_nav_zyx(*rpy)
            self._R_gyro_cfg = self._R_mount_cfg @ R_body_to_nav_zyx(tilt[0], tilt[1], 0.0)
        self.calibrator = GyroBiasCalibrator(self.options.calibration)
        self.heading: HeadingSolution | None = None
        self.on_final: Callable[[Slot], None] | None = None
        """Called with every sample leaving the history (its state is then final)."""
        self.counters = {"rts_accepted": 0, "rts_rejected_nis": 0, "rts_too_old": 0,
                         "rts_for_heading": 0, "rts_ignored": 0, "imu_nonfinite": 0,
                         "imu_time_backwards": 0, "imu_time_jump": 0, "imu_saturated": 0,
                         "pole_reseeds": 0}
        self.last_status = SAMPLE_OK
        """What became of the last IMU sample (``prism_ecu.fusion.acf.SAMPLE_STATUSES``)."""
        self._init: HeadingInitialiser | None = None
        self._init_k: deque[int] = deque()  # sample index of each of _init.samples
        self._t_last: float | None = None
        self._slots: deque[Slot] = deque()
        self._k = -1
        self._t_start = math.nan
        self._rejections = 0
        self._first_rejection_t_s = 0.0
        self._last_rejection_t_s = 0.0
        self._tip_y = np.zeros(3)  # pole_reseed: first innovation of the coherent rejections
        self._tip_t_s = 0.0        # … its measurement time
        self._tip_n = 0            # … and how many rejections agree with it (0: none)
        self._tip_z = np.zeros(3)  # … the RTS point of that first one
        self._tip_motion_m = 0.0   # … and how far the later agreeing points are from it
        self._gap_since_accept = False  # an IMU gap since the last RTS update within the gate
        self._moving = False  # pole_reseed: the last rejection was too large for the attitude
        self._reseeded = False  # the next start follows a pole_reseed
        self._suspect = False  # new samples not valid (``Slot.suspect``)
        self._last_y = np.zeros(3)
        self._n_rts = 0
        self._mount_kept: tuple[Array, Array] | None = None
        """μ and its 3×3 covariance carried over a ``restart`` (a property of the hardware)."""
        self._heading_prior: tuple[float, float] | None = None
        """``(yaw, σ)`` given before the filter runs; it starts the filter at the next RTS epoch."""

    # --- AttitudeEstimator protocol -----------------------------------------------------------

    @property
    def initialised(self) -> bool:
        """True once the heading is found and the filter runs (the output may not be valid)."""
        return bool(self._slots)

    @property
    def ready(self) -> bool:
        """True once heading, biases and the attitude part of the POI σ have converged."""
        return bool(self._slots) and self.slot_valid(self._slots[-1])

    def update(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> None:
        """Consume one IMU sample (body frame, rad/s and m/s²) taken at ``t_s``.

        Bad samples (NaN/inf, an axis at full scale, time not after the last accepted sample)
        are refused and counted, the state untouched (``last_status`` says which). A gap above
        ``limits.max_dt_s`` is counted and not integrated: during the heading search the
        calibration restarts; while filtering the history is finalised and the new sample
        re-anchors with the last state, the settle timer restarting (invalid for settle_s)."""
        g = np.asarray(gyro_rad_s, float)
        a = np.asarray(accel_m_s2, float)
        self._k += 1
        status = check_imu_sample(float(t_s), g, a, self._t_last, self.options.limits)
        self.last_status = status
        if status != SAMPLE_OK and status != SAMPLE_TIME_JUMP:
            key = {SAMPLE_NAN: "imu_nonfinite", SAMPLE_SATURATED: "imu_saturated",
                   SAMPLE_TIME_BACKWARDS: "imu_time_backwards"}[status]
            self.counters[key] += 1
            return
        if self._R_mount_cfg is not None:  # the configured mount: into the configured axes
            assert self._R_gyro_cfg is not None
            g, a = self._R_gyro_cfg @ g, self._R_mount_cfg @ a
        jump = status == SAMPLE_TIME_JUMP
        self._t_last = float(t_s)
        if jump:
            self.counters["imu_time_jump"] += 1
            self._gap_since_accept = True
            if self._init is not None and not self._slots:
                self.calibrator.restart("IMU time jump during the heading search")
                self._init = None
        if not self.calibrator.done:
            if self.calibrator.update(g, a):
                roll, pitch = accel_tilt_rad(self.calibrator.mean_accel_m_s2)
                self._init = HeadingInitialiser(
                    self.layout.pole, self.L_prism, self.L_poi, roll, pitch,
                    self.calibrator.gyro_bias_rad_s, self.options.gravity_m_s2,
                    self.options.heading_init)
                self._init_k.clear()
                self._init_update(t_s, g, a)
            return
        if not self._slots:
            self._init_update(t_s, g, a)
            return
        prev = self._slots[-1]
        if jump:
            x, P = prev.x.copy(), prev.P.copy()
            while self._slots:
                self._finalise(self._slots.popleft())
            self._t_start = t_s
        else:
            x, P = propagate(prev.x, prev.P, prev.gyro, prev.accel, g, a, t_s - prev.t_s,
                             self.options.process, self.layout, self.options.gravity_m_s2)
        slot = Slot(self._k, t_s, g, a, x, P, suspect=self._suspect)
        self._constrain(slot)
        self._slots.append(slot)
        while len(self._slots) > 1 and self._slots[0].t_s < t_s - self.options.history_s:
            self._finalise(self._slots.popleft())

    def _init_update(self, t_s: float, g: Array, a: Array) -> None:
        """Feed the heading search, remembering each kept sample's index (refused samples
        leave gaps in the indices)."""
        assert self._init is not None
        self._init.update(t_s, g, a)
        self._init_k.append(self._k)
        while len(self._init_k) > len(self._init.samples):
            self._init_k.popleft()

    def attitude_rad(self) -> tuple[float, float, float]:
        """Current ``(roll, pitch, yaw)`` in rad (ZYX, B→N); NaN before initialisation."""
        if not self._slots:
            return (math.nan, math.nan, math.nan)
        r, p, y = euler_zyx_from_R(rot_of_quat(output_quat(self._slots[-1].x, self.layout)))
        return float(r), float(p), float(y)

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Operator override: heading set to ``yaw_rad`` (tilt kept), its σ back to the initial
        floor, history dropped. The filter estimates heading itself; RTS updates pull it back."""
        if not self._slots or not math.isfinite(yaw_rad):
            return
        last = self._slots[-1]
        while len(self._slots) > 1:
            self._finalise(self._slots.popleft())
        R_out = rot_of_quat(output_quat(last.x, self.layout))  # the configured axes' yaw
        dpsi = yaw_rad - math.atan2(R_out[1, 0], R_out[0, 0])
        last.x[Q_] = quat_from_R(rot_z(dpsi) @ rot_of_quat(last.x[Q_]))
        last.P[2, :] = 0.0
        last.P[:, 2] = 0.0
        last.P[2, 2] = self.options.initial.heading_floor_rad ** 2
        self._t_start = last.t_s

    def update_heading(self, yaw_rad: float, sigma_rad: float) -> bool:
        """A heading observation: yaw (ZYX, rad) of the configured body axes with its 1-σ, e.g.
        the operator's yaw reset or a stored heading. Before the filter runs (calibrating, or the
        heading search at rest) it is kept as a prior and the next RTS epoch of the search
        starts the filter with it, motion or not (its σ floored as the closed-form one's:
        ``InitialUncertainty.heading_floor_rad``). While the filter runs, a Kalman update at
        the newest sample (older samples finalised first, as ``reset_yaw``: an RTS epoch before
        it is then too old). False, nothing changed, for a non-finite yaw or σ ≤ 0."""
        if not (math.isfinite(yaw_rad) and math.isfinite(sigma_rad) and sigma_rad > 0.0):
            return False
        if not self._slots:
            self._heading_prior = (float(yaw_rad), float(sigma_rad))
            return True
        while len(self._slots) > 1:
            self._finalise(self._slots.popleft())
        s = self._slots[-1]
        lay = self.layout
        R = rot_of_quat(output_quat(s.x, lay))
        c2 = R[0, 0] ** 2 + R[1, 0] ** 2
        d = yaw_rad - math.atan2(R[1, 0], R[0, 0])
        y = np.array([math.atan2(math.sin(d), math.cos(d))])
        # ψ = atan2(R10, R00) of R_out = Exp(δθ_out)·R̂_out:
        # ∂ψ/∂δθ_out = (−R20·R00/c², −R20·R10/c², 1)
        h = np.array([-R[2, 0] * R[0, 0] / c2, -R[2, 0] * R[1, 0] / c2, 1.0])
        H = np.zeros((1, lay.n))
        H[0, 0:3] = h
        if lay.mount:  # δθ_out = δθ − R_imu·J_r·δμ
            H[0, lay.mu] = -h @ (rot_of_quat(s.x[Q_]) @ mount_jr(s.x))
        s.x, s.P, _, _ = kalman_update(s.x, s.P, y, H, np.array([[sigma_rad ** 2]]), lay)
        return True

    def _prior_solution(self, rec: RtsRecord) -> HeadingSolution:
        """The stated heading as the heading search's solution for a start at ``rec``: ψ₀
        turns the zero-yaw attitude of the sample ``_start`` starts at onto the stated yaw."""
        assert self._init is not None and self._heading_prior is not None
        yaw, sigma = self._heading_prior
        self._heading_prior = None
        samples = self._init.samples
        i = min(range(len(samples)), key=lambda j: abs(samples[j][0] - rec.t_given_s))
        x = np.zeros(NX)
        x[Q_] = samples[i][3]
        if self._mount_kept is not None:
            x[MU_] = self._mount_kept[0]
        R = rot_of_quat(output_quat(x, self.layout))
        psi = yaw - math.atan2(R[1, 0], R[0, 0])
        psi = math.atan2(math.sin(psi), math.cos(psi))
        offset = rec.z_n_m - rot_z(psi) @ rot_of_quat(samples[i][3]) @ self._init.L_pp
        # _start inflates a closed-form σ by heading_factor; a stated σ is taken as it is
        return HeadingSolution(psi, sigma / self.options.initial.heading_factor, offset, 0, 0.0)

    def restart(self, lever_arm_imu_to_prism_m: Array, lever_arm_imu_to_poi_m: Array) -> None:
        """Configuration change (lever arms, Helmert): drop the filter state (history
        finalised) and search the heading again, with the new lever arms, from the current
        tilt and gyro bias. The idle calibration is kept, so no new still period is needed;
        the fix returns once the heading is found again (heading-convergence time)."""
        L_prism = np.asarray(lever_arm_imu_to_prism_m, float).reshape(3)
        L_poi = np.asarray(lever_arm_imu_to_poi_m, float).reshape(3)
        if not (np.all(np.isfinite(L_prism)) and np.all(np.isfinite(L_poi))):
            raise ValueError("restart: lever arms must be finite")
        self.L_prism, self.L_poi = L_prism, L_poi
        self._rejections = 0
        self._tip_n = 0
        self._moving = False
        self._suspect = False
        self._reseeded = False
        if self._init is None:  # still calibrating: the search will use the new lever arms
            return
        if self._slots:
            q, bias = self._slots[-1].x[Q_].copy(), self._slots[-1].x[BG_].copy()
            if self.layout.mount:
                mu = self.layout.mu
                self._mount_kept = (self._slots[-1].x[MU_].copy(),
                                    self._slots[-1].P[mu, mu].copy())
            while self._slots:
                self._finalise(self._slots.popleft())
        else:
            q, bias = np.asarray(self._init.q, float).copy(), self._init.bias.copy()
        R = rot_of_quat(q)
        roll = math.atan2(R[2, 1], R[2, 2])
        pitch = math.atan2(-R[2, 0], math.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2))
        self._init = HeadingInitialiser(self.layout.pole, self.L_prism, self.L_poi, roll, pitch,
                                        bias, self.options.gravity_m_s2,
                                        self.options.heading_init)
        self._init_k.clear()

    def diagnostics(self) -> dict[str, float]:
        """σ's, time offset and validity at the newest sample (empty before the start)."""
        return self.slot_diagnostics(self._slots[-1]) if self._slots else {}

    # --- RTS ----------------------------------------------------------------------------------

    def update_rts(self, t_epoch_s: float, t_arrival_s: float, D_m: float, Hz_rad: float,
                   V_rad: float, helmert: Helmert, *, epoch_from_arrival: bool = False) -> bool:
        """Feed one RTS observation when it arrives; returns True if it was used.

        ``t_epoch_s`` is the caller's epoch on the IMU clock (recorded, or arrival − configured
        latency: then ``epoch_from_arrival``, and the update models ``epoch_jitter_s``); the
        estimated time offset τ corrects it. ``helmert`` maps RTS → N.
        """
        index = self._n_rts
        self._n_rts += 1
        if not (math.isfinite(t_epoch_s) and math.isfinite(D_m) and D_m > 0.0
                and math.isfinite(Hz_rad) and math.isfinite(V_rad)):
            self.counters["rts_ignored"] += 1
            return False
        z = helmert.apply(polar_to_cartesian(D_m, Hz_rad, V_rad))
        noise = self.options.rts_noise
        cov = rts_covariance_n(D_m, Hz_rad, V_rad, helmert.scale, helmert.R,
                               noise.distance_sigma(D_m), noise.angle_sigma_rad)
        rec = RtsRecord(index, float(t_epoch_s), float(t_arrival_s), z, cov,
                        epoch_from_arrival=bool(epoch_from_arrival))
        if self._init is None:
            self.counters["rts_ignored"] += 1
            return False
        if not self._slots:
            if self._heading_prior is not None:  # a stated heading: no motion needed
                self._start(self._prior_solution(rec), rec)
                return True
            self._init.add_rts(rec.t_given_s, z)
            rec.used_for_heading = True
            self.counters["rts_for_heading"] += 1
            sol = self._init.solution()
            if sol is not None:
                self._start(sol, rec)
            return True
        return self._apply_delayed(rec)

    def _start(self, sol: HeadingSolution, rec: RtsRecord) -> None:
        """Start filtering with the closed-form heading at the stored sample nearest the epoch
        of ``rec`` (the RTS point that completed it), then catch up to the newest sample.

        Starting at that epoch, not at the arrival, makes the run independent of the latency.
        Off the pole the position comes from ``rec`` (mm) rather than from the double
        integration (cm after a few seconds); the velocity from the integration."""
        assert self._init is not None
        init = self._init
        samples = list(init.samples)
        times = [s[0] for s in samples]
        i = min(range(len(times)), key=lambda j: abs(times[j] - rec.t_given_s))
        t, g, a, q_tilde, v_tilde = samples[i]
        R = rot_z(sol.psi_rad) @ rot_of_quat(q_tilde)
        x = np.zeros(NX)
        x[Q_] = quat_from_R(R)
        x[BG_] = init.bias
        if self.layout.pole:
            x[C_] = sol.offset_n_m
            x[P_] = sol.offset_n_m - R @ self.L_poi
            x[V_] = -R @ cross3(g - init.bias, self.L_poi)
        else:
            x[V_] = rot_z(sol.psi_rad) @ v_tilde
            x[P_] = rec.z_n_m - R @ self.L_prism + (t - rec.t_given_s) * x[V_]
        P0 = np.diag(self.options.initial.variances(self.layout, sol.sigma_rad))
        if self._reseeded:  # the tilt carried from a walk to the new point is rougher
            P0[0:2, 0:2] *= RESEED_TILT_FACTOR ** 2
            self._reseeded = False
        if self._mount_kept is not None:  # after a restart: the mount is the same hardware
            x[MU_] = self._mount_kept[0]
            P0[self.layout.mu, self.layout.mu] = self._mount_kept[1]
        self.heading = sol
        self._t_start = t
        ks = list(self._init_k)
        self._slots.append(Slot(ks[i], t, g, a, x, P0.copy()))
        for j in range(i + 1, len(samples)):
            t, g, a = samples[j][:3]
            self._slots.append(Slot(ks[j], t, g, a, x, P0.copy()))
        self._repropagate(0)

    def _apply_delayed(self, rec: RtsRecord) -> bool:
        slots = self._slots
        tau = float(slots[-1].x[TAU_])
        t_meas = rec.t_given_s + tau
        times = [s.t_s for s in slots]
        i = bisect.bisect_left(times, t_meas)
        if i > 0 and (i == len(times) or t_meas - times[i - 1] < times[i] - t_meas):
            i -= 1
        half_step = 0.5 * (times[1] - times[0]) if len(times) > 1 else 0.01
        if t_meas < times[0] - half_step:
            self.counters["rts_too_old"] += 1
            return False
        o = self.options
        span_s = t_meas - self._first_rejection_t_s
        forced = (self._rejections >= o.max_consecutive_rejections and span_s >= o.rejection_span_s
                  and not self._rts_gap(t_meas))
        if forced and self._moving:  # pole_reseed: a new point, or still carried: not pulled
            if self._tip_moved(t_meas):
                self.counters["rts_rejected_nis"] += 1
                self.counters["pole_reseeds"] += 1
                self.restart(self.L_prism, self.L_poi)
                self._reseeded = True
                return False
            forced = span_s >= RESEED_WAIT_SPANS * o.rejection_span_s  # lost: pull it back
        gate = None if forced else o.gate_nis
        if forced and not self.layout.pole:  # the filter is lost: move its position, not
            rec.reset = True  # its attitude and biases (docs/eskf.md, Validity flag)
        if not self._rts_update(slots[i], rec, gate):
            if self._rejections == 0 or self._rts_gap(t_meas):
                self._first_rejection_t_s = t_meas  # an RTS gap: the span counts from here
            self._last_rejection_t_s = t_meas
            self._rejections += 1
            self.counters["rts_rejected_nis"] += 1
            self._track_tip(t_meas, rec.z_n_m)
            self._mark_not_valid(i)
            return False
        self._rejections = 0
        self._tip_n = 0
        self._moving = False
        if not forced or self.layout.pole:  # a forced pull (vehicle) stays not valid until an
            self._suspect = False  # update passes the gate: pulled metres, its σ did not grow
        if not forced:  # back within the gate: converged back after a gap, if there was one
            self._gap_since_accept = False
        self.counters["rts_accepted"] += 1
        slots[i].rts.append(rec)
        self._repropagate(i)
        return True

    def _rts_gap(self, t_meas: float) -> bool:
        """More than half of ``rejection_span_s`` since the last rejection: the run's span
        counts again (a span of 0, forcing after the count alone, has no gaps)."""
        span = self.options.rejection_span_s
        return span > 0.0 and t_meas - self._last_rejection_t_s > 0.5 * span

    def _track_tip(self, t_meas: float, z_n_m: Array) -> None:
        """After a rejection: does its innovation agree (within
        ``pole_reseed_tolerance_m``) with the first of the coherent run? If not, that run
        starts again from this one.

        A tip set down elsewhere displaces every RTS point from the prediction by the same
        vector, however the rod turns; a wrong attitude (a crooked or inconsistent filter)
        or a wrong prism standing still while the rod turns give innovations that change
        with the rod's attitude, unless the rod stands still: so the RTS points of the
        agreeing rejections must also have moved (``_tip_motion_m``). An innovation of 3
        tolerances or more (a tilt error of 17° on a 1 m rod), no IMU gap since the last
        update within the gate: the tip may be moving (``_moving``: not forced in)."""
        o = self.options
        y = self._last_y
        tol = o.pole_reseed_tolerance_m
        if self._tip_n == 0 or float(np.linalg.norm(y - self._tip_y)) > tol:
            self._tip_y = y.copy()
            self._tip_t_s = t_meas
            self._tip_n = 1
            self._tip_z = z_n_m.copy()
            self._tip_motion_m = 0.0
        else:
            self._tip_n += 1
            self._tip_motion_m = max(self._tip_motion_m,
                                     float(np.linalg.norm(z_n_m - self._tip_z)))
        self._moving = (o.pole_reseed and self.layout.pole and not self._gap_since_accept
                        and float(np.linalg.norm(y)) >= 3.0 * tol)

    def _mark_not_valid(self, i: int) -> None:
        """After a rejection at slot ``i``: with ``pole_reseed`` in pole mode any rejection,
        in every mode a run the gate may be suspended for (``max_consecutive_rejections``),
        makes the samples from its epoch on not valid (``Slot.suspect``) until one is
        accepted: the RTS point and the filter disagree there."""
        o = self.options
        if (o.pole_reseed and self.layout.pole) or self._rejections >= o.max_consecutive_rejections:
            self._suspect = True
            for j in range(i, len(self._slots)):
                self._slots[j].suspect = True

    def _tip_moved(self, t_meas: float) -> bool:
        """The rejections say the tip was set down elsewhere: at least 3 of them, spanning
        half of ``rejection_span_s``, agree on one displacement of at least 3 tolerances
        (more than a tilt error can explain on the rod) while their RTS points moved by a
        tolerance or more (not a wrong prism standing still), and no IMU gap since the last update
        within the gate (a gap converges back through forced updates: the tilt propagated
        across it is stale, a search from it would start wrong)."""
        o = self.options
        return (not self._gap_since_accept and self._tip_n >= 3
                and t_meas - self._tip_t_s >= 0.5 * o.rejection_span_s
                and self._tip_motion_m >= o.pole_reseed_tolerance_m
                and float(np.linalg.norm(self._tip_y)) >= 3.0 * o.pole_reseed_tolerance_m)

    def lever_imu(self, x: Array, L: Array) -> Array:
        """A configured lever arm in the IMU's own axes, ``Exp(μ)ᵀ·L`` (``L`` without μ)."""
        if not self.layout.mount:
            return L
        out: Array = mount_matrix(x).T @ L
        return out

    def _rts_update(self, slot: Slot, rec: RtsRecord, gate: float | None) -> bool:
        x = slot.x
        dt_extra = rec.t_given_s + float(x[TAU_]) - slot.t_s
        h, H, v_p = rts_model(x, slot.gyro - x[BG_], self.lever_imu(x, self.L_prism), dt_extra,
                              self.layout)
        cov = rec.cov_n_m2
        if rec.epoch_from_arrival and self.options.epoch_jitter_s > 0.0:
            cov = cov + self.options.epoch_jitter_s ** 2 * np.outer(v_p, v_p)
        self._last_y = rec.z_n_m - h
        P = slot.P
        if rec.reset:  # position uncorrelated, its variance the innovation's square: the
            P = P.copy()  # pull lands on the RTS point and leaves attitude, velocity, biases
            y2 = max(float(self._last_y @ self._last_y), FORCED_PULL_MIN_VAR_M2)
            P[PP, :] = 0.0
            P[:, PP] = 0.0
            P[PP, PP] = np.eye(3) * y2
        xn, Pn, nis, ok = kalman_update(x, P, self._last_y, H, cov, self.layout, gate)
        rec.nis = nis
        rec.accepted = ok
        slot.x, slot.P = xn, Pn
        return ok

    def _repropagate(self, i: int) -> None:
        slots = self._slots
        o = self.options
        for j in range(i + 1, len(slots)):
            prev, s = slots[j - 1], slots[j]
            s.x, s.P = propagate(prev.x, prev.P, prev.gyro, prev.accel, s.gyro, s.accel,
                                 s.t_s - prev.t_s, o.process, self.layout, o.gravity_m_s2)
            self._constrain(s)
            for rec in s.rts:
                self._rts_update(s, rec, None)

    def _constrain(self, s: Slot) -> None:
        c = self.options.constraints
        mode = self.options.mode
        if mode == "free" or s.k % c.interval_samples:
            return
        w = s.gyro - s.x[BG_]
        L = self.lever_imu(s.x, self.L_poi)
        if mode == "pole":
            h, H = pole_model(s.x, w, L, self.layout)
            Rm = np.diag([c.pole_position_m ** 2] * 3 + [c.pole_velocity_m_s ** 2] * 3)
        else:
            h, H = nhc_model(s.x, w, L, self.layout)
            Rm = np.diag([c.vehicle_lateral_m_s ** 2, c.vehicle_vertical_m_s ** 2])
        s.x, s.P, _, _ = kalman_update(s.x, s.P, -h, H, Rm, self.layout)

    # --- outputs ------------------------------------------------------------------------------

    def slot_valid(self, s: Slot) -> bool:
        """Validity of one stored sample: settled, and every σ below its threshold."""
        v = self.options.validity
        d = s.P.diagonal().tolist()
        return (not s.suspect and s.t_s - self._t_start >= v.settle_s
                and d[2] <= v.heading_sigma_rad ** 2
                and max(d[9:12]) <= v.gyro_bias_sigma_rad_s ** 2
                and max(d[12:15]) <= v.accel_bias_sigma_m_s2 ** 2
                and self.poi_sigma_m(s) <= v.poi_sigma_m)

    def attitude_cov(self, s: Slot) -> Array:
        """3×3 covariance of the output attitude's error (the configured axes):
        ``δθ_out = δθ − R·J_r·δμ`` with the mounting misalignment, else that of δθ."""
        P = s.P
        if not self.layout.mount:
            return P[0:3, 0:3]
        mu = self.layout.mu
        A = rot_of_quat(s.x[Q_]) @ mount_jr(s.x)
        Ptm = P[0:3, mu]
        C: Array = P[0:3, 0:3] - Ptm @ A.T - A @ Ptm.T + A @ P[mu, mu] @ A.T
        return C

    def poi_sigma_m(self, s: Slot) -> float:
        """3-D σ of the POI caused by the attitude uncertainty through the prism → POI lever."""
        rl = rot_of_quat(s.x[Q_]) @ self.lever_imu(s.x, self.L_poi - self.L_prism)
        S = skew3(float(rl[0]), float(rl[1]), float(rl[2]))
        return math.sqrt(max(float(np.trace(S @ self.attitude_cov(s) @ S.T)), 0.0))

    def _finalise(self, s: Slot) -> None:
        if self.on_final is not None:
            self.on_final(s)

    def flush(self) -> None:
        """Hand every stored sample to ``on_final`` (end of a recording); keeps the newest."""
        while len(self._slots) > 1:
            self._finalise(self._slots.popleft())
        if self._slots:
            self._finalise(self._slots[-1])

    def slot_diagnostics(self, s: Slot) -> dict[str, float]:
        """Heading/tilt/bias σ's, time offset and validity of one stored sample."""
        d = s.P.diagonal().tolist()
        lay = self.layout
        # heading and tilt σ of the filter's (IMU) axes: those of the configured axes also
        # carry the twist of the mount about the rod, which no pole measurement sees and the POI
        # does not depend on (the POI σ below uses the configured axes' covariance)
        return {
            "eskf_heading_sigma_rad": math.sqrt(d[2]),
            "eskf_tilt_sigma_rad": math.sqrt(max(d[0], d[1])),
            "eskf_poi_attitude_sigma_m": self.poi_sigma_m(s),
            "eskf_time_offset_s": float(s.x[TAU_]),
            "eskf_time_offset_sigma_s": math.sqrt(d[lay.tau]) if lay.time_offset else 0.0,
            "eskf_gyro_bias_sigma_rad_s": math.sqrt(max(d[9:12])),
            "eskf_accel_bias_sigma_m_s2": math.sqrt(max(d[12:15])),
            "eskf_valid": float(self.slot_valid(s)),
        }

    def attitude_at(self, t_s: float) -> Array | None:
        """Quaternion B→N at ``t_s`` from the history (slerp; extrapolated ≤ one sample at the
        newest end with the bias-corrected rate); None outside the history. For the online
        fusion: the attitude at an RTS epoch including every update up to now."""
        slots = self._slots
        if not slots or not math.isfinite(t_s):
            return None
        times = [s.t_s for s in slots]
        i = bisect.bisect_right(times, t_s) - 1
        if i < 0:
            return None
        s = slots[i]
        lay = self.layout
        if i == len(slots) - 1:
            if t_s - s.t_s > 0.05:
                return None
            x = s.x.copy()
            x[Q_] = quat_times_exp(s.x[Q_], (s.gyro - s.x[BG_]) * (t_s - s.t_s))
            return output_quat(x, lay)
        n = slots[i + 1]
        return quat_slerp(output_quat(s.x, lay), output_quat(n.x, lay),
                          (t_s - s.t_s) / (n.t_s - s.t_s))

    @property
    def time_offset_s(self) -> float:
        """Estimated RTS time offset τ (s): true epoch = given epoch + τ (0 before the start)."""
        return float(self._slots[-1].x[TAU_]) if self._slots else 0.0

    @property
    def time_offset_sigma_s(self) -> float:
        """1-σ of τ (s); NaN before the start or when τ is not estimated."""
        if not self._slots or not self.layout.time_offset:
            return math.nan
        return math.sqrt(float(self._slots[-1].P[self.layout.tau, self.layout.tau]))

    def poi_n_m(self) -> Array | None:
        """The filter's own POI ``p + R·L_poi`` at the newest sample (None before start)."""
        if not self._slots:
            return None
        x = self._slots[-1].x
        poi: Array = x[P_] + rot_of_quat(x[Q_]) @ self.lever_imu(x, self.L_poi)
        return poi

    def state(self) -> tuple[Array, Array] | None:
        """Copies of the newest nominal state (:data:`~prism_ecu.fusion.eskf.core.NX`) and P."""
        if not self._slots:
            return None
        return self._slots[-1].x.copy(), self._slots[-1].P.copy()


__all__ = ["ErrorStateKalmanFilter", "RtsRecord", "Slot"]
