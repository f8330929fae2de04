"""Tests for prism_ecu.fusion.helmert: 3D Helmert RTS → N and its closed-form LSQ fit."""

from __future__ import annotations

import numpy as np
import pytest

from prism_ecu.fusion.helmert import Helmert, HelmertError, fit_helmert
from prism_ecu.fusion.rotation import rot_x, rot_y, rot_z

ARCSEC = np.pi / (180.0 * 3600.0)


def random_helmert(rng: np.random.Generator) -> Helmert:
    """Any rotation (full-range ZYX angles), scale 0.5..2, translation up to 1e7 m."""
    angles = [rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi / 2, np.pi / 2),
              rng.uniform(-np.pi, np.pi)]
    t = rng.uniform(-1.0, 1.0, 3) * 10.0 ** rng.uniform(0.0, 7.0)
    return Helmert.from_parameters(rng.uniform(0.5, 2.0), angles, t)


def random_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points spread over tens to thousands of metres around an offset of up to 1 km."""
    spread = 10.0 ** rng.uniform(1.0, 3.5)
    return rng.uniform(-1000.0, 1000.0, 3) + spread * rng.standard_normal((n, 3))


def reflect_x() -> np.ndarray:
    return np.diag([-1.0, 1.0, 1.0])


# --- 1. random similarity transforms ------------------------------------------------------------

@pytest.mark.parametrize("seed", range(50))
def test_random_similarity_recovered(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = random_helmert(rng)
    src = random_points(rng, int(rng.integers(4, 21)))
    dst = truth.apply(src)
    fit = fit_helmert(src, dst)
    h = fit.transform
    mag = max(1.0, float(np.max(np.abs(dst))))  # rounding of dst is ~1e-16 of this
    np.testing.assert_allclose(h.R, truth.R, rtol=0, atol=1e-9)
    assert h.scale == pytest.approx(truth.scale, rel=1e-9)
    np.testing.assert_allclose(h.t_m, truth.t_m, rtol=0, atol=1e-9 * mag)
    assert np.linalg.det(h.R) == pytest.approx(1.0, abs=1e-12)
    assert fit.n_points == src.shape[0]
    assert fit.residuals_m.shape == src.shape
    assert fit.residual_norms_m.shape == (src.shape[0],)
    assert np.max(fit.residual_norms_m) < 1e-12 * mag
    assert fit.rms_m < 1e-12 * mag


# --- 2. EPSG Guidance Note 7-2 worked example ---------------------------------------------------

# WGS 72 → WGS 84, position vector transformation (EPSG method 1033):
# tX = tY = 0, tZ = +4.5 m, rX = rY = 0, rZ = +0.554" = 2.685868e-6 rad, dS = +0.219 ppm.
# Hand check with the first-order EPSG matrix, M = 1 + 0.219e-6:
#   X' = M·(X − rZ·Y)     = 3657660.66 − 0.687 + 0.801      = 3657660.774  (published .78)
#   Y' = M·(rZ·X + Y)     = 255768.55 + 9.824 + 0.056        = 255778.430   (published .43)
#   Z' = M·Z + tZ         = 5201382.11 + 1.139 + 4.5         = 5201387.749  (published .75)
EPSG_SRC = np.array([3657660.66, 255768.55, 5201382.11])
EPSG_DST = np.array([3657660.78, 255778.43, 5201387.75])
EPSG_SCALE = 1.0 + 0.219e-6
EPSG_T = [0.0, 0.0, 4.5]


def test_epsg_position_vector_example() -> None:
    h = Helmert.from_parameters(EPSG_SCALE, [0.0, 0.0, 0.554 * ARCSEC], EPSG_T, "position_vector")
    np.testing.assert_allclose(h.apply(EPSG_SRC), EPSG_DST, rtol=0, atol=0.01)
    # Same operation expressed in the coordinate-frame convention (EPSG 1032): rZ = −0.554".
    cf = Helmert.from_parameters(EPSG_SCALE, [0.0, 0.0, -0.554 * ARCSEC], EPSG_T,
                                 "coordinate_frame")
    np.testing.assert_allclose(cf.R, h.R, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cf.apply(EPSG_SRC), h.apply(EPSG_SRC), rtol=0, atol=1e-8)
    # Reverse transformation brings the published target back to the source.
    np.testing.assert_allclose(h.inverse().apply(EPSG_DST), EPSG_SRC, rtol=0, atol=0.01)
    np.testing.assert_allclose(h.apply_inverse(EPSG_DST), EPSG_SRC, rtol=0, atol=0.01)


def test_position_vector_first_order_matches_epsg_matrix() -> None:
    rx, ry, rz = 2e-6, -3e-6, 5e-6
    R = Helmert.from_parameters(1.0, [rx, ry, rz], [0, 0, 0]).R
    epsg = np.array([[1.0, -rz, ry], [rz, 1.0, -rx], [-ry, rx, 1.0]])
    np.testing.assert_allclose(R, epsg, rtol=0, atol=1e-10)
    np.testing.assert_allclose(Helmert.from_parameters(1.0, [rx, ry, rz], [0, 0, 0],
                                                       "coordinate_frame").R,
                               epsg.T, rtol=0, atol=1e-10)


def test_large_rotation_is_exact() -> None:
    # An RTS whose circle zero points 123° away: rz is not small, R must be the exact Rz.
    rz = np.deg2rad(123.0)
    h = Helmert.from_parameters(1.0, [0.0, 0.0, rz], [10.0, 20.0, 30.0])
    np.testing.assert_allclose(h.R, rot_z(rz), rtol=0, atol=1e-15)
    np.testing.assert_allclose(h.apply([1.0, 0.0, 0.0]),
                               [10.0 + np.cos(rz), 20.0 + np.sin(rz), 30.0], atol=1e-12)


# --- 3. degenerate inputs -----------------------------------------------------------------------

GOOD_SRC = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]])


@pytest.mark.parametrize(
    ("src", "dst", "kwargs", "match"),
    [
        (GOOD_SRC[:2], GOOD_SRC[:2], {}, "at least 3"),
        (np.outer(np.arange(5.0), [1.0, 2.0, 3.0]), np.outer(np.arange(5.0), [1.0, 2.0, 3.0]) + 1,
         {}, "collinear"),
        (np.tile([5.0, 6.0, 7.0], (4, 1)), GOOD_SRC, {}, "coincide"),
        (GOOD_SRC, GOOD_SRC[:3], {}, "mismatch"),
        (GOOD_SRC[:, :2], GOOD_SRC[:, :2], {}, r"\(n, 3\)"),
        (GOOD_SRC, np.where(GOOD_SRC == 10.0, np.nan, GOOD_SRC), {}, "non-finite"),
        (np.where(GOOD_SRC == 10.0, np.inf, GOOD_SRC), GOOD_SRC, {}, "non-finite"),
        (GOOD_SRC, GOOD_SRC, {"weights": [1.0, 1.0, -1.0, 1.0]}, "weights"),
        (GOOD_SRC, GOOD_SRC, {"weights": [0.0, 0.0, 0.0, 0.0]}, "positive weight"),
        (GOOD_SRC, GOOD_SRC, {"weights": [1.0, 0.0, 0.0, 1.0]}, "positive weight"),
        (GOOD_SRC, GOOD_SRC, {"weights": [1.0, 1.0, 1.0]}, "length"),
        (GOOD_SRC, GOOD_SRC, {"weights": [1.0, 1.0, np.nan, 1.0]}, "weights"),
    ],
)
def test_degenerate_inputs_raise(src, dst, kwargs, match) -> None:
    with pytest.raises(HelmertError, match=match):
        fit_helmert(src, dst, **kwargs)


def test_helmert_error_is_value_error() -> None:
    assert issubclass(HelmertError, ValueError)


def test_nearly_collinear_respects_tolerance() -> None:
    line = np.outer(np.arange(6.0), [3.0, 4.0, 0.0])
    bent = line + np.array([0.0, 0.0, 1e-6])[None, :] * (np.arange(6.0) % 2)[:, None]
    fit_helmert(bent, bent)  # off-line spread 1e-6 m over 25 m passes the default 1e-9
    with pytest.raises(HelmertError, match="collinear"):
        fit_helmert(bent, bent, collinear_tol=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_mirrored_3d_point_set_raises(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    truth = random_helmert(rng)
    src = random_points(rng, int(rng.integers(4, 12)))
    dst = truth.apply(src @ reflect_x().T)
    with pytest.raises(HelmertError, match="reflection"):
        fit_helmert(src, dst)
    with pytest.raises(HelmertError, match="reflection"):
        fit_helmert(src, dst, fix_scale=True)


@pytest.mark.parametrize("seed", range(20))
def test_coplanar_mirror_is_a_rotation_not_an_error(seed: int) -> None:
    # A planar set and its mirror image are related by a proper rotation: det(UVᵀ) may come out
    # −1 (third singular value 0), the sign correction is legitimate and the fit is exact.
    rng = np.random.default_rng(200 + seed)
    truth = random_helmert(rng)
    n = int(rng.integers(3, 8))
    plane = np.column_stack([rng.uniform(-100, 100, (n, 2)), np.zeros(n)])
    tilt = rot_x(rng.uniform(-1, 1)) @ rot_y(rng.uniform(-1, 1))
    src = plane @ tilt.T + rng.uniform(-50, 50, 3)
    dst = truth.apply(src @ reflect_x().T)
    fit = fit_helmert(src, dst)
    assert np.linalg.det(fit.transform.R) == pytest.approx(1.0, abs=1e-12)
    assert fit.rms_m < 1e-12 * max(1.0, float(np.max(np.abs(dst))))


def test_noisy_nearly_planar_proper_rotation_does_not_raise() -> None:
    # Out-of-plane spread (1 mm) below the noise (1 cm): det(UVᵀ) flips to −1 with a third
    # singular value clearly above rounding for some seeds, yet the data is not mirrored and the
    # fit must go through (a bare "det < 0 and σ3 > 0 → reflection" rule would raise here).
    flipped = 0
    for seed in range(20):
        rng = np.random.default_rng(300 + seed)
        truth = random_helmert(rng)
        n = 8
        src = np.column_stack([rng.uniform(-20, 20, (n, 2)), 1e-3 * rng.standard_normal(n)])
        dst = truth.apply(src) + 1e-2 * rng.standard_normal((n, 3))
        U, D, Vt = np.linalg.svd((dst - dst.mean(0)).T @ (src - src.mean(0)))
        flipped += bool(np.linalg.det(U @ Vt) < 0 and D[2] > 1e-9 * D[0])
        fit = fit_helmert(src, dst)
        assert np.linalg.det(fit.transform.R) == pytest.approx(1.0, abs=1e-12)
        assert fit.rms_m < 0.05
        # the scale is the least-squares optimum for the fitted (sign-corrected) rotation
        xs, xd = src - src.mean(0), dst - dst.mean(0)
        s_opt = np.sum(xd * (xs @ fit.transform.R.T)) / np.sum(xs**2)
        assert fit.transform.scale == pytest.approx(s_opt, rel=1e-12)
    assert flipped >= 3  # the scenario really is exercised


# --- 4. weights and fixed scale -----------------------------------------------------------------

def test_zero_weight_outlier_is_ignored() -> None:
    rng = np.random.default_rng(7)
    truth = random_helmert(rng)
    src = random_points(rng, 10)
    dst = truth.apply(src) + 1e-3 * rng.standard_normal((10, 3))
    dst_bad = dst.copy()
    dst_bad[4] += [500.0, -300.0, 200.0]
    w = np.ones(10)
    w[4] = 0.0
    ref = fit_helmert(np.delete(src, 4, axis=0), np.delete(dst, 4, axis=0))
    fit = fit_helmert(src, dst_bad, weights=w)
    np.testing.assert_allclose(fit.transform.R, ref.transform.R, rtol=0, atol=1e-12)
    assert fit.transform.scale == pytest.approx(ref.transform.scale, rel=1e-12)
    np.testing.assert_allclose(fit.transform.t_m, ref.transform.t_m, rtol=0, atol=1e-6)
    assert fit.rms_m == pytest.approx(ref.rms_m, rel=1e-6)
    assert fit.n_points == 10
    assert fit.residual_norms_m[4] > 100.0  # the outlier is still reported
    unweighted = fit_helmert(src, dst_bad)
    assert np.max(np.abs(unweighted.transform.R - ref.transform.R)) > 1e-6


def test_weighted_rms_and_weight_scale_invariance() -> None:
    rng = np.random.default_rng(11)
    truth = random_helmert(rng)
    src = random_points(rng, 12)
    dst = truth.apply(src) + 0.01 * rng.standard_normal((12, 3))
    w = rng.uniform(0.1, 5.0, 12)
    fit = fit_helmert(src, dst, weights=w)
    r = dst - fit.transform.apply(src)
    np.testing.assert_allclose(fit.residuals_m, r, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fit.residual_norms_m, np.linalg.norm(r, axis=1), atol=1e-9)
    expected = np.sqrt(np.sum(w * np.sum(r**2, axis=1)) / np.sum(w))
    assert fit.rms_m == pytest.approx(expected, rel=1e-9)
    assert fit.rms_m != pytest.approx(np.sqrt(np.mean(np.sum(r**2, axis=1))), rel=1e-3)
    scaled = fit_helmert(src, dst, weights=1000.0 * w)
    np.testing.assert_allclose(scaled.transform.R, fit.transform.R, rtol=0, atol=1e-12)
    assert scaled.rms_m == pytest.approx(fit.rms_m, rel=1e-9)
    plain = fit_helmert(src, dst)
    assert plain.rms_m == pytest.approx(np.sqrt(np.mean(plain.residual_norms_m**2)), rel=1e-12)


@pytest.mark.parametrize("fix_scale", [False, True])
def test_weighted_fit_is_least_squares_optimum(fix_scale: bool) -> None:
    rng = np.random.default_rng(5)
    truth = random_helmert(rng)
    src = random_points(rng, 9)
    dst = truth.apply(src) + 0.05 * rng.standard_normal((9, 3))
    w = rng.uniform(0.2, 3.0, 9)
    best = fit_helmert(src, dst, weights=w, fix_scale=fix_scale).transform

    def cost(h: Helmert) -> float:
        return float(np.sum(w * np.sum((dst - h.apply(src)) ** 2, axis=1)))

    c0 = cost(best)
    for k in range(7):
        if fix_scale and k == 0:
            continue
        for step in (-1e-5, 1e-5):
            d = np.zeros(7)
            d[k] = step
            h = Helmert(best.scale * (1 + d[0]), best.R @ rot_z(d[3]) @ rot_y(d[2]) @ rot_x(d[1]),
                        best.t_m + 1e3 * d[4:])
            assert cost(h) >= c0 * (1 - 1e-12)


def test_fix_scale_returns_unit_scale_and_best_rotation() -> None:
    rng = np.random.default_rng(3)
    truth = Helmert.from_parameters(1.5, [0.3, -0.2, 2.5], [1e5, -2e5, 300.0])
    src = random_points(rng, 8)
    dst = truth.apply(src)
    fit = fit_helmert(src, dst, fix_scale=True)
    assert fit.transform.scale == 1.0
    np.testing.assert_allclose(fit.transform.R, truth.R, rtol=0, atol=1e-12)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    np.testing.assert_allclose(fit.transform.t_m, mu_d - truth.R @ mu_s, rtol=0, atol=1e-6)
    assert fit.rms_m > 1.0  # a wrong (unit) scale leaves residuals
    free = fit_helmert(src, dst)
    assert free.transform.scale == pytest.approx(1.5, rel=1e-12)


# --- 5. round trips -----------------------------------------------------------------------------

@pytest.mark.parametrize("convention", ["position_vector", "coordinate_frame"])
@pytest.mark.parametrize("seed", range(20))
def test_parameters_round_trip(convention, seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    scale = rng.uniform(0.5, 2.0)
    angles = np.array([rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1)])
    t = rng.uniform(-1e6, 1e6, 3)
    h = Helmert.from_parameters(scale, angles, t, convention)
    s2, a2, t2 = h.parameters(convention)
    assert s2 == scale
    np.testing.assert_allclose(a2, angles, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t2, t)
    sign = 1.0 if convention == "position_vector" else -1.0
    rx, ry, rz = sign * angles
    np.testing.assert_allclose(h.R, rot_z(rz) @ rot_y(ry) @ rot_x(rx), rtol=0, atol=1e-15)
    other = "coordinate_frame" if convention == "position_vector" else "position_vector"
    np.testing.assert_allclose(h.parameters(other)[1], -angles, rtol=0, atol=1e-12)


def test_parameters_of_identity() -> None:
    s, a, t = Helmert.identity().parameters()
    assert s == 1.0
    np.testing.assert_array_equal(a, np.zeros(3))
    np.testing.assert_array_equal(t, np.zeros(3))


@pytest.mark.parametrize("seed", range(10))
def test_apply_inverse_and_composition(seed: int) -> None:
    rng = np.random.default_rng(500 + seed)
    h = random_helmert(rng)
    p = random_points(rng, 7)
    q = h.apply(p)
    mag = max(1.0, float(np.max(np.abs(q))))
    np.testing.assert_allclose(h.apply_inverse(q), p, rtol=0, atol=1e-12 * mag)
    inv = h.inverse()
    np.testing.assert_allclose(inv.apply(q), p, rtol=0, atol=1e-12 * mag)
    np.testing.assert_allclose(h.apply(p[0]), q[0], rtol=1e-15, atol=0)  # (3,) input
    # inverse ∘ h has s = 1, R = I, t = 0
    assert inv.scale * h.scale == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(inv.R @ h.R, np.eye(3), rtol=0, atol=1e-15)
    comp_t = inv.scale * (inv.R @ h.t_m) + inv.t_m
    np.testing.assert_allclose(comp_t, np.zeros(3), rtol=0, atol=1e-15 * mag)
    np.testing.assert_allclose(inv.inverse().R, h.R, rtol=0, atol=1e-15)


def test_identity() -> None:
    h = Helmert.identity()
    assert h.is_identity()
    assert Helmert().is_identity()
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(h.apply(p), p)
    assert not Helmert.from_parameters(1.0, [0, 0, 1e-6], [0, 0, 0]).is_identity()
    assert not Helmert(1.0 + 1e-9).is_identity()
    assert not Helmert(t_m=np.array([0.0, 0.0, 1e-6])).is_identity()
    fit = fit_helmert(GOOD_SRC, GOOD_SRC)
    assert fit.transform.is_identity(tol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_three_points_recover_transform_exactly(seed: int) -> None:
    rng = np.random.default_rng(600 + seed)
    truth = random_helmert(rng)
    src = random_points(rng, 3)  # 3 points are always coplanar: no reflection error allowed
    fit = fit_helmert(src, truth.apply(src))
    mag = max(1.0, float(np.max(np.abs(truth.t_m))))
    np.testing.assert_allclose(fit.transform.R, truth.R, rtol=0, atol=1e-9)
    assert fit.transform.scale == pytest.approx(truth.scale, rel=1e-9)
    np.testing.assert_allclose(fit.transform.t_m, truth.t_m, rtol=0, atol=1e-9 * mag)


def test_apply_rejects_bad_shape() -> None:
    with pytest.raises(HelmertError):
        Helmert().apply([1.0, 2.0])
    with pytest.raises(HelmertError):
        Helmert().apply_inverse(np.zeros((4, 2)))


# --- 6. invalid construction --------------------------------------------------------------------

@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"R": np.diag([1.0, 1.0, 1.001])}, "orthonormal"),
        ({"R": np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])}, "orthonormal"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "det"),
        ({"R": -np.eye(3)}, "det"),
        ({"R": np.eye(2)}, "3x3"),
        ({"R": np.full((3, 3), np.nan)}, "finite"),
        ({"scale": 0.0}, "scale"),
        ({"scale": -1.0}, "scale"),
        ({"scale": float("nan")}, "scale"),
        ({"scale": float("inf")}, "scale"),
        ({"t_m": np.array([0.0, np.inf, 0.0])}, "non-finite"),
        ({"t_m": np.zeros(2)}, "3 elements"),
    ],
)
def test_invalid_construction_raises(kwargs, match) -> None:
    with pytest.raises(HelmertError, match=match):
        Helmert(**kwargs)


def test_from_parameters_rejects_bad_input() -> None:
    with pytest.raises(HelmertError, match="convention"):
        Helmert.from_parameters(1.0, [0, 0, 0], [0, 0, 0], "bursa_wolf")  # type: ignore[arg-type]
    with pytest.raises(HelmertError, match="3 elements"):
        Helmert.from_parameters(1.0, [0, 0], [0, 0, 0])
    with pytest.raises(HelmertError, match="scale"):
        Helmert.from_parameters(-1.0, [0, 0, 0], [0, 0, 0])


def test_helmert_is_immutable() -> None:
    h = Helmert.from_parameters(2.0, [0.1, 0.2, 0.3], [1.0, 2.0, 3.0])
    with pytest.raises(AttributeError):
        h.scale = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        h.R[0, 0] = 5.0
    R = np.eye(3)
    h2 = Helmert(R=R)
    R[0, 0] = 2.0  # the caller's array is copied, not aliased
    assert h2.is_identity()
