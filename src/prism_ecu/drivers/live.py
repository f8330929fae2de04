"""The live source: the RTS serial link and the Smart Prism board link as one runtime ``Source``.

**One time base: the runtime clock.** ``source_time(now_s) == now_s``; each read is stamped
with the runtime time right after it returns and handed to the sans-I/O
:class:`~prism_ecu.sources.decoder.InputDecoder` (rules: ``docs/inputs.md``); every chunk can
be recorded to a session log for replay.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from prism_ecu.drivers.serial_port import LinkEvent, SerialLink
from prism_ecu.sources.board_link import BoardLinkEncoder
from prism_ecu.sources.board_messages import PROTOCOL_MINOR, FusionCommand, Hello
from prism_ecu.sources.board_settings import BoardSettingsSync
from prism_ecu.sources.decoder import (
    BOARD,
    BOARD_TX,
    RTS,
    InputConfig,
    InputDecoder,
    InputStatus,
)
from prism_ecu.sources.events import Event

if TYPE_CHECKING:
    from prism_ecu.drivers.session_log import SessionLogWriter


class LiveSource:
    """The runtime's source over real links; optionally records every chunk to a session log.

    ``clock`` (the runtime clock's ``now_s``) stamps each read right after it returns; without
    it the ``now_s`` passed to :meth:`poll` is used. ``send_hello`` writes HELLO on every board
    (re)connect, so a BOARD_INFO arrives and is logged.
    """

    def __init__(self, rts: SerialLink | None, board: SerialLink | None, *,
                 config: InputConfig | None = None, recorder: SessionLogWriter | None = None,
                 clock: Callable[[], float] | None = None, send_hello: bool = True) -> None:
        if rts is None and board is None:
            raise ValueError("LiveSource needs an RTS link, a board link or both")
        self.links: dict[str, SerialLink | None] = {RTS: rts, BOARD: board}
        self.decoder = InputDecoder(config, expect_board=board is not None)
        self.recorder = recorder
        self._clock = clock
        self._encoder = BoardLinkEncoder()
        self._tx: list[bytes] = []
        if board is not None and send_hello:
            board.on_open = self._hello

    def _hello(self, link: SerialLink) -> None:
        """Handshake on connect: the board answers BOARD_INFO + ACK; the board fusion's
        settings (if the host uses its POI) are sent again after it."""
        frame = self._encoder.encode(Hello(1, PROTOCOL_MINOR))
        if link.write(frame):
            self._tx.append(frame)
        if self.decoder.board_settings is not None:
            self.decoder.board_settings.restart()

    def configure_board(self, commands: list[FusionCommand]) -> None:
        """Keep the board fusion's settings at ``commands`` (sent from the next poll, again
        until ACKed); the board's POIs are used only while they are in force."""
        if self.decoder.board_settings is None:
            self.decoder.board_settings = BoardSettingsSync()
        self.decoder.board_settings.set(commands)

    def _send_settings(self, now_s: float) -> None:
        sync, link = self.decoder.board_settings, self.links[BOARD]
        if sync is None or link is None or not link.is_open:
            return
        for msg in sync.due(now_s):
            seq = self._encoder.next_seq
            frame = self._encoder.encode(msg)
            if link.write(frame, now_s):
                sync.sent(msg.TYPE, seq, now_s)
                self._tx.append(frame)

    def source_time(self, now_s: float) -> float:
        """The runtime clock is the source clock."""
        return now_s

    @property
    def finished(self) -> bool:
        """A live source never finishes."""
        return False

    def poll(self, now_s: float) -> list[Event]:
        """Read every link once; decode; record; return the events in read order."""
        out: list[Event] = []
        for name, link in self.links.items():
            if link is None:
                continue
            data = link.read_available(now_s)
            t = self._clock() if self._clock is not None else now_s
            events = link.drain_events()
            for t_ev, kind, text in events:
                if kind is LinkEvent.OPENED:
                    self._event(f"{name}.open", t_ev, text)
            for frame in self._tx:
                if self.recorder is not None:
                    self.recorder.data(now_s, BOARD_TX, frame)
            self._tx.clear()
            if data:
                if self.recorder is not None:
                    self.recorder.data(t, name, data)
                out.extend(self.decoder.feed(name, data, t))
            for t_ev, kind, text in events:
                if kind is LinkEvent.LOST:
                    self._event(f"{name}.lost", t_ev, text)
        self._send_settings(now_s)
        return out

    def _event(self, channel: str, t_s: float, text: str) -> None:
        if self.recorder is not None:
            self.recorder.event(t_s, channel, text)
        self.decoder.link_event(channel, t_s)

    def write_board(self, data: bytes, now_s: float) -> bool:
        """Send a command frame to the board (recorded as ``board.tx``)."""
        link = self.links[BOARD]
        ok = link is not None and link.write(data, now_s)
        if ok and self.recorder is not None:
            self.recorder.data(now_s, BOARD_TX, data)
        return ok

    def status(self, now_s: float) -> InputStatus:
        """Link health and counters now."""
        return self.decoder.status(now_s, self.links)

    def close(self) -> None:
        """Close the links and the recorder."""
        for link in self.links.values():
            if link is not None:
                link.close()
        if self.recorder is not None:
            self.recorder.close()
