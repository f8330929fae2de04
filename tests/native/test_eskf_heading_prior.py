"""A stated heading (update_heading): before the filter runs it is a prior that starts the
filter at rest, at the first RTS epoch after the calibration; while it runs, a Kalman update of
the yaw. Python reference and C core fed the same calls agree after every one of them."""

import math

import numpy as np
import pytest

from prism_ecu.fusion.eskf import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.native.eskf import CErrorStateKalmanFilter
from prism_ecu.sim import SimResult, simulate

ATT_TOL_RAD = 1e-9
POI_TOL_M = 1e-6
PRIOR_ERROR_RAD = math.radians(0.7)
PRIOR_SIGMA_RAD = math.radians(1.0)


def _sim(scenario: str, seed: int) -> SimResult:
    if scenario == "pole":
        return simulate("pole", seed, motion="circling", idle_s=12.0, duration_s=24.0,
                        end_still_s=1.0)
    return simulate("tractor", seed, passes=1, duration_s=40.0)


def _truth_yaw(s: SimResult, t_s: float) -> float:
    return float(np.interp(t_s, s.truth.t_s, np.unwrap(s.truth.yaw_rad)))


def _angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _run(s: SimResult, filters, prior: tuple[float, float] | None, until_s: float,
         check=None) -> None:
    """Feed every filter the same samples in arrival order (with the prior first)."""
    for f in filters:
        assert prior is None or f.update_heading(*prior)
    h = s.helmert.transform()
    order = np.argsort(s.rts.t_arrival_s, kind="stable")
    j = 0
    for i in range(len(s.imu)):
        t = float(s.imu.t_s[i])
        if t > until_s:
            return
        for f in filters:
            f.update(t, s.imu.gyro_rad_s[i], s.imu.accel_m_s2[i])
        while j < len(order) and s.rts.t_arrival_s[order[j]] <= t:
            r = int(order[j])
            args = (float(s.rts.t_s[r]), float(s.rts.t_arrival_s[r]), float(s.rts.D_m[r]),
                    float(s.rts.Hz_rad[r]), float(s.rts.V_rad[r]), h)
            used = {f.update_rts(*args) for f in filters}
            assert len(used) == 1
            j += 1
        if check is not None:
            check(t)


def _pair(s: SimResult, mode: str):
    opts = EskfOptions(mode=mode)
    return (ErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts),
            CErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts))


def _same(py, c, where) -> None:
    assert py.initialised == c.initialised and py.ready == c.ready, where
    if py.initialised:
        d = np.array(py.attitude_rad()) - np.array(c.attitude_rad())
        assert np.max(np.abs(np.arctan2(np.sin(d), np.cos(d)))) <= ATT_TOL_RAD, where
        assert np.max(np.abs(py.poi_n_m() - c.poi_n_m())) <= POI_TOL_M, where


@pytest.mark.parametrize(("scenario", "mode"), [("tractor", "vehicle"), ("pole", "pole")])
def test_prior_starts_the_filter_at_rest_in_both_backends(sp_core, scenario, mode):
    s = _sim(scenario, 3)
    motion_s = 15.0 if scenario == "tractor" else 12.0  # both stand still until then
    yaw0 = _truth_yaw(s, 0.0)
    py, c = _pair(s, mode)
    started: list[float] = []

    def check(t: float) -> None:
        _same(py, c, t)
        if py.initialised and not started:
            started.append(t)

    _run(s, (py, c), (yaw0 + PRIOR_ERROR_RAD, PRIOR_SIGMA_RAD), motion_s - 0.5, check)
    assert started and started[0] < motion_s - 2.0  # after the 10 s calibration, at rest
    # it starts where it was told, the σ stated (the prior error stays: nothing observes it)
    err = _angle(py.attitude_rad()[2] - _truth_yaw(s, motion_s - 0.5))
    assert abs(err - PRIOR_ERROR_RAD) < math.radians(0.2)
    assert py.diagnostics()["eskf_heading_sigma_rad"] == pytest.approx(PRIOR_SIGMA_RAD, rel=0.05)
    assert py.heading is not None and py.heading.n_epochs == 0
    # without the prior, nothing at rest
    py2, c2 = _pair(s, mode)
    _run(s, (py2, c2), None, motion_s - 0.5)
    assert not py2.initialised and not c2.initialised


def test_heading_observation_while_running_pulls_the_yaw_by_its_weight(sp_core):
    s = _sim("tractor", 4)
    py, c = _pair(s, "vehicle")
    _run(s, (py, c), None, 24.0)
    assert py.initialised
    yaw = py.attitude_rad()[2]
    sig = py.diagnostics()["eskf_heading_sigma_rad"]
    target = yaw + math.radians(2.0)
    for f in (py, c):  # as weak as the filter's own heading: about half-way
        assert f.update_heading(target, sig)
    _same(py, c, "after the update")
    moved = _angle(py.attitude_rad()[2] - yaw)
    assert 0.3 * math.radians(2.0) < moved < 0.7 * math.radians(2.0)
    assert py.diagnostics()["eskf_heading_sigma_rad"] < sig
    for f in (py, c):  # a far stronger one: (nearly) all the way
        assert f.update_heading(target, sig * 1e-3)
    _same(py, c, "after the strong update")
    assert abs(_angle(py.attitude_rad()[2] - target)) < math.radians(0.01)


def test_bad_heading_changes_nothing(sp_core):
    s = _sim("tractor", 4)
    for f in _pair(s, "vehicle"):
        for bad in ((math.nan, 0.01), (0.0, math.inf), (0.0, 0.0), (0.0, -1.0)):
            assert not f.update_heading(*bad)
        _run(s, (f,), None, 14.0)
        assert not f.initialised  # no prior was kept: still searching at rest
