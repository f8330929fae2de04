"""The ECU runtime on python-can's virtual bus with a simulated clock: claim, broadcast rates,
independent decodes, honest quality, requests, and robustness to foreign traffic."""

import random
from pathlib import Path

import cantools
import numpy as np
import pytest

from prism_ecu.ecu.runtime import IDLE_CAP_QUIET_S, IDLE_CAP_S
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.requests import AckControl, Acknowledgment, request_frame
from prism_ecu.nmea2000.multiframe import decode_126464, decode_126996
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029
from prism_ecu.sim import truth_at

DBC_FILE = Path(__file__).resolve().parents[2] / "dbc" / "prism_ecu.dbc"
PGN_MASK = 0x3FFFF00  # match by PGN: ignore priority and source address


@pytest.fixture(scope="module")
def dbc():
    return cantools.database.load_file(str(DBC_FILE), frame_id_mask=PGN_MASK)


def reassemble(frames, pgn):
    rx = FastPacketReceiver({pgn})
    out = []
    for f in frames:
        msg = rx.on_frame(f, f.timestamp_s)
        if msg is not None:
            out.append(msg)
    return out


def test_nothing_but_claim_traffic_before_the_address_is_held(harness):
    h = harness()
    h.run(1.0)
    pgns = [J1939Id.from_can_id(f.can_id).pgn for f in h.frames()]
    claim_done = h.rt.stack.claimer.can_transmit
    assert claim_done and pgns[:2] == [59904, 60928]
    t_claim = h.frames(60928)[0].timestamp_s
    for f in h.frames():
        if J1939Id.from_can_id(f.can_id).pgn not in (59904, 60928):
            assert f.timestamp_s >= t_claim + 0.25  # ISO 11783-5: 250 ms after the claim


def test_rates_within_one_percent_over_60_simulated_seconds(harness):
    h = harness()
    h.run(20.0)  # claim, calibration (10 s idle), first fixes
    n0 = {pgn: len(h.frames(pgn)) for pgn in (129025, 129026, 127250, 65267, 65256, 126992)}
    fp0 = len(reassemble(h.frames(129029), 129029))
    h.run(60.0)
    expected = {129025: 10, 129026: 10, 127250: 10, 65267: 5, 65256: 5, 126992: 1}
    for pgn, hz in expected.items():
        n = len(h.frames(pgn)) - n0[pgn]
        assert n == pytest.approx(60 * hz, rel=0.01), pgn
    n129029 = len(reassemble(h.frames(129029), 129029)) - fp0
    assert n129029 == pytest.approx(60, abs=1)
    gaps = np.diff(h.times(129025)[-500:])
    assert gaps.max() < 0.1 + 0.0015 and gaps.min() > 0.1 - 0.0015


def test_every_pgn_decodes_independently_and_positions_match_truth(harness, dbc):
    """cantools (from the repo's DBC) for single frames, the table decoder for 129029; with
    the true attitude the broadcast POI equals the simulator's truth to RTS-noise level."""
    h = harness(truth_attitude=True)
    h.run(40.0)
    kinds = set()
    for f in h.frames():
        pgn = J1939Id.from_can_id(f.can_id).pgn
        if pgn in (129029, 129044, 129542):  # fast packet (tests/ecu/test_noise_stats.py)
            continue
        msg = dbc.get_message_by_frame_id(f.can_id)
        msg.decode(f.data)
        kinds.add(pgn)
    assert {129025, 129026, 127250, 127257, 126992, 65267, 65256, 60928} <= kinds
    geo = h.rt.outputs.geo
    utc0 = h.rt.outputs.utc_of(0.0)
    errs = []
    for m in reassemble(h.frames(129029), 129029):
        d = decode_129029(m.payload)
        if d.method != GnssMethod.RTK_FIXED:
            assert d.latitude_deg is None  # never a position without a fix
            continue
        t_utc = d.date_days * 86400.0 + d.time_s
        t_src = t_utc - (utc0 - utc0.replace(year=1970, month=1, day=1, hour=0, minute=0,
                                             second=0, microsecond=0)).total_seconds()
        truth = truth_at(h.sim.trajectory, [t_src], h.sim.lever_arm_imu_to_prism_m,
                         h.sim.lever_arm_imu_to_poi_m).p_poi_n_m[0]
        lat, lon, alt = geo.to_geodetic(*map(float, truth))
        errs.append(((d.latitude_deg - lat) * 111_200.0,
                     (d.longitude_deg - lon) * 111_200.0 * np.cos(np.radians(lat)),
                     d.altitude_m - alt))
    errs = np.array(errs)
    assert len(errs) >= 20
    assert np.sqrt(np.mean(np.sum(errs**2, axis=1))) < 0.005  # RTS noise ≈ 1–2 mm
    # 129025 (1e-7 deg ≈ 1 cm) is the POI propagated to its transmit time: compare with the
    # truth at that time (constant-velocity propagation over ≤ 0.25 s costs a few cm in turns).
    rapid = []
    for f in h.frames(129025)[-200:]:
        v = dbc.get_message_by_frame_id(f.can_id).decode(f.data)
        t_src = f.timestamp_s - 1000.0 + h.sim.imu.t_s[0]
        truth = truth_at(h.sim.trajectory, [t_src], h.sim.lever_arm_imu_to_prism_m,
                         h.sim.lever_arm_imu_to_poi_m).p_poi_n_m[0]
        lat, lon, _ = geo.to_geodetic(*map(float, truth))
        rapid.append(np.hypot((v["latitude"] - lat) * 111_200.0,
                              (v["longitude"] - lon) * 111_200.0 * np.cos(np.radians(lat))))
    assert np.sqrt(np.mean(np.square(rapid))) < 0.03 and max(rapid) < 0.08


def test_stale_rts_switches_to_method_0_within_the_timeout(harness):
    h = harness(rts_cut_s=35.0)
    h.run(40.0)  # RTS silent from source time 35 s (runtime ≈ 1035 s)
    t_cut = 1000.0 + 35.0 - h.sim.imu.t_s[0]
    timeout = h.config.output.stale_timeout_s
    last_rapid = h.times(129025).max()
    assert t_cut < last_rapid <= t_cut + timeout + 0.11
    after = [m for m in reassemble(h.frames(129029), 129029)
             if m.timestamp_s > t_cut + timeout + 0.01]
    assert after, "129029 keeps coming at 1 Hz"
    for m in after:
        d = decode_129029(m.payload)
        assert d.method == GnssMethod.NO_GNSS and d.latitude_deg is None
    assert not h.rt.status().fresh


def test_requests_are_answered_and_unsupported_ones_nacked(harness):
    h = harness()
    h.run(1.0)
    sa = h.rt.stack.address
    h.send(request_frame(126996, 0x30))  # global
    h.send(request_frame(126464, 0x30, destination=sa))
    h.send(request_frame(65262, 0x30, destination=sa))  # engine temperature: not ours
    h.send(request_frame(65263, 0x30))  # global, unsupported: silence
    h.run(0.5)
    info = reassemble(h.frames(126996), 126996)
    assert len(info) == 1 and decode_126996(info[0].payload).model_id.startswith("prism-ecu")
    _, pgns = decode_126464(reassemble(h.frames(126464), 126464)[0].payload)
    assert {129025, 129029, 65267} <= set(pgns)
    acks = [Acknowledgment.from_bytes(f.data) for f in h.frames(59392)]
    assert [(a.control, a.pgn) for a in acks] == [(AckControl.NACK, 65262)]
    assert J1939Id.from_can_id(h.frames(59392)[0].can_id).destination == 0x30


def test_request_for_address_claim_is_answered(harness):
    h = harness()
    h.run(1.0)
    n = len(h.frames(60928))
    h.send(request_frame(60928, 0x30))
    h.run(0.2)
    assert len(h.frames(60928)) == n + 1


def test_foreign_and_malformed_frames_do_not_disturb_the_ecu(harness):
    h = harness()
    h.run(20.0)
    rng = random.Random(7)
    for _ in range(2000):
        can_id = rng.getrandbits(29)
        if (can_id >> 8) & 0x3FFFF in (0xEE00, 0xEEFF) or (can_id >> 16) & 0xFF == 0xEE:
            continue  # random address claims would legitimately start contention
        h.send(CanFrame(can_id, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))))
        h.run(0.001)
    n0 = len(h.frames(129025))
    h.run(5.0)
    assert len(h.frames(129025)) - n0 == pytest.approx(50, abs=1)
    assert h.rt.stack.claimer.can_transmit and h.rt.stack.address == 128


def test_address_contention_with_a_lower_name_moves_the_ecu(harness):
    from prism_ecu.isobus.address_claim import address_claim_frame
    from prism_ecu.isobus.name import IsoName

    h = harness()
    h.run(1.0)
    rival = IsoName.gnss_nmea2000(1, manufacturer_code=0, self_configurable=False)
    assert rival.to_int() < h.rt.stack.claimer.name.to_int()
    h.send(address_claim_frame(rival, 128))
    h.run(1.0)
    new_sa = h.rt.stack.address
    assert new_sa not in (128, 254)
    h.run(20.0)
    assert {J1939Id.from_can_id(f.can_id).source for f in h.frames(129025)} == {new_sa}


def test_commanded_address_by_bam_moves_the_ecu(harness):
    from prism_ecu.isobus.transport import TransportProtocol

    h = harness()
    h.run(1.0)
    name = h.rt.stack.claimer.name
    tool = TransportProtocol(lambda: 0xF9)
    tool.send(65240, name.to_bytes() + bytes([0x9A]), 0xFF, 6, now_s=h.clock.now_s())
    for _ in range(20):  # BAM: TP.CM then one TP.DT every 50 ms
        for f in tool.pop_outgoing():
            h.send(f)
        h.run(0.05)
        tool.poll(h.clock.now_s())
    h.run(1.0)
    assert h.rt.stack.address == 0x9A
    claims = [f for f in h.frames(60928) if f.can_id & 0xFF == 0x9A]
    assert claims and claims[-1].data == name.to_bytes()
    assert h.frames(129025) == [] or all(J1939Id.from_can_id(f.can_id).source == 0x9A
                                         for f in h.frames(129025)
                                         if f.timestamp_s > claims[-1].timestamp_s + 0.3)


def test_an_output_value_that_does_not_fit_is_skipped_and_counted(harness):
    h = harness()
    h.run(15.0)
    real = h.rt.outputs.build

    def flaky(name, *a, **kw):
        if name == "129026":
            raise ValueError("sog outside the PGN's range")
        return real(name, *a, **kw)

    h.rt.outputs.build = flaky
    n0 = len(h.frames(129025))
    h.run(2.0)
    assert h.rt.output_errors >= 19 and "129026" in h.rt.last_output_error
    assert len(h.frames(129025)) - n0 == pytest.approx(20, abs=1)  # everything else goes on


def test_a_helmert_change_does_not_mix_frames_in_the_velocity(harness):
    from dataclasses import replace

    h = harness()
    h.run(25.0)
    g = h.rt.fusion.geometry
    moved = replace(g, helmert=type(g.helmert).from_parameters(
        *g.helmert.parameters()[:2], g.helmert.parameters()[2] + np.array([500.0, 0.0, 0.0])))
    h.rt.fusion.set_geometry(moved)
    h.run(0.5)
    state = h.rt.fusion.state_at(h.rt.source.source_time(h.clock.now_s()))
    assert state is not None and np.linalg.norm(state.poi_velocity_n_m_s) < 5.0


def test_idle_timeout_lets_a_simulated_source_loop_sleep_until_something_is_due(harness):
    h = harness()
    h.rt.start()
    waits = []
    for _ in range(1500):  # claiming: only the claim timers count, never a busy loop
        waits.append(h.rt.idle_timeout_s(0.002))
        h.rt.step()
        h.clock.advance(0.001)
    assert min(waits[:100]) > 0.0 and max(waits) <= IDLE_CAP_QUIET_S
    assert max(waits) > IDLE_CAP_S  # the 250 ms claim wait is slept in long pieces
    assert h.rt.stack.claimer.can_transmit
    assert h.rt.idle_timeout_s(0.002) > 0.0


def test_idle_timeout_is_short_while_a_bam_is_paced(harness):
    h = harness(overrides={"output": {k: 0.0 for k in (
        "rate_129025_hz", "rate_129026_hz", "rate_129029_hz", "rate_127250_hz",
        "rate_127257_hz", "rate_126992_hz", "rate_129044_hz", "rate_65267_hz",
        "rate_65256_hz")}})
    h.run(1.0)
    assert h.rt.stack.claimer.can_transmit
    assert h.rt.idle_timeout_s(0.002) > IDLE_CAP_S  # nothing due soon: a long sleep
    h.rt._send(h.rt.stack.send(65242, bytes(range(40)), 6, now_s=h.clock.now_s()))  # a BAM
    assert h.rt.stack.transport.active_sessions == 1
    assert 0.0 < h.rt.idle_timeout_s(0.002) <= IDLE_CAP_S  # its packets are paced on time


def test_addressed_request_for_software_id_is_answered_by_rts_cts_to_the_requester(harness):
    from prism_ecu.isobus.transport import TransportProtocol

    h = harness()
    h.run(1.0)
    sa = h.rt.stack.address
    peer_tp = TransportProtocol(lambda: 0x30)
    h.send(request_frame(65242, 0x30, destination=sa))
    got = []
    for _ in range(200):  # the peer's side of RTS/CTS, frame by frame
        h.run(0.005)
        for f in h.frames():
            ident = J1939Id.from_can_id(f.can_id)
            if ident.pgn in (60416, 60160) and ident.source == sa and f not in got:
                got.append(f)
                assert ident.destination == 0x30  # never a BAM to everyone
                got_msgs = peer_tp.on_frame(f, h.clock.now_s())
                for out in peer_tp.pop_outgoing():
                    h.send(out)
                if got_msgs:
                    assert got_msgs[0].pgn == 65242 and b"prism-ecu" in got_msgs[0].payload
                    return
    raise AssertionError(f"no 65242 by RTS/CTS, frames {got}")


def test_two_back_to_back_global_requests_are_both_answered(harness):
    h = harness()
    h.run(1.0)
    h.send(request_frame(65242, 0x30))
    h.send(request_frame(64965, 0x30))
    h.run(3.0)
    bams = [f for f in h.frames(60416) if f.data[0] == 32]
    assert sorted(int.from_bytes(f.data[5:8], "little") for f in bams) == [64965, 65242]
    assert h.rt.stack.counters.tp_send_errors == 0
