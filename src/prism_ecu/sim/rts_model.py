"""RTS sensor model: epochs, polar observations of the prism centre, noise and latency.

The prism truth in N is mapped to the instrument frame by the inverse Helmert
(``p_RTS = Rᵀ(p_N − t)/s``), converted to ``(D, Hz, V)`` by :mod:`prism_ecu.fusion.polar`
(Hz clockwise, docs/frames.md) and disturbed with white noise: σ_D = a + b·D (1 mm + 1.5 ppm),
σ_Hz = σ_V = 1″. Epochs are on the IMU clock at ``rate_hz`` with a small sampling jitter; the
arrival time adds a latency and a uniform jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.polar import cartesian_to_polar
from prism_ecu.fusion.samples import RtsObservations

Array = NDArray[np.float64]
ARCSEC = np.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class RtsErrorModel:
    """1-σ measurement noise and the epoch jitter of the RTS."""

    distance_sigma_m: float = 1e-3
    distance_sigma_ppm: float = 1.5
    angle_sigma_arcsec: float = 1.0
    """σ of Hz and of V, each."""
    sampling_jitter_s: float = 0.002
    """Epochs are ``t0 + k/rate`` plus uniform ±this."""

    def distance_sigma(self, D_m: ArrayLike) -> Array:
        """σ_D (m) for slant distances ``D_m``: constant + ppm part, as on datasheets."""
        return self.distance_sigma_m + 1e-6 * self.distance_sigma_ppm * np.asarray(D_m)


def rts_epochs(rng: np.random.Generator, imu_t_s: Array, rate_hz: float,
               sampling_jitter_s: float, ideal: bool) -> Array:
    """Measurement epochs (IMU clock) within the IMU record.

    Ideal: exactly every ``fs/rate``-th IMU sample time when that ratio is an integer (else a
    jitter-free grid from the first IMU sample). Otherwise a grid with a random phase plus
    uniform sampling jitter.
    """
    t_first, t_last = float(imu_t_s[0]), float(imu_t_s[-1])
    fs = (len(imu_t_s) - 1) / (t_last - t_first)
    step = fs / rate_hz
    if ideal:
        if abs(step - round(step)) < 1e-9:
            return imu_t_s[:: round(step)].copy()
        return t_first + np.arange(int((t_last - t_first) * rate_hz) + 1) / rate_hz
    t0 = t_first + sampling_jitter_s + rng.uniform(0.0, 1.0 / rate_hz)
    t = t0 + np.arange(int((t_last - t0) * rate_hz) + 1) / rate_hz
    t = t + rng.uniform(-sampling_jitter_s, sampling_jitter_s, size=t.size)
    return t[(t >= t_first) & (t <= t_last)]


def observe_prism(p_prism_n_m: Array, helmert: Helmert, model: RtsErrorModel,
                  rng: np.random.Generator | None) -> tuple[Array, Array, Array]:
    """``(D, Hz, V)`` of prism positions in N; noise-free when ``rng`` is None."""
    D, Hz, V = cartesian_to_polar(helmert.apply_inverse(p_prism_n_m))
    if rng is not None:
        D = D + rng.normal(0.0, 1.0, size=D.shape) * model.distance_sigma(D)
        Hz = np.mod(Hz + rng.normal(0.0, model.angle_sigma_arcsec * ARCSEC, size=Hz.shape),
                    2.0 * np.pi)
        V = V + rng.normal(0.0, model.angle_sigma_arcsec * ARCSEC, size=V.shape)
    return D, Hz, V


def simulate_rts(rng: np.random.Generator, t_s: Array, p_prism_n_m: Array, helmert: Helmert,
                 model: RtsErrorModel, latency_s: float, latency_jitter_s: float,
                 ideal: bool) -> RtsObservations:
    """Observations at epochs ``t_s`` of the prism truth ``p_prism_n_m`` (at those epochs)."""
    D, Hz, V = observe_prism(p_prism_n_m, helmert, model, None if ideal else rng)
    if ideal:
        arrival = t_s.copy()
    else:
        arrival = t_s + latency_s + rng.uniform(-latency_jitter_s, latency_jitter_s,
                                                size=t_s.size)
    return RtsObservations(t_s=t_s.copy(), D_m=D, Hz_rad=Hz, V_rad=V, t_arrival_s=arrival)
