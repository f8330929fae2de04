"""The online fusion reads the estimator's newest state once per change, not once per output."""

import numpy as np

from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.online import FusionGeometry, OnlineFusion

L_PRISM = (0.0, 0.0, 0.1)
L_POI = (0.0, 0.0, -1.0)


class CountingEstimator:
    """A level eskf stand-in whose position state follows the samples; counts state() reads."""

    def __init__(self) -> None:
        self.x = np.zeros(20)
        self.x[0] = 1.0
        self.P = np.eye(19) * 1e-6
        self.ready = self.initialised = True
        self.reads = 0
        self.yaw_resets = 0

    def update(self, t_s, gyro_rad_s, accel_m_s2):
        self.x[4] = t_s  # the IMU position moves with every sample

    def attitude_rad(self):
        return (0.0, 0.0, 0.0)

    def reset_yaw(self, yaw_rad=0.0):
        self.x[5] += 1.0

    def diagnostics(self):
        return {}

    def state(self):
        self.reads += 1
        return self.x.copy(), self.P.copy()


def _fusion(est):
    f = OnlineFusion(est, FusionGeometry(L_PRISM, L_POI, Helmert.identity()))
    for t in (9.98, 10.0):
        f.on_imu(t, np.zeros(3), np.array([0.0, 0.0, 9.81]))
    assert f.on_rts(9.99, 10.0, 20.0, 0.3, 1.5)
    return f


def test_one_read_per_sample_and_fresh_after_each_change():
    est = CountingEstimator()
    f = _fusion(est)
    reads = est.reads
    outputs = [f.state_at(10.0 + 0.001 * i) for i in range(5)]  # five outputs of one slot
    assert est.reads == reads + 1
    assert all(s is not None and np.isclose(s.poi_n_m[0], 10.0) for s in outputs)
    f.on_imu(10.01, np.zeros(3), np.array([0.0, 0.0, 9.81]))  # a new sample: read again
    s = f.state_at(10.01)
    assert est.reads == reads + 2 and np.isclose(s.poi_n_m[0], 10.01)
    f.reset_yaw(0.0)  # a command changes the state too
    s = f.state_at(10.01)
    assert est.reads == reads + 3 and np.isclose(s.poi_n_m[1], 1.0)


def test_prism_velocity_is_fitted_on_demand_from_the_states_own_epochs():
    est = CountingEstimator()
    f = _fusion(est)
    for k in range(1, 5):  # a moving prism: epochs 20 ms apart, 1 m/s along Hz's direction
        t = 10.0 + 0.02 * k
        f.on_imu(t, np.zeros(3), np.array([0.0, 0.0, 9.81]))
        f.on_rts(t - 0.01, t, 20.0 + 0.02 * k, 0.3, 1.5)
    state = f.state_at(10.08)
    expected = f.prism_velocity_n_m_s().copy()
    assert np.linalg.norm(expected) > 0.5
    f.on_imu(10.1, np.zeros(3), np.array([0.0, 0.0, 9.81]))
    f.on_rts(10.09, 10.1, 25.0, 0.3, 1.5)  # a jump: the newest fit is now different
    assert not np.allclose(f.prism_velocity_n_m_s(), expected)
    assert np.allclose(state.velocity_n_m_s, expected)  # the state keeps its own epochs
