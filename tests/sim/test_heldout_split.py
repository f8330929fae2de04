"""The tuning / held-out split of benchmarks/heldout.py: fixed, disjoint and actually wide."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _heldout() -> ModuleType:
    sys.path.insert(0, str(BENCH))  # heldout.py imports its sibling estimators.py
    try:
        spec = importlib.util.spec_from_file_location("heldout_bench", BENCH / "heldout.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))


def test_sets_are_fixed_and_disjoint() -> None:
    h = _heldout()
    tune, held = h.make_jobs("tuning", 12, 3), h.make_jobs("heldout", 12, 3)
    assert [j[3] for j in held] == [j[3] for j in h.make_jobs("heldout", 12, 3)]  # reproducible
    assert {j[1] for j in tune}.isdisjoint({j[1] for j in held})
    assert min(j[1] for j in held) >= h.HELDOUT_FIRST_SEED
    assert [j[3] for j in tune] != [j[3] for j in held]  # different draws, not just seeds
    # every tractor run is scored at 5 and at 20 Hz
    rates = sorted(j[2]["rts_rate_hz"] for j in held if j[0] == "tractor")
    assert rates == [5.0] * 3 + [20.0] * 3


def test_draws_span_the_wide_simulator() -> None:
    h = _heldout()
    jobs = h.make_jobs("heldout", 60, 0)
    motions = {j[2]["motion"] for j in jobs}
    assert len(motions) >= 8
    lat = np.array([j[2]["latency_s"] for j in jobs])
    assert 0.02 <= lat.min() and lat.max() <= 0.06 and np.ptp(lat) > 0.03
    angles = np.array([j[2]["rts_errors"].angle_sigma_arcsec for j in jobs])
    assert 0.5 <= angles.min() and angles.max() <= 2.0
    assert {j[2]["rts_rate_hz"] for j in jobs} == {5.0, 10.0, 20.0}
    assert any(j[2]["rts_errors"].has_events for j in jobs)
    assert any(not j[2]["rts_errors"].has_events for j in jobs)
    assert len({id(j[2]["imu_errors"]) for j in jobs}) == 2  # both IMU presets


def test_vehicle_options_change_the_tractor_runs_only() -> None:
    h = _heldout()
    base = h.make_jobs("tuning", 12, 3)
    flagged = h.make_jobs("tuning", 12, 3, vehicle_mount_poi_sigma_m=0.006, level_roll=True)
    assert [(*j[:2], j[3]) for j in base] == [(*j[:2], j[3]) for j in flagged]
    for b, f in zip(base, flagged, strict=True):
        if b[0] == "pole":
            assert b[2] == f[2]
            continue
        assert f[2]["_eskf"]["vehicle_mount_states"] is True
        assert f[2]["_eskf"]["validity"].poi_sigma_m == 0.006
        assert f[2]["imu_errors"].mount_axis_scale == (0.0, 1.0, 1.0)
        mount = b[2]["imu_errors"].mount_misalignment_deg
        assert f[2]["imu_errors"].mount_misalignment_deg == mount


def test_poi_nees_is_one_for_errors_of_the_stated_size() -> None:
    """The benchmark's NEES: errors drawn with E‖e‖² = σ²_att + tr Σ_RTS give ≈ 1, three times
    larger errors ≈ 9 (an overconfident filter)."""
    from prism_ecu.fusion.eskf.core import rts_covariance_n
    from prism_ecu.fusion.eskf.options import RtsNoiseModel
    from prism_ecu.sim import simulate

    h = _heldout()
    sim = simulate("pole", 1, idle_s=12.0, duration_s=20.0, end_still_s=1.0)
    rng = np.random.default_rng(0)
    n = 4000
    idx = rng.integers(0, len(sim.truth.t_s), size=n)
    t = sim.truth.t_s[idx]
    D = rng.uniform(5.0, 60.0, n)
    Hz = rng.uniform(0.0, 2 * np.pi, n)
    V = rng.uniform(1.3, 1.8, n)
    s_att = rng.uniform(0.5e-3, 3e-3, n)
    nominal = RtsNoiseModel()
    tr = np.array([np.trace(rts_covariance_n(d, hz, v, 1.0, np.eye(3), nominal.distance_sigma(d),
                                             nominal.angle_sigma_rad))
                   for d, hz, v in zip(D, Hz, V, strict=True)])
    e = rng.normal(size=(n, 3)) * np.sqrt((s_att ** 2 + tr) / 3.0)[:, None]
    for k, expected in ((1.0, 1.0), (3.0, 9.0)):
        p = sim.truth.p_poi_n_m[idx] + k * e
        cols = {"t": t, "poi_x": p[:, 0], "poi_y": p[:, 1], "poi_z": p[:, 2], "D": D, "Hz": Hz,
                "V": V, "eskf_poi_attitude_sigma_m": s_att}
        nees = h.poi_nees(sim, cols, np.ones(n, bool), nominal)
        assert abs(nees - expected) < 0.1 * expected, (k, nees)
