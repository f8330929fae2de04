"""A dropped answer to a request addressed to us gets one 59392 Acknowledgment, control 3
"Cannot Respond" (ISO 11783-3 / SAE J1939-21; layout as canboat's PGN 59392 and AgIsoStack++'s
AcknowledgementType::CannotRespond), never more than one per requester every 2 s and 18 frames/s
in total; a global request gets nothing; an unsupported PGN gets its NACK, not "try later".
Frames are counted and their bytes checked on a simulated clock."""

import itertools
import random

from request_flood import request_flood

from prism_ecu.isobus.budget import OncePerWindow
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.network import NetworkStack
from prism_ecu.isobus.requests import (
    ACKNOWLEDGMENT_PGN,
    CANNOT_RESPOND_RATE_PER_S,
    CANNOT_RESPOND_WINDOW_S,
    AckControl,
    Acknowledgment,
    RequestResponder,
)

PRODUCT = bytes(134)  # 126996: 20 fast-packet frames per answer
OURS = 128


def claimed_stack() -> tuple[NetworkStack, float]:
    r = RequestResponder(fast_packet_pgns=frozenset({126996}))
    r.register(126996, lambda: PRODUCT)
    stack = NetworkStack(IsoName.gnss_nmea2000(5), OURS, rng=random.Random(1), responder=r)
    t = 0.0
    stack.start(t)
    while not stack.can_transmit:
        t += 0.001
        stack.poll(t)
    return stack, t + 1.0


def acks(frames: list[tuple[float, CanFrame]]) -> list[tuple[float, J1939Id, CanFrame]]:
    out = []
    for t, f in frames:
        ident = J1939Id.from_can_id(f.can_id)
        if ident.pgn == ACKNOWLEDGMENT_PGN:
            out.append((t, ident, f))
    return out


def flood(stack, t0, seconds, requesters, pgn=126996, per_ms=3, destination=OURS):
    """Every frame the stack sent in answer to the flood, with its time."""
    return [(t, f) for t, frames in request_flood(stack, t0, seconds, requesters, pgn, per_ms,
                                                  destination) for f in frames]


def test_one_requester_over_its_budget_gets_one_cannot_respond_per_window_with_exact_bytes():
    stack, t0 = claimed_stack()
    seconds = 10.0
    sent = flood(stack, t0, seconds, [0x40])
    not_now = acks(sent)
    assert stack.counters.answers_dropped > 20_000
    # one per 2 s window: the first at the first dropped answer, then every 2 s
    assert len(not_now) == int(seconds / CANNOT_RESPOND_WINDOW_S)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(not_now)]
    assert all(g >= CANNOT_RESPOND_WINDOW_S - 1e-9 for g in gaps)
    for _, ident, f in not_now:
        assert f.can_id == 0x18E84080  # priority 6, PGN 0xE800 to 0x40, from 0x80
        assert (ident.priority, ident.destination, ident.source) == (6, 0x40, OURS)
        # control 3, group function FF, reserved FF FF, address 0x40, PGN 126996 LE
        assert f.data == bytes.fromhex("03 FF FF FF 40 14 F0 01")
        assert Acknowledgment.from_bytes(f.data) == Acknowledgment(
            AckControl.CANNOT_RESPOND, 126996, address=0x40)
    assert stack.counters.cannot_respond_sent == len(not_now)
    assert stack.counters.cannot_respond_suppressed == stack.counters.answers_dropped - len(
        not_now)


def test_global_requests_never_get_cannot_respond():
    stack, t0 = claimed_stack()
    sent = flood(stack, t0, 5.0, list(range(0, 120)), destination=0xFF)
    assert stack.counters.answers_dropped > 10_000
    assert acks(sent) == []
    assert stack.counters.cannot_respond_sent == 0


def test_requests_to_another_node_get_nothing():
    stack, t0 = claimed_stack()
    sent = flood(stack, t0, 2.0, [0x40], destination=0x81)
    assert sent == [] and stack.counters.answers_dropped == 0


def test_many_requesters_cannot_make_it_amplify():
    """120 requesters × 25 requests/s each: Cannot Respond stays within 18 frames/s in total
    (1 % of ≈ 1 800 frames/s) plus its 18-frame burst, whatever the request rate."""
    stack, t0 = claimed_stack()
    seconds = 6.0
    sent = flood(stack, t0, seconds, list(range(0, 120)))
    not_now = acks(sent)
    assert len(not_now) <= CANNOT_RESPOND_RATE_PER_S * (1 + seconds)
    assert len(not_now) >= CANNOT_RESPOND_RATE_PER_S * seconds * 0.9  # and it keeps saying so
    by_requester: dict[int, list[float]] = {}
    for t, ident, _ in not_now:
        by_requester.setdefault(ident.destination, []).append(t)
    for times in by_requester.values():
        assert all(b - a >= CANNOT_RESPOND_WINDOW_S - 1e-9
                   for a, b in itertools.pairwise(times))
    for w in range(int(seconds)):
        n = sum(1 for t, _, _ in not_now if t0 + w <= t < t0 + w + 1)
        assert n <= 2 * CANNOT_RESPOND_RATE_PER_S


def test_an_unsupported_pgn_gets_its_nack_not_cannot_respond():
    stack, t0 = claimed_stack()
    sent = flood(stack, t0, 4.0, [0x41], pgn=0xFEFE)
    controls = [f.data[0] for _, _, f in acks(sent)]
    budgeted = stack.answer_budget.answers_allowed
    assert controls.count(AckControl.CANNOT_RESPOND) == 0
    # the budgeted NACKs, then one more NACK per 2 s window for the dropped ones
    assert controls.count(AckControl.NACK) == budgeted + 2
    assert acks(sent)[-1][2].data == bytes.fromhex("01 FF FF FF 41 FE FE 00")


def test_nothing_without_an_address():
    stack, _ = claimed_stack()
    fresh = NetworkStack(IsoName.gnss_nmea2000(6), OURS, rng=random.Random(2))
    assert fresh.cannot_respond(0x40, 126996, 0.0) == []
    assert fresh.counters.cannot_respond_suppressed == 1
    assert stack.cannot_respond(0xFE, 126996, 5.0)[0].can_id == 0x18E8FF80  # 254: global


def test_once_per_window_exact():
    b = OncePerWindow(2.0, 0.1, 2.0)
    assert [b.allow(1, 0.0), b.allow(1, 1.9), b.allow(2, 1.9), b.allow(3, 1.95)] == [
        True, False, True, False]  # peer 3: the total (burst 2) is spent
    assert b.allow(1, 12.0) and not b.allow(4, 12.0)  # 1 frame refilled by 12 s: used by 1
    assert (b.granted, b.refused) == (3, 3)
