"""The board fusion's settings as the host wants them, kept in force on the board (sans-I/O).

The host sends SET_FUSION, SET_LEVER_ARMS and SET_HELMERT (docs/serial_protocol.md §3.9) and
waits for their ACKs: a command without an answer is sent again after ``RETRY_S`` with a new
``seq``, at most ``MAX_ATTEMPTS`` times (§4). The board applies a command before it queues the
ACK, so a board POI is known to use the wanted settings exactly when every command's newest
send has been answered ``OK``: :attr:`BoardSettingsSync.in_force`. Until then (start-up, a
change over CAN, a board reset, a refusal, a board that never answers) the board's POIs must
not be used, and the decoder drops them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from prism_ecu.sources.board_messages import (
    Ack,
    AckResult,
    FusionCommand,
    MsgType,
)

RETRY_S = 0.25  # §4: a command without ACK is repeated after 250 ms …
MAX_ATTEMPTS = 4  # … up to 3 times (4 sends in all)


@dataclass
class _Command:
    """One wanted command and where it stands."""

    msg: FusionCommand
    seq: int | None = None  # header seq of the newest send; None: not sent yet
    t_sent_s: float = -math.inf
    attempts: int = 0
    result: AckResult | None = None  # the answer to the newest send


@dataclass
class BoardSettingsCounters:
    """What the sync did (for the status line and tests)."""

    sent: int = 0
    acked_ok: int = 0
    refused: int = 0
    unanswered: int = 0  # commands given up after MAX_ATTEMPTS sends
    restarts: int = 0  # board resets / reconnects: everything sent again
    pois_dropped: int = 0  # board POIs not used because the settings were not in force
    stale_acks: int = 0  # ACKs of an older send (ignored)


@dataclass
class BoardSettingsSync:
    """The wanted fusion settings and their ACK state; :meth:`due` says what to send now."""

    _commands: dict[int, _Command] = field(default_factory=dict)
    counters: BoardSettingsCounters = field(default_factory=BoardSettingsCounters)
    error: str | None = None  # why the settings are not in force (refusal, no answer)

    def set(self, commands: Iterable[FusionCommand]) -> None:
        """Want ``commands`` (one per type): a command whose values changed, or that was not
        answered OK, is sent (again); an unchanged one in force stays so."""
        for msg in commands:
            old = self._commands.get(int(msg.TYPE))
            if old is not None and old.msg == msg and old.result is AckResult.OK:
                continue
            self._commands[int(msg.TYPE)] = _Command(msg)
        self._update_error()

    def restart(self) -> None:
        """The board lost its settings (reset, reconnect): send every command again."""
        self.counters.restarts += 1
        for c in self._commands.values():
            c.seq, c.t_sent_s, c.attempts, c.result = None, -math.inf, 0, None
        self._update_error()

    @property
    def in_force(self) -> bool:
        """True when every wanted command's newest send was answered OK (and there is one)."""
        return bool(self._commands) and all(c.result is AckResult.OK
                                            for c in self._commands.values())

    def due(self, now_s: float) -> list[FusionCommand]:
        """Commands to send at ``now_s``: never sent, or unanswered for ``RETRY_S`` (a command
        unanswered after ``MAX_ATTEMPTS`` sends is given up: :attr:`error`)."""
        out: list[FusionCommand] = []
        for c in self._commands.values():
            if c.result is not None or now_s - c.t_sent_s < RETRY_S:
                continue
            if c.attempts >= MAX_ATTEMPTS:
                if c.result is None and c.seq is not None:
                    c.seq = None  # no further ACK of it counts
                    self.counters.unanswered += 1
                    c.result = AckResult.FAILED
                    self._update_error()
                continue
            out.append(c.msg)
        return out

    def sent(self, msg_type: int, seq: int, now_s: float) -> None:
        """``msg_type`` went out with header ``seq`` at ``now_s``."""
        c = self._commands.get(int(msg_type))
        if c is None:
            return
        c.seq, c.t_sent_s = seq & 0xFF, now_s
        c.attempts += 1
        self.counters.sent += 1

    def on_ack(self, ack: Ack) -> None:
        """An ACK from the board: it settles the command whose newest send it answers."""
        c = self._commands.get(ack.cmd_type)
        if c is None:
            return
        if c.seq is None or ack.cmd_seq != c.seq or c.result is not None:
            self.counters.stale_acks += 1
            return
        try:
            c.result = AckResult(ack.result)
        except ValueError:
            c.result = AckResult.FAILED
        if c.result is AckResult.OK:
            self.counters.acked_ok += 1
        else:
            self.counters.refused += 1
        self._update_error()

    def _update_error(self) -> None:
        for c in self._commands.values():
            if c.result is not None and c.result is not AckResult.OK:
                what = MsgType(c.msg.TYPE).name
                self.error = (f"board gave no answer to {what}" if c.attempts >= MAX_ATTEMPTS
                              and c.seq is None else f"board refused {what}: {c.result.name}")
                return
        self.error = None
