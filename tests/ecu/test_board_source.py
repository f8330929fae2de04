"""``[attitude] source = "board"``: the ECU broadcasts the board's own POI (board link message
POI) with its σ and quality, judged stale at the send instant as on the host path; the host's
settings go to the board. Simulated clock, python-can virtual bus, a scripted source."""

import itertools
import math
import random

import can
import numpy as np
import pytest

from prism_ecu.clock import SimulatedClock
from prism_ecu.config.model import ConfigError, parse_config
from prism_ecu.drivers.can_port import BusPort, from_message
from prism_ecu.ecu.board_poi import BoardPoiFusion, board_commands
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029
from prism_ecu.sources.board_messages import (
    Poi,
    PoiEstimator,
    PoiFlags,
    PoiQuality,
    SetFusion,
    SetHelmert,
    SetLeverArms,
)
from prism_ecu.sources.events import BoardPoiEvent, ImuEvent

_chan = itertools.count()
ORIGIN = (48.0, 11.0, 500.0)
CONFIG = {
    "geometry": {"lever_arm_imu_to_prism_m": [0.0, 0.0, 0.2],
                 "lever_arm_imu_to_poi_m": [0.05, -0.02, -1.5]},
    "attitude": {"source": "board", "estimator": "eskf", "mode": "pole"},
    "rts": {"latency_s": 0.012},
    "helmert": {"translation_m": [10.0, 20.0, 1.0], "rotation_rad": [0.0, 0.0, 0.3]},
    "geo": {"mode": "enu", "origin": list(ORIGIN)},
    "output": {"rate_129029_hz": 5.0},
}
V_N_M_S = np.array([0.4, -0.3, 0.0])  # the POI moves on a straight line
P0_N_M = np.array([5.0, 7.0, 1.0])
SIGMA_N_M = (0.004, 0.005, 0.012)
RTS_AGE_S = 0.015  # the POI's t_us is this much after its RTS epoch (latency + a sample)


def poi_at(t_s: float) -> np.ndarray:
    return P0_N_M + V_N_M_S * t_s


class BoardScript:
    """A source of IMU samples (100 Hz) and board POIs (5 Hz, at source time ``t_k``): the
    board's POI of its RTS epoch ``t_k − RTS_AGE_S`` propagated to ``t_k``; ``quality(t)`` and
    ``poi_until_s`` script the board. Records the settings commands the runtime sends."""

    def __init__(self, t0_runtime_s, quality=lambda t: PoiQuality.FIXED, poi_until_s=math.inf,
                 sigma=SIGMA_N_M):
        self.t0 = t0_runtime_s
        self.commands: list[list] = []
        events: list[tuple[float, object]] = []
        for k in range(1, 1000):
            t = k * 0.01
            events.append((t, ImuEvent(t, np.zeros(3), np.array([0.0, 0.0, 9.81]))))
        for k in range(1, 50):
            t = 0.2 * k + 0.003
            if t > poi_until_s:
                break
            q = quality(t)
            poi = Poi.from_si(round(t * 1e6), tuple(poi_at(t)), sigma, (0.01, -0.02, 0.3),
                              RTS_AGE_S, q, PoiEstimator.ESKF,
                              PoiFlags.RTS_FRESH | PoiFlags.PROPAGATED)
            events.append((t, BoardPoiEvent(t, poi)))
        events.sort(key=lambda e: e[0])
        self._events = events
        self._i = 0

    def configure_board(self, commands):
        self.commands.append(list(commands))

    def source_time(self, now_s):
        return now_s - self.t0

    def poll(self, now_s):
        t = self.source_time(now_s)
        out = []
        while self._i < len(self._events) and self._events[self._i][0] <= t:
            out.append(self._events[self._i][1])
            self._i += 1
        return out

    @property
    def finished(self):
        return False


class Rig:
    def __init__(self, config=None, **script):
        self.config = parse_config(config or CONFIG)
        chan = f"board-src-{next(_chan)}"
        self.ecu_bus = can.Bus(interface="virtual", channel=chan)
        self.peer = can.Bus(interface="virtual", channel=chan)
        self.clock = SimulatedClock(1000.0)
        self.source = BoardScript(self.clock.now_s(), **script)
        self.rt = EcuRuntime(self.config, BusPort(self.ecu_bus), self.clock, self.source,
                             rng=random.Random(0))
        self.seen = []

    def run(self, seconds, step_s=0.001):
        end = self.clock.now_s() + seconds
        while self.clock.now_s() < end:
            self.rt.step()
            while (m := self.peer.recv(0)) is not None:
                self.seen.append(from_message(m, self.clock.now_s()))
            self.clock.advance(step_s)

    def messages(self, pgn):
        rx = FastPacketReceiver({pgn})
        out = []
        for f in self.seen:
            if f is None or J1939Id.from_can_id(f.can_id).pgn != pgn:
                continue
            got = rx.on_frame(f, f.timestamp_s)
            if got is not None:
                out.append(got)
        return out

    def close(self):
        self.ecu_bus.shutdown()
        self.peer.shutdown()


@pytest.fixture
def rig():
    made = []

    def make(**kw):
        r = Rig(**kw)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


def source_time_of(rt, d):
    utc0 = rt.outputs.utc_of(0.0)
    day0 = (utc0 - utc0.replace(year=1970, month=1, day=1, hour=0, minute=0, second=0,
                                microsecond=0)).total_seconds()
    return d.date_days * 86400.0 + d.time_s - day0


def test_the_broadcast_129029_is_the_board_poi_at_its_rts_epoch_with_its_sigma(rig):
    """Each 129029 carries a board POI at the board's RTS epoch (t_us − rts_age mapped),
    RTK fixed as the board graded it; its σ is the board's (129542), not a host estimate."""
    r = rig()
    r.run(6.0)
    assert isinstance(r.rt.fusion, BoardPoiFusion)
    geo = r.rt.outputs.geo
    fixed = [d for d in map(lambda m: decode_129029(m.payload), r.messages(129029))
             if d.method == GnssMethod.RTK_FIXED]
    assert len(fixed) >= 20
    for d in fixed:
        t = source_time_of(r.rt, d)
        # the epoch times are the board's RTS epochs: 0.2 k + 0.003 − RTS_AGE_S
        k = round((t + RTS_AGE_S - 0.003) / 0.2)
        assert t == pytest.approx(0.2 * k + 0.003 - RTS_AGE_S, abs=2e-3)
        lat, lon, h = geo.to_geodetic(*map(float, poi_at(t)))
        assert (d.latitude_deg - lat) * 111_200.0 == pytest.approx(0.0, abs=2e-3)
        assert ((d.longitude_deg - lon) * 111_200.0 * math.cos(math.radians(lat))
                == pytest.approx(0.0, abs=2e-3))
        assert d.altitude_m == pytest.approx(h, abs=2e-3)
    st = r.rt.status()
    assert st.fresh and st.converged
    assert st.poi_sigma_h_m == pytest.approx(math.hypot(0.004, 0.005), abs=1e-5)
    cov = r.rt.fusion.poi_covariance_n_m2()
    assert np.sqrt(np.diag(cov)) == pytest.approx(SIGMA_N_M, abs=1e-5)
    from prism_ecu.nmea2000 import dbc
    noise = [dbc.decode_payload(129542, m.payload) for m in r.messages(129542)]
    valued = [n for n in noise if n["rms_position_uncertainty"] is not None]
    assert valued and all(n["rms_position_uncertainty"] == pytest.approx(0.01) for n in valued)
    assert all(n["std_alt_error"] == pytest.approx(0.02) for n in valued)  # 0.012 up to 1 cm


def test_the_rapid_position_is_the_board_poi_propagated_to_the_send_instant(rig):
    r = rig()
    r.run(5.0)
    fix, sigma = r.rt.position_fix()
    t = r.rt.source.source_time(r.clock.now_s())
    # position_fix puts "now" on the nearest whole 10 ms of UTC (not of source time: the
    # runtime's UTC origin is the wall clock at start-up, so the two differ by any fraction)
    rem_us = r.rt.outputs.utc_of(t).microsecond % 10_000
    t += (-rem_us if 2 * rem_us < 10_000 else 10_000 - rem_us) / 1e6
    lat, lon, _ = r.rt.outputs.geo.to_geodetic(*map(float, poi_at(t)))
    assert fix.fresh and fix.method == GnssMethod.RTK_FIXED
    assert (fix.lat_deg - lat) * 111_200.0 == pytest.approx(0.0, abs=2e-3)
    assert ((fix.lon_deg - lon) * 111_200.0 * math.cos(math.radians(lat))
            == pytest.approx(0.0, abs=2e-3))
    assert sigma == pytest.approx(math.hypot(0.004, 0.005), abs=1e-5)


def test_a_stale_board_poi_is_never_broadcast_as_fixed(rig):
    """The board stops sending POIs at 3 s (its IMU samples keep coming): from the newest
    RTS epoch + stale_timeout_s on, at the send instant, every 129029 is 'no GNSS'."""
    r = rig(poi_until_s=3.0)
    r.run(7.0)
    t_last_epoch = 2.803 - RTS_AGE_S
    timeout = r.config.output.stale_timeout_s
    late = [(m.timestamp_s - 1000.0, decode_129029(m.payload)) for m in r.messages(129029)]
    after = [d for t, d in late if t > t_last_epoch + timeout + 0.002]
    before = [d for t, d in late if 1.5 < t < t_last_epoch]
    assert after and before
    assert all(d.method == GnssMethod.RTK_FIXED for d in before)
    assert all(d.method == GnssMethod.NO_GNSS and d.latitude_deg is None for d in after)
    assert not r.rt.status().fresh


def test_board_quality_passes_through_float_and_converging(rig):
    """CONVERGING (heading not yet observable on the board): no fix at all; FLOAT: RTK float
    (even with a σ under 2 cm: the board's grading is the one that counts)."""
    r = rig(quality=lambda t: PoiQuality.CONVERGING if t < 2.0 else PoiQuality.FLOAT)
    r.run(5.0)
    got = [(m.timestamp_s - 1000.0, decode_129029(m.payload)) for m in r.messages(129029)]
    early = [d for t, d in got if t < 1.9]
    late = [d for t, d in got if t > 2.3]
    assert early and late
    assert all(d.method == GnssMethod.NO_GNSS for d in early)
    assert all(d.method == GnssMethod.RTK_FLOAT and d.latitude_deg is not None for d in late)


def test_no_sigma_from_the_board_acf_means_no_129542_values(rig):
    r = rig(sigma=None)
    r.run(3.0)
    from prism_ecu.nmea2000 import dbc
    noise = [dbc.decode_payload(129542, m.payload) for m in r.messages(129542)]
    assert noise and all(n["rms_position_uncertainty"] is None for n in noise)
    assert r.rt.status().poi_sigma_h_m is None


def test_the_host_settings_go_to_the_board_at_start_and_on_a_change_over_can(rig):
    r = rig()
    (first,) = r.source.commands
    fusion, arms, helmert = first
    assert fusion == SetFusion(PoiEstimator.ESKF, 0, 12000, 0)
    assert arms == SetLeverArms.from_si((0.0, 0.0, 0.2), (0.05, -0.02, -1.5))
    assert isinstance(helmert, SetHelmert) and helmert.refusal() is None
    assert helmert.t_m.tolist() == pytest.approx([10.0, 20.0, 1.0])
    c, s = math.cos(0.3), math.sin(0.3)
    assert abs(helmert.R[0, 0] - c) < 1e-9 and abs(abs(helmert.R[0, 1]) - s) < 1e-9
    r.run(2.0)
    from prism_ecu.config.model import with_overrides
    new = with_overrides(r.config, {"geometry": {"lever_arm_imu_to_poi_m": [0.0, 0.0, -1.0]}})
    r.rt._apply_config(new)  # the configuration service's commit hook
    assert len(r.source.commands) == 2
    assert r.source.commands[1][1] == SetLeverArms.from_si((0.0, 0.0, 0.2), (0.0, 0.0, -1.0))
    assert board_commands(new) == r.source.commands[1]
    assert r.rt.fusion.last_epoch is None  # POIs of the old settings dropped
    # a board POI read before a change but not yet fed is never fed after it
    old = BoardPoiEvent(2.1, Poi.from_si(2_100_000, (0.0, 0.0, 0.0), SIGMA_N_M, (0.0, 0.0, 0.0),
                                         RTS_AGE_S, PoiQuality.FIXED, PoiEstimator.ESKF))
    r.rt._samples.append(old)
    r.rt._apply_config(with_overrides(new, {"geometry": {"lever_arm_imu_to_poi_m":
                                                         [0.0, 0.0, -1.2]}}))
    assert old not in r.rt._samples and len(r.source.commands) == 3


def test_board_source_refuses_host_only_epoch_settings():
    for rts, key in (({"epoch": "arrival"}, "rts.epoch"),
                     ({"latency_jitter_s": 0.01}, "rts.latency_jitter_s")):
        with pytest.raises(ConfigError) as exc:
            parse_config({**CONFIG, "rts": rts})
        assert exc.value.key == key and "board" in str(exc.value)
    parse_config({**CONFIG, "attitude": {"source": "host"}, "rts": {"epoch": "arrival"}})
    with pytest.raises(ConfigError):
        parse_config({**CONFIG, "attitude": {"source": "mcu"}})
