"""Two points of interest on a real vcan0: both receivers share one CAN_RAW socket.

The kernel never hands a socket the frames it sent itself (CAN_RAW_RECV_OWN_MSGS is off by
default), so the receivers of one ECU learn of each other only through the runtime's shared
port. Here the ECU (in this process, simulated clock, the paper's ACF) runs on python-can's
socketcan bus; a second kernel socket observes and plays a contender. Checked on what crossed
vcan0: two claims with NAMEs that differ in the function instance only, a contention that moves
only the receiver that lost, and 129029 with a position from both addresses, differing by the
rotated lever arm difference. Every wait has a wall-clock deadline; nothing sleeps.
"""

from __future__ import annotations

import random
import time

import can
import numpy as np
import pytest

from prism_ecu.clock import SimulatedClock
from prism_ecu.config.model import config_to_dict, parse_config
from prism_ecu.drivers.can_port import BusPort, from_message, to_message
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.harness.simulated import SimulatedSource
from prism_ecu.isobus.address_claim import address_claim_frame
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, IsoName
from prism_ecu.nmea2000.pgn129029 import decode_129029
from prism_ecu.sim import simulate

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
HITCH_OFFSET_M = np.array([2.0, 0.3, 0.4])
WALL_DEADLINE_S = 600.0  # an emulated guest is slow; the protocol needs far less


def _config():
    sim = simulate("tractor", seed=0)
    d = config_to_dict(parse_config(sim.config))
    rear = d["geometry"].pop("lever_arm_imu_to_poi_m")
    d["attitude"]["estimator"] = "acf"
    d["poi"] = [{"name": "rear axle", "lever_arm_imu_to_poi_m": rear},
                {"name": "front hitch",
                 "lever_arm_imu_to_poi_m": list(np.asarray(rear) + HITCH_OFFSET_M)}]
    return sim, parse_config(d)


def test_two_receivers_on_one_socket_claim_contend_and_broadcast():
    sim, cfg = _config()
    ecu_bus = can.Bus(interface="socketcan", channel=CHANNEL)
    obs = can.Bus(interface="socketcan", channel=CHANNEL)
    try:
        clock = SimulatedClock(1000.0)
        rt = EcuRuntime(cfg, BusPort(ecu_bus), clock,
                        SimulatedSource(sim.imu, sim.rts, clock.now_s()), rng=random.Random(0))
        r0, r1 = rt.receivers.receivers
        seen: list[can.Message] = []
        t_wall = time.monotonic()

        def run(sim_s, until=None):
            end = clock.now_s() + sim_s
            while clock.now_s() < end or (until is not None and not until()):
                assert time.monotonic() - t_wall < WALL_DEADLINE_S, "no progress on vcan0"
                rt.step()
                while (m := obs.recv(0.0)) is not None:
                    seen.append(m)
                clock.advance(0.002)

        def claims():
            return [(m.arbitration_id & 0xFF, IsoName.from_bytes(bytes(m.data))) for m in seen
                    if J1939Id.from_can_id(m.arbitration_id).pgn == ADDRESS_CLAIM_PGN]

        run(1.0, until=lambda: {a for a, _ in claims()} >= {128, 129})
        got = dict(claims())
        a, b = got[128], got[129]
        assert (a.function_instance, b.function_instance) == (0, 1)
        assert a.to_int() ^ b.to_int() == (1 << 35)  # only the function instance differs
        assert r0.stack.claimer.address_table.get(129) == b  # learnt through the shared port
        assert r1.stack.claimer.address_table.get(128) == a

        obs.send(to_message(address_claim_frame(IsoName.from_int(1), 129)))  # a lower NAME
        run(0.5, until=lambda: r1.stack.address not in (129, 254))
        assert r0.stack.address == 128 and r1.stack.address not in (128, 129, 254)
        assert r1.stack.claimer.counters.addresses_lost == 1
        assert r0.stack.claimer.counters.addresses_lost == 0

        run(16.0)  # calibration (≈ 10 s) and some RTS epochs
        rx = FastPacketReceiver({129029})
        fixes: dict[int, dict[int, tuple[float, float]]] = {}
        for m in seen:
            f = from_message(m, 0.0)
            got_fp = rx.on_frame(f, 0.0) if f is not None else None
            if got_fp is None or got_fp.pgn != 129029:
                continue
            d = decode_129029(got_fp.payload)
            if d.latitude_deg is not None:
                fixes.setdefault(m.arbitration_id & 0xFF, {})[d.sid] = (d.latitude_deg,
                                                                         d.longitude_deg)
        here = fixes.get(128, {})
        there = fixes.get(r1.stack.address, {})
        both = set(here) & set(there)
        assert both, f"129029 with a position from both receivers: {sorted(fixes)}"
        geo = rt.outputs.geo
        lat0, lon0, _ = geo.to_geodetic(0.0, 0.0, 0.0)
        lat1, _, _ = geo.to_geodetic(0.0, 1.0, 0.0)
        _, lon1, _ = geo.to_geodetic(1.0, 0.0, 0.0)
        for sid in both:  # horizontal offset in metres, ≈ |R·ΔL| horizontally (> 1 m here)
            dn = (there[sid][0] - here[sid][0]) / (lat1 - lat0)
            de = (there[sid][1] - here[sid][1]) / (lon1 - lon0)
            assert 1.0 < np.hypot(dn, de) < np.linalg.norm(HITCH_OFFSET_M) + 0.05
    finally:
        ecu_bus.shutdown()
        obs.shutdown()
