"""Write security: a challenge–response unlock (HMAC-SHA256, pre-shared key) that derives a
session key, and a truncated MAC with a freshness value on every write (in the spirit of AUTOSAR
SecOC), so a node spoofing the tool's address can neither write nor lock the tool out; and, if
the tool asks for it in its unlock response, the same on every reply to it, under a key of its
own (direction-bound), so the tool can tell the ECU's replies from a spoofer's.

Sans-I/O: time comes in as ``now_s``, nonces from an injected source (``secrets.token_bytes`` by
default). The key never leaves this module: not in a repr, a message or a reply. Byte layouts,
sizes and their reasons: docs/config_protocol.md §6.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prism_ecu.config.protocol import MAC_BYTES, NONCE_BYTES, Nack
from prism_ecu.isobus.budget import TokenBucket

UNLOCK_LABEL = b"prism-ecu unlock v2"  # domain separation: this MAC means nothing elsewhere
SESSION_LABEL = b"prism-ecu session v1"  # the session key's derivation
REPLY_LABEL = b"prism-ecu reply v1"  # the reply key Kr = HMAC(Ks, label): ECU → tool only
REPLY_AUTH_FLAG = 0x01  # UNLOCK_RESPONSE flags byte, bit 0: authenticate the replies to me
DEFAULT_UNLOCK_TIMEOUT_S = 60.0
CHALLENGE_TIMEOUT_S = 10.0  # a nonce must be answered within this time
BACKOFF_BASE_S = 1.0  # after the n-th failed challenge of a NAME: base · 2^(n−1), capped
BACKOFF_MAX_S = 300.0
GLOBAL_WINDOW_S = 60.0  # unlock failures counted over this window, across all addresses
GLOBAL_FAILURE_LIMIT = 30  # above it, NAMEs with failures get their old nonce, not a fresh one
MAX_CHALLENGES = 256  # challenges kept (one per NAME and address)
MIN_KEY_BYTES = 16
NAME_BYTES = 8
NO_NAME = 0xFFFF_FFFF_FFFF_FFFF  # the tool's NAME when its address never claimed
FRESHNESS_BYTES = 4  # u32 LE, full (not truncated): no reconstruction, never wraps in a session
WRITE_MAC_BYTES = 8  # 64-bit truncated HMAC-SHA256 (docs/config_protocol.md §6.2 says why)
AUTH_TRAILER_BYTES = FRESHNESS_BYTES + WRITE_MAC_BYTES
MAC_WRONG, FRESHNESS_STALE = 1, 2  # NOT_AUTHENTIC details

class SecurityError(ValueError):
    """The security configuration or the key file is unusable (the message never shows the key)."""


class Refused(Exception):  # noqa: N818 - a refusal, not an error of the program
    """A request refused with a NACK reason (and a detail, e.g. seconds to wait)."""

    def __init__(self, reason: Nack, detail: int = 0xFFFF) -> None:
        super().__init__(reason.name)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class SecurityPolicy:
    """The key (or none) and the unlock rules."""

    key: bytes | None = field(default=None, repr=False)
    unlock_timeout_s: float = DEFAULT_UNLOCK_TIMEOUT_S
    insecure_allow_writes: bool = False
    challenge_timeout_s: float = CHALLENGE_TIMEOUT_S
    backoff_base_s: float = BACKOFF_BASE_S
    backoff_max_s: float = BACKOFF_MAX_S
    global_failure_limit: int = GLOBAL_FAILURE_LIMIT
    global_window_s: float = GLOBAL_WINDOW_S

    def __post_init__(self) -> None:
        if self.key is not None and len(self.key) < MIN_KEY_BYTES:
            raise SecurityError(f"the key must have at least {MIN_KEY_BYTES} bytes")
        if self.key is not None and self.insecure_allow_writes:
            raise SecurityError("insecure_allow_writes contradicts a configured key: drop one")
        if not self.unlock_timeout_s > 0 or not self.challenge_timeout_s > 0:
            raise SecurityError("unlock and challenge timeouts must be > 0")


def _name(name: int) -> bytes:
    return name.to_bytes(NAME_BYTES, "little")


def unlock_mac(key: bytes, ecu_nonce: bytes, tool_nonce: bytes, tool_address: int,
               tool_name: int, ecu_name: int, flags: int | None = None) -> bytes:
    """The unlock response R: HMAC-SHA256(key, label | Ne | Nt | tool SA | tool NAME | ECU NAME
    [| flags]); the flags byte is covered when the tool sends one, so nobody can strip it."""
    message = (UNLOCK_LABEL + ecu_nonce + tool_nonce + bytes([tool_address]) + _name(tool_name)
               + _name(ecu_name) + (b"" if flags is None else bytes([flags])))
    return hmac.new(key, message, hashlib.sha256).digest()


def session_key(key: bytes, ecu_nonce: bytes, tool_nonce: bytes, tool_name: int,
                ecu_name: int) -> bytes:
    """Ks = HMAC-SHA256(key, label | Ne | Nt | tool NAME | ECU NAME): fresh for both sides."""
    message = SESSION_LABEL + ecu_nonce + tool_nonce + _name(tool_name) + _name(ecu_name)
    return hmac.new(key, message, hashlib.sha256).digest()


def write_mac(key_s: bytes, command: int, body: bytes, freshness: int, tool_name: int,
              ecu_name: int) -> bytes:
    """First 8 bytes of HMAC-SHA256(Ks, command | body | FV u32 LE | tool NAME | ECU NAME)."""
    message = (bytes([command]) + body + struct.pack("<I", freshness) + _name(tool_name)
               + _name(ecu_name))
    return hmac.new(key_s, message, hashlib.sha256).digest()[:WRITE_MAC_BYTES]


def reply_key(key_s: bytes) -> bytes:
    """Kr = HMAC-SHA256(Ks, "prism-ecu reply v1"): a key for the ECU → tool direction only, so
    no MAC the tool computed for a write can ever pass as a reply's, nor the other way round."""
    return hmac.new(key_s, REPLY_LABEL, hashlib.sha256).digest()


def reply_mac(key_r: bytes, request: bytes, reply: bytes, freshness: int, tool_name: int,
              ecu_name: int) -> bytes:
    """First 8 bytes of HMAC-SHA256(Kr, len(request) u16 LE | request | reply | FV u32 LE |
    tool NAME | ECU NAME). ``request`` and ``reply`` are whole payloads (header, command, tid,
    body; the request with its own trailer, the reply without): the reply is bound to the one
    request it answers, so a genuine reply to a spoofer's request with the same tid fails."""
    message = (struct.pack("<H", len(request)) + request + reply + struct.pack("<I", freshness)
               + _name(tool_name) + _name(ecu_name))
    return hmac.new(key_r, message, hashlib.sha256).digest()[:WRITE_MAC_BYTES]


def seal_reply(key_r: bytes, request: bytes, reply: bytes, freshness: int, tool_name: int,
               ecu_name: int) -> bytes:
    """``reply | FV | MAC``: a reply as the ECU sends it to a tool that asked for it."""
    return (reply + struct.pack("<I", freshness)
            + reply_mac(key_r, request, reply, freshness, tool_name, ecu_name))


def seal(key_s: bytes, command: int, body: bytes, freshness: int, tool_name: int,
         ecu_name: int) -> bytes:
    """``body | FV | MAC``: a write's body as the tool sends it."""
    return (body + struct.pack("<I", freshness)
            + write_mac(key_s, command, body, freshness, tool_name, ecu_name))


@dataclass
class WriteSession:
    """The tool's side of one unlock: the session key and the next freshness value; with
    ``reply_key`` (the tool asked for authenticated replies) also the newest reply freshness."""

    key_s: bytes = field(repr=False)
    tool_name: int
    ecu_name: int
    last_freshness: int = 0
    reply_key: bytes | None = field(default=None, repr=False)
    last_reply_freshness: int = 0
    replies_refused: int = 0  # replies whose trailer was missing, wrong or not fresh

    @classmethod
    def after_unlock(cls, key: bytes, ecu_nonce: bytes, tool_nonce: bytes, tool_name: int,
                     ecu_name: int, authenticated_replies: bool = False) -> WriteSession:
        """The session both sides derive from a successful unlock."""
        key_s = session_key(key, ecu_nonce, tool_nonce, tool_name, ecu_name)
        return cls(key_s, tool_name, ecu_name,
                   reply_key=reply_key(key_s) if authenticated_replies else None)

    def open_reply(self, request: bytes, payload: bytes) -> bytes | None:
        """The reply to ``request`` without its trailer if its MAC is right and its freshness
        newer than the last accepted one (then remembered); None (counted) otherwise. Without
        a reply key the payload is returned as it is."""
        if self.reply_key is None:
            return payload
        if len(payload) < AUTH_TRAILER_BYTES:
            self.replies_refused += 1
            return None
        inner, tail = payload[:-AUTH_TRAILER_BYTES], payload[-AUTH_TRAILER_BYTES:]
        freshness = struct.unpack_from("<I", tail)[0]
        expected = reply_mac(self.reply_key, request, inner, freshness, self.tool_name,
                             self.ecu_name)
        if not hmac.compare_digest(expected, tail[FRESHNESS_BYTES:]) or (
                freshness <= self.last_reply_freshness):
            self.replies_refused += 1
            return None
        self.last_reply_freshness = freshness
        return inner

    def seal(self, command: int, body: bytes) -> bytes:
        """``body`` with the next freshness value and its MAC appended."""
        self.last_freshness += 1
        return seal(self.key_s, command, body, self.last_freshness, self.tool_name,
                    self.ecu_name)


def parse_key(text: str) -> bytes:
    """A key from hex text (whitespace and ``#`` comment lines ignored), ≥ 16 bytes."""
    digits = "".join(line.split("#", 1)[0] for line in text.splitlines()).replace(" ", "")
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise SecurityError("key is not hexadecimal") from None
    if len(key) < MIN_KEY_BYTES:
        raise SecurityError(f"key has {len(key)} bytes, needs at least {MIN_KEY_BYTES}")
    return key


def load_key_file(path: str | Path) -> bytes:
    """Read a hex key file (kept out of the configuration so reads over the bus never see it)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SecurityError(f"{p}: cannot read the key file ({exc.__class__.__name__})") from None
    try:
        return parse_key(text)
    except SecurityError as exc:
        raise SecurityError(f"{p}: {exc}") from None


def policy_from_config(config: Any, base_dir: str | Path | None = None) -> SecurityPolicy:
    """The policy of a configuration's ``[security]`` section (proposed; absent → no key).

    ``key_file`` is read relative to ``base_dir`` (the configuration file's folder).
    """
    sec = getattr(config, "security", None)
    if sec is None:
        return SecurityPolicy()
    key = None
    if getattr(sec, "key_file", None):
        path = Path(sec.key_file)
        key = load_key_file(path if path.is_absolute() or base_dir is None
                            else Path(base_dir) / path)
    return SecurityPolicy(key=key, unlock_timeout_s=sec.unlock_timeout_s,
                          insecure_allow_writes=sec.insecure_allow_writes)


@dataclass
class _Challenge:
    nonce: bytes
    ecu_name: int
    expires_s: float
    failures: int = 0


@dataclass
class _Backoff:
    failures: int = 0  # challenges in a row that ended with wrong responses only
    until_s: float = -math.inf
    last_failure_s: float = -math.inf


@dataclass
class _Session:
    address: int
    tool_name: int
    key_s: bytes = field(repr=False)
    expires_s: float
    last_freshness: int = 0
    reply_key: bytes | None = field(default=None, repr=False)  # the tool asked for it
    reply_freshness: int = 0  # of the last reply sealed


UnlockSession = _Session  # what a reply is sealed with (ConfigService keeps it for one request)


class UnlockManager:
    """Who may write now (one unlocked address and NAME at a time, until the unlock expires),
    and whether each of its writes is authentic and fresh."""

    def __init__(self, policy: SecurityPolicy, own_name: Callable[[], int],
                 nonce_source: Callable[[int], bytes] = secrets.token_bytes,
                 peer_name: Callable[[int], int | None] | None = None) -> None:
        self.policy = policy
        self._own_name = own_name
        self._nonce_source = nonce_source
        self._peer_name = peer_name
        self._challenges: dict[tuple[int, int], _Challenge] = {}  # (tool NAME, address)
        self._backoff: dict[int, _Backoff] = {}  # by tool NAME
        self._failure_seconds: deque[list[int]] = deque()  # [whole second, failures in it]
        self._session: _Session | None = None
        self.unlocks = 0
        self.failures = 0
        self.mac_failures = 0
        self.replays = 0
        self.fresh_nonces = 0
        self.reissued_nonces = 0

    @property
    def key_configured(self) -> bool:
        """True if a key is set (writes need an unlock and an authenticator)."""
        return self.policy.key is not None

    @property
    def insecure(self) -> bool:
        """True if writes are allowed without a key (explicit configuration only)."""
        return self.policy.key is None and self.policy.insecure_allow_writes

    def tool_name(self, source: int) -> int:
        """The NAME that claimed ``source`` (:data:`NO_NAME` if none or no address table)."""
        name = self._peer_name(source) if self._peer_name is not None else None
        return NO_NAME if name is None else name

    def owner(self, now_s: float) -> int | None:
        """The unlocked address, None if none (an expired session is dropped here)."""
        if self._session is not None and now_s >= self._session.expires_s:
            self._session = None
        return None if self._session is None else self._session.address

    def remaining_s(self, now_s: float) -> float:
        """Seconds left on the unlock (0 if none)."""
        return (max(0.0, self._session.expires_s - now_s)
                if self.owner(now_s) is not None and self._session is not None else 0.0)

    def failures_last_window(self, now_s: float) -> int:
        """Unlock failures across all addresses in the last ``global_window_s`` (counted per
        whole second: memory stays one entry per second of the window, whatever the rate)."""
        q = self._failure_seconds
        while q and q[0][0] <= math.floor(now_s - self.policy.global_window_s):
            q.popleft()
        return sum(count for _, count in q)

    def _count_failure(self, name: int, now_s: float) -> None:
        self.failures += 1
        second = math.floor(now_s)
        q = self._failure_seconds
        if q and q[-1][0] == second:
            q[-1][1] += 1
        else:
            q.append([second, 1])
        self.failures_last_window(now_s)  # drops what left the window
        self._backoff.setdefault(name, _Backoff()).last_failure_s = now_s
        if len(self._backoff) > MAX_CHALLENGES:  # NAMEs are cheap to invent: keep it bounded
            stale = sorted(self._backoff, key=lambda n: (self._backoff[n].until_s,
                                                         self._backoff[n].last_failure_s))
            for n in stale[:len(self._backoff) - MAX_CHALLENGES]:
                del self._backoff[n]

    def write_refusal(self, source: int, now_s: float) -> Nack | None:
        """Why ``source`` may not write now (None: it may, given an authentic message)."""
        if self.insecure:
            return None
        if not self.key_configured:
            return Nack.NO_KEY
        owner = self.owner(now_s)
        if owner == source:
            return None
        return Nack.LOCKED if owner is None else Nack.BUSY

    def verify_write(self, source: int, command: int, body: bytes, now_s: float) -> bytes:
        """The body of an authentic, fresh write from the unlocked ``source`` (the trailer
        stripped); raises :class:`Refused` NOT_AUTHENTIC (detail 1 MAC, 2 replay). Without a
        key (insecure bench mode) the body is returned as it is."""
        if self.insecure:
            return body
        reason = self.write_refusal(source, now_s)
        if reason is not None:
            raise Refused(reason)
        s = self._session
        assert s is not None
        if len(body) < AUTH_TRAILER_BYTES:
            self.mac_failures += 1
            raise Refused(Nack.NOT_AUTHENTIC, MAC_WRONG)
        inner, tail = body[:-AUTH_TRAILER_BYTES], body[-AUTH_TRAILER_BYTES:]
        freshness = struct.unpack_from("<I", tail)[0]
        expected = write_mac(s.key_s, command, inner, freshness, s.tool_name, self._own_name())
        if not hmac.compare_digest(expected, tail[FRESHNESS_BYTES:]):
            self.mac_failures += 1
            raise Refused(Nack.NOT_AUTHENTIC, MAC_WRONG)
        if freshness <= s.last_freshness:
            self.replays += 1
            raise Refused(Nack.NOT_AUTHENTIC, FRESHNESS_STALE)
        s.last_freshness = freshness
        return inner

    def _fresh_allowed(self, name: int, now_s: float) -> bool:
        b = self._backoff.get(name)
        if b is None:
            return True
        if now_s < b.until_s:
            return False
        recent = now_s - b.last_failure_s < self.policy.global_window_s
        return not (recent and self.failures_last_window(now_s) > self.policy.global_failure_limit)

    def _end_challenge(self, name: int, c: _Challenge, now_s: float) -> None:
        """A challenge ended unanswered: if it drew wrong responses, back the NAME off."""
        if c.failures == 0:
            return
        b = self._backoff.setdefault(name, _Backoff())
        b.failures += 1
        b.until_s = now_s + min(self.policy.backoff_base_s * 2.0 ** (b.failures - 1),
                                self.policy.backoff_max_s)

    def _prune(self, now_s: float) -> None:
        """Keep at most MAX_CHALLENGES: drop expired ones without failures first, then expired
        ones, then the valid ones closest to expiry."""
        excess = len(self._challenges) - MAX_CHALLENGES + 1
        if excess <= 0:
            return
        cs = self._challenges
        order = sorted(cs, key=lambda k: (cs[k].expires_s >= now_s, cs[k].failures > 0,
                                          cs[k].expires_s))
        for key in order[:excess]:
            del cs[key]

    def challenge(self, source: int, now_s: float) -> bytes:
        """The nonce for ``source``: the pending one if valid, the old one again while its NAME
        is backed off, else a fresh one; raises :class:`Refused` (NO_KEY, BUSY)."""
        if not self.key_configured:
            raise Refused(Nack.NO_KEY)
        owner = self.owner(now_s)
        if owner is not None and owner != source:
            raise Refused(Nack.BUSY, owner)
        name, ecu_name = self.tool_name(source), self._own_name()
        key = (name, source)
        c = self._challenges.get(key)
        if c is not None and c.ecu_name == ecu_name:
            if now_s <= c.expires_s:
                return c.nonce
            self._end_challenge(name, c, now_s)
            if not self._fresh_allowed(name, now_s):  # the same nonce, valid again
                c.expires_s, c.failures = now_s + self.policy.challenge_timeout_s, 0
                self.reissued_nonces += 1
                return c.nonce
        nonce = bytes(self._nonce_source(NONCE_BYTES))
        if len(nonce) != NONCE_BYTES:
            raise ValueError(f"nonce source gave {len(nonce)} bytes, not {NONCE_BYTES}")
        self._challenges.pop(key, None)
        self._prune(now_s)
        self._challenges[key] = _Challenge(nonce, ecu_name,
                                           now_s + self.policy.challenge_timeout_s)
        self.fresh_nonces += 1
        return nonce

    def respond(self, source: int, tool_nonce: bytes, mac: bytes, now_s: float,
                flags: int | None = None) -> float:
        """Check a response to ``source``'s challenge; returns the unlock's seconds. A wrong one
        is counted but leaves the challenge answerable (a spoofer cannot lock the tool out).
        ``flags`` (the optional 49th byte, covered by the MAC): REPLY_AUTH_FLAG = seal every
        reply to this session (:meth:`seal_reply`)."""
        if not self.key_configured:
            raise Refused(Nack.NO_KEY)
        name = self.tool_name(source)
        c = self._challenges.get((name, source))
        if c is None or now_s > c.expires_s or c.ecu_name != self._own_name():
            raise Refused(Nack.BAD_SEQUENCE)
        owner = self.owner(now_s)
        if owner is not None and owner != source:
            raise Refused(Nack.BUSY, owner)
        assert self.policy.key is not None
        expected = unlock_mac(self.policy.key, c.nonce, tool_nonce, source, name, c.ecu_name,
                              flags)
        if (len(tool_nonce) != NONCE_BYTES or len(mac) != MAC_BYTES
                or not hmac.compare_digest(expected, mac)):
            c.failures += 1
            self._count_failure(name, now_s)
            raise Refused(Nack.AUTH_FAILED, 0)
        del self._challenges[(name, source)]
        self._backoff.pop(name, None)
        key_s = session_key(self.policy.key, c.nonce, tool_nonce, name, c.ecu_name)
        self._session = _Session(source, name, key_s, now_s + self.policy.unlock_timeout_s,
                                 reply_key=(reply_key(key_s) if flags == REPLY_AUTH_FLAG
                                            else None))
        self.unlocks += 1
        return self.policy.unlock_timeout_s

    def reply_session(self, source: int, now_s: float) -> _Session | None:
        """The session whose replies to ``source`` are sealed (None: replies go as they are)."""
        s = self._session
        if self.owner(now_s) == source and s is not None and s.reply_key is not None:
            return s
        return None

    def open_read(self, source: int, command: int, body: bytes,
                  now_s: float) -> tuple[bytes, _Session | None]:
        """A read's body and the session to seal its reply with: a read from the holder of a
        session with sealed replies may carry the write trailer (§6.6); if its MAC is right the
        trailer is stripped (a stale freshness is NOT_AUTHENTIC, as for a write). Any other
        read is handled as it is and its reply goes unsealed."""
        s = self.reply_session(source, now_s)
        if s is None or len(body) < AUTH_TRAILER_BYTES:
            return body, None
        inner, tail = body[:-AUTH_TRAILER_BYTES], body[-AUTH_TRAILER_BYTES:]
        freshness = struct.unpack_from("<I", tail)[0]
        expected = write_mac(s.key_s, command, inner, freshness, s.tool_name, self._own_name())
        if not hmac.compare_digest(expected, tail[FRESHNESS_BYTES:]):
            return body, None
        if freshness <= s.last_freshness:
            self.replays += 1
            raise Refused(Nack.NOT_AUTHENTIC, FRESHNESS_STALE)
        s.last_freshness = freshness
        return inner, s

    def seal_reply(self, session: _Session, request: bytes, reply: bytes) -> bytes:
        """``reply`` to ``request`` with the session's next reply freshness and its MAC."""
        assert session.reply_key is not None
        session.reply_freshness += 1
        return seal_reply(session.reply_key, request, reply, session.reply_freshness,
                          session.tool_name, self._own_name())

    def holds_session(self, source: int, now_s: float) -> bool:
        """True if ``source`` holds the unlock (so its LOCK must be authentic)."""
        return self.key_configured and self.owner(now_s) == source

    def lock(self, source: int) -> bool:
        """End ``source``'s unlock (True if it held one). The caller checks the LOCK's
        authenticator first; pending challenges stay (a spoofed LOCK must not drop them)."""
        if self._session is not None and self._session.address == source:
            self._session = None
            return True
        return False

    def forget(self, source: int) -> None:
        """Another NAME now uses ``source``: end its session (back-off stays with the NAME)."""
        self.lock(source)


# Replies to peers that do not hold the unlock (docs/config_protocol.md §6.5), counted in
# frames: 54 a second in the long run (3 % of ≈ 1 800 frames/s on 250 kbit/s), a burst of 270
# (one READ_ALL page of up to 256 frames fits). A reply is granted while the total holds at
# least one frame and then charged in full (the bucket may go into debt by one reply), so in T
# seconds at most 270 + 54·T + 256 frames go out. Each address has a credit of 3 replies, one
# more every 20 s (an unlock's two and a read): with credit a reply goes whenever the total
# holds a frame; without credit, while other addresses asked within CONTENTION_S, only while
# the total is above half (alone, a reader is bounded by the total only). 250 flooding
# addresses refill 12.5 credited replies a second. The holder of the unlock is never budgeted.
REPLY_RATE_FRAMES_PER_S = 54.0
REPLY_BURST_FRAMES = 270.0
REPLY_CREDIT_PER_S = 1.0 / 20.0
REPLY_CREDIT_BURST = 3.0
MAX_REPLY_FRAMES = 256  # a 1785-byte TP reply: RTS + 255 TP.DT
CONTENTION_S = 2.0  # other addresses asked within this long: the half rule applies
TP_PACKET_BYTES = 7  # a reply longer than 8 bytes goes as RTS + one TP.DT per 7 bytes


def reply_frames(payload_len: int) -> int:
    """Frames we send for one reply: 1 for ≤ 8 bytes, else the RTS and its data packets."""
    return 1 if payload_len <= 8 else 1 + -(-payload_len // TP_PACKET_BYTES)


class ReplyBudget:
    """Which configuration replies go out: all to the unlocked address, the others within a
    total frame budget that a flood of requests from many addresses cannot push above its
    share, nor drain for a tool that was quiet (its credit lets it use the lower half)."""

    def __init__(self) -> None:
        self.total = TokenBucket(REPLY_RATE_FRAMES_PER_S, REPLY_BURST_FRAMES)
        self._credit: dict[int, TokenBucket] = {}  # per address, at most 256
        self._recent: deque[tuple[float, int]] = deque()  # (t, address) of recent attempts
        self._recent_count: dict[int, int] = {}  # address → its entries in _recent
        self.replies_dropped = 0  # replies not sent: over the budget (the request was handled)
        self.frames_granted = 0

    def allow(self, destination: int, payload_len: int, owner: int | None,
              now_s: float) -> bool:
        """True if a reply of ``payload_len`` bytes to ``destination`` may be sent now."""
        if destination == owner:
            return True
        credit = self._credit.get(destination & 0xFF)
        if credit is None:
            credit = TokenBucket(REPLY_CREDIT_PER_S, REPLY_CREDIT_BURST)
            self._credit[destination & 0xFF] = credit
        others = self._note_attempt(destination & 0xFF, now_s)
        floor = 1.0 if credit.take(now_s) or not others else self.total.burst / 2
        if self.total.available(now_s) < floor:
            self.replies_dropped += 1
            return False
        frames = reply_frames(payload_len)
        self.total.charge(now_s, frames)
        self.frames_granted += frames
        return True

    def _note_attempt(self, address: int, now_s: float) -> bool:
        """Remember this attempt; True if other addresses asked within CONTENTION_S (O(1)
        amortised: each attempt enters and leaves the window once, so the window holds at
        most the replies of the last CONTENTION_S)."""
        while self._recent and self._recent[0][0] < now_s - CONTENTION_S:
            _, old = self._recent.popleft()
            self._recent_count[old] -= 1
            if not self._recent_count[old]:
                del self._recent_count[old]
        self._recent.append((now_s, address))
        self._recent_count[address] = self._recent_count.get(address, 0) + 1
        return len(self._recent_count) > 1
