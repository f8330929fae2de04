"""Token buckets that bound what the stack sends because someone else asked (sans-I/O).

A bucket holds up to ``burst`` tokens and refills at ``rate_per_s``; sending n frames takes n
tokens. Over any window of T seconds it lets through at most ``burst + rate_per_s · T``, which is
how docs/network_management.md states the request-answer share of the bus. Time comes from the
caller (``now_s``), so tests are exact; a clock that steps back refills nothing.
"""

from __future__ import annotations


class TokenBucket:
    """``rate_per_s`` tokens a second, at most ``burst`` saved up; starts full."""

    def __init__(self, rate_per_s: float, burst: float) -> None:
        if not rate_per_s > 0 or not burst >= 1:
            raise ValueError(f"need rate_per_s > 0 and burst >= 1, got {rate_per_s}, {burst}")
        self.rate_per_s = rate_per_s
        self.burst = burst
        self._tokens = burst
        self._t_s: float | None = None

    def _refill(self, now_s: float) -> None:
        if self._t_s is not None and now_s > self._t_s:
            self._tokens = min(self.burst, self._tokens + (now_s - self._t_s) * self.rate_per_s)
        if self._t_s is None or now_s > self._t_s:
            self._t_s = now_s

    def available(self, now_s: float) -> float:
        """Tokens available at ``now_s``."""
        self._refill(now_s)
        return self._tokens

    def can_take(self, now_s: float, n: float = 1.0) -> bool:
        """True if ``n`` tokens are available at ``now_s`` (nothing is taken)."""
        return self.available(now_s) >= n

    def take(self, now_s: float, n: float = 1.0) -> bool:
        """Take ``n`` tokens if available; False (and nothing taken) otherwise."""
        if not self.can_take(now_s, n):
            return False
        self._tokens -= n
        return True

    def charge(self, now_s: float, n: float) -> None:
        """Take ``n`` tokens even if fewer are left: the bucket goes into debt, which the
        refill pays back first (a caller that grants only while ``available ≥ 1`` is over by
        at most one charge)."""
        self._refill(now_s)
        self._tokens -= n

    def time_until(self, now_s: float, n: float = 1.0) -> float:
        """Seconds from ``now_s`` until ``n`` tokens are available (0 if they are now)."""
        missing = n - self.available(now_s)
        return 0.0 if missing <= 0 else missing / self.rate_per_s


class FairBudget:
    """A total bucket shared by many peers, kept usable for a quiet peer during a flood.

    Each peer (key: its source address, so at most 256 exist) has a credit bucket with a slow
    refill. Every attempt spends the peer's credit if it has some, granted or not, so a
    flooding peer is out of credit after its first few attempts. A peer with credit is served
    whenever the total holds its frames; a peer without credit only while the total is above
    half its burst. Flooders therefore hold the total near half full and a peer that has been
    quiet (the tool asking to unlock) still finds its frames there. Over any window of T
    seconds at most ``total_burst + total_rate_per_s · T`` frames are granted, whoever asks.
    """

    def __init__(self, total_rate_per_s: float, total_burst: float,
                 credit_rate_per_s: float, credit_burst: float) -> None:
        self.total = TokenBucket(total_rate_per_s, total_burst)
        self._credit_rate_per_s = credit_rate_per_s
        self._credit_burst = credit_burst
        self._credit: dict[int, TokenBucket] = {}
        self.granted = 0  # attempts granted
        self.refused = 0  # attempts refused
        self.frames_granted = 0.0

    def allow(self, peer: int, frames: float, now_s: float) -> bool:
        """Grant ``frames`` to ``peer`` (and take them from the total) or refuse."""
        credit = self._credit.get(peer & 0xFF)
        if credit is None:
            credit = TokenBucket(self._credit_rate_per_s, self._credit_burst)
            self._credit[peer & 0xFF] = credit
        has_credit = credit.take(now_s, min(frames, self._credit_burst))
        floor = 0.0 if has_credit else self.total.burst / 2
        if self.total.available(now_s) - frames < floor:
            self.refused += 1
            return False
        self.total.take(now_s, frames)
        self.granted += 1
        self.frames_granted += frames
        return True


class OncePerWindow:
    """At most one grant per peer in any ``window_s`` and, across all peers, what a total
    bucket allows: the bound for a reply that says "not now" (one frame each), so answering a
    flood of refused requests can never become a flood of its own. At most 256 peers are
    remembered (key: the source address)."""

    def __init__(self, window_s: float, total_rate_per_s: float, total_burst: float) -> None:
        if not window_s > 0:
            raise ValueError(f"need window_s > 0, got {window_s}")
        self.window_s = window_s
        self.total = TokenBucket(total_rate_per_s, total_burst)
        self._last_s: dict[int, float] = {}
        self.granted = 0
        self.refused = 0

    def allow(self, peer: int, now_s: float) -> bool:
        """Grant one frame to ``peer`` (not granted to it within the window, total permitting)."""
        last = self._last_s.get(peer & 0xFF)
        if (last is not None and now_s - last < self.window_s) or not self.total.take(now_s):
            self.refused += 1
            return False
        self._last_s[peer & 0xFF] = now_s
        self.granted += 1
        return True
