"""The terminal tool on the bus: a control function with its own NAME and claimed address
(``BusNode``), device discovery (``scan``) and the configuration client (``ConfigClient``).

Single-threaded and clock-injected like the ECU: ``BusNode.pump`` drives the network stack for a
while; an optional ``on_idle`` callback lets tests step an in-process ECU and a simulated clock.
"""

from __future__ import annotations

import contextlib
import random
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from prism_ecu.clock import Clock
from prism_ecu.config import protocol as p
from prism_ecu.config.protocol import Command
from prism_ecu.config.security import REPLY_AUTH_FLAG, WriteSession, unlock_mac
from prism_ecu.drivers.can_port import BusPort
from prism_ecu.isobus.fast_packet import CompletedMessage
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, IsoName
from prism_ecu.isobus.network import NetworkStack
from prism_ecu.isobus.pgns import ACKNOWLEDGMENT_PGN
from prism_ecu.isobus.pgns import PRODUCT_INFO_PGN as PRODUCT_INFO_PGN
from prism_ecu.isobus.requests import CANNOT_RESPOND_WINDOW_S, AckControl, request_frame
from prism_ecu.nmea2000.multiframe import ProductInfo, decode_126996
from prism_ecu.tool.explain import explain_nack, range_problem, unknown_parameter

TOOL_PREFERRED_ADDRESS = 0xF9  # J1939 "off-board diagnostic-service tool #1"
TOOL_FUNCTION = 130  # ISO 11783 global function: off-board diagnostic-service tool (J1939)
REPLY_TIMEOUT_S = 1.5  # a request unanswered this long is a time-out (TP reply included)
CLAIM_TIMEOUT_S = 1.5
UNLOCK_DEADLINE_S = 2.0  # the unlock must succeed within this, floods included
UNLOCK_ATTEMPTS = 4  # challenge–response rounds tried within the deadline
# With sealed replies (docs/config_protocol.md §6.6) the ECU cannot seal a refusal of the
# request's permission or authenticator; such a NACK is taken, flagged, only if no sealed reply
# came within UNSEALED_GRACE_S of it (a spoofer's "refused" must not hide the real "done").
UNSEALED_NACKS = frozenset({p.Nack.LOCKED, p.Nack.BUSY, p.Nack.NO_KEY, p.Nack.NOT_AUTHENTIC,
                            p.Nack.AUTH_FAILED, p.Nack.BAD_SEQUENCE, p.Nack.BAD_LENGTH,
                            p.Nack.OUT_OF_RANGE})
UNSEALED_GRACE_S = 0.3
RESEND_AFTER_S = 0.25  # a request whose reply has not begun this long is sent again …
RESENDS = 4  # … at most this often within its time-out (the ECU answers a copy from its cache)
# … and never sooner than a sixth of the time-out: a slow link or ECU given a long --timeout
# (an emulated guest) is not sent copies at a fast host's pace (the default 1.5 s gives 0.25 s)
RESEND_TIMEOUT_FRACTION = 1.0 / (RESENDS + 2)
# A 59392 Cannot Respond to our request (the ECU's reply budget was spent, e.g. by a flood):
# the ECU sends at most one per address every CANNOT_RESPOND_WINDOW_S and answers a copy of the
# request from its cache (docs/config_protocol.md §6.5), so the tool waits that window out and
# sends the request again, at most BUSY_RETRIES times, instead of resending into the refusal.
BUSY_RETRIES = 3
POINTS_PER_UPLOAD = 30  # 30 × 48 bytes + 2 fits one ISO TP transfer (≤ 1785 bytes)


class ToolError(RuntimeError):
    """A request failed: time-out or NACK (``reason`` says which)."""

    def __init__(self, message: str, reason: str = "timeout", reply: p.Reply | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.reply = reply


def tool_name(identity_number: int = 0x1F00) -> IsoName:
    """The tool's NAME: industry group 2, service-tool function, self-configurable."""
    return IsoName(identity_number=identity_number, function=TOOL_FUNCTION, industry_group=2,
                   self_configurable=True)


@dataclass
class Device:
    """A device seen on the bus."""

    address: int
    name: IsoName
    product: ProductInfo | None = None


@dataclass
class BusNode:
    """The tool's control function; all traffic goes through :meth:`pump`."""

    bus: can.BusABC
    clock: Clock
    name: IsoName = field(default_factory=tool_name)
    preferred_address: int = TOOL_PREFERRED_ADDRESS
    on_idle: Callable[[], None] | None = None
    rng: random.Random = field(default_factory=random.Random)

    def __post_init__(self) -> None:
        self.port = BusPort(self.bus)
        self.stack = NetworkStack(self.name, self.preferred_address, (128, 247), self.rng)
        self.inbox: list[CompletedMessage] = []
        self.claims: dict[int, IsoName] = {}
        self._outbox: list[CanFrame] = self.stack.start(self.clock.now_s())
        self._listeners: list[Callable[[CanFrame, float], object]] = []

    def add_frame_listener(self, listener: Callable[[CanFrame, float], object]) -> None:
        """Call ``listener(frame, now_s)`` for every frame received, before the stack sees it
        (the monitor decodes the bus this way)."""
        self._listeners.append(listener)

    def queue(self, frames: list[CanFrame]) -> None:
        """Frames to send on the next pump."""
        self._outbox += frames

    def pump(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        """Run the stack for ``seconds`` or until ``until()`` holds."""
        end = self.clock.now_s() + seconds
        while self.clock.now_s() < end and not (until is not None and until()):
            now = self.clock.now_s()
            out, self._outbox = self._outbox + self.stack.poll(now), []
            for f in out:
                self.port.send(f)
            frame = self.port.recv(0.0 if self.on_idle else 0.002, now)
            while frame is not None:
                self._watch_claim(frame)
                for listener in self._listeners:
                    listener(frame, now)
                self._outbox += self.stack.on_frame(frame, now)
                frame = self.port.recv(0.0, now)
            self.inbox += self.stack.pop_messages()
            if self.on_idle is not None:
                self.on_idle()

    def _watch_claim(self, frame: CanFrame) -> None:
        ident = J1939Id.from_can_id(frame.can_id)
        if ident.pgn == ADDRESS_CLAIM_PGN and len(frame.data) == 8 and ident.source < 254:
            self.claims[ident.source] = IsoName.from_bytes(frame.data)

    def claim(self) -> int:
        """Wait until our address is claimed; returns it."""
        self.pump(CLAIM_TIMEOUT_S, until=lambda: self.stack.can_transmit)
        if not self.stack.can_transmit:
            raise ToolError("the tool could not claim an address on the bus")
        return self.stack.address

    def scan(self, listen_s: float = 1.0, product_info: bool = True,
             stop_when: Callable[[int, IsoName], bool] | None = None) -> list[Device]:
        """Request address claims, list every device; ask each for 126996 if wanted.

        ``stop_when(address, name)``: stop listening as soon as a claim it accepts has been
        heard (a tool looking for one known device need not wait out ``listen_s``; a search
        for "the" GNSS device must, to see whether there are several)."""
        self.claim()
        self.queue([request_frame(ADDRESS_CLAIM_PGN, self.stack.address)])
        own = self.stack.address

        def heard() -> bool:
            return stop_when is not None and any(
                stop_when(sa, n) for sa, n in self.claims.items() if sa != own)

        self.pump(listen_s, until=heard)
        devices = {sa: Device(sa, n) for sa, n in self.claims.items()
                   if sa != self.stack.address}
        if product_info:
            for sa in devices:
                self.queue([request_frame(PRODUCT_INFO_PGN, self.stack.address, sa)])
            self.pump(listen_s)
            for m in self.inbox:
                if m.pgn == PRODUCT_INFO_PGN and m.source in devices:
                    with contextlib.suppress(ValueError):
                        devices[m.source].product = decode_126996(m.payload, strict=False)
        return sorted(devices.values(), key=lambda d: d.address)


def _param(name: str) -> p.Param:
    """The protocol's parameter called ``name``; ValueError naming the nearest ones."""
    param = p.PARAM_BY_NAME.get(name)
    if param is None:
        raise ValueError(unknown_parameter(name))
    return param


class ConfigClient:
    """Requests to one ECU's configuration service; exactly one reply per request."""

    def __init__(self, node: BusNode, target: int, target_name: IsoName,
                 timeout_s: float = REPLY_TIMEOUT_S, authenticated_replies: bool = True,
                 notify: Callable[[str], None] | None = None) -> None:
        """``authenticated_replies``: ask the ECU to seal its replies to us once unlocked and
        refuse every reply that is not sealed right (docs/config_protocol.md §6.6); False only
        for an ECU whose firmware predates it (it answers a 49-byte unlock with BAD_LENGTH).
        ``notify(text)``: told when the tool waits for a busy ECU (the CLI prints it)."""
        self.node = node
        self.notify = notify
        self.busy_waits = 0  # Cannot Respond answers waited out (all calls)
        # our TP receiver never budgets the CTS to the ECU we configure: a flood of RTS to our
        # address (replies to a spoofer's requests) must not use up what its replies need
        node.stack.trusted_names.add(target_name)
        self.authenticated_replies = authenticated_replies
        self.replies_refused = 0  # replies dropped as not authentic (missing/wrong/stale MAC)
        self.last_reply_authentic = False  # the last call's reply was sealed right
        self.timeout_s = timeout_s
        self.target = target
        self.target_name = target_name
        self.header = p.Header(target_name.manufacturer_code)
        self._tid = random.Random(target).randrange(256)
        self.session: WriteSession | None = None  # set by unlock: seals every write

    def _sealed(self, command: int, body: bytes) -> bytes:
        """A write's body with freshness and MAC appended once unlocked (LOCK too); with
        authenticated replies a read's too, which is what makes the ECU seal its reply."""
        needs = command not in p.NO_UNLOCK_COMMANDS or command == Command.LOCK
        s = self.session
        if s is not None and s.reply_key is not None and command in p.READ_COMMANDS:
            needs = True
        return s.seal(command, body) if needs and s is not None else body

    def call(self, command: int, body: bytes = b"", timeout_s: float | None = None,
             check: bool = True, verify_with: WriteSession | None = None) -> p.Reply:
        """Send one request, wait for its reply; raises ToolError on time-out or NACK. While
        unlocked with authenticated replies (or with ``verify_with``: the session an unlock
        response is about to start) only a reply sealed right for this request counts."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        self._tid = (self._tid + 1) % 256
        tid = self._tid
        node = self.node
        node.claim()
        payload = p.encode_request(self.header, command, tid, self._sealed(command, body))

        def send_request() -> None:  # the first time, and every copy: the same bytes
            node.queue(node.stack.send(p.PROPRIETARY_A_PGN, payload, p.CONFIG_PRIORITY,
                                       self.target, node.clock.now_s()))

        send_request()
        reply: list[p.Reply] = []
        session = self.session if verify_with is None else verify_with
        if command in (Command.UNLOCK_CHALLENGE, Command.UNLOCK_RESPONSE) and verify_with is None:
            session = None  # not sealed: no session of ours covers them
        sent = payload if len(payload) > 8 else payload.ljust(8, b"\xff")  # as on the wire
        refused_before = self.replies_refused
        sealed = session is not None and session.reply_key is not None
        plain: list[tuple[float, p.Reply]] = []  # unsealed NACKs: used only if nothing better
        busy: list[float] = []  # when a Cannot Respond to our requests came
        self.last_reply_authentic = not sealed

        def got() -> bool:
            keep = []
            for m in node.inbox:
                if self._cannot_respond(m):
                    busy.append(node.clock.now_s())
                    continue
                ours = m.pgn == p.PROPRIETARY_A_PGN and m.source == self.target
                r = p.decode_reply(self.header, m.payload) if ours else None
                if r is not None and r.tid == tid and r.command == command:
                    if sealed:
                        assert session is not None
                        inner = session.open_reply(sent, bytes(m.payload))
                        if inner is None:  # spoofed, replayed, garbled, or an unsealed NACK
                            self.replies_refused += 1
                            if not r.ok and r.nack in UNSEALED_NACKS and not plain:
                                plain.append((node.clock.now_s(), r))
                            continue
                        r = p.decode_reply(self.header, inner)
                        if r is None:
                            self.replies_refused += 1
                            continue
                        self.last_reply_authentic = True
                    reply.append(r)
                else:
                    keep.append(m)
            node.inbox = keep
            if not reply and plain and (verify_with is not None
                                        or node.clock.now_s() - plain[0][0] >= UNSEALED_GRACE_S):
                self.replies_refused -= 1  # taken after all, flagged
                reply.append(plain[0][1])
            return bool(reply)

        end = node.clock.now_s() + timeout_s
        resend_after_s = max(RESEND_AFTER_S, RESEND_TIMEOUT_FRACTION * timeout_s)
        resends = waits = 0
        while True:
            resend = resends < RESENDS
            left = end - node.clock.now_s()
            node.pump(min(left, resend_after_s) if resend else left,
                      until=lambda: got() or bool(busy))
            if reply:
                break
            if busy:
                if waits == BUSY_RETRIES:
                    raise ToolError(f"0x{self.target:02X} busy: it answered "
                                    f"{Command(command).name} with Cannot Respond {waits + 1} "
                                    f"times, {CANNOT_RESPOND_WINDOW_S:g} s apart; try again "
                                    "later", "busy")
                waits += 1
                self.busy_waits += 1
                if self.notify is not None:
                    self.notify(f"ECU 0x{self.target:02X} busy (Cannot Respond to "
                                f"{Command(command).name}), retrying in "
                                f"{CANNOT_RESPOND_WINDOW_S:g} s")
                node.pump(CANNOT_RESPOND_WINDOW_S - (node.clock.now_s() - busy[0]), until=got)
                busy.clear()
                if reply:
                    break
                send_request()
                end = node.clock.now_s() + timeout_s  # a full reply time for the retry
                resends = 0
                continue
            if node.clock.now_s() >= end or not resend:
                break
            rx = node.stack.transport._sessions.get((self.target, node.stack.address))
            if rx is None or node.clock.now_s() - rx.last_activity_s >= resend_after_s:
                # no reply under way: the request or its TP reply was lost or garbled (e.g. by
                # a node sending with our address): the same bytes again, which the ECU
                # answers as a retransmission (docs/config_protocol.md §2, §6.6)
                send_request()
                resends += 1
        if not reply:
            refused = self.replies_refused - refused_before
            if refused:
                raise ToolError(f"{refused} repl{'y' if refused == 1 else 'ies'} from "
                                f"0x{self.target:02X} to {Command(command).name} refused as not "
                                f"authentic (spoofed?) and no authentic one within {timeout_s} s",
                                "not_authentic")
            raise ToolError(f"no reply from 0x{self.target:02X} to "
                            f"{Command(command).name} within {timeout_s} s")
        r = reply[0]
        if check and not r.ok:
            reason = (p.Nack(r.nack).name if r.nack is not None
                      and r.nack in p.Nack._value2member_map_ else str(r.nack))
            note = ("" if self.last_reply_authentic or verify_with is not None else
                    " (this NACK is not authenticated and may be spoofed: check with config get)")
            raise ToolError(explain_nack(Command(command).name, r.nack or 0, r.detail) + note,
                            reason, r)
        return r

    def _cannot_respond(self, m: CompletedMessage) -> bool:
        """A 59392 Cannot Respond from our ECU to us for the configuration PGN (byte 0 = 3,
        bytes 5..7 the PGN: SAE J1939-21 Acknowledgment, ISO 11783-3)."""
        data = bytes(m.payload)
        return (m.pgn == ACKNOWLEDGMENT_PGN and m.source == self.target
                and m.destination == self.node.stack.address and len(data) >= 8
                and data[0] == AckControl.CANNOT_RESPOND
                and int.from_bytes(data[5:8], "little") == p.PROPRIETARY_A_PGN)

    def unlock(self, key: bytes, deadline_s: float = UNLOCK_DEADLINE_S) -> None:
        """Challenge–response unlock with the pre-shared key; derives the session that
        authenticates every later write (docs/config_protocol.md §6). Tries again (at most
        :data:`UNLOCK_ATTEMPTS` times within ``deadline_s``) when a reply is lost or garbled,
        e.g. by a node sending with our address; raises the last error."""
        self.session = None
        end = self.node.clock.now_s() + deadline_s
        for attempt in range(UNLOCK_ATTEMPTS):
            left = end - self.node.clock.now_s()
            try:
                self._unlock_once(key, max(min(self.timeout_s, left), 0.05))
                return
            except ToolError as exc:
                retry = exc.reason in ("timeout", "BAD_SEQUENCE", "AUTH_FAILED", "BAD_LENGTH",
                                       "not_authentic")
                if not retry or attempt == UNLOCK_ATTEMPTS - 1 or self.node.clock.now_s() >= end:
                    if exc.reason == "BAD_LENGTH" and self.authenticated_replies:
                        raise ToolError(f"{exc} (an ECU whose firmware predates authenticated "
                                        "replies refuses the 49-byte unlock response so; "
                                        "unlock it with authenticated_replies=False)",
                                        exc.reason, exc.reply) from exc
                    raise

    def _unlock_once(self, key: bytes, timeout_s: float) -> None:
        nonce = self.call(Command.UNLOCK_CHALLENGE, timeout_s=timeout_s).body[:p.NONCE_BYTES]
        tool_nonce = secrets.token_bytes(p.NONCE_BYTES)
        tool, ecu = self.node.name.to_int(), self.target_name.to_int()
        if not self.authenticated_replies:  # an ECU without §6.6: 48 bytes, replies as they are
            mac = unlock_mac(key, nonce, tool_nonce, self.node.stack.address, tool, ecu)
            self.call(Command.UNLOCK_RESPONSE, tool_nonce + mac, timeout_s=timeout_s)
            self.session = WriteSession.after_unlock(key, nonce, tool_nonce, tool, ecu)
            return
        flags = REPLY_AUTH_FLAG
        mac = unlock_mac(key, nonce, tool_nonce, self.node.stack.address, tool, ecu, flags)
        session = WriteSession.after_unlock(key, nonce, tool_nonce, tool, ecu,
                                            authenticated_replies=True)
        self.call(Command.UNLOCK_RESPONSE, tool_nonce + mac + bytes([flags]),
                  timeout_s=timeout_s, verify_with=session)  # its ACK is sealed already
        self.session = session

    def lock(self) -> None:
        """End the unlock (authenticated, so a spoofed LOCK cannot end it for us)."""
        self.call(Command.LOCK)
        self.session = None

    def read_all_toml(self) -> str:
        """The configuration in force as canonical TOML (READ_ALL, paged)."""
        chunks, page, pages = [], 0, 1
        while page < pages:
            got = p.unpack_page(self.call(Command.READ_ALL,
                                          p.pack_fields("BB", p.FORMAT_TOML, page)).body)
            pages = got.pages
            chunks.append(got.chunk)
            page += 1
        return b"".join(chunks).decode("utf-8")

    def read_param(self, name: str) -> object:
        """One parameter's value in force; ValueError for a name the protocol does not know."""
        param = _param(name)
        return p.unpack_param(self.call(Command.READ_PARAM,
                                        p.pack_fields("H", param.pid)).body)[1]

    def set_param(self, name: str, value: object) -> object:
        """Set one parameter; returns the value now in force. An OUT_OF_RANGE NACK is explained
        by the validator's own words (key, allowed range, unit) on the configuration in force."""
        param = _param(name)
        try:
            return p.unpack_param(self.call(Command.SET_PARAM,
                                            p.pack_param(param.pid, value)).body)[1]
        except ToolError as exc:
            if exc.reason != p.Nack.OUT_OF_RANGE.name:
                raise
            try:
                problem = range_problem(self.read_all_toml(), name, value)
            except ToolError:
                problem = None
            if problem is None:
                raise
            raise ToolError(f"SET_PARAM refused: {problem} [OUT_OF_RANGE]", exc.reason,
                            exc.reply) from None

    def status(self) -> p.Status:
        """Flags, owner, revision, fault counters."""
        return p.unpack_status(self.call(Command.READ_STATUS).body)

    def upload_and_fit(self, pairs: list[tuple[p.Vec3, p.Vec3]], fix_scale: bool,
                       dry_run: bool) -> p.FitReply:
        """Upload control-point pairs in TP-sized chunks and let the ECU fit (and apply)."""
        for first in range(0, len(pairs), POINTS_PER_UPLOAD):
            self.call(Command.UPLOAD_POINTS,
                      p.pack_points(first, pairs[first:first + POINTS_PER_UPLOAD]))
        flags = (p.FIT_FIX_SCALE if fix_scale else 0) | (p.FIT_DRY_RUN if dry_run else 0)
        return p.unpack_fit(self.call(Command.FIT_HELMERT, p.pack_fields("B", flags)).body)
