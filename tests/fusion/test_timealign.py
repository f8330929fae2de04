"""Attitude at the RTS epoch: slerp interpolation, the paper's latest-on-arrival, latency."""

import math

import numpy as np
import pytest

from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.polar import cartesian_to_polar
from prism_ecu.fusion.rotation import R_body_to_nav_zyx_batch
from prism_ecu.fusion.samples import RtsObservations
from prism_ecu.fusion.timealign import attitude_at, rts_epochs_s


def ramp_series(n=101, dt=0.01, rate=(0.5, -0.3, 1.0)):
    t = np.arange(n) * dt
    return AttitudeSeries(t_s=t, roll_rad=rate[0] * t, pitch_rad=rate[1] * t,
                          yaw_rad=rate[2] * t, valid=np.ones(n, bool),
                          extras={"alpha_dyn": np.linspace(0.9, 1.0, n)})


def test_interpolation_between_samples():
    s = ramp_series(rate=(0.0, 0.0, 1.0))  # pure yaw ramp: slerp is exactly linear in yaw
    p = attitude_at(s, np.array([0.005, 0.0125, 0.5]), "interpolate")
    assert p.valid.all()
    np.testing.assert_allclose(p.yaw_rad, [0.005, 0.0125, 0.5], atol=1e-12)
    np.testing.assert_allclose(p.extras["alpha_dyn"][0], 0.9005, atol=1e-12)
    np.testing.assert_allclose(p.t_attitude_s, [0.005, 0.0125, 0.5])


def test_interpolation_of_combined_rotation_is_close_to_linear_for_small_steps():
    s = ramp_series()
    p = attitude_at(s, np.array([0.505]), "interpolate")
    # 10 ms steps at ≤ 1 rad/s: slerp and linear Euler interpolation agree to ~1e-5 rad.
    np.testing.assert_allclose([p.roll_rad[0], p.pitch_rad[0], p.yaw_rad[0]],
                               [0.2525, -0.1515, 0.505], atol=2e-5)


def test_latest_takes_the_newest_sample_at_or_before_the_query():
    s = ramp_series(rate=(0.0, 0.0, 1.0))
    p = attitude_at(s, np.array([0.0149, 0.02, 0.9999]), "latest")
    np.testing.assert_allclose(p.yaw_rad, [0.01, 0.02, 0.99], atol=1e-12)
    np.testing.assert_allclose(p.t_attitude_s, [0.01, 0.02, 0.99])


def test_queries_outside_or_on_invalid_samples_are_invalid():
    s = ramp_series()
    valid = s.valid.copy()
    valid[50] = False
    s = AttitudeSeries(s.t_s, s.roll_rad, s.pitch_rad, s.yaw_rad, valid)
    q = np.array([-0.001, 0.495, 0.505, 1.0, 1.001, np.nan])
    p = attitude_at(s, q, "interpolate")
    assert p.valid.tolist() == [False, False, False, True, False, False]
    assert np.isnan(p.roll_rad[~p.valid]).all()
    p = attitude_at(s, q, "latest")
    assert p.valid.tolist() == [False, True, False, True, True, False]


def test_epochs_from_arrival_minus_latency():
    t = np.array([1.0, np.nan, 3.0])
    arrival = np.array([1.04, 2.05, 3.03])
    np.testing.assert_allclose(rts_epochs_s(t, arrival, "measured", 0.03), [1.0, 2.02, 3.0])
    np.testing.assert_allclose(rts_epochs_s(t, arrival, "arrival", 0.03), [1.01, 2.02, 3.0])
    with pytest.raises(ValueError, match="arrival"):
        rts_epochs_s(t, None, "arrival", 0.03)


def test_pipeline_interpolation_beats_latest_on_a_moving_rod():
    """A rod swinging at 40°/s: latest-on-arrival (40 ms late) costs centimetres, the
    interpolated attitude at the true epoch gives the POI to sub-mm."""
    dt = 0.01
    t = np.arange(0, 5, dt)
    roll = np.radians(30) * np.sin(2 * math.pi * 0.2 * t)
    pitch = np.radians(20) * np.sin(2 * math.pi * 0.3 * t)
    yaw = np.full_like(t, 0.3)
    series = AttitudeSeries(t, roll, pitch, yaw, np.ones(len(t), bool))
    lever_b = np.array([0.0, 0.0, -0.992 - 0.0756])
    t_rts = np.arange(0.513, 4.9, 0.2)
    R = R_body_to_nav_zyx_batch(
        np.radians(30) * np.sin(2 * math.pi * 0.2 * t_rts),
        np.radians(20) * np.sin(2 * math.pi * 0.3 * t_rts), np.full_like(t_rts, 0.3))
    poi = np.array([5.0, 8.0, -1.5])
    prism = poi - R @ lever_b
    D, Hz, V = cartesian_to_polar(prism)
    rts = RtsObservations(t_s=t_rts, D_m=D, Hz_rad=Hz, V_rad=V, t_arrival_s=t_rts + 0.04)
    base = dict(lever_arm_imu_to_prism_m=(0, 0, 0.0756), lever_arm_imu_to_poi_m=(0, 0, -0.992),
                helmert=Helmert.identity())
    interp = process_epochs(rts, series, PipelineOptions(**base, pairing="interpolate"))
    latest = process_epochs(rts, series, PipelineOptions(**base, pairing="latest"))
    arrival = process_epochs(rts, series, PipelineOptions(**base, pairing="interpolate",
                                                          epoch_source="arrival",
                                                          latency_s=0.04))

    def err(cols):
        return np.linalg.norm(np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
                              - poi, axis=1)

    assert err(interp).max() < 5e-4
    assert err(arrival).max() < 5e-4
    assert err(latest).max() > 0.01
    np.testing.assert_allclose(interp["t"], t_rts)
    assert (interp["valid"] == 1).all()
