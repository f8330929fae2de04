"""The samples a source hands the runtime, on the source (IMU/board) clock in seconds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from prism_ecu.sources.board_messages import FusionCommand, Poi


@dataclass(frozen=True)
class ImuEvent:
    """One IMU sample: body-frame rates (rad/s) and specific force (m/s²) at ``t_s``."""

    t_s: float
    gyro_rad_s: NDArray[np.float64]
    accel_m_s2: NDArray[np.float64]


@dataclass(frozen=True)
class RtsEvent:
    """One RTS observation; ``t_epoch_s`` NaN when only the arrival time is known."""

    t_epoch_s: float
    t_arrival_s: float
    D_m: float
    Hz_rad: float
    V_rad: float


@dataclass(frozen=True)
class BoardPoiEvent:
    """The board's own fusion result (board link message POI): ``t_s`` is its ``t_us`` mapped
    to the source clock like an IMU sample's; position, σ, attitude and quality as sent."""

    t_s: float
    poi: Poi


Event = ImuEvent | RtsEvent | BoardPoiEvent


class Source(Protocol):
    """Anything that yields samples as the runtime's clock advances."""

    def poll(self, now_s: float) -> list[Event]:
        """Samples that have arrived by ``now_s`` (runtime clock), in arrival order."""
        ...

    def source_time(self, now_s: float) -> float:
        """The source clock's reading at runtime time ``now_s``."""
        ...

    @property
    def finished(self) -> bool:
        """True when no more samples will come."""
        ...


class StatusLine(Protocol):
    """A status that prints as one line."""

    def line(self) -> str:
        """One human-readable line."""
        ...


class LinkStatus(StatusLine, Protocol):
    """The health of a source's input links: one line, and whether the IMU (board) link is
    delivering (no attitude is used while it is not)."""

    board_link_ok: bool


@runtime_checkable
class PrestampedSource(Protocol):
    """A source whose samples carry their own times (a simulator, a replay): it need not be
    read promptly. Sources without it stamp samples when read and are polled often."""

    needs_fast_poll: bool


@runtime_checkable
class ReportsLinkStatus(Protocol):
    """A source with input links (live or replayed) that reports their health."""

    def status(self, now_s: float) -> LinkStatus:
        """Link health and counters at runtime time ``now_s``."""
        ...


@runtime_checkable
class ConfiguresBoard(Protocol):
    """A source that can keep the board fusion's settings in force (live board link)."""

    def configure_board(self, commands: list[FusionCommand]) -> None:
        """Send these settings commands until the board ACKs them."""
        ...
