"""Single-frame PGN codec: encodes and decodes through cantools from the project DBC.

``dbc/prism_ecu.dbc`` is the single source of the single-frame layouts; the package ships a
byte-identical copy (``prism_ecu/nmea2000/prism_ecu.dbc``, checked by a test) so an installed
wheel finds it. Frame ids in the DBC carry the placeholder source address 0xFE. cantools
matches only on the (masked) frame id, so this module maps frames to messages by PGN itself:
any source, priority and destination decode.

Value conventions: ``None`` or a missing signal → the DBC's ``GenSigStartValue`` (the NA
sentinel for data fields, 0 for the NAME spare bit); decoded sentinels and any raw value
outside the DBC's ``[min|max]`` come back as ``None``. Unused bits are sent as 1s.
Facts and their public sources: docs/pgns.md.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import cantools

from prism_ecu.isobus.frame import GLOBAL_ADDRESS, CanFrame, J1939Id
from prism_ecu.isobus.pgns import SINGLE_FRAME_BYTES

if TYPE_CHECKING:
    from cantools.database.can import Database, Message, Signal

DBC_NAME = "prism_ecu.dbc"
# The repository copy (the one `cantools decode` users point at); None in an installed wheel.
_REPO_DBC = Path(__file__).resolve().parents[3] / "dbc" / DBC_NAME
REPO_DBC_PATH: Path | None = _REPO_DBC if _REPO_DBC.is_file() else None
# `cantools decode -m` mask that ignores priority and source address (bits 28..26, 7..0).
PGN_FRAME_ID_MASK = 0x03FF_FF00
UNUSED_BITS = 0xFF  # reserved bits and bytes are 1s

SignalValue = float | int | str | None
# A message packed by hand: (message, its signal names, unused bits, (signal, LSB, mask)s).
_Packer = tuple["Message", frozenset[str], int, tuple[tuple["Signal", int, int], ...]]


class DbcCodecError(ValueError):
    """A PGN, signal or value the DBC does not describe or cannot carry."""


def package_dbc_text() -> str:
    """The DBC shipped inside the package (identical to ``dbc/prism_ecu.dbc``)."""
    return resources.files(__package__).joinpath(DBC_NAME).read_text(encoding="utf-8")


@functools.cache
def database() -> Database:
    """Load the DBC once (strict: overlapping signals are an error)."""
    db = cantools.database.load_string(package_dbc_text(), database_format="dbc", strict=True)
    if not isinstance(db, cantools.database.can.Database):
        raise DbcCodecError(f"{DBC_NAME} is not a CAN database")
    for message in db.messages:
        message.unused_bit_pattern = UNUSED_BITS
    return db


@functools.cache
def _by_pgn() -> dict[int, Message]:
    table: dict[int, Message] = {}
    for message in database().messages:
        pgn = J1939Id.from_can_id(message.frame_id).pgn
        if pgn in table:
            raise DbcCodecError(f"PGN {pgn} appears twice in {DBC_NAME}")
        table[pgn] = message
    return table


def pgns() -> frozenset[int]:
    """Every single-frame PGN the DBC describes: the ones one CAN frame decodes."""
    return frozenset(pgn for pgn, m in _by_pgn().items() if m.length <= SINGLE_FRAME_BYTES)


def payload_pgns() -> frozenset[int]:
    """Every PGN the DBC describes, with the fast-packet ones (129542) whose message is the
    reassembled payload: :func:`decode_payload` decodes them after reassembly."""
    return frozenset(_by_pgn())


def message_for_pgn(pgn: int) -> Message:
    """The cantools message of ``pgn``; ``DbcCodecError`` if the DBC has none."""
    try:
        return _by_pgn()[pgn]
    except KeyError:
        raise DbcCodecError(f"PGN {pgn} (0x{pgn:05X}) is not in {DBC_NAME}") from None


def default_priority(pgn: int) -> int:
    """The priority in the DBC frame id (docs/pgns.md defaults)."""
    return J1939Id.from_can_id(message_for_pgn(pgn).frame_id).priority


def cycle_time_ms(pgn: int) -> int | None:
    """The DBC's ``GenMsgCycleTime`` (default transmit interval), ``None`` if on request."""
    return message_for_pgn(pgn).cycle_time


@functools.cache
def _raw_limits(signal: Signal) -> tuple[int, int]:
    """Raw range a value may take: the DBC's ``[min|max]`` within the field's bits (once per
    signal: the DBC is loaded once and never changes)."""
    conv = signal.conversion
    low = signal.minimum if signal.minimum is not None else None
    high = signal.maximum if signal.maximum is not None else None
    raw_low = -(1 << (signal.length - 1)) if signal.is_signed else 0
    raw_high = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    if low is not None:
        raw_low = max(raw_low, int(conv.numeric_scaled_to_raw(low)))
    if high is not None:
        raw_high = min(raw_high, int(conv.numeric_scaled_to_raw(high)))
    return raw_low, raw_high


def _to_raw(pgn: int, signal: Signal, value: SignalValue) -> int:
    if value is None:
        if signal.raw_initial is None:
            raise DbcCodecError(f"PGN {pgn} signal {signal.name!r} has no default; give a value")
        return int(signal.raw_initial)
    if isinstance(value, str):
        try:
            return int(signal.conversion.choice_to_number(value))
        except (KeyError, TypeError):
            raise DbcCodecError(f"PGN {pgn} signal {signal.name!r}: no choice {value!r}") from None
    if not math.isfinite(value):
        raise DbcCodecError(f"PGN {pgn} signal {signal.name!r}: {value!r} is not finite")
    raw = int(signal.conversion.numeric_scaled_to_raw(value))
    low, high = _raw_limits(signal)
    if not low <= raw <= high:
        raise DbcCodecError(
            f"PGN {pgn} signal {signal.name!r}: {value!r} {signal.unit or ''} is outside "
            f"[{signal.minimum}, {signal.maximum}]"
        )
    return raw


@functools.cache
def _packer(pgn: int) -> _Packer | None:
    """How to pack ``pgn`` without cantools' per-call work: the message, its signal names,
    the unused bits (1s) and per signal (signal, LSB position, mask), for messages whose
    signals are all little-endian and unmultiplexed (every one in the DBC); None otherwise."""
    message = message_for_pgn(pgn)
    if message.is_multiplexed() or any(sig.byte_order != "little_endian"
                                       for sig in message.signals):
        return None
    used = 0
    fields = []
    for sig in message.signals:
        mask = (1 << sig.length) - 1
        used |= mask << sig.start
        fields.append((sig, sig.start, mask))
    unused = ((1 << (8 * message.length)) - 1) & ~used
    return message, frozenset(sig.name for sig in message.signals), unused, tuple(fields)


def encode_payload(pgn: int, values: Mapping[str, SignalValue]) -> bytes:
    """Payload bytes of ``pgn`` from physical ``values`` (see the module docstring).

    Values become raw integers through the DBC's own conversions and limits; the bits are
    packed here (little-endian Intel layout, unused bits 1, as cantools' ``encode`` with
    ``padding=True``), which costs a fraction of cantools' generic encoder on the ECU's hot
    path (tests/nmea2000/test_dbc_packer.py checks the bytes against cantools)."""
    packer = _packer(pgn)
    if packer is None:
        return _encode_cantools(pgn, values)
    message, known, word, fields = packer
    if not known.issuperset(values):
        unknown = set(values) - known
        raise DbcCodecError(f"PGN {pgn} ({message.name}) has no signal(s) {sorted(unknown)}")
    for sig, start, mask in fields:
        word |= (_to_raw(pgn, sig, values.get(sig.name)) & mask) << start
    return word.to_bytes(message.length, "little")


def _encode_cantools(pgn: int, values: Mapping[str, SignalValue]) -> bytes:
    """:func:`encode_payload` through cantools' generic encoder (the reference)."""
    message = message_for_pgn(pgn)
    known = {s.name for s in message.signals}
    unknown = set(values) - known
    if unknown:
        raise DbcCodecError(f"PGN {pgn} ({message.name}) has no signal(s) {sorted(unknown)}")
    raw = {s.name: _to_raw(pgn, s, values.get(s.name)) for s in message.signals}
    return message.encode(raw, scaling=False, padding=True, strict=False)


def encode(
    pgn: int,
    values: Mapping[str, SignalValue],
    source: int,
    priority: int | None = None,
    destination: int = GLOBAL_ADDRESS,
) -> CanFrame:
    """One CAN frame of ``pgn`` from ``source``; priority defaults to the DBC's.

    ``destination`` applies to PDU1 PGNs (59904, 59392, 60928) only; PDU2 PGNs are broadcast.
    """
    prio = default_priority(pgn) if priority is None else priority
    can_id = J1939Id(prio, pgn, source, destination).to_can_id()
    return CanFrame(can_id, encode_payload(pgn, values))


def decode_payload(
    pgn: int, data: bytes, *, decode_choices: bool = False
) -> dict[str, SignalValue]:
    """Physical values of a ``pgn`` payload; sentinels and out-of-range raws → ``None``."""
    message = message_for_pgn(pgn)
    if len(data) < message.length:
        raise DbcCodecError(f"PGN {pgn} needs {message.length} bytes, got {len(data)}")
    raw = message.decode(bytes(data[: message.length]), scaling=False, decode_choices=False)
    if not isinstance(raw, Mapping):  # a multiplexed/container message: none in the DBC
        raise DbcCodecError(f"PGN {pgn}: not a plain message")
    out: dict[str, SignalValue] = {}
    for signal in message.signals:
        value = int(_scalar(raw[signal.name]))  # scaling=False: the raw value
        low, high = _raw_limits(signal)
        choices: Mapping[int, object] = signal.conversion.choices or {}
        if decode_choices and value in choices:
            out[signal.name] = str(choices[value])
        elif not low <= value <= high:
            out[signal.name] = None
        else:
            out[signal.name] = _scalar(signal.conversion.raw_to_scaled(value,
                                                                        decode_choices=False))
    return out


def _scalar(value: object) -> float | int:
    """A scaled signal value (cantools types it as possibly a named choice; without choice
    decoding it is always a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DbcCodecError(f"unexpected decoded value {value!r}")
    return value


def decode(frame: CanFrame, *, decode_choices: bool = False) -> tuple[int, dict[str, SignalValue]]:
    """``(pgn, values)`` of a frame from any source, priority or destination (matched by PGN)."""
    pgn = J1939Id.from_can_id(frame.can_id).pgn
    return pgn, decode_payload(pgn, frame.data, decode_choices=decode_choices)
