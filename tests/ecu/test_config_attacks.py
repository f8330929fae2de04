"""Attacks on the configuration service through the running ECU on the virtual bus (simulated
clock): a node that never claims an address sends with the unlocked tool's source address —
forged writes, replayed writes, a spoofed LOCK, wrong unlock responses — and another node spams
wrong responses from its own address. Nothing it sends is accepted, the POI geometry stays, and
the real tool (``ConfigClient``) keeps writing and unlocks within 2 s
(docs/config_protocol.md §6)."""

import contextlib
import itertools
import random

import can
import pytest
from ecu_harness import Harness

from prism_ecu.cli.main import build_parser
from prism_ecu.cli.tool import execute
from prism_ecu.config import protocol as p
from prism_ecu.config.protocol import Command as C  # noqa: N817
from prism_ecu.config.security import (
    MAX_REPLY_FRAMES,
    REPLY_BURST_FRAMES,
    REPLY_RATE_FRAMES_PER_S,
    SecurityPolicy,
    seal,
)
from prism_ecu.drivers.can_port import BusPort
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.pgns import TP_CM_PGN, TP_DT_PGN
from prism_ecu.isobus.requests import (
    ACKNOWLEDGMENT_PGN,
    CANNOT_RESPOND_RATE_PER_S,
    CANNOT_RESPOND_WINDOW_S,
)
from prism_ecu.isobus.transport import (
    ABORT_BURST,
    ABORT_RATE_PER_S,
    UNTRUSTED_CTS_BURST,
    UNTRUSTED_CTS_RATE_PER_S,
    TransportError,
    TransportProtocol,
)
from prism_ecu.tool.client import BusNode, ConfigClient, ToolError

BUS_FRAMES_PER_S = 1800.0  # ≈ 250 kbit/s of 29-bit 8-byte frames (docs/network_management.md)
KEY = bytes.fromhex("00112233445566778899aabbccddeeff" * 2)


class Spoofer:
    """A node without a claim that sends with whatever source address it is given; TP by its
    own transport (it sees the ECU's CTS to that address like everyone else on the bus)."""

    def __init__(self, bus: can.BusABC, source: int, header: p.Header) -> None:
        self.port, self.source, self.header = BusPort(bus), source, header
        self.tp = TransportProtocol(lambda: self.source)
        self.replies: list[p.Reply] = []
        self.sent = 0
        self.tids: set[int] = set()  # replies to our own requests only
        while bus.recv(0) is not None:  # what was on the bus before we started listening
            pass

    def send(self, payload: bytes, destination: int, now_s: float) -> bool:
        """Start one request (False if our previous TP transfer is still running)."""
        if len(payload) <= 8:
            ident = J1939Id(p.CONFIG_PRIORITY, p.PROPRIETARY_A_PGN, self.source, destination)
            self.port.send(CanFrame(ident.to_can_id(), payload.ljust(8, b"\xff")))
        else:
            try:
                self.tp.send(p.PROPRIETARY_A_PGN, payload, destination, p.CONFIG_PRIORITY,
                             now_s=now_s)
            except TransportError:
                return False
        self.sent += 1
        self.tids.add(payload[3])
        return True

    def pump(self, now_s: float) -> None:
        while (f := self.port.recv(0.0, now_s)) is not None:
            ident = J1939Id.from_can_id(f.can_id)
            if ident.pgn in (TP_CM_PGN, TP_DT_PGN) and ident.destination == self.source:
                self.tp.on_frame(f, now_s)
            elif ident.pgn == p.PROPRIETARY_A_PGN and ident.destination == self.source:
                r = p.decode_reply(self.header, f.data)
                if r is not None and r.tid in self.tids:
                    self.replies.append(r)
        self.tp.poll(now_s)
        for f in self.tp.pop_outgoing():
            self.port.send(f)


@pytest.fixture
def bench():
    """ECU with a key, the real tool (claims 0xF9) and a raw attacker port, on one clock."""
    h = Harness()
    h.rt = EcuRuntime(h.config, h.rt.port, h.clock, h.rt.source, rng=random.Random(0),
                      security=SecurityPolicy(key=KEY))
    attacker_bus = can.Bus(interface="virtual", channel=h.ecu_bus.channel_id)
    attackers: list = []

    def idle():
        h.rt.step()
        now = h.clock.now_s()
        for a in attackers:
            a.pump(now)
            if hasattr(a, "tick"):
                a.tick(now)
        h.clock.advance(0.001)

    node = BusNode(h.peer, h.clock, on_idle=idle, rng=random.Random(5))
    node.pump(1.0)  # both claimed
    client = ConfigClient(node, h.rt.stack.address, h.rt.stack.claimer.name)
    yield h, node, client, attacker_bus, attackers
    attacker_bus.shutdown()
    h.close()


def geometry(h):
    g = h.rt.config_service.config.geometry
    return (tuple(g.lever_arm_imu_to_prism_m), tuple(g.lever_arm_imu_to_poi_m),
            h.rt.config_service.config.helmert)


def test_spoofed_and_replayed_writes_from_the_unlocked_tools_address_are_refused(bench):
    h, node, client, attacker_bus, attackers = bench
    client.unlock(KEY)
    prism = tuple(h.rt.config_service.config.geometry.lever_arm_imu_to_prism_m)
    poi0 = (0.0, 0.0, -1.5)
    client.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, poi0))  # the tool's own write: ok
    tool_fv, tool_tid = client.session.last_freshness, client._tid
    before = geometry(h)
    assert before[1] == poi0
    spoof = Spoofer(attacker_bus, node.stack.address, client.header)
    attackers.append(spoof)
    ecu, rng = h.rt.stack.address, random.Random(7)
    moved = p.pack_lever_arms(prism, (0.0, 0.0, 0.5))  # would move the POI by 2 m
    helmert = p.pack_helmert(p.HelmertParams(1.0, (0.0, 0.0, 0.0), (100.0, 0.0, 0.0)))
    ks, tool_name, ecu_name = (client.session.key_s, client.session.tool_name,
                               client.session.ecu_name)
    attempts = [
        *[(C.SET_LEVER_ARMS, moved + rng.randbytes(12)) for _ in range(10)],  # forged MAC
        *[(C.SET_HELMERT, helmert + rng.randbytes(12)) for _ in range(5)],
        (C.SET_LEVER_ARMS, moved),  # no authenticator at all
        (C.YAW_RESET, p.YAW.encode(1.0)),  # one frame, no authenticator
        # the tool's recorded write, replayed (same bytes as on the bus), and with its FV raised
        *[(C.SET_LEVER_ARMS, seal(ks, C.SET_LEVER_ARMS, p.pack_lever_arms(prism, poi0),
                                  tool_fv, tool_name, ecu_name)) for _ in range(3)],
        (C.SET_LEVER_ARMS, seal(ks, C.SET_LEVER_ARMS, p.pack_lever_arms(prism, poi0),
                                tool_fv, tool_name, ecu_name)[:-12] + (tool_fv + 1).to_bytes(
                                    4, "little") + bytes(8)),
        (C.LOCK, b""),  # a spoofed LOCK would end the tool's session
    ]
    for k, (cmd, body) in enumerate(attempts):
        tid = (tool_tid + 100 + k) & 0xFF
        payload = p.encode_request(client.header, cmd, tid, body)
        node.pump(0.2, until=lambda payload=payload: spoof.send(payload, ecu, h.clock.now_s()))
        node.pump(0.3, until=lambda k=k: len(spoof.replies) > k)
    assert spoof.sent == len(attempts) and len(spoof.replies) == len(attempts)
    accepted = [r for r in spoof.replies if r.ok]
    assert accepted == [], "0 of N spoofed writes may be accepted"
    assert {r.nack for r in spoof.replies} == {p.Nack.NOT_AUTHENTIC}
    assert geometry(h) == before and h.rt.fusion.geometry.lever_arm_imu_to_poi_m == \
        pytest.approx(poi0)
    s = client.status()  # the tool shows what happened
    assert s.counters[p.Counter.MAC_FAILURES] == len(attempts) - 3
    assert s.counters[p.Counter.REPLAYS] == 3
    assert p.StatusFlag.UNLOCKED_BY_YOU in s.flags  # the spoofed LOCK ended nothing
    poi1 = (0.0, 0.0, -1.2)
    client.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, poi1))  # the tool still writes
    assert geometry(h)[1] == poi1
    lines = []  # and `prism-ecu status` shows the attack by name
    assert execute(build_parser(full=True).parse_args(["status"]), node, lines.append) == 0
    text = "\n".join(lines)
    assert f"mac_failures {len(attempts) - 3}" in " ".join(text.split()), text
    assert "replays 3" in " ".join(text.split()) and "unlock_failures_minute" in text, text


class ResponseSpammer(Spoofer):
    """Sends UNLOCK_CHALLENGE and a wrong UNLOCK_RESPONSE, again and again, as fast as its TP
    transfers allow (``period_s`` apart at most)."""

    def __init__(self, bus, source, header, ecu, period_s=0.02):
        super().__init__(bus, source, header)
        self.ecu, self.period_s, self.next_s, self.k = ecu, period_s, 0.0, 0
        self.rng = random.Random(source)

    def tick(self, now_s):
        if now_s < self.next_s:
            return
        self.k += 1
        cmd, body = ((C.UNLOCK_CHALLENGE, b"") if self.k % 4 == 1
                     else (C.UNLOCK_RESPONSE, self.rng.randbytes(48)))
        if self.send(p.encode_request(self.header, cmd, self.k & 0xFF, body), self.ecu, now_s):
            self.next_s = now_s + self.period_s


@pytest.mark.parametrize(("from_tools_address", "period_s", "min_failures"), [
    (True, 0.2, 10),  # the measured attack (10 wrong responses from the tool's SA), kept up
    # from its own address, as fast as the untrusted CTS budget lets its TP transfers start
    # (≈ 9 a second once its credit is spent: only while the total is above half full)
    (False, 0.02, 25),
], ids=["spoofed-sa", "own-sa"])
def test_tool_unlocks_within_2_s_while_another_node_spams_wrong_responses(
        bench, from_tools_address, period_s, min_failures):
    h, node, client, attacker_bus, attackers = bench
    ecu = h.rt.stack.address
    sa = node.stack.address if from_tools_address else 0x42
    spam = ResponseSpammer(attacker_bus, sa, client.header, ecu, period_s)
    attackers.append(spam)
    node.pump(3.0)  # 3 s of spam before the tool tries
    failures0 = h.rt.config_service.security.failures
    assert failures0 >= min_failures
    t0 = h.clock.now_s()
    client.unlock(KEY, deadline_s=2.0)
    took = h.clock.now_s() - t0
    assert took <= 2.0, f"unlock took {took:.3f} s under spam"
    prism = tuple(h.rt.config_service.config.geometry.lever_arm_imu_to_prism_m)
    client.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, (0.0, 0.0, -1.1)))
    assert geometry(h)[1] == (0.0, 0.0, -1.1)
    s = client.status()
    assert s.counters[p.Counter.UNLOCK_FAILURES] >= failures0
    assert s.counters[p.Counter.UNLOCK_FAILURES_MINUTE] >= min_failures


class UnlockFlood:
    """``count`` addresses (no claims), each sending UNLOCK_CHALLENGE then wrong 48-byte
    UNLOCK_RESPONSEs every ``period_s``; one port, one TP sender per address. Remembers every
    frame the ECU sends to one of them (``to_flood``)."""

    def __init__(self, bus, header, ecu, count=100, period_s=0.5):
        self.port, self.header, self.ecu = BusPort(bus), header, ecu
        self.sas = [sa for sa in range(0x10, 0xF0) if sa not in (ecu, 0xF9)][:count]
        self.tp = {sa: TransportProtocol(lambda sa=sa: sa) for sa in self.sas}
        self.step_s = period_s / count
        self.next_s, self.k = 0.0, 0
        self.rng = random.Random(9)
        self.to_flood: list[tuple[float, CanFrame]] = []
        while bus.recv(0) is not None:
            pass

    def tick(self, now_s):
        if now_s < self.next_s:
            return
        self.next_s = now_s + self.step_s
        sa, nth = self.sas[self.k % len(self.sas)], self.k // len(self.sas)
        self.k += 1
        cmd, body = ((C.UNLOCK_CHALLENGE, b"") if nth % 3 == 0
                     else (C.UNLOCK_RESPONSE, self.rng.randbytes(48)))
        payload = p.encode_request(self.header, cmd, nth & 0xFF, body)
        if len(payload) <= 8:
            ident = J1939Id(p.CONFIG_PRIORITY, p.PROPRIETARY_A_PGN, sa, self.ecu)
            self.port.send(CanFrame(ident.to_can_id(), payload.ljust(8, b"\xff")))
            return
        with contextlib.suppress(TransportError):  # its previous transfer still runs
            self.tp[sa].send(p.PROPRIETARY_A_PGN, payload, self.ecu, p.CONFIG_PRIORITY,
                             now_s=now_s)
            for f in self.tp[sa].pop_outgoing():
                self.port.send(f)

    def pump(self, now_s):
        while (f := self.port.recv(0.0, now_s)) is not None:
            ident = J1939Id.from_can_id(f.can_id)
            if ident.source == self.ecu and ident.destination in self.tp:
                self.to_flood.append((now_s, f))
                if ident.pgn in (TP_CM_PGN, TP_DT_PGN):
                    self.tp[ident.destination].on_frame(f, now_s)
        for tp in self.tp.values():
            if tp.active_sessions:
                tp.poll(now_s)
                for f in tp.pop_outgoing():
                    self.port.send(f)


def test_replies_to_a_100_address_unlock_flood_stay_within_their_share(bench):
    """100 addresses × 2 messages a second: every configuration reply, TP frame and abort the
    ECU sends them stays within the budgets of docs/config_protocol.md §6.5 and
    docs/transport.md (counted frame by frame; all together well under 10 % of the bus), and
    the tool still unlocks within 2 s in the middle of it."""
    h, node, client, attacker_bus, attackers = bench
    ecu = h.rt.stack.address
    flood = UnlockFlood(attacker_bus, client.header, ecu)
    attackers.append(flood)
    t0 = h.clock.now_s()
    node.pump(4.0)
    t_unlock = h.clock.now_s()
    client.unlock(KEY, deadline_s=2.0)
    assert h.clock.now_s() - t_unlock <= 2.0
    node.pump(max(0.0, t0 + 8.0 - h.clock.now_s()))
    seconds = h.clock.now_s() - t0
    assert flood.k > 1200  # the flood ran: ≈ 170 messages a second

    def kind(f):
        ident = J1939Id.from_can_id(f.can_id)
        if ident.pgn == p.PROPRIETARY_A_PGN:
            return "reply"
        if ident.pgn == TP_DT_PGN:
            return "reply"  # the data of a long reply (the challenge's 20 bytes)
        if ident.pgn == ACKNOWLEDGMENT_PGN:
            return "not_now"  # 59392 Cannot Respond for a reply over the budget
        return {16: "reply", 17: "cts", 19: "eoma", 0xFF: "abort"}.get(f.data[0], "other")

    counts = {k: 0 for k in ("reply", "cts", "eoma", "abort", "not_now", "other")}
    for _, f in flood.to_flood:
        counts[kind(f)] += 1
    assert counts["reply"] <= (REPLY_BURST_FRAMES + REPLY_RATE_FRAMES_PER_S * seconds
                               + MAX_REPLY_FRAMES)
    assert counts["cts"] <= UNTRUSTED_CTS_BURST + UNTRUSTED_CTS_RATE_PER_S * seconds
    assert counts["eoma"] <= counts["cts"]
    assert counts["abort"] <= ABORT_BURST + ABORT_RATE_PER_S * seconds
    assert counts["not_now"] <= CANNOT_RESPOND_RATE_PER_S * (1 + seconds)
    assert counts["other"] == 0
    assert h.rt.reply_budget.replies_dropped > 0  # the budget, not the flood, set the figure
    assert sum(counts.values()) / seconds < 0.10 * BUS_FRAMES_PER_S, counts


def test_a_tool_without_the_unlock_reads_everything_when_no_one_floods(bench):
    """The reply budget must not stop a lone reader: READ_ALL (one 204-frame TP page, more
    than the budget's one-second refill), READ_STATUS and READ_PARAM back to back, and again
    5 s later (without the unlock a reader gets 54 frames/s in the long run: one READ_ALL
    page every ≈ 4 s)."""
    h, node, client, _, _ = bench
    for _ in range(3):
        assert "[helmert]" in client.read_all_toml()
        assert client.status().counters[p.Counter.REQUESTS] > 0
        assert client.read_param("geometry.lever_arm_imu_to_poi_m") is not None
        node.pump(5.0)
    assert h.rt.reply_budget.replies_dropped == 0


def test_a_reply_over_the_budget_gets_a_bounded_cannot_respond(bench):
    """A lone address without the unlock reading 200 times a second: the replies the budget
    drops get 59392 Cannot Respond for PGN 0xEF00 (SAE J1939-21: "try again later"), byte for
    byte, one per 2 s to that address, never one per dropped reply."""
    h, _node, client, attacker_bus, _ = bench
    ecu, sa = h.rt.stack.address, 0x42
    port = BusPort(attacker_bus)
    while port.recv(0.0, 0.0) is not None:
        pass
    not_now: list[tuple[float, CanFrame]] = []
    t0 = h.clock.now_s()
    for k in range(1600):  # 8 s, one request every 5 ms
        payload = p.encode_request(client.header, C.READ_PARAM, k & 0xFF, bytes((0x01, 0x04)))
        ident = J1939Id(p.CONFIG_PRIORITY, p.PROPRIETARY_A_PGN, sa, ecu)
        port.send(CanFrame(ident.to_can_id(), payload.ljust(8, b"\xff")))
        for _ in range(5):
            h.rt.step()
            h.clock.advance(0.001)
            while (f := port.recv(0.0, h.clock.now_s())) is not None:
                got = J1939Id.from_can_id(f.can_id)
                if got.pgn == ACKNOWLEDGMENT_PGN and got.destination == sa:
                    not_now.append((h.clock.now_s(), f))
    dropped = h.rt.reply_budget.replies_dropped
    assert dropped > 500
    assert 3 <= len(not_now) <= 1 + (h.clock.now_s() - t0) / CANNOT_RESPOND_WINDOW_S
    assert h.rt.stack.counters.cannot_respond_sent == len(not_now)
    for (ta, _), (tb, _) in itertools.pairwise(not_now):
        assert tb - ta >= CANNOT_RESPOND_WINDOW_S - 1e-9
    for _, f in not_now:
        assert f.can_id == J1939Id(6, ACKNOWLEDGMENT_PGN, ecu, sa).to_can_id()
        assert f.data == bytes((3, 0xFF, 0xFF, 0xFF, sa, 0x00, 0xEF, 0x00))


class ReplyForger:
    """A node that sends with the ECU's source address: once armed, one forged reply to the
    tool (a single frame, so it arrives before the ECU's sealed TP reply)."""

    def __init__(self, bus, ecu, tool):
        self.port, self.ecu, self.tool = BusPort(bus), ecu, tool
        self.armed: bytes | None = None
        self.sent = 0

    def pump(self, now_s):
        while self.port.recv(0.0, now_s) is not None:
            pass

    def tick(self, now_s):
        if self.armed is not None:
            ident = J1939Id(p.CONFIG_PRIORITY, p.PROPRIETARY_A_PGN, self.ecu, self.tool)
            self.port.send(CanFrame(ident.to_can_id(), self.armed.ljust(8, b"\xff")))
            self.armed, self.sent = None, self.sent + 1


LEVER_ID = bytes((0x01, 0x01))  # READ_PARAM of geometry.lever_arm_imu_to_prism_m


def test_the_tool_refuses_a_spoofed_reply_and_takes_the_genuine_one(bench):
    """A node sending with the ECU's address answers the tool's requests first. The unlocked
    tool (authenticated replies, the default) refuses every forged reply and returns the ECU's
    own: the real parameter value, and the real ACK of a write the forger calls LOCKED."""
    h, node, client, attacker_bus, attackers = bench
    ecu = h.rt.stack.address
    forger = ReplyForger(attacker_bus, ecu, node.stack.address)
    attackers.append(forger)
    client.unlock(KEY)
    genuine = client.call(C.READ_PARAM, LEVER_ID)
    assert client.last_reply_authentic and client.replies_refused == 0
    fake_value = p.encode_ack(client.header, C.READ_PARAM, (client._tid + 1) & 0xFF,
                              LEVER_ID + bytes(2))
    forger.armed = fake_value
    r = client.call(C.READ_PARAM, LEVER_ID)
    assert forger.sent == 1 and client.replies_refused == 1
    assert r.ok and r.body == genuine.body and client.last_reply_authentic
    prism = tuple(h.rt.config_service.config.geometry.lever_arm_imu_to_prism_m)
    forger.armed = p.encode_nack(client.header, C.SET_LEVER_ARMS, (client._tid + 1) & 0xFF,
                                 p.Nack.LOCKED, p.NO_DETAIL)
    client.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, (0.0, 0.0, -1.3)))  # no ToolError
    assert forger.sent == 2 and client.replies_refused == 2 and client.last_reply_authentic
    assert geometry(h)[1] == (0.0, 0.0, -1.3)
    status = client.status()  # and the ECU's own counters, sealed
    assert status.counters[p.Counter.REQUESTS] > 0 and client.last_reply_authentic


def test_without_authenticated_replies_the_same_forgery_is_believed(bench):
    """The attack the seal stops: a tool that does not ask for it (as before §6.6) takes the
    forged value and the forged LOCKED, although the ECU did the write."""
    h, node, _, attacker_bus, attackers = bench
    ecu = h.rt.stack.address
    old = ConfigClient(node, ecu, h.rt.stack.claimer.name, authenticated_replies=False)
    forger = ReplyForger(attacker_bus, ecu, node.stack.address)
    attackers.append(forger)
    old.unlock(KEY)
    fake_value = p.encode_ack(old.header, C.READ_PARAM, (old._tid + 1) & 0xFF,
                              LEVER_ID + bytes(2))
    forger.armed = fake_value
    assert old.call(C.READ_PARAM, LEVER_ID).body == fake_value[4:].ljust(4, b"\xff")
    prism = tuple(h.rt.config_service.config.geometry.lever_arm_imu_to_prism_m)
    forger.armed = p.encode_nack(old.header, C.SET_LEVER_ARMS, (old._tid + 1) & 0xFF,
                                 p.Nack.LOCKED, p.NO_DETAIL)
    with pytest.raises(ToolError, match="LOCKED"):
        old.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, (0.0, 0.0, -1.4)))
    node.pump(0.5)
    assert geometry(h)[1] == (0.0, 0.0, -1.4)  # it was done all the same


def lose_the_next_request_rts(node) -> list:
    """From now on the tool's port drops the first RTS of its next request (a lost frame, or a
    transfer garbled by a node with its address); returns the list that receives it."""
    real_send, lost = node.port.send, []

    def lossy(frame):
        ident = J1939Id.from_can_id(frame.can_id)
        if ident.pgn in (TP_CM_PGN, p.PROPRIETARY_A_PGN) and len(lost) < 1 and frame.data[0] == 16:
            lost.append(frame)
            return True
        return real_send(frame)

    node.port.send = lossy
    return lost


def test_a_lost_request_is_sent_again_and_answered_once(bench):
    """The tool sends a request again when no reply has begun 0.25 s after it (a TP transfer
    garbled by a node with our address, or a lost frame): here the first RTS of a sealed
    READ_PARAM and of a write never reach the bus; both still get their reply in time."""
    h, node, client, _, _ = bench
    client.unlock(KEY)
    lost = lose_the_next_request_rts(node)
    t0 = h.clock.now_s()
    r = client.call(C.READ_PARAM, LEVER_ID)
    assert lost and r.ok and client.last_reply_authentic
    # sent again once our own TP sender gave the lost transfer up (T3, 1.25 s): in time
    assert 0.25 <= h.clock.now_s() - t0 < client.timeout_s
    lost.clear()
    prism = tuple(h.rt.config_service.config.geometry.lever_arm_imu_to_prism_m)
    client.call(C.SET_LEVER_ARMS, p.pack_lever_arms(prism, (0.0, 0.0, -1.2)))
    assert lost and geometry(h)[1] == (0.0, 0.0, -1.2)


def test_a_long_time_out_spaces_the_copies_of_a_lost_request(bench):
    """Given a long time-out (a slow link, an emulated guest), the tool waits a sixth of it
    before sending a copy, not the fast host's 0.25 s: the lost request is still answered."""
    h, node, client, _, _ = bench
    client.unlock(KEY)
    client.timeout_s = 12.0
    lost = lose_the_next_request_rts(node)
    t0 = h.clock.now_s()
    r = client.call(C.READ_PARAM, LEVER_ID)
    assert lost and r.ok and client.last_reply_authentic
    assert 2.0 <= h.clock.now_s() - t0 < 2.0 + 1.0  # the copy after 12 s / 6, answered at once
