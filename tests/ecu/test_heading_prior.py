"""A heading prior (configured, or a yaw reset before the heading is known) makes the ECU's
first RTK fixed come at rest, right after the calibration, instead of after the motion."""

import math

import can

from prism_ecu.config.model import parse_config
from prism_ecu.harness.session import run_session
from prism_ecu.sim import simulate

MOTION_S = 15.0  # the simulated tractor stands still until then


def _first_fixed_s(sim_config: dict, *, yaw_reset_rad: float | None = None,
                   duration_s: float = 14.0) -> float | None:
    """Source time of the first fresh RTK-fixed status (simulated clock), None if none."""
    sim = simulate("tractor", seed=5, rts_rate_hz=20, passes=1, duration_s=40.0)
    cfg = {**sim_config(sim)} if callable(sim_config) else sim_config
    config = parse_config(cfg)
    first: list[float] = []

    def tick(rt, elapsed_s: float) -> None:
        if yaw_reset_rad is not None and elapsed_s > 1.0 and not rt.fusion.estimator.initialised:
            assert rt._reset_yaw(yaw_reset_rad) == yaw_reset_rad  # the config service's hook
        st = rt.status()
        if st.fresh and st.converged and not first:
            first.append(rt.source.source_time(rt.clock.now_s()))

    bus = can.Bus(interface="virtual", channel=f"prior-{id(first)}")
    try:
        run_session(config, sim.imu, sim.rts, bus, None, duration_s, realtime=False,
                    on_tick=tick, tick_s=0.05)
    finally:
        bus.shutdown()
    return first[0] if first else None


def _with(**attitude):
    def build(sim):
        cfg = dict(sim.config)
        cfg["attitude"] = {**cfg["attitude"], **attitude}
        return cfg
    return build


def _truth_yaw(sim) -> float:
    return float(sim.truth.yaw_rad[0])


def test_configured_prior_gives_rtk_fixed_at_rest():
    off = math.radians(0.5)
    first = _first_fixed_s(lambda sim: _with(initial_yaw_rad=_truth_yaw(sim) + off,
                                             initial_yaw_sigma_rad=math.radians(1.0))(sim))
    assert first is not None and first < 11.5  # 10 s calibration, then the first RTS epoch


def test_without_a_prior_nothing_at_rest():
    assert _first_fixed_s(lambda sim: dict(sim.config)) is None


def test_yaw_reset_before_the_heading_is_known_is_the_prior():
    sim = simulate("tractor", seed=5, rts_rate_hz=20, passes=1, duration_s=40.0)
    first = _first_fixed_s(lambda s: dict(s.config), yaw_reset_rad=_truth_yaw(sim))
    assert first is not None and first < 11.5


def test_a_prior_too_vague_for_the_gate_stays_float_at_rest():
    # 5°: the 0.6 m prism → POI lever makes σ_h ≈ 5 cm > 2 cm: no method 4 before motion
    first = _first_fixed_s(lambda sim: _with(initial_yaw_rad=_truth_yaw(sim),
                                             initial_yaw_sigma_rad=math.radians(5.0))(sim))
    assert first is None
