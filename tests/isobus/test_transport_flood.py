"""TP under a session flood (docs/transport.md): 200 source addresses each renewing an RTS to us
every 0.5 s never finish a session, yet a 36-byte RTS/CTS transfer from a configuration tool
completes, our own 20-byte reply to the tool starts at once, aborts stay within their budget and
the work per frame is bounded (counted, not timed). Simulated times only."""

import pytest

from prism_ecu.isobus.budget import FairBudget
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.transport import (
    ABORT_BURST,
    ABORT_RATE_PER_S,
    DEFAULT_MAX_SESSIONS,
    TP_CM_PGN,
    TP_DT_PGN,
    TransportProtocol,
)

US, TOOL = 0x80, 0x23
PGN = 0xEF00
FLOODERS = [sa for sa in range(0x30, 0xF8) if sa not in (US, TOOL)][:200]


def unbudgeted(tp):
    """``tp`` with an unlimited CTS budget: eviction alone, as if every RTS got its CTS (the
    budget's own tests are tests/isobus/test_cts_budget.py)."""
    tp.cts_budget = FairBudget(1e9, 1e9, 1e9, 1e9)
    return tp


def _cm(src, dst, data):
    return CanFrame(J1939Id(7, TP_CM_PGN, src, dst).to_can_id(), data)


def rts(src, size, pgn=PGN):
    packets = -(-size // 7)
    head = bytes([16, size & 0xFF, size >> 8, packets, 0xFF])
    return _cm(src, US, head + pgn.to_bytes(3, "little"))


def bam(src, size, pgn=0xFECA):
    packets = -(-size // 7)
    head = bytes([32, size & 0xFF, size >> 8, packets, 0xFF])
    return _cm(src, 0xFF, head + pgn.to_bytes(3, "little"))


def dts(src, payload):
    out = []
    for k in range(-(-len(payload) // 7)):
        chunk = payload[7 * k:7 * k + 7]
        out.append(CanFrame(J1939Id(7, TP_DT_PGN, src, US).to_can_id(),
                            bytes([k + 1]) + chunk + b"\xff" * (7 - len(chunk))))
    return out


class Flood:
    """400 RTS/s: FLOODERS in turn, each renewed every 0.5 s, none ever sends a DT."""

    def __init__(self):
        self.k = 0

    def frame(self):
        sa = FLOODERS[self.k % len(FLOODERS)]
        self.k += 1
        return rts(sa, 1785)


def _ctses(out, to):
    return [f for f in out if J1939Id.from_can_id(f.can_id).destination == to
            and f.data[0] == 17]


def _transfer_through_flood(tp, flood_between, t0=0.0):
    """The tool's 36-byte transfer, ``flood_between`` flood RTS (2.5 ms apart) between each of
    its frames; returns the completed messages from the tool."""
    flood, t = Flood(), t0
    payload = bytes(range(36))

    def drown():
        nonlocal t
        for _ in range(flood_between):
            tp.on_frame(flood.frame(), t)
            t += 0.0025

    for _ in range(400):  # one second of flood first: the table is full
        tp.on_frame(flood.frame(), t)
        t += 0.0025
    tp.pop_outgoing()
    drown()
    tp.on_frame(rts(TOOL, len(payload)), t)
    assert _ctses(tp.pop_outgoing(), TOOL), "no CTS for the tool"
    done = []
    for f in dts(TOOL, payload):
        drown()
        done += tp.on_frame(f, t)
    return [m for m in done if m.source == TOOL and m.payload == payload], t


def test_untrusted_tool_gets_through_a_full_table_by_evicting_the_oldest_idle():
    tp = unbudgeted(TransportProtocol(lambda: US))
    got, _ = _transfer_through_flood(tp, flood_between=3)
    assert len(got) == 1
    assert tp.counters.sessions_evicted > 300
    assert tp.active_sessions <= DEFAULT_MAX_SESSIONS


def test_trusted_tool_gets_through_however_fast_the_flood():
    """60 new flood sessions between two DTs evict every untrusted session many times over;
    the trusted tool's reception is never a candidate."""
    tp = TransportProtocol(lambda: US, trusted_peer=lambda sa: sa == TOOL)
    got, _ = _transfer_through_flood(tp, flood_between=60)
    assert len(got) == 1


def test_without_trust_a_flood_that_fast_evicts_the_tool_the_reservation_is_what_saves_it():
    tp = unbudgeted(TransportProtocol(lambda: US))
    got, _ = _transfer_through_flood(tp, flood_between=60)
    assert got == []


def test_our_reply_to_the_tool_starts_at_once_in_a_full_table():
    tp = unbudgeted(TransportProtocol(lambda: US))
    flood = Flood()
    for k in range(400):
        tp.on_frame(flood.frame(), k * 0.0025)
    assert tp.active_sessions == DEFAULT_MAX_SESSIONS - 1  # untrusted never take the last slot
    tp.pop_outgoing()
    tp.send(PGN, bytes(20), TOOL, now_s=1.0)  # no TransportBusyError
    out = tp.pop_outgoing()
    assert any(f.data[0] == 16 and J1939Id.from_can_id(f.can_id).destination == TOOL
               for f in out)  # our RTS to the tool


def test_aborts_to_a_flood_stay_within_the_budget():
    tp = TransportProtocol(lambda: US)
    flood = Flood()
    seconds = 10.0
    n = int(seconds / 0.0025)
    aborts = 0
    for k in range(n):
        tp.on_frame(flood.frame(), k * 0.0025)
        aborts += sum(1 for f in tp.pop_outgoing() if f.data[0] == 0xFF)
    assert aborts == tp.counters.aborts_sent
    assert aborts <= ABORT_BURST + ABORT_RATE_PER_S * seconds
    assert tp.counters.aborts_suppressed > 0


def test_work_per_frame_is_bounded_by_the_session_table():
    tp = TransportProtocol(lambda: US)
    flood = Flood()
    n = 4000
    for k in range(n):
        tp.on_frame(flood.frame(), k * 0.0025)
        tp.poll(k * 0.0025)
    # each frame and each poll look at the table at most twice (expiry, eviction)
    assert tp.counters.sessions_scanned <= 2 * n * 2 * DEFAULT_MAX_SESSIONS


def test_one_source_holds_at_most_one_rts_session_and_one_bam():
    tp = unbudgeted(TransportProtocol(lambda: US))
    for k in range(50):
        tp.on_frame(rts(0x40, 100, pgn=0xEF00 + (k % 2) * 0x100), k * 0.001)
        tp.on_frame(bam(0x40, 100, pgn=0xFE00 + k), k * 0.001)
    assert tp.active_sessions == 2


def test_reservation_is_validated():
    with pytest.raises(ValueError):
        TransportProtocol(lambda: US, max_sessions=4, reserved_sessions=4)
