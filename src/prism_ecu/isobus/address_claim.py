"""ISO 11783-5 / J1939-81 address claiming for one internal control function (sans-I/O).

Procedure: pseudo-random delay, Request for Address Claim from
SA 254, 250 ms collecting claims into the address table, claim the preferred address (or the
first free one in the self-configurable range), 250 ms, then the address is held. Contention by
NAME (lower wins), Cannot Claim from SA 254 after the 0..153 ms delay, answers to
Requests for Address Claim in every state, and Commanded Address (PGN 65240).

Under attack (docs/network_management.md): our claim announcements (answers to requests and
defences of our address) are coalesced to at most one per 100 ms, so a request flood costs
≤ 10 frames/s yet every request is answered; a claim of our address by a lower NAME moves us,
and when no address is left we send Cannot Claim; from CANNOT_CLAIM we re-learn the bus every
10 s (our own Request for Address Claim, a fresh address table, 250 ms of answers) and claim an
address nobody answered for. A claim with our own NAME is a duplicate NAME: counted, reported
and answered by re-asserting our address, never by sending from the other one.

The runtime owns the clock and the bus: it calls :meth:`AddressClaimer.start`,
:meth:`~AddressClaimer.on_frame` for every received frame, :meth:`~AddressClaimer.poll`
at least every few ms, sends what they return, and sends nothing else unless
:attr:`~AddressClaimer.can_transmit`. Own frames must not be fed back (no local echo).
Facts and their public sources: docs/network_management.md.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from prism_ecu.isobus.frame import (
    GLOBAL_ADDRESS,
    MAX_UNICAST_ADDRESS,
    NULL_ADDRESS,
    CanFrame,
    J1939Id,
)
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, INDUSTRY_GROUP_AGRICULTURE, IsoName
from prism_ecu.isobus.pgns import COMMANDED_ADDRESS_PGN as COMMANDED_ADDRESS_PGN
from prism_ecu.isobus.requests import (
    NETWORK_MANAGEMENT_PRIORITY,
    REQUEST_PGN,
    decode_request,
    request_frame,
)

COMMANDED_ADDRESS_LENGTH = 9  # NAME (8) + new SA (1)
MAX_COMMANDED_ADDRESS = 251  # new SA ≥ 252 is ignored (TTL)
ADDRESS_CLAIM_WAIT_S = 0.250  # ISO 11783-5 / J1939-81 contention time
RANDOM_DELAY_STEP_S = 0.0006  # 0.6 ms × rand(0..255) = 0..153 ms (ISO 11783-5)
RANDOM_DELAY_MAX_STEPS = 255
SELF_CONFIGURABLE_RANGE = (128, 247)  # ISO 11783 self-configurable addresses (docs/pgns.md)
SELF_CONFIGURABLE_RANGE_IG2 = (128, 235)  # industry group 2, as AIS uses it (docs/pgns.md)
CLAIM_ANNOUNCE_MIN_INTERVAL_S = 0.100  # project choice: < the 250 ms a contender waits
RELEARN_INTERVAL_S = 10.0  # project choice: re-learn from CANNOT_CLAIM (docs/network_management.md)
MAX_EVENTS = 256  # undrained events kept (oldest dropped): bounded memory under attack


def random_delay_s(rng: random.Random) -> float:
    """One pseudo-random transmit delay, 0.6 ms × rand(0..255) ∈ [0, 0.153] s."""
    return RANDOM_DELAY_STEP_S * rng.randint(0, RANDOM_DELAY_MAX_STEPS)


def default_address_range(industry_group: int) -> tuple[int, int]:
    """Self-configurable range for an industry group: 128..235 for IG 2, else 128..247
    (docs/pgns.md)."""
    if industry_group == INDUSTRY_GROUP_AGRICULTURE:
        return SELF_CONFIGURABLE_RANGE_IG2
    return SELF_CONFIGURABLE_RANGE


class ClaimState(Enum):
    """Where the control function is in the claim procedure."""

    NOT_STARTED = "not started"
    WAIT_RANDOM_DELAY = "waiting random delay"  # before the first request, or before a re-claim
    WAIT_FOR_CLAIMS = "waiting for claims"  # request sent, collecting the address table
    CLAIMING = "claiming"  # claim sent, 250 ms contention window
    CLAIMED = "claimed"  # address held: other traffic allowed
    CANNOT_CLAIM = "cannot claim"


@dataclass
class ClaimCounters:
    """What the claim procedure met (each field counts what its comment says)."""

    addresses_lost: int = 0  # our address (claimed or held) taken by a lower NAME
    contentions_won: int = 0  # claims of our address by a higher NAME, answered by ours
    address_violations: int = 0  # non-claim frames from our address by someone else
    duplicate_name_claims: int = 0  # claims with our exact NAME (another device, or spoofed)
    cannot_claim_entries: int = 0  # times no address was left (or ours not self-configurable)
    relearns: int = 0  # Requests for Address Claim we sent from CANNOT_CLAIM
    announcements_deferred: int = 0  # claim answers coalesced into a later one (rate bound)


@dataclass(frozen=True)
class ClaimEvent:
    """One state change or notable decision, for the runtime's log and status line."""

    time_s: float
    state: ClaimState
    address: int  # the address claimed or held, NULL_ADDRESS if none
    reason: str


def address_claim_frame(name: IsoName, source: int) -> CanFrame:
    """60928 to global from ``source`` (254 = Cannot Claim), priority 6 (docs/pgns.md)."""
    ident = J1939Id(NETWORK_MANAGEMENT_PRIORITY, ADDRESS_CLAIM_PGN, source, GLOBAL_ADDRESS)
    return CanFrame(ident.to_can_id(), name.to_bytes())


class AddressClaimer:
    """Address claim state machine for one internal control function.

    ``preferred_address`` may be ``NULL_ADDRESS`` ("any") only for a self-configurable NAME.
    ``rng`` supplies the 0..153 ms delays; inject a seeded one for reproducible runs.
    """

    def __init__(
        self,
        name: IsoName,
        preferred_address: int,
        *,
        address_range: tuple[int, int] | None = None,
        rng: random.Random | None = None,
        request_first: bool = True,
        on_event: Callable[[ClaimEvent], None] | None = None,
    ) -> None:
        lo, hi = address_range or default_address_range(name.industry_group)
        if not 0 <= lo <= hi <= MAX_UNICAST_ADDRESS:
            raise ValueError(f"address range {lo}..{hi} is not within 0..253")
        if not (0 <= preferred_address <= MAX_UNICAST_ADDRESS or preferred_address == NULL_ADDRESS):
            raise ValueError(f"preferred address {preferred_address} must be 0..253 or 254")
        if preferred_address == NULL_ADDRESS and not name.self_configurable:
            raise ValueError("a NAME that is not self-configurable needs a preferred address")
        self.name = name
        self.preferred_address = preferred_address
        self.address_range = (lo, hi)
        self.request_first = request_first
        self.events: list[ClaimEvent] = []  # undrained, the newest MAX_EVENTS
        self.counters = ClaimCounters()
        self.duplicate_name_address: int | None = None  # last SA seen claiming with our NAME
        self._rng = rng if rng is not None else random.Random()
        self._on_event = on_event
        self._state = ClaimState.NOT_STARTED
        self._address = NULL_ADDRESS  # address being claimed or held
        self._deadline_s: float | None = None  # timer of the current state
        self._send_request = False  # WAIT_RANDOM_DELAY ends with a request (else a claim)
        self._cannot_claim_due_s: float | None = None  # scheduled Cannot Claim
        self._last_violation_claim_s = float("-inf")
        self._last_announce_s = float("-inf")  # our last claim frame from a unicast address
        self._announce_due_s: float | None = None  # a coalesced claim answer is owed
        self._relearn_due_s: float | None = None  # CANNOT_CLAIM: when to re-learn the bus
        self._table: dict[int, IsoName] = {}

    # --- what the runtime reads ---------------------------------------------------------------
    @property
    def state(self) -> ClaimState:
        """Current state."""
        return self._state

    @property
    def can_transmit(self) -> bool:
        """True only while the address is held; the runtime gates all other traffic on it."""
        return self._state is ClaimState.CLAIMED

    @property
    def address(self) -> int:
        """The held address, ``NULL_ADDRESS`` while none is held."""
        return self._address if self._state is ClaimState.CLAIMED else NULL_ADDRESS

    @property
    def claiming_address(self) -> int:
        """The address being claimed or held (also during the 250 ms window), else 254."""
        return self._address

    @property
    def address_table(self) -> dict[int, IsoName]:
        """Other control functions by address, from every claim seen (a copy)."""
        return dict(self._table)

    def name_at(self, address: int) -> IsoName | None:
        """The NAME last seen claiming ``address`` (no copy of the table), if any."""
        return self._table.get(address)

    @property
    def next_deadline_s(self) -> float | None:
        """The earliest time :meth:`poll` has something to do, if any."""
        times = [t for t in (self._deadline_s, self._cannot_claim_due_s, self._announce_due_s,
                             self._relearn_due_s) if t is not None]
        return min(times) if times else None

    def drain_events(self) -> list[ClaimEvent]:
        """Return and forget the events collected so far."""
        events, self.events = self.events, []
        return events

    # --- what the runtime calls ---------------------------------------------------------------
    def start(self, now_s: float) -> list[CanFrame]:
        """Begin the procedure: random delay, then request (or claim if not ``request_first``)."""
        if self._state is not ClaimState.NOT_STARTED:
            raise RuntimeError("AddressClaimer.start() called twice")
        self._wait_random_delay(now_s, send_request=self.request_first, reason="started")
        return self.poll(now_s)

    def poll(self, now_s: float) -> list[CanFrame]:
        """Run due timers; returns the frames to send now."""
        out: list[CanFrame] = []
        if self._cannot_claim_due_s is not None and now_s >= self._cannot_claim_due_s:
            self._cannot_claim_due_s = None
            if self._state is ClaimState.CANNOT_CLAIM:
                out.append(address_claim_frame(self.name, NULL_ADDRESS))
        if self._announce_due_s is not None and now_s >= self._announce_due_s:
            self._announce_due_s = None
            if self._state in (ClaimState.CLAIMING, ClaimState.CLAIMED):
                out += self._announce(now_s)
        if (self._relearn_due_s is not None and now_s >= self._relearn_due_s
                and self._state is ClaimState.CANNOT_CLAIM):
            self._relearn_due_s = None
            self.counters.relearns += 1
            self._table.clear()  # squatters that no longer answer are forgotten
            self._wait_random_delay(now_s, send_request=True, reason="re-learning the bus")
        if self._deadline_s is None or now_s < self._deadline_s:
            return out
        self._deadline_s = None
        if self._state is ClaimState.WAIT_RANDOM_DELAY and self._send_request:
            out.append(request_frame(ADDRESS_CLAIM_PGN, NULL_ADDRESS))
            self._set_state(now_s, ClaimState.WAIT_FOR_CLAIMS, "request for address claim sent")
            self._deadline_s = now_s + ADDRESS_CLAIM_WAIT_S
        elif self._state in (ClaimState.WAIT_RANDOM_DELAY, ClaimState.WAIT_FOR_CLAIMS):
            out += self._claim_best(now_s)
        elif self._state is ClaimState.CLAIMING:
            self._set_state(now_s, ClaimState.CLAIMED, "no contention within 250 ms")
        return out

    def on_frame(self, frame: CanFrame, now_s: float) -> list[CanFrame]:
        """Handle one received frame (any PGN); returns the frames to send now."""
        out = self.poll(now_s)
        try:
            ident = J1939Id.from_can_id(frame.can_id)
        except ValueError:
            return out
        if ident.pgn == ADDRESS_CLAIM_PGN:
            out += self._on_claim(ident.source, frame.data, now_s)
        elif ident.pgn == REQUEST_PGN:
            out += self._on_request(ident.destination, frame.data, now_s)
        elif ident.source == self._address:
            out += self._on_address_violation(now_s)
        return out

    def on_commanded_address(self, payload: bytes, source: int, now_s: float) -> list[CanFrame]:
        """Handle a reassembled 65240 payload (NAME + new SA) from ``source``."""
        out = self.poll(now_s)
        if self._state is ClaimState.NOT_STARTED or len(payload) != COMMANDED_ADDRESS_LENGTH:
            return out
        if IsoName.from_bytes(payload[:8]) != self.name:
            return out
        new_address = payload[8]
        holder = self._table.get(new_address)
        if not self.name.self_configurable:
            refusal = "we are not self-configurable"
        elif new_address > MAX_COMMANDED_ADDRESS:
            refusal = "address ≥ 252"
        elif holder is not None and holder < self.name:
            refusal = f"address held by the lower {holder}"
        elif self._state is ClaimState.CLAIMED and new_address == self._address:
            return [*out, address_claim_frame(self.name, new_address)]  # already there
        else:
            self.preferred_address = new_address
            self._cannot_claim_due_s = None
            return [*out, *self._claim(now_s, new_address, f"commanded by SA {source}")]
        self._event(now_s, f"commanded address {new_address} from SA {source} ignored: {refusal}")
        return out

    # --- internals ----------------------------------------------------------------------------
    def _on_claim(self, source: int, data: bytes, now_s: float) -> list[CanFrame]:
        if len(data) != 8 or source == GLOBAL_ADDRESS:
            return []
        other = IsoName.from_bytes(data)
        if other == self.name:
            return self._on_own_name(source, now_s)
        for addr in [a for a, n in self._table.items() if n == other]:
            del self._table[addr]  # that CF moved or cannot claim
        if source == NULL_ADDRESS:
            return []  # Cannot Claim from another CF
        contested = self._state in (ClaimState.CLAIMING, ClaimState.CLAIMED)
        if not contested or source != self._address:
            self._table[source] = other
            return []
        if self.name < other:  # we win: repeat our claim, the other must move
            self.counters.contentions_won += 1
            return self._announce(now_s)
        self._table[source] = other
        self.counters.addresses_lost += 1
        lost = self._address
        self._address = NULL_ADDRESS
        if self.name.self_configurable:
            self._wait_random_delay(now_s, send_request=False, reason=f"lost {lost} to {other}")
        else:
            self._cannot_claim(now_s, f"lost {lost} to {other}, not self-configurable")
        return []

    def _on_own_name(self, source: int, now_s: float) -> list[CanFrame]:
        """A claim with our exact NAME from another address is another device (or a spoofer);
        from our own address it is taken as our echo. NAMEs must be unique (ISO 11783-5) and
        contention cannot separate equal NAMEs: we keep the address we hold, never send from
        the other one, re-assert ours (coalesced) so that the other nodes' address tables
        point back at us, and report it (counter, address, event)."""
        if source in (NULL_ADDRESS, self._address):
            return []  # our own claim echoed by a driver, or a Cannot Claim: no contention
        self.counters.duplicate_name_claims += 1
        self.duplicate_name_address = source
        self._event(now_s, f"claim with our own NAME from SA {source}: duplicate NAME")
        if self._state in (ClaimState.CLAIMING, ClaimState.CLAIMED):
            return self._announce(now_s)
        return []

    def _announce(self, now_s: float) -> list[CanFrame]:
        """Our claim of the address we claim or hold, at most once per 100 ms: a request or
        contention inside that interval is answered by one claim at its end (never starved)."""
        if now_s - self._last_announce_s >= CLAIM_ANNOUNCE_MIN_INTERVAL_S:
            self._last_announce_s = now_s
            self._announce_due_s = None
            return [address_claim_frame(self.name, self._address)]
        self.counters.announcements_deferred += 1
        if self._announce_due_s is None:
            self._announce_due_s = self._last_announce_s + CLAIM_ANNOUNCE_MIN_INTERVAL_S
        return []

    def _on_address_violation(self, now_s: float) -> list[CanFrame]:
        """Someone else sends from our SA: re-claim it (ISO 11783-5, as AIS does), at most
        once per 250 ms so that a misconfigured device cannot make us flood the bus."""
        if self._state is not ClaimState.CLAIMED:
            return []
        self.counters.address_violations += 1
        if now_s - self._last_violation_claim_s < ADDRESS_CLAIM_WAIT_S:
            return []
        self._last_violation_claim_s = now_s
        return [address_claim_frame(self.name, self._address)]

    def _on_request(self, destination: int, data: bytes, now_s: float) -> list[CanFrame]:
        try:
            if decode_request(data) != ADDRESS_CLAIM_PGN:
                return []
        except ValueError:
            return []
        to_us = destination == self._address != NULL_ADDRESS
        if destination != GLOBAL_ADDRESS and not to_us:
            return []
        if self._state in (ClaimState.WAIT_RANDOM_DELAY, ClaimState.WAIT_FOR_CLAIMS):
            return self._claim_best(now_s)  # asked to claim: do it now with what we know
        if self._state in (ClaimState.CLAIMING, ClaimState.CLAIMED):
            return self._announce(now_s)
        if self._state is ClaimState.CANNOT_CLAIM and self._cannot_claim_due_s is None:
            self._cannot_claim_due_s = now_s + random_delay_s(self._rng)
        return []

    def _select_address(self) -> int | None:
        """Preferred address if free (or, for a fixed-address NAME, held by a higher NAME);
        else the first free address of the range if self-configurable (AIS)."""
        preferred = self.preferred_address
        if preferred != NULL_ADDRESS:
            holder = self._table.get(preferred)
            if holder is None or (not self.name.self_configurable and self.name < holder):
                return preferred
        if not self.name.self_configurable:
            return None
        lo, hi = self.address_range
        return next((a for a in range(lo, hi + 1) if a not in self._table), None)

    def frame_sent(self, frame: CanFrame, t_sent_s: float) -> None:
        """The driver put ``frame`` on the bus at ``t_sent_s``. The 250 ms after our claim (or
        our request for address claim) are counted from that instant, not from when the frame
        was made: a loop that is late between making and sending it must still leave the full
        contention time on the wire before it transmits anything else (ISO 11783-5 4.4.2,
        J1939-81: 250 ms after the claim before other traffic)."""
        ident = J1939Id.from_can_id(frame.can_id)
        if self._deadline_s is None or ident.source != self._address_of_window():
            return
        if ((self._state is ClaimState.CLAIMING and ident.pgn == ADDRESS_CLAIM_PGN)
                or (self._state is ClaimState.WAIT_FOR_CLAIMS and ident.pgn == REQUEST_PGN)):
            self._deadline_s = max(self._deadline_s, t_sent_s + ADDRESS_CLAIM_WAIT_S)

    def _address_of_window(self) -> int:
        """Source address of the frame that opened the current 250 ms window."""
        return self._address if self._state is ClaimState.CLAIMING else NULL_ADDRESS

    def _claim_best(self, now_s: float) -> list[CanFrame]:
        address = self._select_address()
        if address is None:
            self._cannot_claim(now_s, "no free address")
            return []
        return self._claim(now_s, address, "claiming")

    def _claim(self, now_s: float, address: int, reason: str) -> list[CanFrame]:
        self._address = address
        self._table.pop(address, None)  # the holder (a higher NAME) must move
        self._last_announce_s = float("-inf")  # a defence right after the claim goes out at once
        self._announce_due_s = None
        self._relearn_due_s = None
        self._set_state(now_s, ClaimState.CLAIMING, reason)
        self._deadline_s = now_s + ADDRESS_CLAIM_WAIT_S
        return [address_claim_frame(self.name, address)]

    def _wait_random_delay(self, now_s: float, *, send_request: bool, reason: str) -> None:
        self._send_request = send_request
        self._set_state(now_s, ClaimState.WAIT_RANDOM_DELAY, reason)
        self._deadline_s = now_s + random_delay_s(self._rng)

    def _cannot_claim(self, now_s: float, reason: str) -> None:
        self._address = NULL_ADDRESS
        self._deadline_s = None
        self._announce_due_s = None
        self.counters.cannot_claim_entries += 1
        self._set_state(now_s, ClaimState.CANNOT_CLAIM, reason)
        self._cannot_claim_due_s = now_s + random_delay_s(self._rng)
        self._relearn_due_s = now_s + RELEARN_INTERVAL_S

    def _set_state(self, now_s: float, state: ClaimState, reason: str) -> None:
        self._state = state
        self._event(now_s, reason)

    def _event(self, now_s: float, reason: str) -> None:
        event = ClaimEvent(now_s, self._state, self._address, reason)
        self.events.append(event)
        if len(self.events) > MAX_EVENTS:
            del self.events[: len(self.events) - MAX_EVENTS]
        if self._on_event is not None:
            self._on_event(event)
