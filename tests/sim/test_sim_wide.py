"""The wider simulator: extra IMU error sources, RTS dropouts and outliers, human pole motions.

Each error source is switched on alone with every other error at zero, so the test sees exactly
that source's effect; the legacy draws must not move when a wide source is switched on.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from prism_ecu.fusion.polar import cartesian_to_polar
from prism_ecu.sim import simulate
from prism_ecu.sim.imu_model import (
    PESSIMISTIC,
    SCH16T_DATASHEET,
    ImuErrorModel,
    draw_imu_errors,
)
from prism_ecu.sim.pole import PERSON_MOTIONS
from prism_ecu.sim.rts_model import RTS_2MM_2PPM, RtsErrorModel

DEG = np.pi / 180.0
SHORT = {"duration_s": 40.0}
ZERO = ImuErrorModel(gyro_noise_density_dps_rthz=0.0, gyro_bias_instability_dph=0.0,
                     gyro_turn_on_bias_dps=0.0, gyro_scale_factor=0.0,
                     gyro_misalignment_deg=0.0, accel_noise_density_m_s2_rthz=0.0,
                     accel_bias_m_s2=0.0, accel_scale_factor=0.0, accel_misalignment_deg=0.0)


def _pair(model: ImuErrorModel, seed: int = 4, **kw: object) -> tuple:
    ideal = simulate("pole", seed, ideal=True, **SHORT, **kw)  # type: ignore[arg-type]
    real = simulate("pole", seed, imu_errors=model, **SHORT, **kw)  # type: ignore[arg-type]
    return ideal, real


def test_wide_sources_leave_the_legacy_draws_alone() -> None:
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    legacy = draw_imu_errors(rng_a, ImuErrorModel(), 500, 100.0)
    wide = draw_imu_errors(rng_b, dataclasses.replace(ImuErrorModel(), mount_misalignment_deg=1.0,
                                                      gyro_g_sensitivity_dps_per_g=0.01),
                           500, 100.0, np.random.default_rng(1))
    assert legacy.R_mount is None and wide.R_mount is not None
    np.testing.assert_array_equal(legacy.gyro_matrix, wide.gyro_matrix)
    np.testing.assert_array_equal(legacy.gyro_bias_drift_rad_s, wide.gyro_bias_drift_rad_s)
    np.testing.assert_array_equal(legacy.accel_bias_m_s2, wide.accel_bias_m_s2)
    # and the RTS stream of a run is the same whatever the IMU model
    a = simulate("pole", 2, **SHORT)
    b = simulate("pole", 2, imu_errors=PESSIMISTIC, **SHORT)
    np.testing.assert_array_equal(a.rts.D_m, b.rts.D_m)
    assert a.rts_outlier is None


def test_mount_misalignment_rotates_both_sensors() -> None:
    ideal, real = _pair(dataclasses.replace(ZERO, mount_misalignment_deg=0.5))
    Rm = real.imu_errors.R_mount
    angle = np.degrees(np.arccos((np.trace(Rm) - 1.0) / 2.0))
    assert 0.05 < angle < 3.0
    np.testing.assert_allclose(real.imu.gyro_rad_s, ideal.imu.gyro_rad_s @ Rm, atol=1e-12)
    np.testing.assert_allclose(real.imu.accel_m_s2, ideal.imu.accel_m_s2 @ Rm, atol=1e-12)


def _rotvec(R: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def test_mount_axis_scale_levels_one_component_and_keeps_every_other_draw() -> None:
    """``mount_axis_scale=(0, 1, 1)``: the same mount draw without its roll (small angles:
    the rotation vector's components scale exactly, Rodrigues of the scaled vector)."""
    model = dataclasses.replace(SCH16T_DATASHEET, mount_misalignment_deg=0.5)
    full = draw_imu_errors(np.random.default_rng(3), model, 300, 100.0, np.random.default_rng(4))
    level = draw_imu_errors(np.random.default_rng(3),
                            dataclasses.replace(model, mount_axis_scale=(0.0, 1.0, 1.0)),
                            300, 100.0, np.random.default_rng(4))
    assert full.R_mount is not None and level.R_mount is not None
    mu_full, mu_level = _rotvec(full.R_mount), _rotvec(level.R_mount)
    assert abs(mu_full[0]) > 1e-4 and mu_level[0] == 0.0
    np.testing.assert_allclose(mu_level[1:], mu_full[1:], rtol=1e-4)
    np.testing.assert_array_equal(full.gyro_g_matrix_rad_s_per_m_s2,
                                  level.gyro_g_matrix_rad_s_per_m_s2)
    np.testing.assert_array_equal(full.accel_bias_drift_m_s2, level.accel_bias_drift_m_s2)


def test_gyro_g_sensitivity_follows_the_specific_force() -> None:
    ideal, real = _pair(dataclasses.replace(ZERO, gyro_g_sensitivity_dps_per_g=0.01))
    G = real.imu_errors.gyro_g_matrix_rad_s_per_m_s2
    extra = real.imu.gyro_rad_s - ideal.imu.gyro_rad_s
    np.testing.assert_allclose(extra, ideal.imu.accel_m_s2 @ G.T, atol=1e-15)
    assert np.ptp(extra, axis=0).max() > 1e-3 * DEG  # tilting changes it: not a constant bias


def test_temperature_ramp_drifts_the_biases_monotonically() -> None:
    model = dataclasses.replace(ZERO, temperature_ramp_k=10.0, temperature_time_constant_s=20.0,
                                gyro_bias_tempco_dps_per_k=1e-3,
                                accel_bias_tempco_m_s2_per_k=1e-3)
    ideal, real = _pair(model)
    dg = real.imu.gyro_rad_s - ideal.imu.gyro_rad_s
    da = real.imu.accel_m_s2 - ideal.imu.accel_m_s2
    for d in (dg, da):
        assert np.all(np.abs(d[0]) < 1e-12)  # starts cold
        growth = np.abs(d[-1]) - np.abs(d[len(d) // 2])
        assert np.all(growth > 0.0) and np.all(np.diff(np.abs(d), axis=0) >= -1e-15)


def test_per_axis_noise_and_accel_bias_instability() -> None:
    model = dataclasses.replace(ZERO, gyro_noise_density_dps_rthz=0.001,
                                gyro_noise_axis_scale=(1.0, 1.0, 2.0))
    ideal, real = _pair(model)
    sd = np.std(real.imu.gyro_rad_s - ideal.imu.gyro_rad_s, axis=0)
    assert sd[2] / sd[0] == pytest.approx(2.0, rel=0.05)
    assert sd[0] == pytest.approx(0.001 * DEG * 10.0, rel=0.05)  # density·√100 Hz
    ideal, real = _pair(dataclasses.replace(ZERO, accel_bias_instability_m_s2=1e-3))
    drift = real.imu.accel_m_s2 - ideal.imu.accel_m_s2
    assert 1e-4 < np.std(drift) < 1e-2 and np.all(np.abs(np.diff(drift, axis=0)) < 1e-3)


def test_presets_are_ordered() -> None:
    for name in ("gyro_noise_density_dps_rthz", "gyro_bias_instability_dph",
                 "gyro_g_sensitivity_dps_per_g", "mount_misalignment_deg", "temperature_ramp_k",
                 "accel_bias_instability_m_s2", "gyro_scale_factor"):
        assert getattr(PESSIMISTIC, name) > getattr(SCH16T_DATASHEET, name) > 0.0, name


def test_rts_distance_noise_presets() -> None:
    assert RTS_2MM_2PPM.distance_sigma(100.0) == pytest.approx(2.2e-3)
    r = simulate("pole", 1, rts_errors=RTS_2MM_2PPM, **SHORT)
    true_D = cartesian_to_polar(r.truth_at_rts.p_prism_n_m)[0]
    assert np.std(r.rts.D_m - true_D) == pytest.approx(2.0e-3, rel=0.2)


def test_rts_dropouts_and_outliers_are_flagged() -> None:
    model = RtsErrorModel(dropouts_per_min=6.0, reflection_probability=0.02,
                          wrong_prism_probability=0.5)
    r = simulate("pole", 5, rts_errors=model, rts_rate_hz=10.0, duration_s=90.0)
    assert r.rts_outlier is not None and r.rts_outlier.shape == r.rts.D_m.shape
    gaps = np.diff(r.rts.t_s)
    assert np.sum(gaps > 0.25) >= 2 and gaps.max() < 5.2  # 0.2–5 s gaps (plus one epoch)
    p_obs_D = r.rts.D_m
    true_D = cartesian_to_polar(r.truth_at_rts.p_prism_n_m)[0]
    good = ~r.rts_outlier
    assert np.max(np.abs(p_obs_D[good] - true_D[good])) < 0.01
    assert r.rts_outlier.sum() >= 1
    bad = np.abs(p_obs_D - true_D) > 0.02
    assert bad.sum() >= 1 and np.all(r.rts_outlier[bad])
    # the ideal run has no events at all
    assert simulate("pole", 5, ideal=True, rts_errors=model, **SHORT).rts_outlier is None


@pytest.mark.parametrize("motion", [*PERSON_MOTIONS, "person"])
def test_person_motions_keep_the_tip_and_move(motion: str) -> None:
    r = simulate("pole", 3, ideal=True, motion=motion, twist_deg=0.0, duration_s=60.0)
    assert np.ptp(r.truth.p_poi_n_m, axis=0).max() == 0.0
    tilt = np.arccos(np.clip(r.truth.R_body_to_nav[:, 2, 2], -1.0, 1.0))
    assert tilt.max() > 2.0 * DEG
    rate = np.linalg.norm(r.imu.gyro_rad_s, axis=1)
    assert rate.max() <= 60.0 * DEG


def test_walkaround_turns_the_rod_about_its_axis() -> None:
    r = simulate("pole", 3, ideal=True, motion="walkaround", twist_deg=0.0, duration_s=60.0)
    turned = np.sum(r.imu.gyro_rad_s[:, 2]) * 0.01
    assert abs(turned) >= np.pi - 1e-6
    still = simulate("pole", 3, ideal=True, motion="rocking", twist_deg=0.0, duration_s=60.0)
    assert np.max(np.abs(still.imu.gyro_rad_s[:, 2])) < 1e-9


def test_pumping_is_quick_and_pauses_hold_still() -> None:
    r = simulate("pole", 6, ideal=True, motion="pumping", twist_deg=0.0, duration_s=60.0)
    tilt = np.arccos(np.clip(r.truth.R_body_to_nav[:, 2, 2], -1.0, 1.0))
    d = np.sign(np.diff(tilt))
    d = d[d != 0]
    assert np.sum(d[1:] != d[:-1]) >= 8  # many quick reversals
    r = simulate("pole", 6, ideal=True, motion="pauses", twist_deg=0.0, duration_s=60.0)
    tilt = np.arccos(np.clip(r.truth.R_body_to_nav[:, 2, 2], -1.0, 1.0))
    still = (np.linalg.norm(r.imu.gyro_rad_s, axis=1) < 1e-9) & (tilt > 5.0 * DEG)
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]]))))[::2]
    assert runs.max() >= 100  # ≥ 1 s held still while tilted
