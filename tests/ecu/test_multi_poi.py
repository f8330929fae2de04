"""Several points of interest ([[poi]]): one fusion, one virtual receiver per POI on the bus.

Virtual bus, simulated clock (1 ms steps), deterministic: two receivers claim two addresses
with two NAMEs, a contention moves only the one that lost, each 129029 carries its own POI and
the two differ by R·(L_b − L_a) from the fusion's attitude at that epoch, a lever-arm write to
one receiver changes only that one, and the configuration tool reaches each by its address.
"""

import math
import random

import numpy as np
import pytest
from ecu_harness import KEY_HEX, Harness

from prism_ecu.config.model import config_to_dict, parse_config
from prism_ecu.config.security import SecurityPolicy
from prism_ecu.config.store import ConfigStore
from prism_ecu.drivers.can_port import BusPort
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.fusion.rotation import R_body_to_nav_zyx
from prism_ecu.isobus.address_claim import address_claim_frame
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, IsoName
from prism_ecu.nmea2000.pgn129029 import decode_129029
from prism_ecu.tool.client import BusNode, ConfigClient

HITCH_OFFSET_M = np.array([-1.8, 0.25, -0.4])  # hitch − rear axle, body frame


def two_poi_config(cfg):
    """``cfg`` with [[poi]] rear axle (its own POI) and a front hitch."""
    rear = list(cfg.geometry.lever_arm_imu_to_poi_m)
    hitch = list(np.asarray(rear) + HITCH_OFFSET_M)
    d = config_to_dict(cfg)
    del d["geometry"]["lever_arm_imu_to_poi_m"]
    d["poi"] = [{"name": "rear axle", "lever_arm_imu_to_poi_m": rear},
                {"name": "front hitch", "lever_arm_imu_to_poi_m": hitch}]
    return parse_config(d)


class Recorder:
    """A port that notes the fusion's newest epoch with every frame it sends."""

    def __init__(self, inner, rt):
        self.inner, self.rt, self.sent = inner, rt, []

    def send(self, frame):
        self.sent.append((frame, self.rt._epochs, self.rt.fusion.last_epoch))
        return self.inner.send(frame)

    def recv(self, timeout_s, now_s):
        return self.inner.recv(timeout_s, now_s)


def two_poi_harness(store=None, security=None, record=False):
    h = Harness()
    h.config = two_poi_config(h.config)
    port = BusPort(h.ecu_bus)
    h.rt = EcuRuntime(h.config, port, h.clock, h.rt.source, rng=random.Random(0),
                      store=store, security=security)
    if record:
        rec = Recorder(port, h.rt)
        h.rt.receivers.shared.base = rec
        h.recorder = rec
    return h


def claims(h):
    """(address, NAME) of every 60928 the peer saw, in order."""
    out = []
    for f in h.frames(ADDRESS_CLAIM_PGN):
        out.append((J1939Id.from_can_id(f.can_id).source, IsoName.from_bytes(f.data)))
    return out


@pytest.fixture
def two():
    made = []

    def make(**kw):
        h = two_poi_harness(**kw)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def test_without_poi_entries_there_is_one_receiver():
    h = Harness()
    try:
        assert h.config.poi == () and h.rt.receivers is None
        h.run(1.0)
        assert {a for a, _ in claims(h)} == {128}
    finally:
        h.close()


def test_two_receivers_claim_two_addresses_with_two_names(two):
    h = two()
    h.run(1.0)
    got = dict(claims(h))
    assert set(got) == {128, 129}
    a, b = got[128], got[129]
    assert a != b
    assert (a.function_instance, b.function_instance) == (0, 1)
    assert (a.manufacturer_code, a.function, a.device_class, a.identity_number) == (
        b.manufacturer_code, b.function, b.device_class, b.identity_number)
    r0, r1 = h.rt.receivers.receivers
    assert (r0.stack.address, r1.stack.address) == (128, 129)
    # each claimer knows the other from the shared bus, as any other CF
    assert r0.stack.claimer.address_table.get(129) == b
    assert r1.stack.claimer.address_table.get(128) == a


def test_a_contention_moves_only_the_receiver_that_lost(two):
    h = two()
    h.run(1.0)
    winner = IsoName.from_int(1)  # lower than any of ours: wins address 129
    h.send(address_claim_frame(winner, 129))
    h.run(1.0)
    r0, r1 = h.rt.receivers.receivers
    assert r0.stack.address == 128
    assert r1.stack.address not in (128, 129, 254)
    assert r1.stack.claimer.counters.addresses_lost == 1
    assert r0.stack.claimer.counters.addresses_lost == 0
    moved = [a for a, n in claims(h) if n == r1.stack.claimer.name]
    assert moved[-1] == r1.stack.address
    assert all(a == 128 for a, n in claims(h) if n == r0.stack.claimer.name)


def _n_of(geo, lat, lon, h_m):
    """N coordinates of a geodetic position (Newton on Geodesy.to_geodetic)."""
    x = np.zeros(3)
    target = np.array([lat, lon, h_m])
    for _ in range(4):
        g0 = np.array(geo.to_geodetic(*x))
        J = np.empty((3, 3))
        for k in range(3):
            dx = np.zeros(3)
            dx[k] = 1.0
            J[:, k] = np.array(geo.to_geodetic(*(x + dx))) - g0
        x = x + np.linalg.solve(J, target - g0)
    return x


def test_each_receiver_sends_its_own_poi_and_they_differ_by_the_rotated_lever(two):
    """Closed loop: 129029 of both receivers decoded off the bus (paired by SID, i.e. the same
    RTS epoch) differ by R(epoch attitude)·(L_hitch − L_rear)."""
    h = two(record=True)
    h.run(20.0, step_s=0.002)
    rx = FastPacketReceiver({129029})
    epoch_of_sid: dict[int, object] = {}
    fixes: dict[int, dict[int, np.ndarray]] = {128: {}, 129: {}}
    geo = h.rt.outputs.geo
    for frame, epochs, last in h.recorder.sent:
        got = rx.on_frame(frame, 0.0)
        if got is None or got.pgn != 129029:
            continue
        d = decode_129029(got.payload)
        if d.latitude_deg is None:
            continue
        sa = J1939Id.from_can_id(frame.can_id).source
        fixes[sa][d.sid] = _n_of(geo, d.latitude_deg, d.longitude_deg, d.altitude_m)
        if sa == 128:
            assert epochs % 253 == d.sid
            epoch_of_sid[d.sid] = last
    both = sorted(set(fixes[128]) & set(fixes[129]))
    assert len(both) >= 5
    for sid in both:
        e = epoch_of_sid[sid]
        R = R_body_to_nav_zyx(e.roll_rad, e.pitch_rad, e.yaw_rad)
        diff = fixes[129][sid] - fixes[128][sid]
        np.testing.assert_allclose(diff, R @ HITCH_OFFSET_M, atol=2e-6)
        assert np.linalg.norm(diff) > 1.0


def test_the_view_state_is_the_same_prism_and_attitude_with_its_own_lever(two):
    h = two()
    h.run(15.0, step_s=0.002)
    r0, r1 = h.rt.receivers.receivers
    t = h.rt.source.source_time(h.clock.now_s())
    a, b = r0.fusion.state_at(t), r1.fusion.state_at(t)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.prism_n_m, b.prism_n_m)
    R = R_body_to_nav_zyx(a.roll_rad, a.pitch_rad, a.yaw_rad)
    np.testing.assert_allclose(b.poi_n_m - a.poi_n_m, R @ HITCH_OFFSET_M, atol=1e-9)
    assert r1.fusion.estimator is r0.fusion.estimator  # one fusion


@pytest.fixture
def bench2(tmp_path, monkeypatch):
    monkeypatch.setenv("PRISM_ECU_KEY", KEY_HEX)
    store = ConfigStore(tmp_path / "prism.toml")
    h = two_poi_harness()
    store.save(h.config)
    h.rt = EcuRuntime(h.config, BusPort(h.ecu_bus), h.clock, h.rt.source,
                      rng=random.Random(0), store=store,
                      security=SecurityPolicy(key=bytes.fromhex(KEY_HEX)))

    def idle():
        h.rt.step()
        h.clock.advance(0.001)

    node = BusNode(h.peer, h.clock, on_idle=idle, rng=random.Random(5))
    node.pump(12.0)
    yield h, node, store
    h.close()


def _client(h, node, index):
    r = h.rt.receivers.receivers[index]
    return ConfigClient(node, r.stack.address, r.stack.claimer.name)


def test_a_lever_arm_write_to_one_receiver_changes_only_that_one(bench2):
    h, node, store = bench2
    r0, r1 = h.rt.receivers.receivers
    before0 = r0.config.geometry.lever_arm_imu_to_poi_m
    c1 = _client(h, node, 1)
    c1.unlock(bytes.fromhex(KEY_HEX))
    assert tuple(c1.read_param("geometry.lever_arm_imu_to_poi_m")) == pytest.approx(
        h.config.poi[1].lever_arm_imu_to_poi_m)
    c1.set_param("geometry.lever_arm_imu_to_poi_m", (1.0, 0.5, -1.0))
    assert r1.fusion.lever_arm_imu_to_poi_m == (1.0, 0.5, -1.0)
    assert r0.config.geometry.lever_arm_imu_to_poi_m == before0
    assert r0.fusion.geometry.lever_arm_imu_to_poi_m == before0
    assert r0.config.poi[1].lever_arm_imu_to_poi_m == (1.0, 0.5, -1.0)
    assert r0.config.poi[0].lever_arm_imu_to_poi_m == before0
    # receiver 0 reads its own lever arm, unchanged
    c0 = _client(h, node, 0)
    assert tuple(c0.read_param("geometry.lever_arm_imu_to_poi_m")) == pytest.approx(before0)
    # a save through receiver 1 writes the whole configuration, both POIs
    from prism_ecu.config import protocol as p

    c1.call(p.Command.SAVE)
    saved = store.load().config
    assert saved.poi[1].lever_arm_imu_to_poi_m == (1.0, 0.5, -1.0)
    assert saved.poi[0].lever_arm_imu_to_poi_m == before0
    assert saved.geometry.lever_arm_imu_to_poi_m == before0


def test_a_write_to_receiver_0_moves_poi_0_only(bench2):
    h, node, _ = bench2
    r0, r1 = h.rt.receivers.receivers
    hitch = r1.fusion.lever_arm_imu_to_poi_m
    c0 = _client(h, node, 0)
    c0.unlock(bytes.fromhex(KEY_HEX))
    c0.set_param("geometry.lever_arm_imu_to_poi_m", (0.1, 0.0, -2.0))
    assert r0.fusion.geometry.lever_arm_imu_to_poi_m == (0.1, 0.0, -2.0)
    assert r0.config.poi[0].lever_arm_imu_to_poi_m == (0.1, 0.0, -2.0)
    assert r1.fusion.lever_arm_imu_to_poi_m == hitch
    assert r1.config_service.config.geometry.lever_arm_imu_to_poi_m == hitch


def test_writes_to_receiver_1_need_its_own_unlock(bench2):
    """The unlock is bound to the receiver's NAME: unlocking receiver 0 does not open 1."""
    h, node, _ = bench2
    r1 = h.rt.receivers.receivers[1]
    before = r1.fusion.lever_arm_imu_to_poi_m
    _client(h, node, 0).unlock(bytes.fromhex(KEY_HEX))
    from prism_ecu.tool.client import ToolError

    with pytest.raises(ToolError):
        _client(h, node, 1).set_param("geometry.lever_arm_imu_to_poi_m", (1.0, 0.5, -1.0))
    assert r1.fusion.lever_arm_imu_to_poi_m == before


def test_each_poi_has_its_own_nmea0183_stream_matching_its_can_poi():
    """pynmea2 decodes both streams; each GGA is scored against the truth of its own POI, as
    its receiver's CAN 129025 is (same SA), and is at least as close."""
    import pynmea2
    from ecu_harness import TruthEstimator
    from test_nmea0183_output import RATES, Memory, _source_time

    from prism_ecu.drivers.nmea0183_out import Nmea0183Sink
    from prism_ecu.ecu.receivers import PoiSink
    from prism_ecu.fusion.online import OnlineFusion
    from prism_ecu.nmea0183.stream import Nmea0183Stream
    from prism_ecu.nmea2000 import dbc
    from prism_ecu.offline.scoring import metres_between
    from prism_ecu.sim import truth_at

    h = Harness()
    try:
        h.config = two_poi_config(h.config)
        mems = [Memory(h.clock), Memory(h.clock)]
        sinks = [Nmea0183Sink(Nmea0183Stream("GP", RATES), mems[0]),
                 PoiSink(Nmea0183Sink(Nmea0183Stream("GN", RATES), mems[1]), 1)]
        h.rt = EcuRuntime(h.config, BusPort(h.ecu_bus), h.clock, h.rt.source,
                          rng=random.Random(0), sinks=sinks)
        truth_fusion = OnlineFusion(TruthEstimator(h.sim), h.rt.fusion.geometry)
        h.rt.fusion = truth_fusion  # accuracy of the output path, not of the ACF
        h.rt.receivers.receivers[1].fusion.fusion = truth_fusion
        h.run(25.0)
        sim, geo = h.sim, h.rt.outputs.geo
        levers = [np.asarray(p.lever_arm_imu_to_poi_m) for p in h.config.poi]

        def err_m(t_src, lat, lon, k):
            tr = truth_at(sim.trajectory, [t_src], sim.lever_arm_imu_to_prism_m,
                          sim.lever_arm_imu_to_poi_m)
            p = tr.p_imu_n_m[0] + tr.R_body_to_nav[0] @ levers[k]
            lat_t, lon_t, _ = geo.to_geodetic(*map(float, p))
            return math.hypot(*metres_between(lat, lon, lat_t, lon_t))

        for k, (mem, talker, sa) in enumerate(zip(mems, ("GP", "GN"), (128, 129),
                                                  strict=True)):
            text = b"".join(d for _, d in mem.chunks).decode("ascii")
            msgs = [pynmea2.parse(line, check=True) for line in text.splitlines()]
            assert {m.talker for m in msgs} == {talker}
            fixed = [m for m in msgs if m.sentence_type == "GGA" and m.gps_qual == 4]
            assert len(fixed) > 50
            nmea = [err_m(_source_time(h, m), m.latitude, m.longitude, k) for m in fixed]
            can_err = []
            for t, msg in h.seen:
                pgn, src = (msg.arbitration_id >> 8) & 0x3FFFF, msg.arbitration_id & 0xFF
                if pgn == 129025 and src == sa:
                    v = dbc.decode_payload(129025, bytes(msg.data))
                    can_err.append(err_m(h.rt.source.source_time(t), v["latitude"],
                                         v["longitude"], k))
            rms_nmea = float(np.sqrt(np.mean(np.square(nmea))))
            rms_can = float(np.sqrt(np.mean(np.square(can_err[-len(nmea):]))))
            assert rms_nmea <= rms_can + 0.003, (k, rms_nmea, rms_can)
            assert rms_nmea < 0.03, (k, rms_nmea)
    finally:
        h.close()


def test_one_poi_entry_sends_exactly_what_the_plain_config_sends():
    """No [[poi]] and a single [[poi]] with the same lever arm: the same frames, byte for byte
    and instant for instant (the ECU's output is unchanged by the feature)."""
    from test_nmea0183_output import _can_frames

    ref = Harness()
    one = Harness()
    try:
        d = config_to_dict(one.config)
        d["poi"] = [{"name": "rear axle",
                     "lever_arm_imu_to_poi_m": list(one.config.geometry.lever_arm_imu_to_poi_m)}]
        cfg = parse_config(d)
        one.rt = EcuRuntime(cfg, BusPort(one.ecu_bus), one.clock, one.rt.source,
                            rng=random.Random(0))
        assert one.rt.receivers is None
        ref.run(15.0)
        one.run(15.0)
        assert len(ref.seen) > 300
        assert _can_frames(one) == _can_frames(ref)
    finally:
        ref.close()
        one.close()


def test_the_tool_reaches_each_receiver_by_its_address(bench2):
    import json

    from ecu_harness import run_tool

    h, node, _ = bench2
    r0, r1 = h.rt.receivers.receivers
    code, out = run_tool(node, "scan", "--json")
    devices = {d["address"]: d for d in json.loads(out)["devices"]}
    assert code == 0 and {128, 129} <= set(devices)
    assert devices[128]["function"] == devices[129]["function"] == 145
    rear = r0.config.geometry.lever_arm_imu_to_poi_m
    code, out = run_tool(node, "config", "set", "geometry.lever_arm_imu_to_poi_m",
                         "1.25", "-0.5", "-1.75", "--address", "129")
    assert code == 0, out
    assert r1.fusion.lever_arm_imu_to_poi_m == (1.25, -0.5, -1.75)
    assert r0.fusion.geometry.lever_arm_imu_to_poi_m == rear
    code, out = run_tool(node, "config", "get", "geometry.lever_arm_imu_to_poi_m",
                         "--address", "129", "--json")
    assert code == 0 and json.loads(out)["value"] == pytest.approx([1.25, -0.5, -1.75])
    code, out = run_tool(node, "config", "get", "geometry.lever_arm_imu_to_poi_m",
                         "--address", "128", "--json")
    assert code == 0 and json.loads(out)["value"] == pytest.approx(list(rear))
    code, out = run_tool(node, "config", "get", "geometry.lever_arm_imu_to_poi_m")
    assert code == 2 and "several GNSS devices" in out  # the tool never guesses which POI


def test_a_yaw_reset_through_receiver_1_resets_the_one_estimator(bench2):
    from ecu_harness import run_tool

    h, node, _ = bench2
    code, out = run_tool(node, "yaw", "reset", "--deg", "90", "--address", "129")
    assert code == 0, out
    yaw = h.rt.fusion.estimator.attitude_rad()[2]
    assert yaw == pytest.approx(math.pi / 2, abs=1e-6)


def test_revert_through_a_further_receiver_restores_the_whole_saved_file(bench2):
    from prism_ecu.config import protocol as p

    h, node, _ = bench2
    r0, r1 = h.rt.receivers.receivers
    rear, hitch = r0.fusion.geometry.lever_arm_imu_to_poi_m, r1.fusion.lever_arm_imu_to_poi_m
    c0, c1 = _client(h, node, 0), _client(h, node, 1)
    c0.unlock(bytes.fromhex(KEY_HEX))
    c1.unlock(bytes.fromhex(KEY_HEX))
    c0.set_param("geometry.lever_arm_imu_to_poi_m", (0.1, 0.0, -2.0))
    c1.set_param("geometry.lever_arm_imu_to_poi_m", (1.0, 0.5, -1.0))
    assert c1.status().flags & p.StatusFlag.UNSAVED_CHANGES
    c1.call(p.Command.REVERT)
    assert r0.fusion.geometry.lever_arm_imu_to_poi_m == rear
    assert r1.fusion.lever_arm_imu_to_poi_m == hitch
    assert r0.config == h.config
    for c in (c0, c1):
        assert not c.status().flags & p.StatusFlag.UNSAVED_CHANGES


def test_each_receiver_answers_requests_on_its_own(two):
    from prism_ecu.isobus.requests import request_frame

    h = two()
    h.run(1.0)
    start = len(h.seen)
    h.send(request_frame(65242, 0x30, 129))  # software id, to the hitch's receiver only
    h.send(request_frame(ADDRESS_CLAIM_PGN, 0x30))  # address claim, to everyone
    h.run(0.5)
    answers = [(J1939Id.from_can_id(m.arbitration_id).pgn, m.arbitration_id & 0xFF)
               for _, m in h.seen[start:]]
    assert (65242, 129) in answers or (0xEC00, 129) in answers  # single frame or TP
    assert all(sa != 128 for pgn, sa in answers if pgn in (65242, 0xEC00, 0xEB00))
    assert (ADDRESS_CLAIM_PGN, 128) in answers and (ADDRESS_CLAIM_PGN, 129) in answers


def test_a_write_to_receiver_1_leaves_the_fusion_of_receiver_0_alone(bench2):
    """The rear axle's epochs (its velocity fit) survive a hitch lever-arm write."""
    h, node, _ = bench2
    r0, r1 = h.rt.receivers.receivers
    h.rt.fusion.set_geometry = None  # any call would raise
    c1 = _client(h, node, 1)
    c1.unlock(bytes.fromhex(KEY_HEX))
    c1.set_param("geometry.lever_arm_imu_to_poi_m", (1.0, 0.5, -1.0))
    assert r1.fusion.lever_arm_imu_to_poi_m == (1.0, 0.5, -1.0)
    assert r0.fusion.last_epoch is not None


def test_sigma_is_per_poi_a_longer_lever_carries_more_attitude_error():
    """With the eskf (which has a covariance), each receiver reports its own POI σ: a POI at
    the prism has only the RTS part, one 8 m away carries the attitude σ through its lever."""
    h = Harness(scenario="pole", overrides={"attitude": {"estimator": "eskf"}})
    try:
        d = config_to_dict(h.config)
        tip = d["geometry"].pop("lever_arm_imu_to_poi_m")
        d["poi"] = [{"name": "tip", "lever_arm_imu_to_poi_m": tip},
                    {"name": "prism", "lever_arm_imu_to_poi_m":
                        list(h.config.geometry.lever_arm_imu_to_prism_m)},
                    {"name": "far", "lever_arm_imu_to_poi_m": [8.0, 0.0, 0.0]}]
        h.config = parse_config(d)
        h.rt = EcuRuntime(h.config, BusPort(h.ecu_bus), h.clock, h.rt.source,
                          rng=random.Random(0))
        h.run(22.0, step_s=0.002)
        sig = [r.poi_sigma_h_m for r in h.rt.receivers.receivers]
        assert all(s is not None for s in sig), sig
        tip_s, prism_s, far_s = sig
        assert prism_s < tip_s < far_s, sig
        # the prism POI's σ is the RTS noise alone (zero lever: no attitude term)
        cov = h.rt.fusion.poi_covariance_n_m2(np.zeros(3))
        assert prism_s == pytest.approx(math.sqrt(cov[0, 0] + cov[1, 1]), rel=1e-9)
    finally:
        h.close()
