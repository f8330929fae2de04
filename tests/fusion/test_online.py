"""Streaming fusion equals the offline pipeline, and propagates the POI between epochs."""

import math

import numpy as np

from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.online import FusionGeometry, OnlineFusion
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.polar import cartesian_to_polar
from prism_ecu.fusion.rotation import R_body_to_nav_zyx_batch
from prism_ecu.fusion.samples import RtsObservations

L_PRISM = (0.0, 0.0, 0.08)
L_POI = (-0.6, 0.0, -2.9)


class TableEstimator:
    """A stand-in estimator that reports a known attitude for each sample time."""

    def __init__(self, t, roll, pitch, yaw):
        self._lookup = {float(ti): (r, p, y) for ti, r, p, y in zip(t, roll, pitch, yaw,
                                                                    strict=True)}
        self._att = (0.0, 0.0, 0.0)
        self.ready = True

    def update(self, t_s, gyro_rad_s, accel_m_s2):
        self._att = self._lookup[t_s]

    def attitude_rad(self):
        return self._att

    def reset_yaw(self, yaw_rad=0.0):
        self._att = (self._att[0], self._att[1], yaw_rad)

    def diagnostics(self):
        return {}


def motion(t):
    roll = np.radians(8) * np.sin(2 * math.pi * 0.4 * t)
    pitch = np.radians(5) * np.sin(2 * math.pi * 0.25 * t + 1.0)
    yaw = 0.2 * t  # turning at 0.2 rad/s
    poi = np.column_stack([10 * np.sin(0.2 * t), 10 * (1 - np.cos(0.2 * t)), 0.02 * t])
    return roll, pitch, yaw, poi


def scenario():
    t_imu = np.round(np.arange(0, 10, 0.01), 6)
    roll, pitch, yaw, _ = motion(t_imu)
    t_rts = np.arange(0.237, 9.8, 0.1)
    r_r, p_r, y_r, poi = motion(t_rts)
    lever_b = np.subtract(L_POI, L_PRISM)
    helmert = Helmert.from_parameters(1.0, (0.0, 0.0, 0.8), (120.0, -40.0, 2.0))
    prism_n = poi - R_body_to_nav_zyx_batch(r_r, p_r, y_r) @ lever_b
    D, Hz, V = cartesian_to_polar(helmert.apply_inverse(prism_n))
    rts = RtsObservations(t_s=t_rts, D_m=D, Hz_rad=Hz, V_rad=V, t_arrival_s=t_rts + 0.035)
    return t_imu, (roll, pitch, yaw), rts, helmert, poi


def run_online(t_imu, att, rts, geometry):
    """Feed IMU and RTS in arrival order, as the runtime would."""
    fusion = OnlineFusion(TableEstimator(t_imu, *att), geometry)
    events = [(t, 0, i) for i, t in enumerate(t_imu)]
    events += [(t, 1, i) for i, t in enumerate(rts.t_arrival_s)]
    out = []
    for _, kind, i in sorted(events):
        if kind == 0:
            out += fusion.on_imu(float(t_imu[i]), np.zeros(3), np.zeros(3))
        else:
            out += fusion.on_rts(float(rts.t_s[i]), float(rts.t_arrival_s[i]), float(rts.D_m[i]),
                                 float(rts.Hz_rad[i]), float(rts.V_rad[i]))
    return fusion, out


def test_online_matches_offline_pipeline():
    t_imu, att, rts, helmert, poi_true = scenario()
    geometry = FusionGeometry(L_PRISM, L_POI, helmert)
    _, epochs = run_online(t_imu, att, rts, geometry)
    series = AttitudeSeries(t_imu, *att, valid=np.ones(len(t_imu), bool))
    offline = process_epochs(rts, series, PipelineOptions(L_PRISM, L_POI, helmert))
    assert len(epochs) == len(rts)
    online_poi = np.array([e.poi_n_m for e in epochs])
    offline_poi = np.column_stack([offline["poi_x"], offline["poi_y"], offline["poi_z"]])
    np.testing.assert_allclose(online_poi, offline_poi, atol=1e-9)
    assert np.abs(online_poi - poi_true).max() < 2e-3  # slerp of a 10 ms step on 3 m


def test_propagation_between_epochs_tracks_a_moving_poi():
    t_imu, att, rts, helmert, _ = scenario()
    keep = t_imu <= 5.29
    fusion, _ = run_online(t_imu[keep], tuple(a[keep] for a in att), rts_cut(rts, 5.29),
                           FusionGeometry(L_PRISM, L_POI, helmert))
    state = fusion.state_at(5.29)
    _, _, _, poi_true = motion(np.array([5.29]))
    assert state is not None and 0.0 < state.rts_age_s < 0.1
    # 2 m/s on a 10 m radius (0.4 m/s²), propagated ≤ 0.1 s with velocity and acceleration.
    assert np.linalg.norm(state.poi_n_m - poi_true[0]) < 0.003
    # The POI velocity is the quadratic fit's slope at the newest epoch.
    tc = np.array([state.t_epoch_s - 1e-3, state.t_epoch_s + 1e-3])
    _, _, _, poi = motion(tc)
    v_true = (poi[1] - poi[0]) / 2e-3
    assert np.linalg.norm(state.poi_velocity_n_m_s - v_true) < 0.03
    assert fusion.state_at(5.29 + 2.0) is None  # never propagated beyond the limit


def rts_cut(rts, t_max):
    keep = rts.t_arrival_s <= t_max
    return RtsObservations(rts.t_s[keep], rts.D_m[keep], rts.Hz_rad[keep], rts.V_rad[keep],
                           rts.t_arrival_s[keep])


def test_rts_epoch_waits_for_the_imu_sample_after_it():
    t_imu, att, rts, helmert, _ = scenario()
    fusion = OnlineFusion(TableEstimator(t_imu, *att), FusionGeometry(L_PRISM, L_POI, helmert))
    for t in t_imu[:50]:  # IMU up to 0.49 s
        fusion.on_imu(float(t), np.zeros(3), np.zeros(3))
    # An epoch at 0.537 s arrives before any IMU sample after it: nothing yet.
    assert fusion.on_rts(0.537, 0.49, float(rts.D_m[3]), float(rts.Hz_rad[3]),
                         float(rts.V_rad[3])) == []
    out = []
    for t in t_imu[50:55]:
        out += fusion.on_imu(float(t), np.zeros(3), np.zeros(3))
    assert len(out) == 1 and out[0].t_s == 0.537


def test_bad_rts_is_counted_not_used():
    t_imu, att, _, helmert, _ = scenario()
    fusion = OnlineFusion(TableEstimator(t_imu, *att), FusionGeometry(L_PRISM, L_POI, helmert))
    fusion.on_imu(0.0, np.zeros(3), np.zeros(3))
    assert fusion.on_rts(float("nan"), 0.0, 10.0, 0.0, 1.5) == []
    assert fusion.on_rts(0.0, 0.0, -1.0, 0.0, 1.5) == []
    assert fusion.rts_rejected == 2 and fusion.last_epoch is None
