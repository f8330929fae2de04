"""RTS polar observations (D, Hz, V) ↔ Cartesian coordinates in the right-handed RTS frame.

The RTS frame has +y along the instrument's horizontal-circle zero (Hz = 0), +x at Hz = +π/2
(Hz runs clockwise seen from above) and +z up along the vertical axis (V = 0 is the zenith).
With Hz clockwise, x = D·sinV·sinHz, y = D·sinV·cosHz, z = D·cosV is right-handed. The paper's
x = R·cos Hz, y = R·sin Hz is left-handed for a clockwise Hz and mirrors the lever arm.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def polar_to_cartesian(D_m: ArrayLike, Hz_rad: ArrayLike, V_rad: ArrayLike) -> Array:
    """Slant distance (m), clockwise Hz and zenith angle V (rad) → ``[..., (x, y, z)]`` in m.

    Vectorised over equal-shaped inputs.
    """
    D = np.asarray(D_m, dtype=float)
    Hz = np.asarray(Hz_rad, dtype=float)
    V = np.asarray(V_rad, dtype=float)
    R_horizontal = D * np.sin(V)
    return np.stack([R_horizontal * np.sin(Hz), R_horizontal * np.cos(Hz), D * np.cos(V)], axis=-1)


def cartesian_to_polar(p_rts_m: ArrayLike) -> tuple[Array, Array, Array]:
    """Inverse of :func:`polar_to_cartesian`: ``(D_m, Hz_rad in [0, 2π), V_rad in [0, π])``."""
    p = np.asarray(p_rts_m, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    D = np.sqrt(x * x + y * y + z * z)
    Hz = np.mod(np.arctan2(x, y), 2.0 * np.pi)
    V = np.arctan2(np.hypot(x, y), z)
    return D, Hz, V
