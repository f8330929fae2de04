"""The CTS that opens a reception from an untrusted peer comes out of a fair budget
(docs/transport.md): a flood of bare RTS gets at most ``UNTRUSTED_CTS_BURST +
UNTRUSTED_CTS_RATE_PER_S · T`` CTS in T seconds, counted frame by frame, while a tool that was
quiet still gets its CTS at once. Simulated times only."""

import random

from test_transport_flood import TOOL, US, Flood, _ctses, dts, rts

from prism_ecu.isobus.budget import FairBudget
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.isobus.transport import (
    UNTRUSTED_CTS_BURST,
    UNTRUSTED_CTS_RATE_PER_S,
    TransportProtocol,
)

FLOOD_STEP_S = 0.0025  # 400 RTS/s from 200 addresses


def _cts_count(out, to=None):
    return sum(1 for f in out if f.data[0] == 17
               and (to is None or J1939Id.from_can_id(f.can_id).destination == to))


def test_cts_to_a_bare_rts_flood_stay_within_the_budget():
    tp = TransportProtocol(lambda: US)
    flood = Flood()
    seconds = 20.0
    n = round(seconds / FLOOD_STEP_S)
    cts = 0
    for k in range(n):
        t = k * FLOOD_STEP_S
        tp.on_frame(flood.frame(), t)
        tp.poll(t)
        cts += _cts_count(tp.pop_outgoing())
    assert 0 < cts <= UNTRUSTED_CTS_BURST + UNTRUSTED_CTS_RATE_PER_S * seconds
    assert cts < 0.05 * n  # without the budget every RTS got one: n CTS
    assert tp.counters.cts_refused >= n - cts - tp.counters.rts_rejected


def test_without_the_budget_the_flood_gets_one_cts_per_rts():
    """The reference the budget is measured against: one CTS per bare RTS."""
    tp = TransportProtocol(lambda: US)
    tp.cts_budget = FairBudget(1e9, 1e9, 1e9, 1e9)
    flood = Flood()
    cts = 0
    for k in range(800):
        tp.on_frame(flood.frame(), k * FLOOD_STEP_S)
        cts += _cts_count(tp.pop_outgoing())
    assert cts == 800


def test_a_quiet_tool_gets_its_cts_at_once_at_any_moment_of_the_flood():
    """Every 1.3 s for 30 s the tool starts a 36-byte transfer in the middle of the flood: each
    one gets its CTS with the RTS and completes (the flood cannot use the tool's credit)."""
    tp = TransportProtocol(lambda: US)
    flood = Flood()
    payload = bytes(range(36))
    done = 0
    next_tool_s = 1.0
    for k in range(round(30.0 / FLOOD_STEP_S)):
        t = k * FLOOD_STEP_S
        tp.on_frame(flood.frame(), t)
        tp.pop_outgoing()
        if t >= next_tool_s:
            next_tool_s += 20.0 / 2  # the tool's credit: 2, one more every 20 s
            tp.on_frame(rts(TOOL, len(payload)), t)
            assert _ctses(tp.pop_outgoing(), TOOL), f"no CTS for the tool at {t:.2f} s"
            for f in dts(TOOL, payload):
                done += sum(1 for m in tp.on_frame(f, t) if m.payload == payload)
    assert done == 3


def test_a_tool_that_floods_too_loses_its_credit_but_not_the_quiet_share():
    """A peer without credit is served only while the total is above half full: alone on the
    bus it still gets a CTS for each of its transfers."""
    tp = TransportProtocol(lambda: US)
    payload = bytes(range(36))
    done = 0
    for k in range(20):
        t = 0.5 * k
        tp.on_frame(rts(TOOL, len(payload)), t)
        for f in dts(TOOL, payload):
            done += sum(1 for m in tp.on_frame(f, t) if m.payload == payload)
    assert done == 20


def test_trusted_peers_do_not_spend_the_budget():
    tp = TransportProtocol(lambda: US, trusted_peer=lambda sa: sa == TOOL)
    payload = bytes(range(36))
    for k in range(100):
        tp.on_frame(rts(TOOL, len(payload)), k * 0.01)
        assert _ctses(tp.pop_outgoing(), TOOL)
        for f in dts(TOOL, payload):
            tp.on_frame(f, k * 0.01)
    assert tp.cts_budget.granted == 0


def test_fair_budget_never_grants_more_than_its_total_in_any_window():
    """250 peers asking at random (1 to 20 frames, 1 ms apart) for 60 s: every 1 s and 10 s
    window holds at most burst + rate · T granted frames."""
    budget = FairBudget(54.0, 81.0, 0.1, 6.0)
    rng = random.Random(3)
    granted: list[tuple[float, int]] = []
    for k in range(60_000):
        t, n = k * 0.001, rng.randint(1, 20)
        if budget.allow(rng.randrange(250), n, t):
            granted.append((t, n))
    assert budget.refused > 0
    for window_s in (1.0, 10.0):
        for start in range(0, 60 - int(window_s)):
            frames = sum(n for t, n in granted if start <= t < start + window_s)
            assert frames <= 81.0 + 54.0 * window_s + 1e-9


def test_fair_budget_keeps_half_for_peers_with_credit():
    """Peers without credit stop at half the total: a peer with credit then finds its frames."""
    budget = FairBudget(10.0, 20.0, 0.01, 4.0)
    for _ in range(200):  # one flooder, all at t = 0: its credit goes on the first attempts
        budget.allow(7, 1, 0.0)
    assert budget.total.available(0.0) >= 10.0 - 1e-9
    assert budget.allow(8, 4, 0.0)  # a quiet peer's 4 frames at once
