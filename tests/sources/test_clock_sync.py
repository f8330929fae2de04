"""MCU → host clock sync: convergence under drift and latency jitter, outliers, resets, jumps.

Simulation: the board sends at 100 Hz; its µs counter runs ``drift_ppm`` fast; the host
receives after 0.2–3 ms (uniform) plus, for 1 % of frames, a 20 ms outlier. Errors are
``to_host(mcu) − (true send time + 0.2 ms floor)``; the floor is what no one-way method sees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_ecu.sources.clock_sync import ClockSync, ClockSyncConfig

FLOOR_S = 0.2e-3
BOUND_S = 60e-6  # |error| after convergence (30 s); measured max ≈ 25 µs, p99 ≈ 20 µs
HOST0_S = 5000.0


def link(seed: int, duration_s: float = 600.0, drift_ppm: float = 50.0, rate_hz: float = 100.0,
         p_outlier: float = 0.01, mcu0_us: int = 3_000_000, t0_s: float = 0.0,
         drift_rate_ppm_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mcu_us, true host send time, host receive time) of a simulated board stream."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz)
    t = t0_s + np.arange(n) / rate_hz + rng.uniform(-50e-6, 50e-6, n)
    ppm = drift_ppm + drift_rate_ppm_s * (t - t0_s)
    mcu_s = np.cumsum(np.diff(t, prepend=t0_s) * (1.0 + ppm * 1e-6))
    mcu = mcu0_us + np.round(mcu_s * 1e6).astype(np.int64)
    latency = rng.uniform(FLOOR_S, 3e-3, n) + np.where(rng.random(n) < p_outlier, 20e-3, 0.0)
    return mcu, HOST0_S + t, HOST0_S + t + latency


def run(cs: ClockSync, mcu: np.ndarray, h_true: np.ndarray, h_rx: np.ndarray,
        after_s: float = 30.0) -> np.ndarray:
    """Feed the stream; errors (s) of to_host for every sample sent ``after_s`` after its start."""
    err = []
    start = h_true[0]
    for m, ht, hr in zip(mcu.tolist(), h_true.tolist(), h_rx.tolist(), strict=True):
        cs.observe(m, hr)
        if ht - start >= after_s:
            err.append(cs.to_host(m) - ht)
    return np.array(err)


def new_sync() -> ClockSync:
    return ClockSync(ClockSyncConfig(latency_floor_s=FLOOR_S))


@pytest.mark.parametrize(("seed", "drift_ppm"), [(0, 50.0), (1, -50.0), (2, 100.0), (3, -100.0)])
def test_ten_minutes_of_drift_and_jitter(seed, drift_ppm):
    cs = new_sync()
    err = run(cs, *link(seed, drift_ppm=drift_ppm))
    st = cs.status
    assert np.abs(err).max() < BOUND_S
    assert abs(err.mean()) < 15e-6
    assert st.synced and st.resets == 0 and st.jumps == 0
    assert st.drift_ppm == pytest.approx(drift_ppm, abs=0.5)
    assert 1e-7 < st.uncertainty_s < 20e-6
    assert st.observations == 60_000 and st.bins >= 50


def test_error_mostly_within_reported_uncertainty():
    cs = new_sync()
    mcu, h_true, h_rx = link(4, duration_s=300.0)
    ratios = []
    for i, (m, ht, hr) in enumerate(zip(mcu.tolist(), h_true.tolist(), h_rx.tolist(),
                                        strict=True)):
        cs.observe(m, hr)
        if i > 3000 and i % 10 == 0:
            ratios.append(abs(cs.to_host(m) - ht) / cs.status.uncertainty_s)
    assert np.percentile(ratios, 95) < 4.0


def test_warm_up_and_sync_flag():
    cs = new_sync()
    assert math.isnan(cs.to_host(123)) and not cs.status.synced
    assert math.isinf(cs.status.uncertainty_s)
    mcu, h_true, h_rx = link(5, duration_s=20.0)
    synced_at = None
    for m, ht, hr in zip(mcu.tolist(), h_true.tolist(), h_rx.tolist(), strict=True):
        cs.observe(m, hr)
        if synced_at is None and cs.status.synced:
            synced_at = ht - h_true[0]
            assert abs(cs.to_host(m) - ht) < 100e-6
    assert synced_at is not None and 9.0 <= synced_at <= 12.0
    # offset: host ≈ MCU + offset at the last observation
    assert cs.status.offset_s == pytest.approx(h_true[-1] - mcu[-1] * 1e-6, abs=100e-6)


def test_many_outliers_do_not_bias_the_envelope():
    cs = new_sync()
    err = run(cs, *link(6, duration_s=180.0, p_outlier=0.2))
    assert np.abs(err).max() < BOUND_S


def test_slowly_changing_drift_is_tracked():
    cs = new_sync()  # 50 → 56 ppm over 10 minutes (warming crystal)
    err = run(cs, *link(7, drift_rate_ppm_s=0.01))
    assert np.abs(err).max() < BOUND_S
    assert cs.status.drift_ppm == pytest.approx(56.0, abs=1.0)


def test_board_reset_is_detected_and_resynced():
    before = link(8, duration_s=300.0)
    after = link(9, duration_s=300.0, mcu0_us=2_000, t0_s=302.0)  # reboot: 2 s silence
    cs = new_sync()
    run(cs, *before)
    err = run(cs, *after, after_s=2.0)  # the drift survives the reset: bounded after 2 s
    st = cs.status
    assert st.resets == 1 and st.jumps == 0 and st.synced
    assert np.abs(err).max() < BOUND_S
    assert st.drift_ppm == pytest.approx(50.0, abs=0.5)


def test_forward_jump_of_the_mcu_clock_is_detected():
    mcu, h_true, h_rx = link(10, duration_s=300.0)
    mcu[15000:] += 3_000_000  # counter glitch: +3 s
    cs = new_sync()
    run(cs, mcu[:15000], h_true[:15000], h_rx[:15000])
    err = run(cs, mcu[15000:], h_true[15000:], h_rx[15000:], after_s=2.0)
    assert cs.status.jumps == 1 and cs.status.resets == 0
    assert np.abs(err).max() < BOUND_S


def test_unseen_reset_during_long_outage_is_detected_as_jump():
    before = link(11, duration_s=120.0)  # MCU reaches ~123 s
    after = link(12, duration_s=120.0, mcu0_us=200_000_000, t0_s=900.0)  # reset unseen
    cs = new_sync()
    run(cs, *before)
    err = run(cs, *after, after_s=4.0)  # confirmed after jump_confirm_s = 2 s of huge latency
    assert cs.status.jumps == 1 and cs.status.resets == 0
    assert np.abs(err).max() < BOUND_S


def test_host_stall_burst_is_not_a_jump():
    mcu, h_true, h_rx = link(13, duration_s=200.0)
    stall = (h_true >= HOST0_S + 100.0) & (h_true < HOST0_S + 101.5)
    h_rx[stall] = HOST0_S + 101.5 + np.linspace(0.0, 1e-3, stall.sum())  # delivered in a burst
    cs = new_sync()
    err = run(cs, mcu, h_true, h_rx)
    st = cs.status
    assert st.jumps == 0 and st.resets == 0 and st.synced
    assert np.abs(err).max() < BOUND_S


def test_observation_gap_keeps_the_mapping():
    mcu, h_true, h_rx = link(14, duration_s=400.0)
    keep = (h_true < HOST0_S + 120.0) | (h_true > HOST0_S + 300.0)  # cable out for 3 min
    mcu, h_true, h_rx = mcu[keep], h_true[keep], h_rx[keep]
    k = int(np.argmax(h_true > HOST0_S + 300.0))
    cs = new_sync()
    run(cs, mcu[:k], h_true[:k], h_rx[:k])
    assert abs(cs.to_host(int(mcu[k])) - h_true[k]) < BOUND_S  # extrapolated over the gap
    err = run(cs, mcu[k:], h_true[k:], h_rx[k:], after_s=0.0)
    assert np.abs(err).max() < BOUND_S
    assert cs.status.jumps == 0 and cs.status.resets == 0 and cs.status.synced


def test_small_backward_step_is_rejected_not_a_reset():
    cs = new_sync()
    assert cs.observe(10_000_000, 100.0)
    assert not cs.observe(9_999_500, 100.001)
    st = cs.status
    assert st.rejected == 1 and st.resets == 0


def test_explicit_reset_keeps_drift_estimate():
    cs = new_sync()
    run(cs, *link(15, duration_s=60.0))
    drift = cs.status.drift_ppm
    cs.reset()
    assert math.isnan(cs.to_host(0)) and not cs.status.synced
    assert cs.status.drift_ppm == pytest.approx(drift)
    cs.observe(1_000, 7000.0)
    assert cs.to_host(1_000) == pytest.approx(7000.0 - FLOOR_S)
