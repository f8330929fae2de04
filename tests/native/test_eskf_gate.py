"""The χ² gate against simulated outliers (reflections, a wrong prism re-acquired after a
dropout): outliers are rejected and a run of rejections shorter than ``rejection_span_s`` is
never forced into the filter — same decisions in the Python reference and in the C core."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np

from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.native.eskf import run_eskf_c
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sim.rts_model import RtsErrorModel

EVENTS = RtsErrorModel(dropouts_per_min=3.0, reflection_probability=0.01,
                       wrong_prism_probability=0.6, wrong_prism_s=(1.0, 1.8))


@cache
def _sim() -> SimResult:
    return simulate("tractor", 14, rts_errors=EVENTS, passes=2, duration_s=80.0)


def _pipeline(s: SimResult) -> PipelineOptions:
    return PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           s.helmert.transform(), latency_s=0.03)


def _poi_error_m(s: SimResult, r: EskfResult) -> float:
    ok = r.attitude.valid
    p = np.column_stack([r.attitude.extras[f"eskf_poi_{a}"] for a in "xyz"])
    return float(np.sqrt(np.mean(np.sum((p[ok] - s.truth.p_poi_n_m[ok]) ** 2, axis=1))))


def test_wrong_prism_is_rejected_not_forced_in() -> None:
    s = _sim()
    assert s.rts_outlier is not None and s.rts_outlier.sum() >= 5
    r = run_eskf_c(s.imu, s.rts, _pipeline(s), EskfOptions(mode="vehicle"))
    accepted = r.rts_columns["eskf_accepted"] == 1.0
    # at most one gets in: a run of rejections that began before a dropout can reach the span
    assert np.sum(accepted & s.rts_outlier) <= 1
    assert _poi_error_m(s, r) < 0.02
    longer = run_eskf_c(s.imu, s.rts, _pipeline(s),
                        EskfOptions(mode="vehicle", rejection_span_s=5.0))
    assert not np.any((longer.rts_columns["eskf_accepted"] == 1.0) & s.rts_outlier)
    # the old rule (forced after 5 rejections whatever their span) lets the wrong prism in
    old = run_eskf_c(s.imu, s.rts, _pipeline(s),
                     EskfOptions(mode="vehicle", rejection_span_s=0.0))
    assert np.sum((old.rts_columns["eskf_accepted"] == 1.0) & s.rts_outlier) >= 3
    # … and since a forced pull moves the position only and is not valid until an update passes
    # the gate, those pulls no longer spoil the valid POI (they did: > 5× before that rule)
    assert _poi_error_m(s, old) < 0.02


def test_gate_decisions_match_the_python_reference() -> None:
    s = _sim()
    for span in (2.0, 0.0):
        o = EskfOptions(mode="vehicle", rejection_span_s=span)
        ref = run_eskf(s.imu, s.rts, _pipeline(s), o)
        got = run_eskf_c(s.imu, s.rts, _pipeline(s), o)
        assert ref.counters == got.counters
        a, b = ref.rts_columns["eskf_accepted"], got.rts_columns["eskf_accepted"]
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        ok = ref.attitude.valid
        assert np.array_equal(ok, got.attitude.valid)
        for name in ("roll_rad", "pitch_rad", "yaw_rad"):
            d = getattr(ref.attitude, name)[ok] - getattr(got.attitude, name)[ok]
            assert np.max(np.abs(np.arctan2(np.sin(d), np.cos(d)))) <= 1e-9


def test_span_setting_is_validated() -> None:
    import pytest
    with pytest.raises(ValueError, match="rejection_span_s"):
        dataclasses.replace(EskfOptions(), rejection_span_s=-1.0)
