"""Smooth analytic time profiles for the simulated trajectories.

Motions are built from *blends*: a value moves from one level to the next along the C⁴
"smootherstep" polynomial of degree 9, whose first four derivatives vanish at both ends. A
piecewise profile of such blends is therefore C⁴ in time, so finite differences of it (the ideal
IMU) are accurate to ~1e-9 even next to a knot, and its integral is available in closed form.
:class:`CumulativeIntegral` integrates any smooth function by Gauss–Legendre quadrature on a grid
aligned with the knots, so quantities without a closed form (the no-spin angle of the pole, the
tractor's position) are still exact to rounding and can be evaluated at any time.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

BLEND_PEAK_SLOPE = 315.0 / 128.0  # max of d/du blend(u), at u = 1/2


def blend(u: ArrayLike) -> Array:
    """C⁴ smootherstep 0 → 1 for ``u`` in [0, 1] (clipped outside), degree-9 polynomial."""
    x = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    lower = x <= 0.5
    y = np.where(lower, x, 1.0 - x)  # symmetry s(u) = 1 − s(1 − u): accurate at both ends
    p = y**5 * (126.0 + y * (-420.0 + y * (540.0 + y * (-315.0 + y * 70.0))))
    return np.where(lower, p, 1.0 - p)


def blend_slope(u: ArrayLike) -> Array:
    """Derivative of :func:`blend` with respect to ``u`` (zero outside [0, 1])."""
    x = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return 630.0 * x**4 * (1.0 - x) ** 4


def blend_integral(u: ArrayLike) -> Array:
    """∫₀ᵘ blend, for ``u`` in [0, 1] (clipped); equals 1/2 at ``u = 1``."""
    x = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    lower = x <= 0.5
    y = np.where(lower, x, 1.0 - x)  # ∫₀ᵘ s = u − 1/2 + ∫₀^{1−u} s for the upper half
    p = y**6 * (21.0 + y * (-60.0 + y * (67.5 + y * (-35.0 + y * 7.0))))
    return np.where(lower, p, x - 0.5 + p)


class BlendProfile:
    """Piecewise profile through knots ``(t_i, v_i)``, blending ``v_i → v_{i+1}`` on each span.

    Values may be scalars (``values`` shape (m,)) or vectors ((m, d)). Before the first knot the
    profile holds ``v_0``, after the last ``v_{m-1}``. Equal consecutive values give a hold.
    """

    def __init__(self, times_s: ArrayLike, values: ArrayLike) -> None:
        """Validate and store the knots (strictly increasing times, at least one knot)."""
        t = np.asarray(times_s, dtype=float).reshape(-1)
        v = np.asarray(values, dtype=float)
        if t.size < 1 or v.shape[0] != t.size:
            raise ValueError("BlendProfile: need as many values as knot times (≥ 1)")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("BlendProfile: knot times must increase strictly")
        self.times_s = t
        self.values = v
        spans = np.diff(t)
        dv = np.diff(v, axis=0)
        # integral of each complete span: v_i·T + Δv·T/2
        expand = (slice(None),) + (None,) * (v.ndim - 1)
        full = v[:-1] * spans[expand] + 0.5 * dv * spans[expand]
        zero = np.zeros((1, *v.shape[1:]))
        self._cum = np.concatenate([zero, np.cumsum(full, axis=0)]) if t.size > 1 else zero

    def _locate(self, t_s: ArrayLike) -> tuple[Array, np.ndarray, Array, Array]:
        t = np.asarray(t_s, dtype=float)
        if self.times_s.size == 1:
            i = np.zeros(t.shape, dtype=int)
            return t, i, np.zeros(t.shape), np.ones(t.shape)
        i = np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0,
                    self.times_s.size - 2)
        span = self.times_s[i + 1] - self.times_s[i]
        u = (t - self.times_s[i]) / span
        return t, i, u, span

    def _dv(self, i: np.ndarray) -> Array:
        if self.times_s.size == 1:
            return np.zeros(i.shape + self.values.shape[1:])
        return self.values[i + 1] - self.values[i]

    def _col(self, x: Array) -> Array:
        return x.reshape(x.shape + (1,) * (self.values.ndim - 1))

    def value(self, t_s: ArrayLike) -> Array:
        """Profile value at ``t_s`` (any shape); vector profiles append their dimension."""
        _, i, u, _ = self._locate(t_s)
        return self.values[i] + self._dv(i) * self._col(blend(u))

    def derivative(self, t_s: ArrayLike) -> Array:
        """Exact time derivative of the profile at ``t_s``."""
        _, i, u, span = self._locate(t_s)
        return self._dv(i) * self._col(blend_slope(u) / span)

    def integral(self, t_s: ArrayLike) -> Array:
        """Exact ∫ from the first knot to ``t_s`` (extends with the end values outside)."""
        t, i, u, span = self._locate(t_s)
        if self.times_s.size == 1:
            return self.values[i] * self._col(t - self.times_s[0])
        uc = np.clip(u, 0.0, 1.0)
        inside = (self.values[i] * self._col(uc * span)
                  + self._dv(i) * self._col(blend_integral(uc) * span))
        before = self.values[0] * self._col(np.minimum(t - self.times_s[0], 0.0))
        after = self.values[-1] * self._col(np.maximum(t - self.times_s[-1], 0.0))
        return self._cum[i] + inside + before + after


class ProfileBuilder:
    """Builds a :class:`BlendProfile` move by move (blend to a value, or hold)."""

    def __init__(self, t0_s: float, value: ArrayLike) -> None:
        """Start at time ``t0_s`` with ``value``."""
        self.times = [float(t0_s)]
        self.values = [np.asarray(value, dtype=float)]

    @property
    def t(self) -> float:
        """Time of the last knot (s)."""
        return self.times[-1]

    @property
    def last(self) -> Array:
        """Value at the last knot."""
        return self.values[-1]

    def to(self, duration_s: float, value: ArrayLike) -> None:
        """Blend to ``value`` over ``duration_s`` (> 0)."""
        if duration_s <= 0.0:
            raise ValueError("profile move needs a positive duration")
        self.times.append(self.times[-1] + float(duration_s))
        self.values.append(np.asarray(value, dtype=float))

    def hold(self, duration_s: float) -> None:
        """Keep the current value for ``duration_s`` (ignored if ≤ 0)."""
        if duration_s > 0.0:
            self.to(duration_s, self.values[-1])

    def build(self) -> BlendProfile:
        """The profile through the knots so far."""
        return BlendProfile(self.times, np.stack(self.values))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class CumulativeIntegral:
    """``F(t) = ∫_{t_a}^{t} f(s) ds`` of a smooth vectorised ``f`` by 8-point Gauss–Legendre.

    ``breakpoints`` (e.g. the knots of the profiles ``f`` is made of) are grid nodes, each span
    being split into steps ≤ ``max_step_s``, so the quadrature never straddles a knot. Outside
    [first, last breakpoint] ``f`` must vanish (the integral is held constant there).
    """

    def __init__(self, f: Callable[[Array], Array], breakpoints_s: ArrayLike,
                 max_step_s: float = 0.05) -> None:
        """Tabulate the integral at the grid nodes."""
        b = np.unique(np.asarray(breakpoints_s, dtype=float))
        nodes = [b[:1]]
        for a, c in itertools.pairwise(b):
            k = max(1, int(np.ceil((c - a) / max_step_s)))
            nodes.append(np.linspace(a, c, k + 1)[1:])
        self.nodes_s = np.concatenate(nodes)
        self._f = f
        if self.nodes_s.size == 1:
            sample = np.asarray(f(self.nodes_s))
            self._cum = np.zeros((1, *sample.shape[1:]))
            return
        pieces = self._gl(self.nodes_s[:-1], self.nodes_s[1:])
        zero = np.zeros((1, *pieces.shape[1:]))
        self._cum = np.concatenate([zero, np.cumsum(pieces, axis=0)])

    def _gl(self, a: Array, b: Array) -> Array:
        half = 0.5 * (b - a)
        s = (0.5 * (a + b))[:, None] + half[:, None] * _GL_X[None, :]
        vals = np.asarray(self._f(s.reshape(-1)))
        vals = vals.reshape(s.shape + vals.shape[1:])
        w = _GL_W.reshape((1, -1) + (1,) * (vals.ndim - 2))
        return np.sum(vals * w, axis=1) * half.reshape((-1,) + (1,) * (vals.ndim - 2))

    def __call__(self, t_s: ArrayLike) -> Array:
        """Integral at ``t_s`` (1-D array), exact to quadrature rounding."""
        t = np.clip(np.asarray(t_s, dtype=float).reshape(-1), self.nodes_s[0], self.nodes_s[-1])
        i = np.clip(np.searchsorted(self.nodes_s, t, side="right") - 1, 0,
                    max(self.nodes_s.size - 2, 0))
        if self.nodes_s.size == 1:
            return self._cum[i]
        return self._cum[i] + self._gl(self.nodes_s[i], t)
