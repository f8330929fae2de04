"""ISO 11783-3 / J1939-21 transport protocol (docs/transport.md): BAM and RTS/CTS sessions for
9..1785-byte messages, send and receive, with sequence checks, T1–T4 and aborts.

Sans-I/O, modelled on AgIsoStack++'s ``TransportProtocolManager`` (docs/references.md): frames in
``on_frame(frame, now_s)``, timers and BAM pacing via ``poll(now_s)``; every frame to send
(TP.CM, TP.DT, CTS, EOMA, abort) goes to one outbox drained with ``pop_outgoing()``, and every
ended session (sent or received) leaves a ``SessionResult`` drained with ``pop_results()``.
Policies (duplicates, out-of-order DTs, second RTS) are in ``docs/transport.md``, and so is
fairness under a session flood: one session per (source, destination) pair and one BAM per
source, at most ``max_sessions - reserved_sessions`` receptions from peers that are not trusted,
the least recently active of them evicted for a newcomer, so the reserved slot is always there
for our own sends and for a trusted peer (the configuration tool, ``trusted_peer``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import NewType

from prism_ecu.isobus.budget import FairBudget, TokenBucket
from prism_ecu.isobus.fast_packet import CompletedMessage
from prism_ecu.isobus.frame import GLOBAL_ADDRESS, MAX_UNICAST_ADDRESS, CanFrame, J1939Id
from prism_ecu.isobus.pgns import PAD_BYTE as PAD_BYTE
from prism_ecu.isobus.pgns import TP_CM_PGN as TP_CM_PGN
from prism_ecu.isobus.pgns import TP_DT_PGN as TP_DT_PGN

TP_DEFAULT_PRIORITY = 7  # AIS; canboat/TTL use 6, so any is accepted
TP_MIN_SIZE_BYTES = 9  # 8 bytes or fewer fit one frame
TP_MAX_SIZE_BYTES = 1785  # 255 packets × 7 bytes, ISO 11783-3
TP_BYTES_PER_PACKET = 7  # TP.DT bytes 1..7 carry data
T1_TIMEOUT_S = 0.750  # receiver waits for the next DT (CM and BAM), ISO 11783-3
T2_TIMEOUT_S = 1.250  # receiver waits for a DT after its CTS, ISO 11783-3
T3_TIMEOUT_S = 1.250  # sender waits for CTS/EOMA after RTS or its last DT, ISO 11783-3
T4_TIMEOUT_S = 1.050  # sender waits for the next CTS after a hold CTS(0), ISO 11783-3
BAM_DT_INTERVAL_DEFAULT_S = 0.050  # J1939-21 via AIS/TTL/PJ
BAM_DT_INTERVAL_MIN_S = 0.010  # AIS configurable lower bound
BAM_DT_INTERVAL_MAX_S = 0.200  # J1939-21 upper bound
NO_CTS_LIMIT = 0xFF  # RTS byte 4: no limit on packets per CTS
DEFAULT_MAX_PACKETS_PER_CTS = 16  # project choice: our receive window per CTS
DEFAULT_MAX_SESSIONS = 16  # project choice: concurrent sessions before abort reason 2
MAX_QUEUED_MESSAGES = 8  # project choice: answers waiting for a busy session (send_or_queue)
MAX_RETRANSMIT_REQUESTS = 5  # project choice: abort reason 5 exists, but no limit is published
DEFAULT_RESERVED_SESSIONS = 1  # project choice: slots untrusted receptions can never take
# Aborts are a courtesy (the peer times out anyway): at most 10 a second, burst 10, so refusing
# a flood never costs more than 0.6 % of a 250 kbit/s bus (docs/transport.md).
ABORT_RATE_PER_S = 10.0
ABORT_BURST = 10.0
# The CTS that opens a reception from an untrusted peer (docs/transport.md): 18 a second in
# all (1 % of ≈ 1 800 frames/s), burst 18; each peer's credit is 2, one more every 20 s. A
# session's EOMA follows its opening CTS, so both together stay ≤ 2 % of the bus; later CTS
# of a session follow the peer's DTs (≤ one per DT received, one per 16 with our window).
UNTRUSTED_CTS_RATE_PER_S = 18.0
UNTRUSTED_CTS_BURST = 18.0
UNTRUSTED_CTS_CREDIT_PER_S = 0.05
UNTRUSTED_CTS_CREDIT_BURST = 2.0

SessionHandle = NewType("SessionHandle", int)


class AbortReason(IntEnum):
    """TP.CM abort reasons, byte 1 of the abort frame."""

    ALREADY_IN_SESSION = 1  # busy: already in a connection-mode session
    SYSTEM_RESOURCES_NEEDED = 2
    TIMEOUT = 3
    CTS_DURING_TRANSFER = 4
    RETRANSMIT_LIMIT = 5
    UNEXPECTED_DT = 6
    BAD_SEQUENCE = 7
    DUPLICATE_SEQUENCE = 8
    SIZE_TOO_BIG = 9  # total message size > 1785 bytes
    OTHER = 250

    @classmethod
    def from_code(cls, code: int) -> AbortReason:
        """Map a received reason byte; codes outside the table become ``OTHER``."""
        try:
            return cls(code)
        except ValueError:
            return cls.OTHER


class _Mux(IntEnum):
    RTS = 16
    CTS = 17
    EOMA = 19
    BAM = 32
    ABORT = 255


class Direction(Enum):
    """Whether we originate (SEND) or receive the transported message."""

    SEND = "send"
    RECEIVE = "receive"


class _State(Enum):
    BAM_SEND = "bam_send"  # deadline = when the next DT is due
    BAM_RECEIVE = "bam_receive"  # deadline = T1
    WAIT_CTS = "wait_cts"  # sender, waiting for CTS or EOMA; deadline = T3
    HOLD = "hold"  # sender after CTS(0); deadline = T4
    RECEIVE = "receive"  # connection-mode receiver; deadline = T2 after CTS, T1 after DT


class TransportError(Exception):
    """A message cannot be sent by TP (no address held, bad arguments)."""


class TransportBusyError(TransportError):
    """A session for this (source, destination) pair, or a BAM from us, is already running."""


@dataclass(frozen=True)
class SessionResult:
    """How a session ended: completed, or aborted with the reason (by us or by the peer)."""

    handle: SessionHandle
    direction: Direction
    pgn: int
    source: int
    destination: int
    size_bytes: int
    completed: bool
    abort_reason: AbortReason | None
    abort_code: int | None  # the raw reason byte (a received unknown code maps to OTHER)
    aborted_by_peer: bool
    timestamp_s: float

    @property
    def reason_name(self) -> str | None:
        """The abort reason's name, e.g. ``"TIMEOUT"``; None if completed."""
        return None if self.abort_reason is None else self.abort_reason.name


@dataclass
class TransportCounters:
    """Statistics; each field counts what its comment says."""

    frames_received: int = 0  # TP.CM/TP.DT frames addressed to us or to global
    frames_ignored: int = 0  # TP frames for other nodes, or for us while we hold no address
    malformed_frames: int = 0  # wrong DLC, unknown mux, size/packets mismatch, short DT
    unexpected_frames: int = 0  # CTS/EOMA/abort/DT that match no session: ignored
    tx_started: int = 0
    tx_completed: int = 0
    tx_aborted: int = 0
    rx_started: int = 0
    rx_completed: int = 0
    rx_aborted: int = 0
    aborts_sent: int = 0
    aborts_received: int = 0  # abort frames that ended one of our sessions
    timeouts: int = 0  # sessions ended by T1, T2, T3 or T4
    sequence_errors: int = 0  # DTs that skipped ahead (reason 7)
    duplicate_packets: int = 0  # DTs repeating a received number (CM: abort 8; BAM: ignored)
    rts_rejected: int = 0  # RTS answered with an abort (busy, too big, bad, no resources)
    holds_received: int = 0  # CTS with 0 packets (hold)
    retransmit_requests: int = 0  # CTS asking again for packets already sent
    bam_replaced: int = 0  # BAM receptions dropped because the source announced a new BAM
    tx_queued: int = 0  # messages that waited for a busy session (send_or_queue)
    tx_queue_dropped: int = 0  # queued messages that could not start (address lost, …)
    sessions_evicted: int = 0  # untrusted receptions ended (Abort 2) to make room for a newcomer
    sessions_refused: int = 0  # new sessions that found no room even after eviction
    aborts_suppressed: int = 0  # aborts not sent because the abort budget was used up
    sessions_scanned: int = 0  # sessions looked at by expiry and eviction (work done)
    cts_refused: int = 0  # RTS from untrusted peers refused: the CTS budget was used up


@dataclass
class _Session:
    handle: SessionHandle
    direction: Direction
    pgn: int
    source: int
    destination: int
    priority: int
    data: bytearray
    total_packets: int
    state: _State
    deadline_s: float
    next_packet: int = 1  # sender BAM: next to send; receiver: next expected
    highest_sent: int = 0  # sender CM: highest packet number sent so far
    window_end: int = 0  # receiver CM: last packet granted by our current CTS
    peer_max_per_cts: int = NO_CTS_LIMIT  # receiver CM: RTS byte 4
    retransmits: int = 0
    last_activity_s: float = 0.0  # last frame from the peer (or the start): eviction order

    @property
    def key(self) -> tuple[int, int]:
        return (self.source, self.destination)

    @property
    def broadcast(self) -> bool:
        return self.destination == GLOBAL_ADDRESS

    @property
    def local(self) -> int:
        return self.source if self.direction is Direction.SEND else self.destination

    @property
    def peer(self) -> int:
        return self.destination if self.direction is Direction.SEND else self.source


def packets_for(size_bytes: int) -> int:
    """TP.DT packets for a message: ceil(size / 7)."""
    return -(-size_bytes // TP_BYTES_PER_PACKET)


def _cm(mux: int, b1: int, b2: int, b3: int, b4: int, pgn: int) -> bytes:
    return bytes([mux, b1, b2, b3, b4, pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF])


class TransportProtocol:
    """All TP sessions of one internal control function whose address ``own_address()`` gives.

    ``max_packets_per_cts`` bounds each CTS we grant as receiver; ``bam_interval_s`` is the gap
    between BAM DTs we send (10..200 ms); ``priority`` is used for CTS, EOMA and abort frames.
    ``reserved_sessions`` of the ``max_sessions`` slots are never given to receptions from
    peers for which ``trusted_peer(source_address)`` is False.
    """

    def __init__(
        self,
        own_address: Callable[[], int],
        *,
        max_packets_per_cts: int = DEFAULT_MAX_PACKETS_PER_CTS,
        bam_interval_s: float = BAM_DT_INTERVAL_DEFAULT_S,
        priority: int = TP_DEFAULT_PRIORITY,
        max_sessions: int = DEFAULT_MAX_SESSIONS,
        reserved_sessions: int = DEFAULT_RESERVED_SESSIONS,
        trusted_peer: Callable[[int], bool] | None = None,
    ) -> None:
        if not 1 <= max_packets_per_cts <= 255:
            raise ValueError("max_packets_per_cts must be 1..255")
        if not BAM_DT_INTERVAL_MIN_S <= bam_interval_s <= BAM_DT_INTERVAL_MAX_S:
            raise ValueError("bam_interval_s must be 0.010..0.200 s")
        if not 0 <= reserved_sessions < max_sessions:
            raise ValueError("reserved_sessions must be 0..max_sessions-1")
        J1939Id(priority, TP_CM_PGN, 0)  # validates the priority
        self._own_address = own_address
        self._max_per_cts = max_packets_per_cts
        self._bam_interval_s = bam_interval_s
        self._priority = priority
        self._max_sessions = max_sessions
        self._reserved = reserved_sessions
        self.trusted_peer: Callable[[int], bool] = trusted_peer or (lambda _source: False)
        self._abort_budget = TokenBucket(ABORT_RATE_PER_S, ABORT_BURST)
        self.cts_budget = FairBudget(UNTRUSTED_CTS_RATE_PER_S, UNTRUSTED_CTS_BURST,
                                     UNTRUSTED_CTS_CREDIT_PER_S, UNTRUSTED_CTS_CREDIT_BURST)
        self._sessions: dict[tuple[int, int], _Session] = {}
        self._outbox: list[CanFrame] = []
        self._results: list[SessionResult] = []
        self._next_handle = 1
        self._queue: list[tuple[int, bytes, int, int]] = []  # (pgn, payload, destination, prio)
        self.counters = TransportCounters()

    def send(self, pgn: int, payload: bytes, destination: int,
             priority: int = TP_DEFAULT_PRIORITY, *, now_s: float) -> SessionHandle:
        """Start sending ``payload``: BAM if ``destination`` is 255, else RTS/CTS.

        Raises ``ValueError`` for sizes outside 9..1785 or a bad destination, ``TransportError``
        while we hold no address, ``TransportBusyError`` if the pair already has a session.
        """
        source = self._own_address()
        if source > MAX_UNICAST_ADDRESS:
            raise TransportError(f"no address held (own address {source})")
        data = bytes(payload)
        if not TP_MIN_SIZE_BYTES <= len(data) <= TP_MAX_SIZE_BYTES:
            raise ValueError(f"TP carries 9..1785 bytes, got {len(data)}")
        if destination == source or MAX_UNICAST_ADDRESS < destination < GLOBAL_ADDRESS:
            raise ValueError(f"invalid TP destination {destination}")
        J1939Id(priority, TP_CM_PGN, source, destination)  # validates priority and addresses
        if not 0 <= pgn < (1 << 18):
            raise ValueError(f"PGN {pgn} out of range")
        if (source, destination) in self._sessions:
            raise TransportBusyError(f"TP session {source}→{destination} already running")
        if not self._make_room(now_s, untrusted_rx=False):
            raise TransportBusyError("too many TP sessions")
        packets = packets_for(len(data))
        broadcast = destination == GLOBAL_ADDRESS
        state, wait_s = (_State.BAM_SEND, self._bam_interval_s) if broadcast else (
            _State.WAIT_CTS, T3_TIMEOUT_S)
        session = _Session(self._new_handle(), Direction.SEND, pgn, source, destination,
                           priority, bytearray(data), packets, state, now_s + wait_s,
                           last_activity_s=now_s)
        self._sessions[session.key] = session
        self.counters.tx_started += 1
        mux, b4 = (_Mux.BAM, PAD_BYTE) if broadcast else (_Mux.RTS, NO_CTS_LIMIT)
        size = len(data)
        self._emit_cm(session, priority, _cm(mux, size & 0xFF, size >> 8, packets, b4, pgn))
        return session.handle

    def send_or_queue(self, pgn: int, payload: bytes, destination: int,
                      priority: int = TP_DEFAULT_PRIORITY, *, now_s: float) -> bool:
        """Like :meth:`send`, but a message whose session cannot start yet (one BAM per source,
        one session per pair, or the session limit) waits in a bounded queue and starts from
        :meth:`poll` once that session has ended. True if it started at once, False if queued;
        a repeat of a queued (PGN, destination) replaces it. Raises like :meth:`send` for bad
        input, and ``TransportBusyError`` when the queue is full (nothing is queued then)."""
        try:
            self.send(pgn, payload, destination, priority, now_s=now_s)
            return True
        except TransportBusyError:
            pass
        entry = (pgn, bytes(payload), destination, priority)
        for i, (q_pgn, _, q_dest, _) in enumerate(self._queue):
            if (q_pgn, q_dest) == (pgn, destination):
                self._queue[i] = entry
                return False
        if len(self._queue) >= MAX_QUEUED_MESSAGES:
            raise TransportBusyError(f"TP queue full ({MAX_QUEUED_MESSAGES} messages)")
        self._queue.append(entry)
        self.counters.tx_queued += 1
        return False

    @property
    def queued(self) -> int:
        """Messages waiting for their session to become free."""
        return len(self._queue)

    def _start_queued(self, now_s: float) -> None:
        waiting, self._queue = self._queue, []
        for pgn, payload, destination, priority in waiting:
            try:
                self.send(pgn, payload, destination, priority, now_s=now_s)
            except TransportBusyError:
                self._queue.append((pgn, payload, destination, priority))
            except (TransportError, ValueError):
                self.counters.tx_queue_dropped += 1  # e.g. the address was lost meanwhile

    def on_frame(self, frame: CanFrame, now_s: float) -> list[CompletedMessage]:
        """Feed one received frame; returns messages it completes (replies go to the outbox)."""
        ident = J1939Id.from_can_id(frame.can_id)
        if ident.pgn not in (TP_CM_PGN, TP_DT_PGN):
            return []
        own = self._own_address()
        if ident.destination != GLOBAL_ADDRESS and (
            ident.destination != own or own > MAX_UNICAST_ADDRESS
        ):
            self.counters.frames_ignored += 1
            return []
        self._expire(now_s)
        self.counters.frames_received += 1
        if ident.pgn == TP_DT_PGN:
            return self._on_dt(ident, frame.data, own, now_s)
        self._on_cm(ident, frame.data, own, now_s)
        return []

    def poll(self, now_s: float) -> None:
        """Run the timers (T1–T4) and send BAM DTs that are due; call it often (≤ 10 ms)."""
        self._expire(now_s)
        for session in list(self._sessions.values()):
            if session.state is _State.BAM_SEND and now_s >= session.deadline_s:
                self._emit_dt(session, session.next_packet)
                session.next_packet += 1
                session.deadline_s = now_s + self._bam_interval_s  # gap ≥ interval
                if session.next_packet > session.total_packets:
                    self._finish(session, now_s)
        if self._queue:
            self._start_queued(now_s)

    def frame_sent(self, frame: CanFrame, t_sent_s: float) -> None:
        """The driver put ``frame`` on the bus at ``t_sent_s``. A BAM's next packet is timed
        from that instant, not from when the packet was made: a sender whose loop is late
        between making a frame and sending it must still leave ≥ the interval between packets
        on the wire (J1939-21 / ISO 11783-3 BAM timing, docs/transport.md)."""
        ident = J1939Id.from_can_id(frame.can_id)
        if ident.pgn not in (TP_CM_PGN, TP_DT_PGN) or ident.destination != GLOBAL_ADDRESS:
            return
        session = self._sessions.get((ident.source, GLOBAL_ADDRESS))
        if session is not None and session.state is _State.BAM_SEND:
            session.deadline_s = max(session.deadline_s, t_sent_s + self._bam_interval_s)

    def pop_outgoing(self) -> list[CanFrame]:
        """Frames to put on the bus, in order; the outbox is emptied."""
        frames, self._outbox = self._outbox, []
        return frames

    def pop_results(self) -> list[SessionResult]:
        """Sessions (sent and received) that ended since the last call."""
        results, self._results = self._results, []
        return results

    def is_active(self, handle: SessionHandle) -> bool:
        """True while the session with this handle runs."""
        return any(s.handle == handle for s in self._sessions.values())

    @property
    def active_sessions(self) -> int:
        """Number of sessions running (both directions)."""
        return len(self._sessions)

    def _on_cm(self, ident: J1939Id, data: bytes, own: int, now_s: float) -> None:
        if len(data) != 8:
            self.counters.malformed_frames += 1
            return
        mux, peer = data[0], ident.source
        pgn = data[5] | (data[6] << 8) | (data[7] << 16)
        if mux == _Mux.BAM and ident.destination == GLOBAL_ADDRESS:
            self._on_bam(ident, data, pgn, now_s)
        elif ident.destination == GLOBAL_ADDRESS:
            self.counters.malformed_frames += 1  # RTS/CTS/EOMA/abort must be addressed
        elif mux == _Mux.RTS:
            self._on_rts(ident, data, pgn, own, now_s)
        elif mux == _Mux.CTS:
            self._on_cts(self._sessions.get((own, peer)), data, pgn, now_s)
        elif mux == _Mux.EOMA:
            self._on_eoma(self._sessions.get((own, peer)), pgn, now_s)
        elif mux == _Mux.ABORT:
            self._on_abort(peer, own, data[1], pgn, now_s)
        else:
            self.counters.malformed_frames += 1

    def _on_bam(self, ident: J1939Id, data: bytes, pgn: int, now_s: float) -> None:
        size, packets = data[1] | (data[2] << 8), data[3]
        if not TP_MIN_SIZE_BYTES <= size <= TP_MAX_SIZE_BYTES or packets != packets_for(size):
            self.counters.malformed_frames += 1
            return
        old = self._sessions.get((ident.source, GLOBAL_ADDRESS))
        if old is not None:  # one BAM per source: the new announcement supersedes it
            self.counters.bam_replaced += 1
            self._finish(old, now_s, AbortReason.OTHER)
        if not self._make_room(now_s, untrusted_rx=not self.trusted_peer(ident.source)):
            self.counters.sessions_refused += 1
            return
        self._start_rx(ident, pgn, size, _State.BAM_RECEIVE, now_s + T1_TIMEOUT_S, now_s)

    def _on_rts(self, ident: J1939Id, data: bytes, pgn: int, own: int, now_s: float) -> None:
        peer, size, packets = ident.source, data[1] | (data[2] << 8), data[3]
        running = self._sessions.get((peer, own))
        reason: AbortReason | None = None
        if running is not None:
            reason = AbortReason.ALREADY_IN_SESSION
        elif size > TP_MAX_SIZE_BYTES:
            reason = AbortReason.SIZE_TOO_BIG
        elif size < TP_MIN_SIZE_BYTES or packets != packets_for(size):
            reason = AbortReason.OTHER
        elif not self.trusted_peer(peer) and not self.cts_budget.allow(peer, 1, now_s):
            self.counters.cts_refused += 1  # before eviction: a refused RTS evicts nobody
            reason = AbortReason.SYSTEM_RESOURCES_NEEDED
        elif not self._make_room(now_s, untrusted_rx=not self.trusted_peer(peer)):
            self.counters.sessions_refused += 1
            reason = AbortReason.SYSTEM_RESOURCES_NEEDED
        if reason is not None:
            self.counters.rts_rejected += 1
            self._emit_abort(own, peer, pgn, reason, now_s)
            if running is not None and running.pgn == pgn:  # the sender reads it as ours too
                self._finish(running, now_s, reason)
            return
        session = self._start_rx(ident, pgn, size, _State.RECEIVE, now_s, now_s)
        session.peer_max_per_cts = data[4] or NO_CTS_LIMIT  # 0 is undefined: treat as no limit
        self._send_cts(session, now_s)

    def _on_cts(self, session: _Session | None, data: bytes, pgn: int, now_s: float) -> None:
        if session is None or session.broadcast or session.pgn != pgn:
            self.counters.unexpected_frames += 1
            return
        session.last_activity_s = now_s
        count, first = data[1], data[2]
        if count == 0:  # hold: the receiver re-sends CTS(0) every Th; each one restarts T4
            self.counters.holds_received += 1
            session.state, session.deadline_s = _State.HOLD, now_s + T4_TIMEOUT_S
            return
        if not 1 <= first <= session.total_packets:
            self._abort(session, AbortReason.OTHER, now_s)
            return
        if first <= session.highest_sent:
            self.counters.retransmit_requests += 1
            session.retransmits += 1
            if session.retransmits > MAX_RETRANSMIT_REQUESTS:
                self._abort(session, AbortReason.RETRANSMIT_LIMIT, now_s)
                return
        last = min(first + count - 1, session.total_packets)
        for number in range(first, last + 1):  # connection mode: no gap between DTs
            self._emit_dt(session, number)
        session.highest_sent = max(session.highest_sent, last)
        session.state, session.deadline_s = _State.WAIT_CTS, now_s + T3_TIMEOUT_S

    def _on_eoma(self, session: _Session | None, pgn: int, now_s: float) -> None:
        if session is None or session.broadcast or session.pgn != pgn:
            self.counters.unexpected_frames += 1
        elif session.highest_sent < session.total_packets:
            self._abort(session, AbortReason.OTHER, now_s)  # EOMA before we sent everything
        else:
            self._finish(session, now_s)

    def _on_abort(self, peer: int, own: int, code: int, pgn: int, now_s: float) -> None:
        ended = False
        for key in ((own, peer), (peer, own)):
            session = self._sessions.get(key)
            if session is not None and session.pgn == pgn:
                self.counters.aborts_received += 1
                self._finish(session, now_s, AbortReason.from_code(code), code, by_peer=True)
                ended = True
        if not ended:
            self.counters.unexpected_frames += 1

    def _on_dt(self, ident: J1939Id, data: bytes, own: int, now_s: float) -> list[CompletedMessage]:
        session = self._sessions.get((ident.source, ident.destination))
        if session is None or session.direction is not Direction.RECEIVE:
            self.counters.unexpected_frames += 1
            return []
        if not data:
            self.counters.malformed_frames += 1
            return []
        number = data[0]
        if number != session.next_packet:
            duplicate = 1 <= number < session.next_packet
            if duplicate:
                self.counters.duplicate_packets += 1
                if session.broadcast:
                    return []  # BAM: a repeat carries the same data and cannot be refused
            else:
                self.counters.sequence_errors += 1
            reason = AbortReason.DUPLICATE_SEQUENCE if duplicate else AbortReason.BAD_SEQUENCE
            self._abort(session, reason, now_s)
            return []
        offset = (number - 1) * TP_BYTES_PER_PACKET
        take = min(TP_BYTES_PER_PACKET, len(session.data) - offset)
        if len(data) - 1 < take:
            self.counters.malformed_frames += 1
            return []
        session.data[offset : offset + take] = data[1 : 1 + take]
        session.next_packet += 1
        session.last_activity_s = now_s
        if session.next_packet > session.total_packets:
            size = len(session.data)
            if not session.broadcast:
                self._emit_cm(session, self._priority, _cm(
                    _Mux.EOMA, size & 0xFF, size >> 8, session.total_packets, PAD_BYTE,
                    session.pgn))
            self._finish(session, now_s)
            return [CompletedMessage(session.pgn, session.source, session.destination,
                                     session.priority, bytes(session.data), now_s)]
        if not session.broadcast and number >= session.window_end:
            self._send_cts(session, now_s)
        else:
            session.deadline_s = now_s + T1_TIMEOUT_S
        return []

    def _new_handle(self) -> SessionHandle:
        handle = SessionHandle(self._next_handle)
        self._next_handle += 1
        return handle

    def _start_rx(self, ident: J1939Id, pgn: int, size: int, state: _State,
                  deadline_s: float, now_s: float) -> _Session:
        session = _Session(self._new_handle(), Direction.RECEIVE, pgn, ident.source,
                           ident.destination, ident.priority, bytearray(size),
                           packets_for(size), state, deadline_s, last_activity_s=now_s)
        self._sessions[session.key] = session
        self.counters.rx_started += 1
        return session

    def _send_cts(self, session: _Session, now_s: float) -> None:
        remaining = session.total_packets - session.next_packet + 1
        count = min(remaining, self._max_per_cts, session.peer_max_per_cts)
        session.window_end = session.next_packet + count - 1
        session.deadline_s = now_s + T2_TIMEOUT_S
        self._emit_cm(session, self._priority, _cm(
            _Mux.CTS, count, session.next_packet, PAD_BYTE, PAD_BYTE, session.pgn))

    def _make_room(self, now_s: float, *, untrusted_rx: bool) -> bool:
        """Room for one new session? Evicts the least recently active untrusted reception if
        the table is full, or if ``untrusted_rx`` and the untrusted share is used up. False if
        nothing can be evicted (the table is full of our sends and trusted receptions)."""
        full = len(self._sessions) >= self._max_sessions
        untrusted = [s for s in self._sessions.values()
                     if s.direction is Direction.RECEIVE and not self.trusted_peer(s.source)]
        self.counters.sessions_scanned += len(self._sessions)
        if not full and not (untrusted_rx
                             and len(untrusted) >= self._max_sessions - self._reserved):
            return True
        if not untrusted:
            return False
        victim = min(untrusted, key=lambda s: s.last_activity_s)
        self.counters.sessions_evicted += 1
        self._abort(victim, AbortReason.SYSTEM_RESOURCES_NEEDED, now_s)
        return True

    def _expire(self, now_s: float) -> None:
        """End sessions whose timer ran out, or whose local address is no longer ours."""
        own = self._own_address()
        self.counters.sessions_scanned += len(self._sessions)
        for session in list(self._sessions.values()):
            local_matters = not session.broadcast or session.direction is Direction.SEND
            if local_matters and session.local != own:  # address lost or changed: cannot go on
                self._finish(session, now_s, AbortReason.OTHER)
                continue
            if session.state is _State.BAM_SEND or now_s <= session.deadline_s:
                continue
            self.counters.timeouts += 1
            if session.broadcast:
                self._finish(session, now_s, AbortReason.TIMEOUT)  # a BAM is never aborted
            else:
                self._abort(session, AbortReason.TIMEOUT, now_s)

    def _abort(self, session: _Session, reason: AbortReason, now_s: float) -> None:
        if not session.broadcast:
            self._emit_abort(session.local, session.peer, session.pgn, reason, now_s)
        self._finish(session, now_s, reason)

    def _emit_abort(self, local: int, peer: int, pgn: int, reason: AbortReason,
                    now_s: float) -> None:
        """Aborts to untrusted peers come out of a bounded budget: a flood of RTS we refuse
        or evict must not make us flood the bus with aborts (the peer times out anyway)."""
        if not self.trusted_peer(peer) and not self._abort_budget.take(now_s):
            self.counters.aborts_suppressed += 1
            return
        self.counters.aborts_sent += 1
        can_id = J1939Id(self._priority, TP_CM_PGN, local, peer).to_can_id()
        self._outbox.append(CanFrame(can_id, _cm(_Mux.ABORT, reason, 0xFF, 0xFF, 0xFF, pgn)))

    def _emit_cm(self, session: _Session, priority: int, data: bytes) -> None:
        can_id = J1939Id(priority, TP_CM_PGN, session.local, session.peer).to_can_id()
        self._outbox.append(CanFrame(can_id, data))

    def _emit_dt(self, session: _Session, number: int) -> None:
        offset = (number - 1) * TP_BYTES_PER_PACKET
        chunk = bytes(session.data[offset : offset + TP_BYTES_PER_PACKET])
        data = bytes([number]) + chunk + bytes([PAD_BYTE]) * (TP_BYTES_PER_PACKET - len(chunk))
        can_id = J1939Id(session.priority, TP_DT_PGN, session.source, session.destination)
        self._outbox.append(CanFrame(can_id.to_can_id(), data))

    def _finish(self, session: _Session, now_s: float, reason: AbortReason | None = None,
                code: int | None = None, by_peer: bool = False) -> None:
        del self._sessions[session.key]
        completed = reason is None
        name = ("tx_" if session.direction is Direction.SEND else "rx_") + (
            "completed" if completed else "aborted"
        )
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        if code is None and reason is not None:
            code = int(reason)
        self._results.append(SessionResult(
            session.handle, session.direction, session.pgn, session.source, session.destination,
            len(session.data), completed, reason, code, by_peer, now_s))
