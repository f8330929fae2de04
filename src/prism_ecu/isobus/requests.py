"""PGN 59904 Request and PGN 59392 Acknowledgment codecs, and a request dispatcher.

Layouts (docs/network_management.md): 59904 (3-byte PGN, DLC 3, accept 3..8) and 59392 (control,
group function, 2 reserved bytes, address acknowledged, PGN). The dispatcher returns *intents*
(:class:`Transmission`); the transport layer (fast packet / TP) frames payloads over 8 bytes.
Requests for PGN 60928 belong to :class:`~prism_ecu.isobus.address_claim.AddressClaimer`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum

from prism_ecu.isobus.budget import TokenBucket
from prism_ecu.isobus.frame import (
    GLOBAL_ADDRESS,
    MAX_UNICAST_ADDRESS,
    NULL_ADDRESS,
    CanFrame,
    J1939Id,
    is_pdu1,
)
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN
from prism_ecu.isobus.pgns import ACKNOWLEDGMENT_PGN as ACKNOWLEDGMENT_PGN
from prism_ecu.isobus.pgns import REQUEST_PGN as REQUEST_PGN

REQUEST_LENGTH = 3  # DLC 3, "no padding" (CB 059904-isoRequest.yaml)
REQUEST_MAX_LENGTH = 8  # accept 3..8 on receive
ACKNOWLEDGMENT_LENGTH = 8
NOT_APPLICABLE = 0xFF  # group function "not applicable" and reserved bytes (docs/pgns.md)
NETWORK_MANAGEMENT_PRIORITY = 6  # 59904 / 59392 / 60928 / 65240 (docs/pgns.md)
MAX_PGN = (1 << 18) - 1


class AckControl(IntEnum):
    """59392 byte 0 (ISO_CONTROL lookup)."""

    ACK = 0
    NACK = 1
    ACCESS_DENIED = 2
    CANNOT_RESPOND = 3


def _check_pgn(pgn: int) -> None:
    if not 0 <= pgn <= MAX_PGN:
        raise ValueError(f"PGN {pgn} out of range (18 bits)")


def encode_request(pgn: int) -> bytes:
    """59904 payload: the requested PGN, 3 bytes little-endian."""
    _check_pgn(pgn)
    return pgn.to_bytes(REQUEST_LENGTH, "little")


def decode_request(data: bytes) -> int:
    """Requested PGN from a 59904 payload; 3..8 bytes accepted, else ValueError."""
    if not REQUEST_LENGTH <= len(data) <= REQUEST_MAX_LENGTH:
        raise ValueError(f"a request is 3..8 bytes, got {len(data)}")
    pgn = int.from_bytes(data[:REQUEST_LENGTH], "little")
    _check_pgn(pgn)
    return pgn


def request_frame(
    pgn: int,
    source: int,
    destination: int = GLOBAL_ADDRESS,
    priority: int = NETWORK_MANAGEMENT_PRIORITY,
) -> CanFrame:
    """A complete 59904 frame, e.g. request for address claim ``18EAFFFE#00EE00``."""
    can_id = J1939Id(priority, REQUEST_PGN, source, destination).to_can_id()
    return CanFrame(can_id, encode_request(pgn))


@dataclass(frozen=True)
class Acknowledgment:
    """One 59392 message; ``address`` is byte 4, the requester's SA (as recommended in
    docs/network_management.md)."""

    control: AckControl
    pgn: int
    address: int = NOT_APPLICABLE
    group_function: int = NOT_APPLICABLE

    def __post_init__(self) -> None:
        _check_pgn(self.pgn)
        if not (0 <= self.address <= 0xFF and 0 <= self.group_function <= 0xFF):
            raise ValueError("address and group function must be 0..255")
        object.__setattr__(self, "control", AckControl(self.control))

    def to_bytes(self) -> bytes:
        """8 bytes: control, group function, FF FF, address, PGN (3 bytes LE)."""
        head = bytes((self.control, self.group_function, NOT_APPLICABLE, NOT_APPLICABLE))
        return head + bytes((self.address,)) + self.pgn.to_bytes(3, "little")

    @classmethod
    def from_bytes(cls, data: bytes) -> Acknowledgment:
        """Decode an 8-byte 59392 payload (reserved bytes 2..3 are not checked)."""
        if len(data) != ACKNOWLEDGMENT_LENGTH:
            raise ValueError(f"an acknowledgment is 8 bytes, got {len(data)}")
        return cls(AckControl(data[0]), int.from_bytes(data[5:8], "little"), data[4], data[1])


@dataclass(frozen=True)
class Transmission:
    """Something to send: the transport layer frames it (single frame, fast packet or TP)."""

    pgn: int
    payload: bytes
    destination: int = GLOBAL_ADDRESS
    priority: int = NETWORK_MANAGEMENT_PRIORITY

    def to_frame(self, source: int) -> CanFrame:
        """Single-frame encoding for payloads of at most 8 bytes (else ValueError)."""
        if len(self.payload) > 8:
            raise ValueError(f"PGN {self.pgn}: {len(self.payload)} bytes need the transport layer")
        can_id = J1939Id(self.priority, self.pgn, source, self.destination).to_can_id()
        return CanFrame(can_id, self.payload)


# Answer budget (docs/network_management.md). A 250 kbit/s bus carries ≈ 1 800 29-bit 8-byte
# frames a second; answers to requests (and their NACKs) may use 2 % of it in the long run and
# 5 % in any one second, whatever is asked, and one requester a third of that.
ANSWER_RATE_FRAMES_PER_S = 36.0  # 2 % of ≈ 1 800 frames/s
ANSWER_BURST_FRAMES = 54.0  # + 36 in that second: ≤ 90 frames in any 1 s = 5 %
REQUESTER_RATE_FRAMES_PER_S = 12.0
REQUESTER_BURST_FRAMES = 30.0  # a tool's start-up asks: 126996 (20 frames) + 126464 + NACKs
# A dropped answer to an addressed request gets one 59392 Cannot Respond instead (J1939-21: a
# destination-specific request is answered, if only with "not now"), itself bounded: one per
# requester per window and 18 frames/s in total (1 % of the bus), so it never amplifies.
CANNOT_RESPOND_WINDOW_S = 2.0
CANNOT_RESPOND_RATE_PER_S = 18.0


class AnswerBudget:
    """Frames we may send to answer requests: one token bucket per requester address and one in
    total; an answer goes out only if both hold its frames (then both pay). At most 256
    requester buckets exist (one per source address), so memory is bounded too."""

    def __init__(self, rate_per_s: float = ANSWER_RATE_FRAMES_PER_S,
                 burst: float = ANSWER_BURST_FRAMES,
                 requester_rate_per_s: float = REQUESTER_RATE_FRAMES_PER_S,
                 requester_burst: float = REQUESTER_BURST_FRAMES) -> None:
        self.total = TokenBucket(rate_per_s, burst)
        self._requester_rate_per_s = requester_rate_per_s
        self._requester_burst = requester_burst
        self._by_requester: dict[int, TokenBucket] = {}
        self.answers_allowed = 0
        self.answers_refused = 0
        self.frames_allowed = 0

    def allow(self, requester: int, frames: int, now_s: float) -> bool:
        """Take ``frames`` from the requester's and the total bucket, or refuse (nothing taken)."""
        bucket = self._by_requester.get(requester & 0xFF)
        if bucket is None:
            bucket = TokenBucket(self._requester_rate_per_s, self._requester_burst)
            self._by_requester[requester & 0xFF] = bucket
        if not (bucket.can_take(now_s, frames) and self.total.can_take(now_s, frames)):
            self.answers_refused += 1
            return False
        bucket.take(now_s, frames)
        self.total.take(now_s, frames)
        self.answers_allowed += 1
        self.frames_allowed += frames
        return True


PayloadProvider = Callable[[], bytes | None]


class RequestResponder:
    """Decides what to do with each received 59904 request (last bullet).

    Supported PGN → answer (global request → global answer, addressed request → to the
    requester); unsupported PGN or provider returning ``None`` → NACK if the request was
    addressed to us, silence if it was global. Nothing is sent without a claimed address.

    A PDU2 answer is broadcast when it fits one frame (or travels as NMEA 2000 fast packet,
    ``fast_packet_pgns``); a longer one to an addressed request goes to the requester, so the
    transport layer uses RTS/CTS to it rather than a BAM to everyone (SAE J1939-21 §5.4.2:
    destination-specific requests for multi-packet PGNs are answered connection-mode).
    """

    def __init__(
        self,
        providers: Mapping[int, PayloadProvider] | None = None,
        priorities: Mapping[int, int] | None = None,
        default_priority: int = NETWORK_MANAGEMENT_PRIORITY,
        fast_packet_pgns: frozenset[int] = frozenset(),
    ) -> None:
        self._fast_packet_pgns = frozenset(fast_packet_pgns)
        self._providers: dict[int, PayloadProvider] = {}
        self._priorities: dict[int, int] = dict(priorities or {})
        self._default_priority = default_priority
        for pgn, provider in (providers or {}).items():
            self.register(pgn, provider)

    def register(self, pgn: int, provider: PayloadProvider, priority: int | None = None) -> None:
        """Answer requests for ``pgn`` with ``provider()``; optional priority for the answer."""
        _check_pgn(pgn)
        if pgn == ADDRESS_CLAIM_PGN:
            raise ValueError("requests for 60928 are answered by the AddressClaimer")
        self._providers[pgn] = provider
        if priority is not None:
            self._priorities[pgn] = priority

    @property
    def supported_pgns(self) -> frozenset[int]:
        """The PGNs this responder answers."""
        return frozenset(self._providers)

    def on_frame(self, frame: CanFrame, our_address: int) -> list[Transmission]:
        """Handle one received frame; anything but a well-formed 59904 gives ``[]``."""
        try:
            ident = J1939Id.from_can_id(frame.can_id)
            if ident.pgn != REQUEST_PGN:
                return []
            requested = decode_request(frame.data)
        except ValueError:
            return []
        return self.on_request(requested, ident.source, ident.destination, our_address)

    def on_request(
        self, requested_pgn: int, requester: int, destination: int, our_address: int
    ) -> list[Transmission]:
        """The 0 or 1 transmissions that answer one request received at ``our_address``."""
        if our_address > MAX_UNICAST_ADDRESS or requested_pgn == ADDRESS_CLAIM_PGN:
            return []  # no address held (no transmissions), or the claimer's business
        if requester == our_address:
            return []  # our own request (echo)
        addressed_to_us = destination == our_address
        if not addressed_to_us and destination != GLOBAL_ADDRESS:
            return []
        provider = self._providers.get(requested_pgn)
        payload = provider() if provider is not None else None
        # An answer to an addressed request goes back to the requester; a requester without
        # an address (254) can only be reached globally.
        reply_to = requester if addressed_to_us and requester != NULL_ADDRESS else GLOBAL_ADDRESS
        if payload is not None:
            # PDU1 answers are addressed; PDU2 answers are broadcast (docs/pgns.md) unless they
            # need J1939 TP, which can address them (RTS/CTS) to the requester.
            multipacket_tp = (len(payload) > 8
                              and requested_pgn not in self._fast_packet_pgns)
            destination_out = (reply_to if is_pdu1(requested_pgn) or multipacket_tp
                               else GLOBAL_ADDRESS)
            priority = self._priorities.get(requested_pgn, self._default_priority)
            return [Transmission(requested_pgn, bytes(payload), destination_out, priority)]
        if not addressed_to_us:
            return []  # never NACK a global request (AIS)
        nack = Acknowledgment(AckControl.NACK, requested_pgn, address=requester)
        return [Transmission(ACKNOWLEDGMENT_PGN, nack.to_bytes(), reply_to)]
