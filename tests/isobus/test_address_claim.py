"""AddressClaimer against itself and scripted peers on a simulated bus (docs/network_management.md).

The in-test bus delivers every frame to every other node; frames sent while handling a frame go
out on the next tick (1 ms by default), so nodes that send in the same tick collide like
simultaneous claims on a real bus. Time is simulated; nothing sleeps.
"""

import random

import pytest

from prism_ecu.isobus.address_claim import (
    ADDRESS_CLAIM_WAIT_S,
    AddressClaimer,
    ClaimState,
    address_claim_frame,
    default_address_range,
    random_delay_s,
)
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.requests import request_frame

US = IsoName.gnss_nmea2000(123456)  # docs/network_management.md example, 0xA07891000001E240
LOWER = IsoName.gnss_isobus(1)  # device class 0 < 60: wins against US
HIGHER = IsoName.gnss_nmea2000(123457)  # loses against US
FIXED_US = IsoName.gnss_nmea2000(123456, self_configurable=False)
OUTSIDE = -1
EPS = 1e-9


class FixedRandom(random.Random):
    """A Random whose 0..255 draw is fixed, for exact timing."""

    def __init__(self, steps: int) -> None:
        super().__init__(0)
        self.steps = steps

    def randint(self, a: int, b: int) -> int:
        assert (a, b) == (0, 255)
        return self.steps


class SimBus:
    """Deterministic broadcast bus with a simulated millisecond clock."""

    def __init__(self, *nodes: AddressClaimer, step_ms: int = 1) -> None:
        self.nodes = list(nodes)
        self.ms = 0
        self.step_ms = step_ms
        self.log: list[tuple[float, int, CanFrame]] = []  # (delivery time, sender, frame)
        self._wire: list[tuple[int, CanFrame]] = []

    @property
    def now(self) -> float:
        return self.ms / 1000

    def add(self, node: AddressClaimer) -> int:
        self.nodes.append(node)
        return len(self.nodes) - 1

    def start(self, *indices: int) -> None:
        for i in indices:
            self._wire += [(i, f) for f in self.nodes[i].start(self.now)]

    def inject(self, frame: CanFrame) -> None:
        self._wire.append((OUTSIDE, frame))

    def step(self) -> None:
        self.ms += self.step_ms
        t = self.now
        sending, self._wire = self._wire, []
        for i, node in enumerate(self.nodes):
            sending += [(i, f) for f in node.poll(t)]
        for sender, frame in sending:
            self.log.append((t, sender, frame))
            for i, node in enumerate(self.nodes):
                if i != sender:
                    self._wire += [(i, g) for g in node.on_frame(frame, t)]

    def run(self, duration_s: float) -> None:
        end = self.ms + round(duration_s * 1000)
        while self.ms < end:
            self.step()

    def sent_by(self, sender: int) -> list[tuple[float, CanFrame]]:
        return [(t, f) for t, s, f in self.log if s == sender]


def claim(name: IsoName, source: int) -> CanFrame:
    return address_claim_frame(name, source)


def sa(frame: CanFrame) -> int:
    return J1939Id.from_can_id(frame.can_id).source


def claimed_node(name: IsoName = US, address: int = 128, **kw) -> tuple[AddressClaimer, float]:
    """A node driven alone to CLAIMED at ``address``; returns it and the current time."""
    node = AddressClaimer(name, address, rng=kw.pop("rng", FixedRandom(10)), **kw)
    node.start(0.0)
    t = 0.0
    while node.state is not ClaimState.CLAIMED:
        t = round(t + 0.001, 3)
        node.poll(t)
        assert t < 1.0
    return node, t


def test_names_order_as_the_tests_assume():
    assert LOWER < US < HIGHER and FIXED_US < LOWER
    assert default_address_range(2) == (128, 235) and default_address_range(4) == (128, 247)


def test_plain_claim_exact_frames_and_timing():
    node = AddressClaimer(US, 128, rng=FixedRandom(100))  # 60 ms initial delay
    bus = SimBus(node)
    bus.start(0)
    samples = []
    while bus.now < 1.0:
        bus.step()
        samples.append((bus.now, node.state, node.can_transmit, node.address))
    (t_req, req), (t_claim, clm) = bus.sent_by(0)
    assert (req.can_id, req.data) == (0x18EAFFFE, bytes.fromhex("00EE00"))  # from SA 254
    assert (clm.can_id, clm.data) == (0x18EEFF80, bytes.fromhex("40E20100009178A0"))
    assert t_req == pytest.approx(0.060)
    assert ADDRESS_CLAIM_WAIT_S - EPS <= t_claim - t_req <= ADDRESS_CLAIM_WAIT_S + 0.001 + EPS
    t_claimed = next(t for t, s, _, _ in samples if s is ClaimState.CLAIMED)
    assert ADDRESS_CLAIM_WAIT_S - EPS <= t_claimed - t_claim <= ADDRESS_CLAIM_WAIT_S + 0.001 + EPS
    assert all(not ok and a == 0xFE for t, _, ok, a in samples if t < t_claimed)
    assert all(ok and a == 128 for t, _, ok, a in samples if t >= t_claimed)
    states = [e.state for e in node.events]
    assert states == [
        ClaimState.WAIT_RANDOM_DELAY,
        ClaimState.WAIT_FOR_CLAIMS,
        ClaimState.CLAIMING,
        ClaimState.CLAIMED,
    ]
    assert node.next_deadline_s is None


def test_without_request_first_claims_after_the_delay():
    node = AddressClaimer(US, 28, rng=FixedRandom(0), request_first=False)
    assert node.start(0.0) == [claim(US, 28)]  # zero delay: claims at once
    assert node.state is ClaimState.CLAIMING and node.claiming_address == 28
    assert node.poll(0.2499) == [] and not node.can_transmit
    node.poll(0.250)
    assert node.address == 28 and node.can_transmit


def test_simultaneous_claims_lower_name_keeps_the_address():
    low = AddressClaimer(US, 128, rng=FixedRandom(5))
    high = AddressClaimer(HIGHER, 128, rng=FixedRandom(5))
    bus = SimBus(low, high)
    bus.start(0, 1)
    bus.run(1.5)
    claims = [(s, sa(f)) for _, s, f in bus.log if J1939Id.from_can_id(f.can_id).pgn == 60928]
    # both claim 128 in the same tick, the winner repeats, the loser moves to the next free one
    assert sorted(claims[:2]) == [(0, 128), (1, 128)]
    assert claims[2:] == [(0, 128), (1, 129)]
    assert (low.state, low.address) == (ClaimState.CLAIMED, 128)
    assert (high.state, high.address) == (ClaimState.CLAIMED, 129)
    assert low.address_table == {129: HIGHER} and high.address_table == {128: US}
    assert not any("lost" in e.reason for e in low.events)
    assert any("lost 128" in e.reason for e in high.events)


def test_three_nodes_converge_with_repeated_losses():
    names = [HIGHER, US, LOWER]
    nodes = [AddressClaimer(n, 128, rng=FixedRandom(3)) for n in names]  # identical delays
    bus = SimBus(*nodes)
    bus.start(0, 1, 2)
    bus.run(2.0)
    assert [n.address for n in nodes] == [130, 129, 128]  # HIGHER lost twice, US once
    assert all(n.can_transmit for n in nodes)
    assert nodes[0].address_table == {128: LOWER, 129: US}
    assert nodes[2].address_table == {129: US, 130: HIGHER}
    # twice, or three times when US's defence of 129 is coalesced into the one 100 ms later
    assert sum("lost" in e.reason for e in nodes[0].events) in (2, 3)


def test_higher_intruder_must_move_we_keep_the_address():
    us, t = claimed_node()
    assert us.on_frame(claim(HIGHER, 128), t + 0.1) == [claim(US, 128)]  # re-sent at once
    assert us.can_transmit and us.address == 128
    assert 128 not in us.address_table
    # the same with a real claimer that joins late without asking first
    bus = SimBus(us)
    bus.ms = round((t + 0.2) * 1000)
    intruder = bus.add(AddressClaimer(HIGHER, 128, rng=FixedRandom(0), request_first=False))
    bus.start(intruder)
    ok_samples = []
    for _ in range(1000):
        bus.step()
        ok_samples.append(us.can_transmit)
    assert all(ok_samples) and us.address == 128
    assert bus.nodes[intruder].address == 129 and us.address_table == {129: HIGHER}


def test_lower_intruder_wins_we_reclaim_the_next_free_address():
    us, t = claimed_node(rng=FixedRandom(50))  # 30 ms re-claim delay
    t_lost = t + 0.1
    assert us.on_frame(claim(LOWER, 128), t_lost) == []
    assert not us.can_transmit and us.address == 0xFE
    assert us.state is ClaimState.WAIT_RANDOM_DELAY
    assert us.address_table == {128: LOWER}
    assert us.poll(t_lost + 0.0299) == []
    assert us.poll(t_lost + 0.030) == [claim(US, 129)]  # no request this time
    assert not us.can_transmit and us.claiming_address == 129
    us.poll(t_lost + 0.030 + ADDRESS_CLAIM_WAIT_S)
    assert us.can_transmit and us.address == 129


def test_fixed_address_loser_sends_cannot_claim_after_the_random_delay():
    steps = random.Random(99).randint(0, 255)
    us, t = claimed_node(FIXED_US, rng=FixedRandom(steps))
    t_lost = t + 0.1
    assert us.on_frame(claim(IsoName.gnss_isobus(1, self_configurable=False), 128), t_lost) == []
    assert us.state is ClaimState.CANNOT_CLAIM and not us.can_transmit and us.address == 0xFE
    delay = 0.0006 * steps
    assert 0.0 <= delay <= 0.153
    assert us.poll(t_lost + delay - 0.0005) == []
    (cc,) = us.poll(t_lost + delay + EPS)
    assert (cc.can_id, cc.data) == (0x18EEFFFE, FIXED_US.to_bytes())
    assert us.poll(t_lost + 1.0) == []  # only once


def test_cannot_claim_when_the_whole_range_is_taken():
    node = AddressClaimer(US, 128, address_range=(128, 130), rng=FixedRandom(20))
    bus = SimBus(node)
    bus.start(0)
    bus.run(0.05)
    assert node.state is ClaimState.WAIT_FOR_CLAIMS
    for sa, other in ((128, HIGHER), (129, LOWER), (130, IsoName.gnss_isobus(9))):
        bus.inject(claim(other, sa))
    bus.run(1.0)
    assert node.state is ClaimState.CANNOT_CLAIM and not node.can_transmit
    ours = [f for _, f in bus.sent_by(0)]
    assert ours == [request_frame(60928, 0xFE), claim(US, 0xFE)]
    t_cc = bus.sent_by(0)[1][0]
    t_decided = next(e.time_s for e in node.events if e.state is ClaimState.CANNOT_CLAIM)
    assert 0.012 - EPS <= t_cc - t_decided <= 0.013 + EPS  # 20 × 0.6 ms, on a 1 ms tick


def test_fixed_address_contends_only_against_a_higher_name():
    node = AddressClaimer(FIXED_US, 128, rng=FixedRandom(0))
    node.on_frame(claim(HIGHER, 128), 0.0)
    node.start(0.0)
    assert node.poll(0.25) == [claim(FIXED_US, 128)]
    other = AddressClaimer(FIXED_US, 128, rng=FixedRandom(0))
    other.on_frame(claim(IsoName.gnss_isobus(1, self_configurable=False), 128), 0.0)
    other.start(0.0)
    assert other.poll(0.25) == [] and other.state is ClaimState.CANNOT_CLAIM


RFAC = request_frame(60928, 0x23)  # request for address claim to global from SA 0x23


def node_in(state: ClaimState) -> tuple[AddressClaimer, float]:
    node = AddressClaimer(US, 128, rng=FixedRandom(10), address_range=(128, 128))
    if state is ClaimState.NOT_STARTED:
        return node, 0.0
    node.start(0.0)
    if state is ClaimState.WAIT_RANDOM_DELAY:
        return node, 0.001
    node.poll(0.006)
    if state is ClaimState.WAIT_FOR_CLAIMS:
        return node, 0.1
    if state is ClaimState.CANNOT_CLAIM:
        node.on_frame(claim(LOWER, 128), 0.1)
        node.poll(0.26)
        node.poll(0.5)  # the first Cannot Claim has gone out
        return node, 0.6
    node.poll(0.256)
    if state is ClaimState.CLAIMING:
        return node, 0.3
    node.poll(0.506)
    return node, 0.6


@pytest.mark.parametrize("state", list(ClaimState))
def test_request_for_address_claim_in_each_state(state):
    node, t = node_in(state)
    assert node.state is state
    deadline_before = node.next_deadline_s
    out = node.on_frame(RFAC, t)
    if state is ClaimState.NOT_STARTED:
        assert out == []
    elif state is ClaimState.CANNOT_CLAIM:
        assert out == [] and node.on_frame(RFAC, t + 0.001) == []  # one reply scheduled
        assert node.poll(t + 0.0059) == []
        assert node.poll(t + 0.006 + EPS) == [claim(US, 0xFE)]
    else:
        assert out == [claim(US, 128)]
        if state is ClaimState.CLAIMING:
            assert node.next_deadline_s == deadline_before  # the 250 ms window is not reset
        expected = ClaimState.CLAIMED if state is ClaimState.CLAIMED else ClaimState.CLAIMING
        assert node.state is expected


def test_requests_that_are_not_for_us_are_ignored():
    node, t = claimed_node()
    assert node.on_frame(request_frame(60928, 0x23, 0x81), t) == []  # other destination
    assert node.on_frame(request_frame(126996, 0x23), t) == []  # other PGN
    assert node.on_frame(CanFrame(RFAC.can_id, RFAC.data[:2]), t) == []  # too short
    assert node.on_frame(request_frame(60928, 0x23, 128), t) == [claim(US, 128)]  # to us
    padded = CanFrame(RFAC.can_id, RFAC.data + b"\xff" * 5)
    assert node.on_frame(padded, t + 0.11) == [claim(US, 128)]  # > 100 ms later: own answer


def commanded(name: IsoName, sa: int) -> bytes:
    return name.to_bytes() + bytes([sa])


def test_commanded_address_is_claimed():
    node, t = claimed_node()
    out = node.on_commanded_address(commanded(US, 140), 0x10, t)
    assert out == [claim(US, 140)]
    assert node.state is ClaimState.CLAIMING and not node.can_transmit
    node.poll(t + ADDRESS_CLAIM_WAIT_S)
    assert node.address == 140 and node.preferred_address == 140
    assert any("commanded by SA 16" in e.reason for e in node.events)
    # evicting a holder with a higher NAME is allowed; it must move
    node.on_frame(claim(HIGHER, 150), t + 0.3)
    assert node.on_commanded_address(commanded(US, 150), 0x10, t + 0.4) == [claim(US, 150)]
    assert 150 not in node.address_table


@pytest.mark.parametrize(
    ("payload", "name"),
    [
        (commanded(HIGHER, 140), US),  # not our NAME
        (commanded(US, 252), US),
        (commanded(US, 253), US),
        (commanded(US, 254), US),
        (commanded(US, 255), US),
        (commanded(US, 130), US),  # held by a lower NAME
        (commanded(US, 140)[:8], US),  # wrong length
        (commanded(US, 140) + b"\xff", US),
        (commanded(FIXED_US, 140), FIXED_US),  # not self-configurable
    ],
)
def test_commanded_address_ignored(payload, name):
    node, t = claimed_node(name)
    node.on_frame(claim(LOWER, 130), t)
    assert node.on_commanded_address(payload, 0x10, t + 0.01) == []
    assert node.can_transmit and node.address == 128 and node.preferred_address == 128


def test_address_table_tracks_claims_moves_and_cannot_claim():
    nodes = [AddressClaimer(n, 128, rng=random.Random(i)) for i, n in enumerate([US, LOWER])]
    bus = SimBus(*nodes)
    bus.start(0, 1)
    bus.run(1.5)
    assert nodes[0].address_table == {nodes[1].address: LOWER}
    assert nodes[1].address_table == {nodes[0].address: US}
    third = IsoName.gnss_isobus(77)
    bus.inject(claim(third, 200))
    bus.run(0.01)
    assert nodes[0].address_table[200] == third
    bus.inject(claim(third, 201))  # it moved
    bus.run(0.01)
    assert 200 not in nodes[0].address_table and nodes[0].address_table[201] == third
    bus.inject(claim(third, 0xFE))  # it cannot claim any more
    bus.run(0.01)
    assert third not in nodes[0].address_table.values()
    assert third not in nodes[1].address_table.values()


def test_own_echo_is_not_contention_and_violation_reclaims_rate_limited():
    node, t = claimed_node()
    assert node.on_frame(claim(US, 128), t) == [] and node.can_transmit
    data_frame = CanFrame(J1939Id(2, 129025, 128).to_can_id(), bytes(8))
    assert node.on_frame(data_frame, t + 0.01) == [claim(US, 128)]
    assert node.on_frame(data_frame, t + 0.02) == []  # at most once per 250 ms
    assert node.on_frame(data_frame, t + 0.27) == [claim(US, 128)]


def test_random_delay_bounds_and_use():
    rng = random.Random(1234)
    draws = [random_delay_s(rng) for _ in range(20000)]
    assert min(draws) == 0.0 and max(draws) == pytest.approx(0.153)
    assert all(0.0 <= d <= 0.153 + EPS for d in draws)
    assert all(abs(d / 0.0006 - round(d / 0.0006)) < 1e-6 for d in draws)
    for seed in range(20):
        expected = 0.0006 * random.Random(seed).randint(0, 255)
        node = AddressClaimer(US, 128, rng=random.Random(seed))
        out, t = node.start(0.0), 0.0
        while not out:
            t = round(t + 0.001, 3)
            out = node.poll(t)
        assert out == [request_frame(60928, 0xFE)]
        assert expected - EPS <= t < expected + 0.001 + EPS and t <= 0.154


def test_events_callback_and_argument_checks():
    seen = []
    node = AddressClaimer(US, 128, rng=FixedRandom(0), on_event=seen.append)
    node.start(0.0)
    assert seen == node.events and seen[-1].state is ClaimState.WAIT_FOR_CLAIMS
    assert node.drain_events() == seen and node.events == []
    with pytest.raises(RuntimeError):
        node.start(0.1)
    with pytest.raises(ValueError):
        AddressClaimer(FIXED_US, 0xFE)
    with pytest.raises(ValueError):
        AddressClaimer(US, 0xFF)
    with pytest.raises(ValueError):
        AddressClaimer(US, 128, address_range=(200, 100))


def test_the_250_ms_after_a_claim_count_from_when_it_left():
    """A claim made at t but put on the bus 40 ms later (a late loop, a busy queue): the
    address is usable only 250 ms after it left, never earlier on the wire."""
    node = AddressClaimer(US, preferred_address=128, rng=FixedRandom(0), request_first=False)
    t0 = 1.0
    frames = node.start(t0)
    while not frames:  # the random delay (0 steps) and then the claim
        t0 += 0.001
        frames = node.poll(t0)
    (claim,) = frames
    assert J1939Id.from_can_id(claim.can_id).source == 128
    assert node.state is ClaimState.CLAIMING
    node.poll(t0 + ADDRESS_CLAIM_WAIT_S)
    assert node.state is ClaimState.CLAIMED  # sent at once: 250 ms from its making
    # The same again with the claim leaving 40 ms after it was made.
    late = AddressClaimer(US, preferred_address=128, rng=FixedRandom(0), request_first=False)
    t1 = 1.0
    frames = late.start(t1)
    while not frames:
        t1 += 0.001
        frames = late.poll(t1)
    late.frame_sent(frames[0], t1 + 0.040)
    late.poll(t1 + ADDRESS_CLAIM_WAIT_S + 0.020)
    assert late.state is ClaimState.CLAIMING and not late.can_transmit
    late.poll(t1 + 0.040 + ADDRESS_CLAIM_WAIT_S - EPS)
    assert late.state is ClaimState.CLAIMING
    late.poll(t1 + 0.040 + ADDRESS_CLAIM_WAIT_S)
    assert late.state is ClaimState.CLAIMED and late.can_transmit


def test_a_sent_report_of_another_frame_does_not_move_the_window():
    """Only our own claim (from the address being claimed) re-anchors the 250 ms."""
    node = AddressClaimer(US, preferred_address=128, rng=FixedRandom(0), request_first=False)
    t = 1.0
    frames = node.start(t)
    while not frames:
        t += 0.001
        frames = node.poll(t)
    other = address_claim_frame(HIGHER, 129)
    node.frame_sent(other, t + 0.1)
    node.frame_sent(CanFrame(J1939Id(2, 129025, 128, 255).to_can_id(), bytes(8)), t + 0.1)
    node.poll(t + ADDRESS_CLAIM_WAIT_S)
    assert node.state is ClaimState.CLAIMED
