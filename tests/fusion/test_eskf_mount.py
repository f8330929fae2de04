"""IMU mounting misalignment states of the ESKF: Jacobians against numerical differentiation of
the measurement models, and the estimate on a crooked IMU (rotation of the IMU against the
configured lever-arm axes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from prism_ecu.fusion.eskf.core import (
    MU_,
    NX,
    ErrorLayout,
    inject,
    mount_matrix,
    nhc_model,
    output_quat,
    pole_model,
    rot_of_quat,
    rts_model,
)
from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions, ValidityThresholds
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.offline.accuracy import interpolate_truth
from prism_ecu.sim import simulate
from prism_ecu.sim.imu_model import ImuErrorModel
from prism_ecu.sim.run import SimResult

LAY = {"pole": ErrorLayout(pole=True, time_offset=True, mount=True),
       "vehicle": ErrorLayout(pole=False, time_offset=True, mount=True)}


def _state(rng: np.random.Generator) -> np.ndarray:
    x = np.zeros(NX)
    q = rng.normal(size=4)
    x[0:4] = q / np.linalg.norm(q)
    x[4:19] = rng.normal(size=15)
    x[19] = 0.01
    x[MU_] = rng.normal(0.0, 0.02, size=3)
    return x


def _lever(x: np.ndarray, L: np.ndarray) -> np.ndarray:
    return np.asarray(mount_matrix(x).T @ L)


@pytest.mark.parametrize("model", ["rts", "pole", "nhc"])
def test_jacobian_matches_numerical_derivative(model: str) -> None:
    rng = np.random.default_rng(3)
    lay = LAY["vehicle" if model == "nhc" else "pole"]
    x = _state(rng)
    w = rng.normal(0.0, 0.5, size=3)
    L = np.array([0.1, -0.2, 1.8])

    def h_of(xx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Li = _lever(xx, L)
        if model == "rts":
            h, H, _ = rts_model(xx, w, Li, 0.02, lay)
        elif model == "pole":
            h, H = pole_model(xx, w, Li, lay)
        else:
            h, H = nhc_model(xx, w, Li, lay)
        return h, H

    h0, H = h_of(x)
    eps = 1e-7
    num = np.empty_like(H)
    for j in range(lay.n):
        dx = np.zeros(lay.n)
        dx[j] = eps
        num[:, j] = (h_of(inject(x, dx, lay))[0] - h0) / eps
    # first order in μ (J_r = I − ½[μ]×): the residual is O(|μ|²) ≈ 4e-4 here
    assert np.allclose(num[:, lay.mu], H[:, lay.mu], atol=1e-3 * np.abs(H).max())
    assert not np.allclose(num[:, lay.mu], 0.0, atol=1e-2)  # μ is seen by this model


def test_output_attitude_is_the_configured_axes() -> None:
    """``R_cfg = R_imu·Exp(μ)ᵀ``: a configured lever arm rotated with the output attitude equals
    the IMU-axes lever rotated with the IMU attitude."""
    rng = np.random.default_rng(5)
    lay = LAY["pole"]
    x = _state(rng)
    L = np.array([0.0, 0.0, 2.0])
    R_out = rot_of_quat(output_quat(x, lay))
    assert np.allclose(R_out @ L, rot_of_quat(x[0:4]) @ _lever(x, L), atol=1e-12)
    assert not np.allclose(R_out, rot_of_quat(x[0:4]), atol=1e-3)


def _pipeline(sim: SimResult) -> PipelineOptions:
    return PipelineOptions(tuple(sim.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(sim.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           sim.helmert.transform())


def _mu_true(sim: SimResult) -> np.ndarray:
    assert sim.imu_errors is not None and sim.imu_errors.R_mount is not None
    Rm = sim.imu_errors.R_mount
    return 0.5 * np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0], Rm[1, 0] - Rm[0, 1]])


def run_eskf_keeping_filter(sim: SimResult, po: PipelineOptions, options: EskfOptions
                            ) -> tuple[EskfResult, ErrorStateKalmanFilter]:
    """``run_eskf``, and the filter it ran (its class swapped for one that records itself)."""
    import prism_ecu.fusion.eskf.run as run_module
    seen: list[ErrorStateKalmanFilter] = []

    class Spy(ErrorStateKalmanFilter):
        def __init__(self, *a: object, **k: object) -> None:
            super().__init__(*a, **k)  # type: ignore[arg-type]
            seen.append(self)

    saved = run_module.ErrorStateKalmanFilter
    run_module.ErrorStateKalmanFilter = Spy  # type: ignore[misc]
    try:
        res = run_eskf(sim.imu, sim.rts, po, options)
    finally:
        run_module.ErrorStateKalmanFilter = saved  # type: ignore[misc]
    return res, seen[-1]


def _poi_rmse_mm(res: EskfResult, sim: SimResult) -> float:
    po = PipelineOptions(tuple(sim.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                         tuple(sim.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                         sim.helmert.transform(), epoch_source="measured")
    cols = process_epochs(res.rts, res.attitude, po)
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    ok = cols["valid"] > 0.5
    e = p[ok] - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, cols["t"][ok])
    return 1000.0 * float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def test_crooked_imu_is_estimated_and_the_poi_stays_near_the_floor() -> None:
    """A 0.6°-class mounting error (the IMU rotated against the lever-arm axes): with the three
    states the POI is within 1.3 mm and the tilt part of μ (across the rod) is found within
    0.1°; without them the same run is about twice as bad."""
    sim = simulate("pole", 4, motion="rocking", idle_s=12.0, duration_s=40.0, end_still_s=1.0,
                   imu_errors=dataclasses.replace(ImuErrorModel(), mount_misalignment_deg=0.6))
    mu_true = _mu_true(sim)
    po = _pipeline(sim)
    with_states, f = run_eskf_keeping_filter(sim, po, EskfOptions(mode="pole"))
    without = run_eskf(sim.imu, sim.rts, po,
                       EskfOptions(mode="pole", estimate_mount_misalignment=False))
    state = f.state()
    assert state is not None
    rod = np.asarray(sim.lever_arm_imu_to_prism_m) - np.asarray(sim.lever_arm_imu_to_poi_m)
    rod = rod / np.linalg.norm(rod)
    across = np.eye(3) - np.outer(rod, rod)  # μ about the rod axis is not observable (nor needed)
    assert np.linalg.norm(across @ (state[0][MU_] - mu_true)) < np.radians(0.1)
    e_with, e_without = _poi_rmse_mm(with_states, sim), _poi_rmse_mm(without, sim)
    # measured: 0.94 mm with the states, 2.12 mm without; μ across the rod within 0.07°
    assert e_with < 1.3 and e_without > 1.8 * e_with, (e_with, e_without)


def test_restart_keeps_the_mount_estimate() -> None:
    """A configuration change restarts the filter, not the hardware: the filter that starts
    again begins from the μ (and its covariance) it had, not from zero and the prior."""
    sim = simulate("pole", 4, motion="rocking", idle_s=12.0, duration_s=40.0, end_still_s=1.0,
                   imu_errors=dataclasses.replace(ImuErrorModel(), mount_misalignment_deg=0.6))
    f = ErrorStateKalmanFilter(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m,
                               EskfOptions(mode="pole"))
    h = sim.helmert.transform()
    r = sim.rts
    arrival = np.asarray(r.t_arrival_s, float)
    j, before, after = 0, None, None
    for i in range(len(sim.imu)):
        t = float(sim.imu.t_s[i])
        f.update(t, sim.imu.gyro_rad_s[i], sim.imu.accel_m_s2[i])
        while j < len(r.t_s) and arrival[j] <= t:
            f.update_rts(float(r.t_s[j]), float(arrival[j]), float(r.D_m[j]),
                         float(r.Hz_rad[j]), float(r.V_rad[j]), h)
            j += 1
        if before is None and t >= 35.0:
            state = f.state()
            assert state is not None
            before = (state[0][MU_].copy(), state[1][f.layout.mu, f.layout.mu].copy())
            f.restart(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m)
            assert not f.initialised
        elif before is not None and after is None and f.initialised:
            after = f.state()
    assert before is not None and after is not None, "the filter did not start again"
    assert np.linalg.norm(before[0]) > np.radians(0.3)  # a real estimate, far from zero
    assert np.linalg.norm(after[0][MU_] - before[0]) < 0.1 * np.linalg.norm(before[0])
    prior = EskfOptions().initial.mount_rad ** 2
    # the two components across the rod had converged (the one about the rod stays at its prior)
    assert np.sort(np.diag(after[1][f.layout.mu, f.layout.mu]))[1] < 0.05 * prior


def test_vehicle_mount_pitch_and_yaw_are_estimated_and_the_roll_is_held() -> None:
    """Tractor with the IMU mounted 0.6°-class crooked: with ``vehicle_mount_states`` the NHC
    finds the mount's pitch (headland turns) and yaw (straights), the unobservable roll stays at
    its configured zero, and the POI error that the pitch caused through the 3 m lever arm
    drops; without the states the same run is several times worse."""
    sim = simulate("tractor", 5, passes=3, duration_s=120.0,
                   imu_errors=dataclasses.replace(ImuErrorModel(), mount_misalignment_deg=0.6,
                                                  mount_axis_scale=(0.0, 1.0, 1.0)))
    mu_true = _mu_true(sim)
    assert mu_true[0] == 0.0 and abs(mu_true[1]) > np.radians(0.3)  # a real pitch error
    po = _pipeline(sim)
    loose = ValidityThresholds(poi_sigma_m=0.01)  # the mount's pitch σ stays ≈ 4 mm of POI
    with_states, f = run_eskf_keeping_filter(sim, po, EskfOptions(
        mode="vehicle", vehicle_mount_states=True, validity=loose))
    without = run_eskf(sim.imu, sim.rts, po, EskfOptions(mode="vehicle", validity=loose))
    assert f.layout.mount and f.layout.n == 19
    state = f.state()
    assert state is not None
    mu = state[0][MU_]
    assert abs(mu[0]) < np.radians(0.02)  # held
    assert np.all(np.abs(mu[1:] - mu_true[1:]) < np.radians(0.15)), np.degrees([mu, mu_true])
    e_with, e_without = _poi_rmse_mm(with_states, sim), _poi_rmse_mm(without, sim)
    # measured: pitch −0.52° (true −0.62°), yaw −0.12° (−0.13°), roll 1e-4°; POI 6.8 vs 31 mm
    assert e_with < 0.4 * e_without, (e_with, e_without)


def test_vehicle_mount_states_are_off_by_default() -> None:
    f = ErrorStateKalmanFilter((0.0, 0.0, 0.08), (-0.6, 0.0, -2.9), EskfOptions(mode="vehicle"))
    assert not f.layout.mount and f.layout.n == 16
    prior = EskfOptions().initial
    lay = ErrorLayout(pole=False, time_offset=True, mount=True)
    d = prior.variances(lay, 0.01)
    assert d[lay.mu].tolist() == [prior.vehicle_mount_roll_rad ** 2] + [prior.mount_rad ** 2] * 2
