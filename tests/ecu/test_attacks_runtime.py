"""The running ECU against hostile nodes on the virtual bus, simulated clock (1 ms steps):
a tool unlocks through a TP session flood, a request flood is answered within the stated bus
share while 129025 keeps 10 Hz, a squatter silences it only while it squats (back within 30 s)
and a duplicate of its NAME shows in the status and in READ_STATUS. Work and frames are
counted; nothing is timed or slept."""

import itertools
import random

import can
import pytest

from prism_ecu.clock import SimulatedClock
from prism_ecu.config import protocol as p
from prism_ecu.config.model import parse_config, with_overrides
from prism_ecu.config.security import SecurityPolicy
from prism_ecu.drivers.can_port import BusPort, from_message, to_message
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.harness.simulated import SimulatedSource
from prism_ecu.isobus.address_claim import address_claim_frame
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.requests import ANSWER_BURST_FRAMES, ANSWER_RATE_FRAMES_PER_S, request_frame
from prism_ecu.isobus.transport import (
    TP_CM_PGN,
    UNTRUSTED_CTS_BURST,
    UNTRUSTED_CTS_RATE_PER_S,
)
from prism_ecu.sim import simulate
from prism_ecu.tool.client import BusNode, ConfigClient

KEY = bytes(range(32))
_chan = itertools.count()


class World:
    """ECU, a tool (BusNode) and an attacker port on one virtual channel."""

    def __init__(self):
        sim = simulate("tractor", seed=0)
        cfg = with_overrides(parse_config(sim.config), {"attitude": {"estimator": "acf"}})
        chan = f"attack-rt-{next(_chan)}"
        self.buses = [can.Bus(interface="virtual", channel=chan) for _ in range(3)]
        self.clock = SimulatedClock(1000.0)
        src = SimulatedSource(sim.imu, sim.rts, self.clock.now_s(), hold_s=sim.still_tail_s)
        self.ecu = EcuRuntime(cfg, BusPort(self.buses[0]), self.clock, src,
                              rng=random.Random(0), security=SecurityPolicy(key=KEY))
        self.attack = None  # callable(now_s) -> frames, each tick
        self.react = None  # callable(frame, now_s) -> frames
        self.seen: list[tuple[float, CanFrame]] = []
        self.tool = BusNode(self.buses[2], self.clock, preferred_address=0xF9,
                            on_idle=self.tick, rng=random.Random(1))

    def tick(self):
        now = self.clock.now_s()
        for f in self.attack(now) if self.attack else []:
            self.buses[1].send(to_message(f))
        self.ecu.step()
        while (m := self.buses[1].recv(0)) is not None:
            f = from_message(m, now)
            if f is None:
                continue
            self.seen.append((now, f))
            for r in self.react(f, now) if self.react else []:
                self.buses[1].send(to_message(r))
        self.clock.advance(0.001)

    def run(self, seconds):
        end = self.clock.now_s() + seconds
        while self.clock.now_s() < end:
            self.tick()

    def ecu_times(self, pgn, t0, t1=1e9):
        """Times of frames with ``pgn`` the attacker saw from any SA the ECU used."""
        return [t for t, f in self.seen if t0 <= t < t1 and
                J1939Id.from_can_id(f.can_id).pgn == pgn and self._ecu_sent(f)]

    def _ecu_sent(self, f):
        return J1939Id.from_can_id(f.can_id).source not in (0xF9, self.tool.stack.address)

    def warm_up(self):
        self.tool.claim()
        self.run(12.0)  # ACF calibration, then 129025 at 10 Hz
        assert self.ecu_times(129025, self.clock.now_s() - 1.0)

    def close(self):
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


def max_gap(times, t0, t1):
    edges = [t0, *times, t1]
    return max(b - a for a, b in itertools.pairwise(edges))


def test_tool_unlocks_through_a_tp_session_flood(world):
    world.warm_up()
    ecu = world.ecu.stack.address
    k = itertools.count()

    def flood(now):  # 200 SAs renewing a 1785-byte RTS every 0.5 s: 400 RTS/s
        out = []
        for _ in range(2 if int(now * 1000) % 5 else 0) or ():
            sa = 0x10 + next(k) % 200
            sa = sa if sa not in (ecu, 0xF9) else 0x0F
            out.append(CanFrame(J1939Id(7, TP_CM_PGN, sa, ecu).to_can_id(),
                                bytes([16, 0xF9, 0x06, 255, 255, 0x00, 0xEF, 0x00])))
        return out

    world.attack = flood
    t_flood = world.clock.now_s()
    world.run(2.0)
    t0 = world.clock.now_s()
    client = ConfigClient(world.tool, ecu, world.ecu.stack.claimer.name)
    client.unlock(KEY)  # challenge (our 20-byte TP reply) + the 36-byte TP response
    assert p.StatusFlag.UNLOCKED_BY_YOU in client.status().flags
    # the unlocked tool now has the reserved TP slot: its sessions are never evicted
    assert world.ecu.stack.is_trusted_peer(world.tool.stack.address)
    assert world.clock.now_s() - t0 < 2.0
    # the flood's bare RTS got CTS only within the untrusted CTS budget (docs/transport.md)
    t1 = world.clock.now_s()
    cts = [f for t, f in world.seen if t >= t_flood and world._ecu_sent(f) and f.data[0] == 17
           and J1939Id.from_can_id(f.can_id).pgn == TP_CM_PGN
           and J1939Id.from_can_id(f.can_id).destination != world.tool.stack.address]
    assert 0 < len(cts) <= UNTRUSTED_CTS_BURST + UNTRUSTED_CTS_RATE_PER_S * (t1 - t_flood)
    assert world.ecu.stack.transport.counters.cts_refused > 500
    times = world.ecu_times(129025, t0 - 2.0, world.clock.now_s())
    assert max_gap(times, t0 - 2.0, world.clock.now_s()) <= 0.150


def test_request_flood_answers_stay_within_the_bus_share_and_129025_keeps_10_hz(world):
    world.warm_up()
    ecu = world.ecu.stack.address
    world.attack = lambda now: [request_frame(126996, (int(now * 1e3) * 3 + i) % 120, ecu)
                                for i in range(3)]  # 3000/s
    t0 = world.clock.now_s()
    world.run(5.0)
    t1 = world.clock.now_s()
    answers = world.ecu_times(126996, t0, t1)
    assert len(answers) <= ANSWER_BURST_FRAMES + ANSWER_RATE_FRAMES_PER_S * 5.0
    assert len(answers) / 5.0 / 1800.0 < 0.03
    times = world.ecu_times(129025, t0, t1)
    assert len(times) >= 49 and max_gap(times, t0, t1) <= 0.150
    dropped = world.ecu.stack.counters.answers_dropped
    assert dropped > 14_000
    cannot_respond = world.ecu_times(59392, t0, t1)  # 59392 control 3 for dropped answers
    assert cannot_respond
    world.attack = None
    counters = ConfigClient(world.tool, ecu, world.ecu.stack.claimer.name).status().counters
    assert counters[p.Counter.ANSWERS_DROPPED] >= dropped
    assert counters[p.Counter.CANNOT_RESPOND_SENT] >= len(cannot_respond)
    assert (counters[p.Counter.CANNOT_RESPOND_SENT] + counters[p.Counter.CANNOT_RESPOND_SUPPRESSED]
            >= dropped)  # every dropped answer got a Cannot Respond or was counted without one


def test_squatter_silences_only_while_it_squats_and_the_status_says_why(world):
    world.warm_up()
    name = world.ecu.stack.claimer.name
    fresh = itertools.count(1)  # NAME values 1, 2, …: far below any real NAME

    def squat(f, now):  # every claim of the ECU answered by a new lower NAME at that address
        i = J1939Id.from_can_id(f.can_id)
        if i.pgn == 60928 and i.source < 254 and f.data == name.to_bytes():
            low = IsoName.from_bytes(next(fresh).to_bytes(8, "little"))  # far below ours
            return [address_claim_frame(low, i.source)]
        return []

    world.react = squat
    first = [address_claim_frame(IsoName.from_bytes(bytes(8)), world.ecu.stack.address)]
    world.attack = lambda now: [first.pop()] if first else []  # take its address once
    t_start = world.clock.now_s()
    world.run(60.0)
    st = world.ecu.status()
    assert st.claim_state != "CLAIMED" and st.network["address_losses"] >= 100
    assert st.network["cannot_claim_entries"] >= 2 and st.network["relearns"] >= 2
    t_end = world.clock.now_s()
    # silent while it squats: every address it claims is taken within the 250 ms window
    assert world.ecu_times(129025, t_start + 0.2, t_end) == []
    world.react = None
    world.run(30.0)
    back = world.ecu_times(129025, t_end)
    assert back and back[0] - t_end <= 30.0
    assert world.ecu.status().claim_state == "CLAIMED"
    client = ConfigClient(world.tool, world.ecu.stack.address, name)
    counters = client.status().counters
    assert counters[p.Counter.ADDRESS_LOSSES] >= 100
    assert counters[p.Counter.CLAIM_STATE] == 4  # claimed


def test_duplicate_name_is_reported_and_output_goes_on(world):
    world.warm_up()
    name = world.ecu.stack.claimer.name
    ecu = world.ecu.stack.address
    world.attack = lambda now: ([address_claim_frame(name, 0x90)]
                                if int(now * 1000) % 200 == 0 else [])
    t0 = world.clock.now_s()
    world.run(3.0)
    st = world.ecu.status()
    assert st.address == ecu and st.claim_state == "CLAIMED"
    assert st.network["duplicate_name_claims"] >= 10
    assert "DUPLICATE NAME at SA 144" in st.line()
    times = world.ecu_times(129025, t0, world.clock.now_s())
    assert max_gap(times, t0, world.clock.now_s()) <= 0.150
    assert all(J1939Id.from_can_id(f.can_id).source != 0x90 for t, f in world.seen if t >= t0
               and f.data != name.to_bytes())
    counters = ConfigClient(world.tool, ecu, name).status().counters
    assert counters[p.Counter.DUPLICATE_NAME_ADDRESS] == 0x90
