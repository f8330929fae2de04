"""Smoke tests of the real kernel CAN stack on vcan0, across separate processes.

(a) python-can sends, ``candump -L`` (can-utils, another process) records, the log parses back.
(b) ``cansend`` (another process) sends, python-can receives.
(c) The kernel J1939 stack (AF_CAN/SOCK_DGRAM/CAN_J1939) sends a 20-byte message; a raw
    python-can listener sees the transport-protocol frames (TP.CM + TP.DT) and reassembles it.

Every receive has a timeout; nothing waits on a fixed sleep.
"""

from __future__ import annotations

import queue
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.vcan

RECV_TIMEOUT_S = 5.0

# J1939 constants from Python's socket module (Linux, Python >= 3.9). The fallbacks are the
# values of linux/can.h (CAN_J1939, SOL_CAN_BASE) and linux/can/j1939.h (J1939_NO_*).
CAN_J1939 = getattr(socket, "CAN_J1939", 7)
J1939_NO_ADDR = getattr(socket, "J1939_NO_ADDR", 0xFF)
J1939_NO_NAME = getattr(socket, "J1939_NO_NAME", 0)
J1939_NO_PGN = getattr(socket, "J1939_NO_PGN", 0x40000)

# SAE J1939-21 transport protocol.
PF_TP_CM = 0xEC  # PGN 0xEC00, connection management
PF_TP_DT = 0xEB  # PGN 0xEB00, data transfer
TP_CM_RTS, TP_CM_CTS, TP_CM_EOMA, TP_CM_BAM, TP_CM_ABORT = 0x10, 0x11, 0x13, 0x20, 0xFF

# An address-claim-like frame: priority 6, PGN 0xEE00 (Address Claimed), to global 0xFF, from 0x80.
ADDRESS_CLAIM_ID = 0x18EEFF80
NAME_BYTES = bytes([0x01, 0x00, 0x20, 0x05, 0x00, 0x81, 0x00, 0x80])


# --------------------------------------------------------------------------------------------
# helpers


class LineReader:
    """Lines of a subprocess's stdout, read by a thread so that every read can time out."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()
        assert proc.stdout is not None
        stream = proc.stdout

        def pump() -> None:
            for line in stream:
                self._lines.put(line.rstrip("\n"))
            self._lines.put(None)  # EOF

        self._thread = threading.Thread(target=pump, daemon=True)
        self._thread.start()

    def readline(self, timeout: float) -> str | None:
        """The next line; None on EOF. Raises queue.Empty after `timeout` seconds."""
        return self._lines.get(timeout=timeout)


@pytest.fixture
def bus(vcan_channel: str) -> Iterator[can.BusABC]:
    with can.Bus(interface="socketcan", channel=vcan_channel) as b:
        yield b


@pytest.fixture
def candump(can_utils: dict[str, str], vcan_channel: str) -> Iterator[tuple[LineReader, list[str]]]:
    """A running `candump -L vcan0`; yields its line reader and the list of lines read so far."""
    proc = subprocess.Popen(
        [can_utils["candump"], "-L", vcan_channel],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield LineReader(proc), []
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=RECV_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_until_candump_listens(bus: can.BusABC, reader: LineReader, seen: list[str]) -> None:
    """Handshake instead of a sleep: send a probe frame until candump prints one.

    candump has no "ready" signal; frames sent before its socket is bound are simply not seen.
    """
    probe = can.Message(arbitration_id=0x7E5, is_extended_id=False, data=b"probe")
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        bus.send(probe)
        try:
            while True:
                line = reader.readline(timeout=0.25)
                if line is None:
                    pytest.fail("candump exited before it printed anything")
                seen.append(line)
                if " 7E5#" in line:
                    return
        except queue.Empty:
            continue
    pytest.fail(f"candump printed no probe frame within 10 s (lines so far: {seen!r})")


def j1939_fields(arbitration_id: int) -> tuple[int, int, int, int]:
    """(priority, PF, PS, SA) of a 29-bit J1939 identifier."""
    return (
        (arbitration_id >> 26) & 0x7,
        (arbitration_id >> 16) & 0xFF,
        (arbitration_id >> 8) & 0xFF,
        arbitration_id & 0xFF,
    )


@dataclass
class TransportReassembler:
    """Minimal J1939-21 TP receiver, just enough to check what the kernel put on the bus."""

    source: int
    control: int | None = None  # TP_CM_BAM or TP_CM_RTS
    destination: int | None = None
    size: int = 0
    packets: int = 0
    pgn: int | None = None
    data: dict[int, bytes] = field(default_factory=dict)
    cm_controls: list[tuple[int, int, int]] = field(default_factory=list)  # (ctrl, SA, DA)

    def feed(self, msg: can.Message) -> None:
        if not msg.is_extended_id:
            return
        _, pf, ps, sa = j1939_fields(msg.arbitration_id)
        d = bytes(msg.data)
        if pf == PF_TP_CM:
            self.cm_controls.append((d[0], sa, ps))
            if d[0] == TP_CM_ABORT:
                pytest.fail(f"transport session aborted: {d.hex()}")
            if sa == self.source and d[0] in (TP_CM_BAM, TP_CM_RTS):
                self.control = d[0]
                self.destination = ps
                self.size = d[1] | d[2] << 8
                self.packets = d[3]
                self.pgn = d[5] | d[6] << 8 | d[7] << 16
        elif pf == PF_TP_DT and sa == self.source and self.control is not None:
            self.data[d[0]] = d[1:8]

    @property
    def complete(self) -> bool:
        return self.control is not None and all(i in self.data for i in range(1, self.packets + 1))

    def payload(self) -> bytes:
        return b"".join(self.data[i] for i in range(1, self.packets + 1))[: self.size]


def collect_transport(
    listener: can.BusABC, reassembler: TransportReassembler, until_eoma: bool = False
) -> list[can.Message]:
    frames: list[can.Message] = []
    deadline = time.monotonic() + 10.0
    while True:
        done = reassembler.complete and (
            not until_eoma or any(c[0] == TP_CM_EOMA for c in reassembler.cm_controls)
        )
        if done:
            return frames
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            pytest.fail(f"transport incomplete after 10 s: {reassembler!r}")
        msg = listener.recv(timeout=remaining)
        if msg is None:
            continue
        frames.append(msg)
        reassembler.feed(msg)


def j1939_socket(channel: str, address: int) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, CAN_J1939)
    s.settimeout(RECV_TIMEOUT_S)
    # Static addressing: (interface, NAME, PGN, address); no address claiming needed.
    s.bind((channel, J1939_NO_NAME, J1939_NO_PGN, address))
    return s


# --------------------------------------------------------------------------------------------
# (a) python-can -> candump


def test_candump_records_what_python_can_sends(bus, candump, tmp_path: Path) -> None:
    reader, lines = candump
    wait_until_candump_listens(bus, reader, lines)

    sent = [
        can.Message(arbitration_id=ADDRESS_CLAIM_ID, is_extended_id=True, data=NAME_BYTES),
        # EEC1-like: priority 3, PGN 0xF004 (PDU2), from engine 0x00.
        can.Message(arbitration_id=0x0CF00400, is_extended_id=True, data=bytes(range(8))),
        can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\xde\xad\xbe\xef"),
    ]
    for msg in sent:
        bus.send(msg)

    # candump prints 29-bit identifiers as 8 hex digits, 11-bit ones as 3.
    wanted = {
        f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}" for m in sent
    }
    deadline = time.monotonic() + 10.0
    while wanted - {line.split()[-1].split("#")[0] for line in lines}:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            pytest.fail(f"candump did not print all frames within 10 s: {lines!r}")
        try:
            line = reader.readline(timeout=remaining)
        except queue.Empty:
            continue
        if line is None:
            pytest.fail(f"candump exited early: {lines!r}")
        lines.append(line)

    # The log in candump's -L format must parse back (python-can's own reader) to what was sent.
    log = tmp_path / "candump.log"
    log.write_text("\n".join(lines) + "\n")
    parsed = [
        m
        for m in can.CanutilsLogReader(log)
        if not (m.arbitration_id == 0x7E5 and not m.is_extended_id)
    ]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in parsed] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent
    ]
    assert all(m.channel == "vcan0" for m in parsed)
    claim_line = next(line for line in lines if "18EEFF80#" in line)
    assert claim_line.split()[-1] == "18EEFF80#" + NAME_BYTES.hex().upper()


# --------------------------------------------------------------------------------------------
# (b) cansend -> python-can


@pytest.mark.parametrize(
    ("frame", "arbitration_id", "extended", "data"),
    [
        ("18EEFF80#" + NAME_BYTES.hex().upper(), ADDRESS_CLAIM_ID, True, NAME_BYTES),
        ("7DF#0201050000000000", 0x7DF, False, bytes.fromhex("0201050000000000")),
        ("1FFFFFFF#", 0x1FFFFFFF, True, b""),
    ],
    ids=["address-claim-29bit", "obd-11bit", "max-id-empty"],
)
def test_python_can_receives_what_cansend_sends(
    can_utils, vcan_channel, frame, arbitration_id, extended, data
) -> None:
    # The bus is bound before cansend starts, so no frame can be missed: no handshake needed.
    with can.Bus(
        interface="socketcan",
        channel=vcan_channel,
        can_filters=[{"can_id": arbitration_id, "can_mask": 0x1FFFFFFF, "extended": extended}],
    ) as listener:
        done = subprocess.run(
            [can_utils["cansend"], vcan_channel, frame],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert done.returncode == 0, done.stderr
        msg = listener.recv(timeout=RECV_TIMEOUT_S)
    assert msg is not None, f"no frame within {RECV_TIMEOUT_S} s after `cansend {frame}`"
    assert msg.arbitration_id == arbitration_id
    assert msg.is_extended_id is extended
    assert bytes(msg.data) == data
    assert msg.channel == vcan_channel


# --------------------------------------------------------------------------------------------
# (c) kernel J1939 stack -> raw python-can listener

PAYLOAD = bytes(range(0x30, 0x30 + 20))  # 20 bytes: 3 TP.DT packets of 7 bytes
PGN_PROPRIETARY_A = 0xEF00  # PDU1: the destination address goes into the identifier


def test_j1939_broadcast_uses_bam(vcan_channel) -> None:
    with (
        can.Bus(interface="socketcan", channel=vcan_channel) as listener,
        j1939_socket(vcan_channel, 0x80) as tx,
    ):
        tx.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)  # required for DA 0xFF
        tx.sendto(PAYLOAD, (vcan_channel, J1939_NO_NAME, PGN_PROPRIETARY_A, J1939_NO_ADDR))
        tp = TransportReassembler(source=0x80)
        frames = collect_transport(listener, tp)

    assert tp.control == TP_CM_BAM
    assert tp.destination == 0xFF
    assert (tp.size, tp.packets, tp.pgn) == (20, 3, PGN_PROPRIETARY_A)
    assert tp.payload() == PAYLOAD
    cm = [f for f in frames if j1939_fields(f.arbitration_id)[1] == PF_TP_CM]
    dt = [f for f in frames if j1939_fields(f.arbitration_id)[1] == PF_TP_DT]
    assert all(f.is_extended_id and f.dlc == 8 for f in cm + dt)
    assert [f.arbitration_id & 0x3FFFF00 for f in cm] == [0x0ECFF00]  # PGN 0xEC00 to global
    assert {f.arbitration_id & 0x3FFFF00 for f in dt} == {0x0EBFF00}  # PGN 0xEB00 to global
    assert [f.data[0] for f in dt] == [1, 2, 3]


def test_j1939_to_destination_uses_rts_cts(vcan_channel) -> None:
    # A second kernel J1939 endpoint at 0x90 answers the RTS with CTS and EndOfMsgAck, so the
    # session runs to completion; the raw listener watches the whole conversation.
    with (
        can.Bus(interface="socketcan", channel=vcan_channel) as listener,
        j1939_socket(vcan_channel, 0x90) as rx,
        j1939_socket(vcan_channel, 0x80) as tx,
    ):
        tx.sendto(PAYLOAD, (vcan_channel, J1939_NO_NAME, PGN_PROPRIETARY_A, 0x90))
        tp = TransportReassembler(source=0x80)
        collect_transport(listener, tp, until_eoma=True)
        # (interface, NAME, PGN, address); CPython leaves the interface name '' here (its
        # SIOCGIFNAME lookup on a J1939 socket fails), so it is not checked.
        data, (_ifname, _name, pgn, src) = rx.recvfrom(4096)

    assert tp.control == TP_CM_RTS
    assert tp.destination == 0x90
    assert (tp.size, tp.packets, tp.pgn) == (20, 3, PGN_PROPRIETARY_A)
    assert tp.payload() == PAYLOAD
    controls = tp.cm_controls
    assert controls[0] == (TP_CM_RTS, 0x80, 0x90)
    assert (TP_CM_CTS, 0x90, 0x80) in controls
    assert controls[-1] == (TP_CM_EOMA, 0x90, 0x80)
    # ...and the kernel's own reassembly on the receiving socket agrees.
    assert (data, pgn, src) == (PAYLOAD, PGN_PROPRIETARY_A, 0x80)
