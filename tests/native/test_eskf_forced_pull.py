"""Vehicle mode, a wrong prism tracked longer than the gate's ``rejection_span_s``: once a run of
rejections is long enough to suspend the gate, the samples are not valid, and a forced pull keeps
them not valid until an RTS update passes the gate again — the pull moves the state by metres
and its covariance does not grow, so the σ alone would call it valid. The same in the Python
reference and the C core. (What this does not cover, measured: the filter stays lost after such
a pull, and later updates that pass the gate make some of its samples valid again while they
are decimetres off; docs/eskf.md, Validity flag.)"""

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


def test_a_forced_pull_is_not_valid_until_an_update_passes_the_gate() -> None:
    s, obs, po = _wrong_prism()
    o = EskfOptions(mode="vehicle")
    r = run_eskf_c(s.imu, obs, po, o)
    t, valid, e = s.imu.t_s, r.attitude.valid, _errors_m(s, r)
    assert valid[t < T_WRONG_S].sum() > 1000 and e[valid & (t < T_WRONG_S)].max() < 0.01
    # from the 5th rejection on (0.25 s at 20 Hz, + latency) through the pull: never valid
    window = (t >= T_WRONG_S + 0.5) & (t < T_WRONG_S + WRONG_FOR_S + 12.0)
    assert not np.any(valid & window)
    assert np.any(e[window] > 0.1)  # while the filter was decimetres to metres off


def test_forced_pull_same_in_python_and_c() -> None:
    s, obs, po = _wrong_prism()
    o = EskfOptions(mode="vehicle")
    py, c = run_eskf(s.imu, obs, po, o), run_eskf_c(s.imu, obs, po, o)
    assert py.counters == c.counters
    assert np.array_equal(py.attitude.valid, c.attitude.valid)
