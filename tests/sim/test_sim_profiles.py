"""Blends, blend profiles and the cumulative quadrature the trajectories are made of."""

from __future__ import annotations

import numpy as np
import pytest

from prism_ecu.fusion.rotation import R_from_rotvec
from prism_ecu.sim.profiles import (
    BLEND_PEAK_SLOPE,
    BlendProfile,
    CumulativeIntegral,
    blend,
    blend_integral,
    blend_slope,
)
from prism_ecu.sim.trajectory import exp_so3, rot_z_stack


def test_blend_ends_and_smoothness() -> None:
    u = np.linspace(0.0, 1.0, 100001)
    s = blend(u)
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) >= 0.0)
    du = u[1] - u[0]
    np.testing.assert_allclose(np.gradient(s, du), blend_slope(u), atol=1e-6)
    assert np.max(blend_slope(u)) == pytest.approx(BLEND_PEAK_SLOPE, rel=1e-9)
    # the first four derivatives vanish at the ends: s(u) = O(u⁵)
    assert blend(1e-3) < 2e-13 and 1.0 - blend(1.0 - 1e-3) < 2e-13
    assert blend_integral(1.0) == pytest.approx(0.5, abs=1e-15)
    trapz = np.sum(0.5 * (s[1:] + s[:-1])) * du
    assert blend_integral(1.0) == pytest.approx(trapz, abs=1e-9)


def test_profile_value_derivative_integral() -> None:
    p = BlendProfile([1.0, 3.0, 4.0, 7.0], [[0.0, 1.0], [2.0, 1.0], [2.0, -1.0], [-1.0, 0.0]])
    t = np.linspace(0.0, 8.0, 80001)
    v = p.value(t)
    np.testing.assert_allclose(v[t < 1.0], np.tile([0.0, 1.0], ((t < 1.0).sum(), 1)))
    np.testing.assert_allclose(p.value([3.0, 7.5]), [[2.0, 1.0], [-1.0, 0.0]])
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(v, dt, axis=0), p.derivative(t), atol=1e-6)
    num = np.concatenate([[[0.0, 0.0]],
                          np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)])
    np.testing.assert_allclose(p.integral(t) - p.integral(0.0), num, atol=1e-7)


def test_profile_rejects_bad_knots() -> None:
    with pytest.raises(ValueError):
        BlendProfile([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError):
        BlendProfile([0.0, 1.0], [1.0])


def test_cumulative_integral_exact_for_smooth_function() -> None:
    def f(t: np.ndarray) -> np.ndarray:
        return np.where((t >= 0.0) & (t <= 10.0), np.cos(3.0 * t) + t**2, 0.0)

    F = CumulativeIntegral(f, [0.0, 2.5, 10.0], max_step_s=0.1)
    t = np.array([0.0, 0.123, 2.5, 6.789, 10.0, 12.0])
    exact = np.sin(3.0 * np.minimum(t, 10.0)) / 3.0 + np.minimum(t, 10.0) ** 3 / 3.0
    np.testing.assert_allclose(F(t), exact, rtol=0, atol=1e-12)


def test_batched_rotations_match_rotation_module() -> None:
    rng = np.random.default_rng(0)
    r = rng.normal(size=(20, 3)) * np.logspace(-9, 0.5, 20)[:, None]
    R = exp_so3(r)
    for k in range(20):
        np.testing.assert_allclose(R[k], R_from_rotvec(r[k]), atol=1e-15)
    a = rng.uniform(-4, 4, 5)
    for k, Rz in enumerate(rot_z_stack(a)):
        np.testing.assert_allclose(Rz, R_from_rotvec([0.0, 0.0, a[k]]), atol=1e-15)
