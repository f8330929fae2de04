"""The network stack of the ECU's one internal control function: address claim, requests,
fast packet and TP wired together, framing each outgoing PGN the way its protocol needs.

Sans-I/O like its parts: frames and ``now_s`` in, frames out. Everything but address-claim
traffic is held back while the address is not claimed (ISO 11783-5).
Facts and their public sources: docs/network_management.md.
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from dataclasses import dataclass

from prism_ecu.isobus.address_claim import COMMANDED_ADDRESS_PGN, AddressClaimer, ClaimState
from prism_ecu.isobus.budget import OncePerWindow
from prism_ecu.isobus.fast_packet import (
    CompletedMessage,
    FastPacketReceiver,
    FastPacketSender,
    frame_count,
)
from prism_ecu.isobus.frame import GLOBAL_ADDRESS, NULL_ADDRESS, CanFrame, J1939Id
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, IsoName
from prism_ecu.isobus.pgns import FAST_PACKET_PGNS as FAST_PACKET_PGNS
from prism_ecu.isobus.pgns import PAD_BYTE, SINGLE_FRAME_BYTES
from prism_ecu.isobus.requests import (
    ACKNOWLEDGMENT_PGN,
    CANNOT_RESPOND_RATE_PER_S,
    CANNOT_RESPOND_WINDOW_S,
    NETWORK_MANAGEMENT_PRIORITY,
    REQUEST_PGN,
    AckControl,
    Acknowledgment,
    AnswerBudget,
    RequestResponder,
    Transmission,
)
from prism_ecu.isobus.transport import (
    TP_CM_PGN,
    TP_DT_PGN,
    TransportError,
    TransportProtocol,
    packets_for,
)


@dataclass
class NetworkCounters:
    """What the stack did with traffic (names say what they count)."""

    frames_in: int = 0
    frames_undecodable: int = 0
    frames_from_own_address: int = 0
    messages_received: int = 0
    sends_suppressed_no_address: int = 0
    tp_send_errors: int = 0
    answer_frames_sent: int = 0  # frames sent at once to answer requests (TP: the first frame)
    answers_dropped: int = 0  # answers (or NACKs) not sent: the answer budget was used up
    cannot_respond_sent: int = 0  # 59392 sent for a dropped answer (or the dropped NACK itself)
    cannot_respond_suppressed: int = 0  # dropped answers that got nothing: over that budget


class NetworkStack:
    """One internal control function on the bus."""

    def __init__(self, name: IsoName, preferred_address: int,
                 address_range: tuple[int, int] | None = None,
                 rng: random.Random | None = None,
                 responder: RequestResponder | None = None) -> None:
        self.claimer = AddressClaimer(name, preferred_address, address_range=address_range,
                                      rng=rng)
        self.responder = responder or RequestResponder()
        self.answer_budget = AnswerBudget()
        self.cannot_respond_budget = OncePerWindow(CANNOT_RESPOND_WINDOW_S,
                                                   CANNOT_RESPOND_RATE_PER_S,
                                                   CANNOT_RESPOND_RATE_PER_S)
        self.trusted_addresses: set[int] = set()  # e.g. the SA holding the unlock
        self.trusted_names: set[IsoName] = set()  # e.g. the configuration tool's NAME
        self.transport = TransportProtocol(lambda: self.claimer.address,
                                           trusted_peer=self.is_trusted_peer)
        self.fast_tx = FastPacketSender()
        self.fast_rx = FastPacketReceiver(FAST_PACKET_PGNS)
        self.counters = NetworkCounters()
        self._inbox: list[CompletedMessage] = []

    @property
    def address(self) -> int:
        """Our source address (254 while none is held)."""
        return self.claimer.address

    def is_trusted_peer(self, address: int) -> bool:
        """May ``address`` use the TP slot kept free for the configuration tool? True for the
        addresses in :attr:`trusted_addresses` and for the address a NAME of
        :attr:`trusted_names` holds now (from the address claims seen)."""
        if address in self.trusted_addresses:
            return True
        return bool(self.trusted_names) and self.claimer.name_at(address) in self.trusted_names

    @property
    def can_transmit(self) -> bool:
        """True while the address is claimed."""
        return self.claimer.can_transmit

    def start(self, now_s: float) -> list[CanFrame]:
        """Begin address claiming."""
        return self.claimer.start(now_s)

    def robustness_counters(self) -> dict[str, int]:
        """What hostile or broken nodes made the stack do (docs/network_management.md), for
        the ECU status and the tool's READ_STATUS; the claim state as its index in
        ``ClaimState`` (0 not started … 4 claimed, 5 cannot claim)."""
        c = self.claimer.counters
        dup = self.claimer.duplicate_name_address
        return {"claim_state": list(ClaimState).index(self.claimer.state),
                "address_losses": c.addresses_lost,
                "duplicate_name_claims": c.duplicate_name_claims,
                "duplicate_name_address": 0xFFFFFFFF if dup is None else dup,
                "address_violations": c.address_violations,
                "cannot_claim_entries": c.cannot_claim_entries,
                "relearns": c.relearns,
                "answers_dropped": self.counters.answers_dropped,
                "cannot_respond_sent": self.counters.cannot_respond_sent,
                "cannot_respond_suppressed": self.counters.cannot_respond_suppressed,
                "fast_packet_partials_evicted": self.fast_rx.counters.partials_evicted,
                "tp_sessions_evicted": self.transport.counters.sessions_evicted}

    def pop_messages(self) -> list[CompletedMessage]:
        """Application messages received since the last call (single and multi-frame)."""
        out, self._inbox = self._inbox, []
        return out

    def on_frame(self, frame: CanFrame, now_s: float) -> list[CanFrame]:
        """Handle one received frame; returns the frames to send in reply."""
        self.counters.frames_in += 1
        try:
            ident = J1939Id.from_can_id(frame.can_id)
        except ValueError:
            self.counters.frames_undecodable += 1
            return []
        out = list(self.claimer.on_frame(frame, now_s))
        if ident.source == self.address and ident.pgn != ADDRESS_CLAIM_PGN:
            self.counters.frames_from_own_address += 1  # the claimer handles the violation
            return out
        pgn = ident.pgn
        if pgn == ADDRESS_CLAIM_PGN:
            return out
        if pgn == REQUEST_PGN:
            if self.can_transmit:
                for t in self.responder.on_frame(frame, self.address):
                    if not self.answer_budget.allow(ident.source, self.frames_for(t.pgn,
                                                    len(t.payload)), now_s):
                        self.counters.answers_dropped += 1  # the requester may ask again
                        if ident.destination == self.address:  # never for a global request
                            out += self._not_now(ident.source, t, now_s)
                        continue
                    sent = self.send(t.pgn, t.payload, t.priority, t.destination, now_s)
                    self.counters.answer_frames_sent += len(sent)
                    out += sent
            return out
        if pgn in (TP_CM_PGN, TP_DT_PGN):
            for msg in self.transport.on_frame(frame, now_s):
                out += self._deliver(msg, now_s)
            return out + self.transport.pop_outgoing()
        if self.fast_rx.is_fast_packet(pgn):
            fast = self.fast_rx.on_frame(frame, now_s)
            if fast is not None:
                out += self._deliver(fast, now_s)
            return out
        addressed = ident.destination in (GLOBAL_ADDRESS, self.address)
        if addressed:
            out += self._deliver(CompletedMessage(pgn, ident.source, ident.destination,
                                                  ident.priority, frame.data, now_s), now_s)
        return out

    def cannot_respond(self, requester: int, pgn: int, now_s: float) -> list[CanFrame]:
        """59392 Cannot Respond (control 3) for ``pgn`` to ``requester``, whose request to us
        we handled but cannot answer now (the answer is over its budget): ISO 11783-3 /
        SAE J1939-21, "try again later". One frame, at most one per requester every
        ``CANNOT_RESPOND_WINDOW_S`` and ``CANNOT_RESPOND_RATE_PER_S`` in total, else nothing."""
        ack = Acknowledgment(AckControl.CANNOT_RESPOND, pgn, address=requester)
        return self._ack_within_budget(requester, ack.to_bytes(), now_s)

    def _not_now(self, requester: int, dropped: Transmission, now_s: float) -> list[CanFrame]:
        """The one frame a dropped answer to an addressed request still gets: Cannot Respond
        for a PGN we support; for an unsupported one the NACK itself (it is one frame, and
        "cannot respond" would wrongly invite the requester to ask again)."""
        if dropped.pgn == ACKNOWLEDGMENT_PGN:
            return self._ack_within_budget(requester, dropped.payload, now_s)
        return self.cannot_respond(requester, dropped.pgn, now_s)

    def _ack_within_budget(self, requester: int, ack: bytes, now_s: float) -> list[CanFrame]:
        if not self.can_transmit or not self.cannot_respond_budget.allow(requester, now_s):
            self.counters.cannot_respond_suppressed += 1
            return []
        to = GLOBAL_ADDRESS if requester == NULL_ADDRESS else requester
        self.counters.cannot_respond_sent += 1
        return self.send(ACKNOWLEDGMENT_PGN, ack, NETWORK_MANAGEMENT_PRIORITY, to, now_s)

    def _deliver(self, msg: CompletedMessage, now_s: float) -> list[CanFrame]:
        if msg.pgn == COMMANDED_ADDRESS_PGN:
            return self.claimer.on_commanded_address(msg.payload, msg.source, now_s)
        self.counters.messages_received += 1
        self._inbox.append(msg)
        return []

    def poll(self, now_s: float) -> list[CanFrame]:
        """Timers of every protocol; returns due frames (claims, BAM data, aborts)."""
        out = list(self.claimer.poll(now_s))
        self.transport.poll(now_s)
        self.fast_rx.poll(now_s)
        return out + self.transport.pop_outgoing()

    @staticmethod
    def frames_for(pgn: int, size_bytes: int) -> int:
        """Frames one message of ``pgn`` takes on the bus: 1, its fast-packet frames, or TP's
        announcement plus data packets (connection mode also gets CTS/EOMA from the peer)."""
        if pgn in FAST_PACKET_PGNS:
            return frame_count(size_bytes)
        if size_bytes <= SINGLE_FRAME_BYTES:
            return 1
        return 1 + packets_for(size_bytes)

    def send(self, pgn: int, payload: bytes, priority: int,
             destination: int = GLOBAL_ADDRESS, now_s: float = 0.0) -> list[CanFrame]:
        """Frame one PGN: single frame, fast packet (NMEA 2000 fast PGNs) or TP (> 8 bytes).

        Returns nothing (and counts it) while no address is held. TP data frames after the
        first come from :meth:`poll` (BAM pacing, CTS replies).
        """
        if not self.can_transmit:
            self.counters.sends_suppressed_no_address += 1
            return []
        source = self.address
        if pgn in FAST_PACKET_PGNS:
            return self.fast_tx.encode(pgn, payload, priority, source, destination)
        if len(payload) <= SINGLE_FRAME_BYTES:
            data = bytes(payload) + bytes([PAD_BYTE]) * (SINGLE_FRAME_BYTES - len(payload))
            if pgn == REQUEST_PGN:
                data = bytes(payload)  # 59904 is sent with DLC 3
            ident = J1939Id(priority, pgn, source, destination)
            return [CanFrame(ident.to_can_id(), data)]
        try:
            self.transport.send_or_queue(pgn, payload, destination, priority, now_s=now_s)
        except (TransportError, ValueError):
            self.counters.tp_send_errors += 1
            return []
        return self.transport.pop_outgoing()

    def send_all(self, items: Iterable[tuple[int, bytes, int]], now_s: float) -> list[CanFrame]:
        """Broadcast several ``(pgn, payload, priority)`` at once."""
        out: list[CanFrame] = []
        for pgn, payload, prio in items:
            out += self.send(pgn, payload, prio, GLOBAL_ADDRESS, now_s)
        return out
