"""Answers to requests are bounded (docs/network_management.md): whatever is asked, the stack
sends at most 2 % of a 250 kbit/s bus (≈ 36 of 1 800 frames/s) in the long run and 5 % in any
second; one requester gets at most a third of that and cannot starve another. Frames are
counted on a simulated clock."""

import random

import pytest
from request_flood import request_flood

from prism_ecu.isobus.budget import TokenBucket
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.network import NetworkStack
from prism_ecu.isobus.requests import (
    ANSWER_BURST_FRAMES,
    ANSWER_RATE_FRAMES_PER_S,
    CANNOT_RESPOND_RATE_PER_S,
    REQUESTER_BURST_FRAMES,
    REQUESTER_RATE_FRAMES_PER_S,
    RequestResponder,
    request_frame,
)

BUS_FRAMES_PER_S = 1800.0
PRODUCT = bytes(134)  # 126996 is 134 bytes: 20 fast-packet frames


def claimed_stack():
    r = RequestResponder(fast_packet_pgns=frozenset({126996, 126464}))
    r.register(126996, lambda: PRODUCT)
    r.register(65242, lambda: b"prism-ecu 1.0*")  # 14 bytes: BAM (1 + 2 frames)
    stack = NetworkStack(IsoName.gnss_nmea2000(5), 128, rng=random.Random(1), responder=r)
    t = 0.0
    stack.start(t)
    while not stack.can_transmit:
        t += 0.001
        stack.poll(t)
    return stack, t


def flood(stack, t0, seconds, requesters, pgn=126996, per_ms=3, addressed=True):
    """``per_ms`` requests each ms; returns [(t, frames answered)]."""
    return [(t, len(frames)) for t, frames in request_flood(
        stack, t0, seconds, requesters, pgn, per_ms, 128 if addressed else 255)]


@pytest.mark.parametrize("pgn,addressed", [(126996, True), (126996, False), (65242, True),
                                           (0xFEFE, True)])  # the last one gets NACKs
def test_flood_from_many_requesters_stays_within_the_stated_share(pgn, addressed):
    stack, t0 = claimed_stack()
    seconds = 5.0
    got = flood(stack, t0 + 1, seconds, [a for a in range(0, 120)], pgn, addressed=addressed)
    sent = sum(n for _, n in got)
    budgeted = stack.answer_budget.frames_allowed
    not_now = stack.counters.cannot_respond_sent  # one frame each (test_cannot_respond.py)
    assert not_now <= CANNOT_RESPOND_RATE_PER_S * (1 + seconds)
    assert budgeted <= ANSWER_BURST_FRAMES + ANSWER_RATE_FRAMES_PER_S * seconds
    assert sent <= budgeted + not_now
    assert (budgeted + not_now) / seconds / BUS_FRAMES_PER_S < 0.04  # ≈ 3 %, well under 10 %
    for w in range(int(seconds)):  # any one second: ≤ 5 % of the bus, 7 % with Cannot Respond
        n = sum(n for t, n in got if t0 + 1 + w <= t < t0 + 2 + w)
        assert n <= ANSWER_BURST_FRAMES + ANSWER_RATE_FRAMES_PER_S + 2 * CANNOT_RESPOND_RATE_PER_S
        assert n / BUS_FRAMES_PER_S <= 0.07
    assert stack.counters.answers_dropped > 10_000
    assert budgeted > 0.8 * ANSWER_RATE_FRAMES_PER_S * seconds  # and it keeps answering


def test_one_requester_gets_its_share_and_cannot_starve_another():
    stack, t0 = claimed_stack()
    seconds = 10.0
    answered_b = 0
    sent_a = 0
    for ms in range(int(seconds * 1000)):
        t = t0 + 1 + ms / 1000
        for _ in range(3):
            sent_a += len(stack.on_frame(request_frame(126996, 0x40, 128), t))
        if ms % 2000 == 500:  # B asks every 2 s (20 frames within its own 12 frames/s)
            answered_b += bool(stack.on_frame(request_frame(126996, 0x41, 128), t))
        stack.poll(t)
    assert sent_a <= REQUESTER_BURST_FRAMES + REQUESTER_RATE_FRAMES_PER_S * seconds
    assert answered_b == 5


def test_token_bucket_exact():
    b = TokenBucket(10.0, 5.0)
    assert [b.take(0.0) for _ in range(6)] == [True] * 5 + [False]
    assert not b.take(0.05) and b.take(0.1)
    assert b.time_until(0.1, 3) == pytest.approx(0.3)
    assert not b.take(0.05)  # a clock stepping back refills nothing
    assert b.available(100.0) == 5.0  # never above the burst
    with pytest.raises(ValueError):
        TokenBucket(0.0, 1.0)
