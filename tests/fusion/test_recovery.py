"""Recovery after a configuration change: a wrong Helmert is set, then the right one again;
the ESKF searches its heading again each time and the fix comes back, right, within the
heading-convergence time — the same in the Python reference and in the C core."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from prism_ecu.fusion.eskf import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.online import FusionGeometry, OnlineFusion
from prism_ecu.native.eskf import CErrorStateKalmanFilter
from prism_ecu.sim import SimResult, simulate

T_WRONG_S, T_RIGHT_S = 40.0, 55.0
RECOVER_S = 15.0  # heading search + settle after the right Helmert is back


@cache
def _sim() -> SimResult:
    return simulate("pole", 7, motion="mixed", duration_s=90.0)


def _run(make, restart: bool = True) -> tuple[list[tuple[float, bool, float]], object]:
    """Feed the run in arrival order; returns (t, ready, POI error m) per epoch."""
    s = _sim()
    # without the restart the old behaviour, also without pole_reseed (which re-seeds by itself)
    est = make(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m,
               EskfOptions(mode="pole", pole_reseed=restart))
    if not restart:
        est.restart = None  # type: ignore[attr-defined]  # the old behaviour: state kept
    right = FusionGeometry(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           s.helmert.transform())
    c, w = np.cos(np.radians(25.0)), np.sin(np.radians(25.0))
    wrong = FusionGeometry(right.lever_arm_imu_to_prism_m, right.lever_arm_imu_to_poi_m,
                           Helmert(1.0, np.array([[c, -w, 0.0], [w, c, 0.0], [0.0, 0.0, 1.0]]),
                                   np.array([0.4, -0.3, 0.0])))
    fusion = OnlineFusion(est, right)
    imu, rts = s.imu, s.rts
    arr = np.asarray(rts.t_arrival_s)
    j, out, phase = 0, [], 0
    for i in range(len(imu)):
        t = float(imu.t_s[i])
        if phase == 0 and t >= T_WRONG_S:
            fusion.set_geometry(wrong)
            phase = 1
        elif phase == 1 and t >= T_RIGHT_S:
            fusion.set_geometry(right)
            phase = 2
        epochs = fusion.on_imu(t, imu.gyro_rad_s[i], imu.accel_m_s2[i])
        while j < len(arr) and arr[j] <= t:
            epochs += fusion.on_rts(float(rts.t_s[j]) + 0.03, float(arr[j]),
                                    float(rts.D_m[j]), float(rts.Hz_rad[j]),
                                    float(rts.V_rad[j]))
            j += 1
        for e in epochs:
            k = int(np.argmin(np.abs(s.truth.t_s - e.t_s)))
            out.append((e.t_s, bool(est.ready),
                        float(np.linalg.norm(e.poi_n_m - s.truth.p_poi_n_m[k]))))
    return out, est


def _after_right(out: list[tuple[float, bool, float]]) -> list[tuple[float, bool, float]]:
    return [o for o in out if o[0] > T_RIGHT_S + 0.5]


@pytest.mark.parametrize("make", [CErrorStateKalmanFilter, ErrorStateKalmanFilter],
                         ids=["c", "python"])
def test_fix_returns_after_wrong_then_right_helmert(make) -> None:
    out, _ = _run(make)
    before = [o for o in out if o[0] < T_WRONG_S and o[1]]
    assert before and np.sqrt(np.mean([o[2] ** 2 for o in before])) < 0.005
    late = _after_right(out)
    valid = [o for o in late if o[1]]
    assert valid, "the fix never came back"
    assert valid[0][0] - T_RIGHT_S < RECOVER_S
    errs = np.array([o[2] for o in valid if o[0] > valid[0][0] + 2.0])
    assert errs.size > 50 and np.sqrt(np.mean(errs ** 2)) < 0.005 and errs.max() < 0.02


def test_without_restart_the_fix_stays_wrong() -> None:
    out, _ = _run(CErrorStateKalmanFilter, restart=False)
    late = [o for o in _after_right(out) if o[1] and o[0] > T_RIGHT_S + RECOVER_S]
    # the old behaviour: the state kept in the wrong frame fights the right data
    assert not late or np.sqrt(np.mean([o[2] ** 2 for o in late])) > 0.01


def test_restart_same_in_python_and_c() -> None:
    (a, ea), (b, eb) = _run(ErrorStateKalmanFilter), _run(CErrorStateKalmanFilter)
    assert [o[1] for o in a] == [o[1] for o in b]
    assert np.max(np.abs(np.array([o[2] for o in a]) - np.array([o[2] for o in b]))) < 1e-6
    assert ea.counters == eb.counters  # type: ignore[attr-defined]


def test_restart_rejects_bad_lever_arms() -> None:
    s = _sim()
    for make in (CErrorStateKalmanFilter, ErrorStateKalmanFilter):
        est = make(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, EskfOptions())
        with pytest.raises(ValueError, match="finite"):
            est.restart((0.0, 0.0, float("nan")), (0.0, 0.0, -1.0))


def test_only_frame_or_lever_arm_changes_restart() -> None:
    s = _sim()
    calls: list[tuple] = []

    class Spy:
        ready = True

        def restart(self, a, b) -> None:
            calls.append((a, b))

    g = FusionGeometry((0.0, 0.0, 0.08), (0.0, 0.0, -1.0), s.helmert.transform())
    fusion = OnlineFusion(Spy(), g)  # type: ignore[arg-type]
    fusion.set_geometry(FusionGeometry([0.0, 0.0, 0.08], [0.0, 0.0, -1.0],  # type: ignore[arg-type]
                                       s.helmert.transform(), pairing="latest"))
    assert calls == []  # same numbers (a list), pairing only: no restart
    fusion.set_geometry(FusionGeometry((0.0, 0.0, 0.08), (0.0, 0.0, -1.2), g.helmert))
    fusion.set_geometry(FusionGeometry((0.0, 0.0, 0.08), (0.0, 0.0, -1.2),
                                       Helmert(1.0, np.eye(3), np.array([0.0, 0.0, 0.1]))))
    assert len(calls) == 2
