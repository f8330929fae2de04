"""Write unlock by challenge–response: HMAC-SHA256 over a fresh nonce, the tool's source address
and the ECU's NAME with a pre-shared key; bound to one address, expiring, rate-limited.

Sans-I/O: time comes in as ``now_s``, nonces from an injected source (``secrets.token_bytes`` by
default). The key never leaves this module: not in a repr, a message or a reply. See
docs/config_protocol.md §Security.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prism_ecu.config.protocol import MAC_BYTES, NONCE_BYTES, Nack

UNLOCK_LABEL = b"prism-ecu unlock v1"  # domain separation: this MAC means nothing elsewhere
DEFAULT_UNLOCK_TIMEOUT_S = 60.0
CHALLENGE_TIMEOUT_S = 10.0  # a nonce must be answered within this time, once
BACKOFF_BASE_S = 1.0  # after the n-th failure in a row: base · 2^(n−1), capped
BACKOFF_MAX_S = 300.0
MIN_KEY_BYTES = 16
NAME_BYTES = 8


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

    def __post_init__(self) -> None:
        if self.key is not None and len(self.key) < MIN_KEY_BYTES:
            raise SecurityError(f"the key must have at least {MIN_KEY_BYTES} bytes")
        if self.key is not None and self.insecure_allow_writes:
            raise SecurityError("insecure_allow_writes contradicts a configured key: drop one")
        if not self.unlock_timeout_s > 0 or not self.challenge_timeout_s > 0:
            raise SecurityError("unlock and challenge timeouts must be > 0")


def unlock_mac(key: bytes, nonce: bytes, tool_address: int, ecu_name: int) -> bytes:
    """HMAC-SHA256(key, label | nonce | tool SA (1 byte) | ECU NAME (8 bytes LE)): the response."""
    message = UNLOCK_LABEL + nonce + bytes([tool_address]) + ecu_name.to_bytes(NAME_BYTES, "little")
    return hmac.new(key, message, hashlib.sha256).digest()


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
    name: int
    expires_s: float


@dataclass
class _Backoff:
    failures: int = 0
    until_s: float = -math.inf


class UnlockManager:
    """Who may write now: one unlocked address at a time, until its unlock expires."""

    def __init__(self, policy: SecurityPolicy, own_name: Callable[[], int],
                 nonce_source: Callable[[int], bytes] = secrets.token_bytes) -> None:
        self.policy = policy
        self._own_name = own_name
        self._nonce_source = nonce_source
        self._challenges: dict[int, _Challenge] = {}
        self._backoff: dict[int, _Backoff] = {}
        self._owner: int | None = None
        self._expires_s = -math.inf
        self.unlocks = 0
        self.failures = 0

    @property
    def key_configured(self) -> bool:
        """True if a key is set (writes need an unlock)."""
        return self.policy.key is not None

    @property
    def insecure(self) -> bool:
        """True if writes are allowed without a key (explicit configuration only)."""
        return self.policy.key is None and self.policy.insecure_allow_writes

    def owner(self, now_s: float) -> int | None:
        """The unlocked address, None if none (expired unlocks are dropped here)."""
        if self._owner is not None and now_s >= self._expires_s:
            self._owner = None
        return self._owner

    def remaining_s(self, now_s: float) -> float:
        """Seconds left on the unlock (0 if none)."""
        return max(0.0, self._expires_s - now_s) if self.owner(now_s) is not None else 0.0

    def write_refusal(self, source: int, now_s: float) -> Nack | None:
        """Why ``source`` may not write now (None: it may)."""
        if self.insecure:
            return None
        if not self.key_configured:
            return Nack.NO_KEY
        owner = self.owner(now_s)
        if owner == source:
            return None
        return Nack.LOCKED if owner is None else Nack.BUSY

    def _check_backoff(self, source: int, now_s: float) -> None:
        b = self._backoff.get(source)
        if b is not None and now_s < b.until_s:
            raise Refused(Nack.RATE_LIMITED, min(math.ceil(b.until_s - now_s), 0xFFFE))

    def challenge(self, source: int, now_s: float) -> bytes:
        """A fresh nonce for ``source`` (replacing any earlier one); raises :class:`Refused`."""
        if not self.key_configured:
            raise Refused(Nack.NO_KEY)
        self._check_backoff(source, now_s)
        owner = self.owner(now_s)
        if owner is not None and owner != source:
            raise Refused(Nack.BUSY, owner)
        nonce = bytes(self._nonce_source(NONCE_BYTES))
        if len(nonce) != NONCE_BYTES:
            raise ValueError(f"nonce source gave {len(nonce)} bytes, not {NONCE_BYTES}")
        self._challenges[source] = _Challenge(nonce, self._own_name(),
                                              now_s + self.policy.challenge_timeout_s)
        return nonce

    def respond(self, source: int, mac: bytes, now_s: float) -> float:
        """Check the response to ``source``'s nonce (one try); returns the unlock's seconds."""
        if not self.key_configured:
            raise Refused(Nack.NO_KEY)
        self._check_backoff(source, now_s)
        pending = self._challenges.pop(source, None)
        if pending is None or now_s > pending.expires_s:
            raise Refused(Nack.BAD_SEQUENCE)
        owner = self.owner(now_s)
        if owner is not None and owner != source:
            raise Refused(Nack.BUSY, owner)
        assert self.policy.key is not None
        expected = unlock_mac(self.policy.key, pending.nonce, source, pending.name)
        if len(mac) != MAC_BYTES or not hmac.compare_digest(expected, mac):
            self.failures += 1
            b = self._backoff.setdefault(source, _Backoff())
            b.failures += 1
            wait = min(self.policy.backoff_base_s * 2.0 ** (b.failures - 1),
                       self.policy.backoff_max_s)
            b.until_s = now_s + wait
            raise Refused(Nack.AUTH_FAILED, min(math.ceil(wait), 0xFFFE))
        self._backoff.pop(source, None)
        self._owner, self._expires_s = source, now_s + self.policy.unlock_timeout_s
        self.unlocks += 1
        return self.policy.unlock_timeout_s

    def lock(self, source: int) -> bool:
        """End ``source``'s unlock (True if it held one)."""
        self._challenges.pop(source, None)
        if self._owner == source:
            self._owner, self._expires_s = None, -math.inf
            return True
        return False

    def forget(self, source: int) -> None:
        """Drop everything about an address (another node now uses it); keeps its backoff."""
        self.lock(source)
