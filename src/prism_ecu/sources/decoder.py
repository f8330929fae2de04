"""The sans-I/O input decoder: RTS-link and board-link bytes (live, or from a session log)
turned into IMU and RTS events on one time base, the runtime clock.

``feed(channel, data, t_s)`` takes the bytes one read returned and the runtime time of that
read. RTS lines read from the RTS link are stamped with that time (``t_arrival``, epoch NaN: the
runtime subtracts ``[rts] latency_s``); IMU samples carry the MCU time ``t_us`` mapped by
:class:`ClockSync` (fed with the runtime time of each read); RTS lines forwarded by the board
carry the MCU receive time of their last byte, mapped the same way — preferred over host
arrival, since it has no USB/OS/poll jitter. The live source (``prism_ecu.drivers.live``),
replay and export share this decoder, so a session log decodes into exactly the events the live
run saw. Rules: ``docs/inputs.md``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from prism_ecu.sources.board_link import (
    DEFAULT_AXIS_MAP,
    AxisMap,
    BoardLinkDecoder,
    to_imu_event,
)
from prism_ecu.sources.board_messages import (
    Ack,
    BoardInfo,
    ImuSample,
    Poi,
    RtsLine,
    RtsLineFlags,
    Status,
)
from prism_ecu.sources.board_settings import BoardSettingsSync
from prism_ecu.sources.clock_sync import ClockSync, ClockSyncConfig
from prism_ecu.sources.events import BoardPoiEvent, Event, ImuEvent, RtsEvent
from prism_ecu.sources.rts_lines import RtsLineDecoder

LOG = logging.getLogger(__name__)
RTS_SILENCE_S = 2.0  # no RTS observation this long: lost lock / link down (5–20 Hz stream)
BOARD_SILENCE_S = 0.5  # no valid IMU sample this long: board link down (100 Hz stream)
MIN_IMU_STEP_S = 1e-6  # mapped IMU times are kept strictly increasing by at least this
RtsPath = Literal["auto", "link", "board"]
# Channel names, shared with the session log (docs/inputs.md)
RTS = "rts"  # bytes read from the RTS link
BOARD = "board"  # bytes read from the board link
BOARD_TX = "board.tx"  # bytes written to the board
DATA_CHANNELS = frozenset({RTS, BOARD, BOARD_TX})
EVENT_CHANNELS = frozenset({f"{c}.{e}" for c in (RTS, BOARD) for e in ("open", "lost")})


@dataclass(frozen=True)
class LogRecord:
    """One input record: host receive time, channel and the raw bytes (or an event's text)."""

    t_s: float
    channel: str
    data: bytes = b""
    text: str = ""


class LinkCounters(Protocol):
    """What the status needs from a link's counters."""

    @property
    def reconnects(self) -> int:
        """Times the link was opened again after a loss."""
        ...

    @property
    def last_error(self) -> str:
        """The last I/O error, empty if none."""
        ...


class Link(Protocol):
    """What the status needs from a link (a serial link in ``prism_ecu.drivers``)."""

    @property
    def is_open(self) -> bool:
        """True while connected."""
        ...

    @property
    def counters(self) -> LinkCounters:
        """Reconnects and the last error."""
        ...


@dataclass(frozen=True)
class InputConfig:
    """Decoding and link-loss rules shared by live runs, replay and export."""

    rts_silence_s: float = RTS_SILENCE_S
    board_silence_s: float = BOARD_SILENCE_S
    rts_path: RtsPath = "auto"  # auto: the board's MCU-stamped lines while they come
    rts_requires_imu: bool = True  # with a board: drop RTS while the IMU is silent
    axis_map: AxisMap = DEFAULT_AXIS_MAP
    clock_sync: ClockSyncConfig | None = None
    rts_decoder: dict[str, Any] = field(default_factory=dict)  # RtsLineDecoder keywords
    board_poi: bool = False  # emit the board's own POI messages ([attitude] source = "board")


@dataclass
class InputCounters:
    """What the decoding core did with the bytes, beyond the decoders' own counters."""

    imu_samples: int = 0  # valid samples returned as events
    imu_invalid: int = 0  # samples with a fault/saturation bit, dropped
    imu_time_clamped: int = 0  # mapped times moved forward to keep them increasing
    rts_link_observations: int = 0  # from the RTS link, returned
    rts_board_observations: int = 0  # forwarded by the board, returned
    rts_unused_path: int = 0  # decoded but dropped by the rts_path rule
    rts_dropped_no_imu: int = 0  # dropped while the IMU was silent
    rts_duplicates: int = 0  # a board line equal to the link line just used (auto failover)
    board_rts_lines_corrupt: int = 0  # RTS_LINE with UART_ERROR/OVERRUN: skipped
    partial_lines_dropped: int = 0  # RTS bytes of an unfinished line at a (re)connect
    board_infos: int = 0
    board_resets: int = 0  # boot_id changed: clock mapping restarted
    statuses: int = 0
    acks: int = 0
    board_pois: int = 0  # board POI messages returned as events
    board_pois_unmapped: int = 0  # … dropped: no clock mapping yet
    link_opens: dict[str, int] = field(default_factory=dict)
    link_losses: dict[str, int] = field(default_factory=dict)


class InputDecoder:
    """Raw chunks (channel, bytes, host time) → runtime events; no I/O, no clock of its own."""

    def __init__(self, config: InputConfig | None = None, *, expect_board: bool = True) -> None:
        self.config = config or InputConfig()
        self.expect_board = expect_board
        self.counters = InputCounters()
        self.rts_decoder = RtsLineDecoder(**self.config.rts_decoder)
        self.board_rts_decoder = RtsLineDecoder(**self.config.rts_decoder)
        self.board_decoder = BoardLinkDecoder()
        self.clock = ClockSync(self.config.clock_sync)
        self.board_info: BoardInfo | None = None
        self.board_status: Status | None = None
        self.last_imu_s = math.nan  # host time of the read that brought the last valid sample
        self.last_rts_s = math.nan  # host time of the read that brought the last RTS event
        self.last_board_rts_s = math.nan  # … of the last one forwarded by the board
        self._boot_id: int | None = None
        self._last_imu_t = -math.inf
        self._last_link_obs: tuple[float, float, float] | None = None
        # with the board's POI in use: the board's settings, whose ACKs gate its POIs
        self.board_settings: BoardSettingsSync | None = None

    # -- input --------------------------------------------------------------------------------

    def feed(self, channel: str, data: bytes, t_host_s: float) -> list[Event]:
        """Events completed by ``data`` read from ``channel`` (``rts`` or ``board``)."""
        if channel == RTS:
            return self._from_link(self.rts_decoder.feed(data, t_host_s), t_host_s)
        if channel == BOARD:
            return self._from_board(data, t_host_s)
        return []  # board.tx: what we sent, nothing to decode

    def link_event(self, channel: str, t_host_s: float) -> None:
        """``rts.open`` / ``board.open`` / ``*.lost``: drop half-received state at a connect."""
        link, _, what = channel.partition(".")
        book = self.counters.link_opens if what == "open" else self.counters.link_losses
        book[link] = book.get(link, 0) + 1
        if what != "open":
            return
        if link == RTS:
            self.rts_decoder = self._fresh(self.rts_decoder)
        elif link == BOARD:
            self.board_decoder.reset()
            self.board_rts_decoder = self._fresh(self.board_rts_decoder)

    def feed_record(self, record: LogRecord) -> list[Event]:
        """One session-log record (data or link event)."""
        if record.channel in EVENT_CHANNELS:
            self.link_event(record.channel, record.t_s)
            return []
        return self.feed(record.channel, record.data, record.t_s)

    # -- internals ----------------------------------------------------------------------------

    def _fresh(self, old: RtsLineDecoder) -> RtsLineDecoder:
        """A decoder without the pending partial line; counters and rejections carried on."""
        if old.pending_bytes:
            self.counters.partial_lines_dropped += 1
        new = RtsLineDecoder(**self.config.rts_decoder)
        new.counters, new.recent_rejections = old.counters, old.recent_rejections
        return new

    def _board_rts_fresh(self, t_host_s: float) -> bool:
        return t_host_s - self.last_board_rts_s <= self.config.rts_silence_s

    def _accept_rts(self, t_host_s: float) -> bool:
        """The rts_requires_imu rule: no RTS into the fusion while the attitude is stale."""
        if not (self.expect_board and self.config.rts_requires_imu):
            return True
        if t_host_s - self.last_imu_s <= self.config.board_silence_s:
            return True
        self.counters.rts_dropped_no_imu += 1
        return False

    def _from_link(self, events: list[RtsEvent], t_host_s: float) -> list[Event]:
        out: list[Event] = []
        path = self.config.rts_path
        for ev in events:
            if path == "board" or (path == "auto" and self._board_rts_fresh(t_host_s)):
                self.counters.rts_unused_path += 1
            elif self._accept_rts(t_host_s):
                self.counters.rts_link_observations += 1
                self.last_rts_s = t_host_s
                self._last_link_obs = (ev.D_m, ev.Hz_rad, ev.V_rad)
                out.append(ev)
        return out

    def _from_board(self, data: bytes, t_host_s: float) -> list[Event]:
        out: list[Event] = []
        for rec in self.board_decoder.feed(data, t_host_s):
            msg = rec.msg
            if isinstance(msg, ImuSample):
                ev = self._imu(msg, t_host_s)
                if ev is not None:
                    out.append(ev)
            elif isinstance(msg, RtsLine):
                out.extend(self._board_rts(msg, t_host_s))
            elif isinstance(msg, Status):
                self.counters.statuses += 1
                self.board_status = msg
                self._check_boot(msg.boot_id)
                self.clock.observe(msg.uptime_us, t_host_s)
            elif isinstance(msg, BoardInfo):
                self.counters.board_infos += 1
                self.board_info = msg
                self._check_boot(msg.boot_id)
                LOG.info("board: protocol %d.%d firmware %d.%d.%d build %08x uid %s, IMU "
                         "%.0f Hz", msg.protocol_major, msg.protocol_minor, msg.fw_major,
                         msg.fw_minor, msg.fw_patch, msg.fw_build, msg.board_uid.hex(),
                         msg.imu_rate_hz)
            elif isinstance(msg, Ack):
                self.counters.acks += 1
                if self.board_settings is not None:
                    self.board_settings.on_ack(msg)
            elif isinstance(msg, Poi) and self.config.board_poi:
                poi = self._board_poi(msg)
                if poi is not None:
                    out.append(poi)
        return out

    def _board_poi(self, msg: Poi) -> BoardPoiEvent | None:
        """The board's POI at its mapped MCU time; dropped while the board may still run on
        other settings than the host's (the stream is in order: a POI after the last ACK was
        computed with the acknowledged settings, docs/serial_protocol.md §3.9)."""
        sync = self.board_settings
        if sync is not None and not sync.in_force:
            sync.counters.pois_dropped += 1
            return None
        t = self.clock.to_host(msg.t_us)
        if not math.isfinite(t):
            self.counters.board_pois_unmapped += 1
            return None
        self.counters.board_pois += 1
        return BoardPoiEvent(t, msg)

    def _check_boot(self, boot_id: int) -> None:
        """A new boot_id: the MCU clock restarted, so the mapping restarts (drift kept)."""
        if self._boot_id is not None and boot_id != self._boot_id:
            self.counters.board_resets += 1
            self.clock.reset()
            if self.board_settings is not None:  # settings live in the board's RAM
                self.board_settings.restart()
            LOG.warning("board rebooted (boot_id %08x → %08x)", self._boot_id, boot_id)
        self._boot_id = boot_id

    def _imu(self, msg: ImuSample, t_host_s: float) -> ImuEvent | None:
        """Map the MCU time, keep times increasing, drop invalid samples."""
        self.clock.observe(msg.t_us, t_host_s)
        if not msg.valid:
            self.counters.imu_invalid += 1
            return None
        t = self.clock.to_host(msg.t_us)
        if t <= self._last_imu_t:
            t = self._last_imu_t + MIN_IMU_STEP_S
            self.counters.imu_time_clamped += 1
        self._last_imu_t = t
        self.last_imu_s = t_host_s
        self.counters.imu_samples += 1
        return to_imu_event(msg, t, self.config.axis_map)

    def _board_rts(self, msg: RtsLine, t_host_s: float) -> list[Event]:
        """A forwarded line, stamped with the mapped MCU time of its last byte."""
        if msg.flags & (RtsLineFlags.UART_ERROR | RtsLineFlags.OVERRUN):
            self.counters.board_rts_lines_corrupt += 1
            self.board_rts_decoder = self._fresh(self.board_rts_decoder)
            return []
        t_line = self.clock.to_host(msg.t_end_us)
        if not math.isfinite(t_line):
            t_line = t_host_s  # no IMU/STATUS yet to map with: host arrival
        data = msg.line
        if msg.flags & RtsLineFlags.IDLE_FLUSH and not data.endswith((b"\n", b"\r")):
            data += b"\r\n"  # the board gave up waiting for the terminator: line is complete
        out: list[Event] = []
        for ev in self.board_rts_decoder.feed(data, t_line):
            if self.config.rts_path == "link":
                self.counters.rts_unused_path += 1
            elif self._last_link_obs == (ev.D_m, ev.Hz_rad, ev.V_rad):
                self.counters.rts_duplicates += 1  # the link delivered this line already
                self.last_board_rts_s = t_host_s  # … but the board forwards: prefer it now
            elif self._accept_rts(t_host_s):
                self.counters.rts_board_observations += 1
                self.last_rts_s = self.last_board_rts_s = t_host_s
                out.append(ev)
        return out

    # -- status -------------------------------------------------------------------------------

    def status(self, now_s: float, links: Mapping[str, Link | None] | None = None
               ) -> InputStatus:
        """Link health and counters at host time ``now_s``."""
        cfg, c = self.config, self.counters
        links = links or {}
        rts_age = now_s - self.last_rts_s if math.isfinite(self.last_rts_s) else None
        imu_age = now_s - self.last_imu_s if math.isfinite(self.last_imu_s) else None
        cs = self.clock.status
        rejected = (self.rts_decoder.counters.lines_rejected
                    + self.board_rts_decoder.counters.lines_rejected)
        errors = [lk.counters.last_error for lk in links.values()
                  if lk is not None and lk.counters.last_error]
        rts_link, board_link = links.get(RTS), links.get(BOARD)
        bc = self.board_decoder.counters
        return InputStatus(
            rts_link_ok=rts_age is not None and rts_age <= cfg.rts_silence_s,
            board_link_ok=imu_age is not None and imu_age <= cfg.board_silence_s,
            rts_age_s=rts_age, imu_age_s=imu_age,
            rts_connected=rts_link is not None and rts_link.is_open,
            board_connected=board_link is not None and board_link.is_open,
            rts_observations=c.rts_link_observations + c.rts_board_observations,
            rts_lines_rejected=rejected, imu_samples=c.imu_samples, imu_invalid=c.imu_invalid,
            board_frame_errors=bc.errors, board_lost_frames=bc.lost_frames,
            rts_reconnects=0 if rts_link is None else rts_link.counters.reconnects,
            board_reconnects=0 if board_link is None else board_link.counters.reconnects,
            clock_synced=cs.synced, clock_drift_ppm=cs.drift_ppm,
            clock_uncertainty_us=cs.uncertainty_s * 1e6,
            last_error=errors[-1] if errors else "", board_fusion=self._board_fusion_text())

    def _board_fusion_text(self) -> str:
        """'' without the board's POI; else whether its settings are in force and why not."""
        sync = self.board_settings
        if sync is None:
            return ""
        if sync.in_force:
            return f"settings in force, POI {self.counters.board_pois}"
        return sync.error or "settings sent, waiting for the board's ACK (POI not used)"


@dataclass(frozen=True)
class InputStatus:
    """Link health for the status line and the broadcast quality (see docs/inputs.md)."""

    rts_link_ok: bool  # an RTS observation within rts_silence_s (lock held, link up)
    board_link_ok: bool  # a valid IMU sample within board_silence_s
    rts_age_s: float | None
    imu_age_s: float | None
    rts_connected: bool
    board_connected: bool
    rts_observations: int
    rts_lines_rejected: int
    imu_samples: int
    imu_invalid: int
    board_frame_errors: int
    board_lost_frames: int
    rts_reconnects: int
    board_reconnects: int
    clock_synced: bool
    clock_drift_ppm: float
    clock_uncertainty_us: float
    last_error: str
    board_fusion: str = ""  # with the board's POI in use: its settings' state, else ""

    def line(self) -> str:
        """One human-readable line."""
        def age(a: float | None) -> str:
            return "  -  " if a is None else f"{a:5.2f}"
        sync = (f"sync {self.clock_drift_ppm:+.1f} ppm ±{self.clock_uncertainty_us:.0f} µs"
                if self.clock_synced else "sync …")
        return (f"RTS {'ok  ' if self.rts_link_ok else 'LOST'} age {age(self.rts_age_s)} s "
                f"n {self.rts_observations} bad {self.rts_lines_rejected} "
                f"re {self.rts_reconnects} | board {'ok  ' if self.board_link_ok else 'LOST'} "
                f"age {age(self.imu_age_s)} s imu {self.imu_samples} err "
                f"{self.board_frame_errors} lost {self.board_lost_frames} re "
                f"{self.board_reconnects} | {sync}"
                + (f" | board fusion: {self.board_fusion}" if self.board_fusion else ""))
