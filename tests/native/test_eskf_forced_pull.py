"""Vehicle mode, a wrong prism tracked longer than the gate's ``rejection_span_s``: once a run of
rejections is long enough to suspend the gate, the samples are not valid; a forced pull resets
the position's variance first, so it moves the position and not the attitude and biases, and
keeps the samples not valid until an RTS update passes the gate again. The filter finds its way
back when the right prism returns, and no valid sample is wrong. The same in the Python
reference and the C core."""

from __future__ import annotations

from functools import cache

import numpy as np

from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.fusion.polar import cartesian_to_polar, polar_to_cartesian
from prism_ecu.fusion.samples import RtsObservations
from prism_ecu.native.eskf import run_eskf_c
from prism_ecu.offline.accuracy import interpolate_truth
from prism_ecu.sim import SimResult, simulate

T_WRONG_S = 60.0
WRONG_FOR_S = 3.0  # > rejection_span_s (2 s): the gate is suspended and the prism pulled in
WRONG_OFFSET_N_M = np.array([1.5, -1.0, 0.2])  # another prism, standing, 1.8 m away


@cache
def _wrong_prism() -> tuple[SimResult, RtsObservations, PipelineOptions]:
    s = simulate("tractor", 0, rts_rate_hz=20.0)
    r = s.rts
    xyz = np.array([polar_to_cartesian(d, h, v) for d, h, v in zip(r.D_m, r.Hz_rad, r.V_rad,
                                                                    strict=True)])
    wrong = (r.t_s >= T_WRONG_S) & (r.t_s < T_WRONG_S + WRONG_FOR_S)
    xyz[wrong] = xyz[np.searchsorted(r.t_s, T_WRONG_S)] + WRONG_OFFSET_N_M
    D, Hz, V = cartesian_to_polar(xyz)
    po = PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                         tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                         s.helmert.transform(), latency_s=0.03)
    return s, RtsObservations(r.t_s, D, Hz, V, r.t_arrival_s), po


def _errors_m(s: SimResult, r: EskfResult) -> np.ndarray:
    p = np.column_stack([r.attitude.extras[f"eskf_poi_{a}"] for a in "xyz"])
    truth = interpolate_truth(s.truth.t_s, s.truth.p_poi_n_m, s.imu.t_s)
    return np.asarray(np.linalg.norm(p - truth, axis=1))


def test_a_forced_pull_is_not_valid_and_the_filter_comes_back() -> None:
    s, obs, po = _wrong_prism()
    o = EskfOptions(mode="vehicle")
    r = run_eskf_c(s.imu, obs, po, o)
    t, valid, e = s.imu.t_s, r.attitude.valid, _errors_m(s, r)
    assert valid[t < T_WRONG_S].sum() > 1000 and e[valid & (t < T_WRONG_S)].max() < 0.01
    # from the 5th rejection on (0.25 s at 20 Hz, + latency) until the right prism is back
    pulled = (t >= T_WRONG_S + 0.5) & (t < T_WRONG_S + WRONG_FOR_S)
    assert not np.any(valid & pulled) and np.any(e[pulled] > 1.0)  # pulled onto the wrong one
    after = t >= T_WRONG_S
    assert e[valid & after].max() < 0.01  # never valid and wrong
    later = t >= T_WRONG_S + WRONG_FOR_S + 10.0
    assert (valid & later).sum() > 0.9 * later.sum()  # back, and valid again
    assert np.sqrt(np.mean(e[valid & later] ** 2)) < 0.005
    assert r.counters["rts_rejected_nis"] < 150  # the wrong prism's 60 rows, and the way back


def test_forced_pull_same_in_python_and_c() -> None:
    s, obs, po = _wrong_prism()
    o = EskfOptions(mode="vehicle")
    py, c = run_eskf(s.imu, obs, po, o), run_eskf_c(s.imu, obs, po, o)
    assert py.counters == c.counters
    assert np.array_equal(py.attitude.valid, c.attitude.valid)
