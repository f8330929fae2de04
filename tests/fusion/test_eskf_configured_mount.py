"""A configured IMU mount (``EskfOptions.vehicle_mount_rpy_rad``): its sign closed-loop through
the simulator (the right mount takes the error out, the opposite sign doubles it), the roll
in particular (the one angle no vehicle motion shows), and its validation."""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.rotation import R_body_to_nav_zyx, euler_zyx_from_R
from prism_ecu.offline.accuracy import interpolate_truth
from prism_ecu.sim import simulate
from prism_ecu.sim.imu_model import ImuErrorModel
from prism_ecu.sim.run import SimResult


@cache
def _crooked_tractor() -> SimResult:
    """Tractor whose only IMU error besides the noise is a 0.6°-class mount (roll 1.27°)."""
    return simulate("tractor", 5, passes=3, duration_s=120.0, imu_errors=dataclasses.replace(
        ImuErrorModel(), mount_misalignment_deg=0.6))


def _poi_rmse_mm(sim: SimResult, rpy: tuple[float, float, float]) -> float:
    po = PipelineOptions(tuple(sim.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                         tuple(sim.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                         sim.helmert.transform())
    res = run_eskf(sim.imu, sim.rts, po, EskfOptions(mode="vehicle", vehicle_mount_rpy_rad=rpy))
    cols = process_epochs(res.rts, res.attitude, dataclasses.replace(
        po, epoch_source="measured"))
    ok = cols["valid"] > 0.5
    assert ok.sum() > 100, ok.sum()
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])[ok]
    e = p - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, cols["t"][ok])
    return 1000.0 * float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def test_the_drawn_mount_configured_takes_the_error_out_and_its_sign_matters() -> None:
    sim = _crooked_tractor()
    assert sim.imu_errors is not None and sim.imu_errors.R_mount is not None
    r, p, y = (float(v) for v in euler_zyx_from_R(sim.imu_errors.R_mount))
    assert abs(r) > math.radians(1.0)  # a real roll: the angle the vehicle cannot observe
    none, right = _poi_rmse_mm(sim, (0.0, 0.0, 0.0)), _poi_rmse_mm(sim, (r, p, y))
    flipped, roll_flipped = _poi_rmse_mm(sim, (-r, -p, -y)), _poi_rmse_mm(sim, (-r, p, y))
    # measured: 71.2 mm without, 2.7 with the drawn mount, 145 negated, 130 with the roll negated
    assert right < 4.0 and right < 0.1 * none, (right, none)
    assert flipped > 1.5 * none and roll_flipped > 1.5 * none, (flipped, roll_flipped, none)


def test_the_gyro_tilt_turns_the_gyro_samples_only() -> None:
    """``vehicle_gyro_tilt_rad``: the gyro samples go through ``R_mount·Ry(p)·Rx(r)``, the
    accelerometer's through ``R_mount`` (a spy on the propagation sees both)."""
    rpy, tilt = (0.01, -0.02, 0.03), (0.004, -0.003)
    f = ErrorStateKalmanFilter((0.0, 0.0, 0.08), (-0.6, 0.0, -2.9), EskfOptions(
        mode="vehicle", vehicle_mount_rpy_rad=rpy, vehicle_gyro_tilt_rad=tilt))
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    f.calibrator.update = lambda g, a: seen.append((g, a)) or False  # type: ignore[method-assign]
    w, acc = np.array([0.01, -0.02, 0.3]), np.array([0.1, 0.2, 9.8])
    f.update(0.0, w, acc)
    M = R_body_to_nav_zyx(*rpy)
    assert np.allclose(seen[0][1], M @ acc, atol=1e-15)
    assert np.allclose(seen[0][0], M @ R_body_to_nav_zyx(tilt[0], tilt[1], 0.0) @ w, atol=1e-15)
    with pytest.raises(ValueError, match="vehicle_gyro_tilt_rad"):
        EskfOptions(mode="vehicle", vehicle_gyro_tilt_rad=(0.0, 0.1))
    with pytest.raises(ValueError, match="for mode 'vehicle'"):
        EskfOptions(mode="pole", vehicle_gyro_tilt_rad=(0.0, 0.01))


def test_a_zero_mount_changes_nothing() -> None:
    f = ErrorStateKalmanFilter((0.0, 0.0, 0.08), (-0.6, 0.0, -2.9),
                               EskfOptions(mode="vehicle", vehicle_mount_rpy_rad=(0.0, 0.0, 0.0)))
    assert f._R_mount_cfg is None


@pytest.mark.parametrize(("options", "match"), [
    ({"mode": "vehicle", "vehicle_mount_rpy_rad": (math.radians(5.1), 0.0, 0.0)}, "within ±5°"),
    ({"mode": "vehicle", "vehicle_mount_rpy_rad": (0.0, math.nan, 0.0)}, "finite"),
    ({"mode": "vehicle", "vehicle_mount_rpy_rad": (0.0, 0.0)}, "three"),
    ({"mode": "pole", "vehicle_mount_rpy_rad": (0.0, 0.01, 0.0)}, "for mode 'vehicle'"),
])
def test_bad_mounts_are_refused(options: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EskfOptions(**options)  # type: ignore[arg-type]
