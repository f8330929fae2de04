"""The ECU as a separate process on a real vcan0, against peers nobody here wrote.

One ``prism-ecu run --sim tractor`` process (real time, ``--duration`` bounded, ``--quiet``) is
shared by every test of this module: starting it costs about a minute in the QEMU guest, most of
it imports and the simulation. ``candump -L vcan0`` (can-utils) records the bus from before the
ECU starts to the end; the tests read that log (a reader thread parses it line by line with
``prism_ecu.io.candump.parse_lines``), so what they check is what went over the kernel's vcan0.
The tests run in file order and each one works out the ECU's *current* address from the log, so
that a test that moves the ECU (section E) does not silently change what a later test checks:

  A  traffic: only address claiming before the claim; the broadcast PGNs from the claimed
     address, their rates over 20 s, decoded by the project's decoders and by ``cantools decode``
  B  robustness: malformed and foreign frames (``cansend``, ``canplayer``); TP sequence checks
  C  the kernel J1939 stack (AF_CAN/SOCK_DGRAM/CAN_J1939) as a peer: requests, TP both ways
  D  a can-j1939 (PyPI) ECU in another process: contention with a higher NAME, request for claim
  E  address changes: commanded address (kernel BAM), ``j1939acd`` with a higher / lower NAME,
     and the ISO 11783-5 timing of every claim seen in the log

Every wait has a deadline; "nothing happened" checks end with a barrier (a request for address
claim that the ECU answers after it has handled everything sent before it), not with a sleep.
Subprocesses are stopped in fixture finalizers, also when a test fails. Figures measured in the
run (rates, latencies) are printed at the end (``vcan_measured``, see conftest.py).
"""

from __future__ import annotations

import itertools
import json
import os
import queue
import random
import re
import signal
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest
from guest_speed import SPEED

from prism_ecu import __version__
from prism_ecu.io.candump import parse_lines
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.nmea2000 import dbc
from prism_ecu.nmea2000.j1939_ident import decode_64965, decode_65242
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029

pytestmark = pytest.mark.vcan

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
DBC_FILE = REPO / "dbc" / "prism_ecu.dbc"
PEER_SCRIPT = HERE / "peer_can_j1939.py"

# --- the ECU under test (defaults of `prism-ecu run`, see docs/pgns.md) ---------------------
ECU_NAME = IsoName.gnss_nmea2000(identity_number=1, manufacturer_code=0)
ECU_NAME_BYTES = ECU_NAME.to_bytes()
PREFERRED_ADDRESS = 128
ADDRESS_RANGE = range(128, 236)  # 128..235, industry group 2
SIM = "tractor"
# One pass of 60 s instead of the default four in 160 s: the tier checks CAN behaviour, and its
# tests run mostly in the still hold after the scenario anyway; simulating costs the guest
# ≈ 20× the host's time, and four passes cost ≈ 4× one (the host takes 0.4 s for this one).
SIM_PARAMS = ("--param", "duration_s=60", "--param", "passes=1")
# The ECU process is light enough for an emulated CPU: the paper's ACF (the tier tests CAN
# behaviour; tests/fusion and the benchmarks judge the estimators), no in-process bus monitor
# (run --quiet without --bus-log), and a simulated source that never runs out (after the
# scenario the tractor stands still and its data keeps coming: SimulatedSource hold).
ESTIMATOR = "acf"
ECU_DURATION_S = 1200  # the ECU ends by itself after this, whatever happens to the test run

# --- deadlines: what the protocol allows + the ECU's work at host speed × measured slowdown
# (guest_speed.py; SPEED.line() is printed in the tier's header and summary)
# Popen → claim: imports and simulating 60 s of tractor data, ≈ 1.5 s on the host, plus the
# 250 ms of the claim procedure; 9p file access in the guest costs more than the CPU, so the
# host figure is taken as 5 s.
ECU_START_TIMEOUT_S = SPEED.allow(0.25 + 0.25, 5.0)
# claim → first 129025: the bias calibration needs 1000 IMU samples (10 s at 100 Hz of real
# time, at any CPU speed) after the scenario's idle start; the ACF is valid right after it.
FIRST_POSITION_TIMEOUT_S = SPEED.allow(20.0, 1.0)
# Any single answer of the ECU: J1939-21 gives a responder Tr = 200 ms (a TP receiver's CTS,
# a NACK, a claim; a new claim after a lost address adds the 0–153 ms ISO 11783-5 delay and
# 250 ms); the ECU's work for it, a backlog of IMU samples included, ≈ 0.1 s on the host.
RECV_TIMEOUT_S = SPEED.allow(0.2 + 0.153 + 0.25, 0.1)
# A barrier (request for address claim, repeated every second until answered).
BARRIER_TIMEOUT_S = SPEED.allow(0.2, 0.5) + 5.0
# A BAM the ECU sends: ≤ 200 ms between packets (J1939-21), ≤ 6 packets for 65242/64965.
BAM_TIMEOUT_S = SPEED.allow(0.2 + 6 * 0.2, 0.1)
# Peer processes (Python with can-j1939; can-utils' j1939acd): start-up and their own
# protocol steps (the peer settles 1 s and listens 1.5 s; j1939acd requests, waits 250 ms).
PEER_START_TIMEOUT_S = SPEED.allow(0.0, 10.0)
PEER_REPORT_TIMEOUT_S = SPEED.allow(1.0 + 1.5 + 1.25, 2.0)
J1939ACD_CLAIM_TIMEOUT_S = SPEED.allow(0.25 + 0.25 + 1.25, 0.5)
# --- peers ----------------------------------------------------------------------------------
KERNEL_SA = 0x30  # kernel J1939 sockets, static address (no claim), outside the ECU's range
INJECT_SA = 0x31  # the "foreign node" of the cansend injection
TP_TEST_SA = 0x32  # python-can sender of the TP sequence tests
COMMANDED_SA = 0xA0
J1939ACD_ALT_SA = 0xC8
LOWER_NAME = ECU_NAME.to_int() - 1  # identity number 0: wins against the ECU
HIGHER_NAME = ECU_NAME.to_int() + 1  # identity number 2: loses
PEER_NAME = ECU_NAME.to_int() + 3  # the can-j1939 peer, identity number 4: loses

# --- PGNs -----------------------------------------------------------------------------------
PGN_REQUEST, PGN_ACK, PGN_CLAIM, PGN_COMMANDED = 59904, 59392, 60928, 65240
PGN_TP_CM, PGN_TP_DT = 60416, 60160
PGN_SOFTWARE_ID, PGN_ECU_ID = 65242, 64965
PGN_PROPRIETARY_A = 0xEF00
TP_RTS, TP_CTS, TP_EOMA, TP_BAM, TP_ABORT = 0x10, 0x11, 0x13, 0x20, 0xFF
FAST_PACKET_PGNS = {129029, 129044, 129542}  # the fast-packet PGNs the ECU broadcasts
EXPECTED_RATES_HZ = {  # the [output] defaults (README, docs/pgns.md)
    129025: 10.0, 129026: 10.0, 127250: 10.0, 65267: 5.0, 65256: 5.0,
    129029: 1.0, 126992: 1.0, 127257: 1.0, 129044: 0.2, 129542: 1.0,
}  # fmt: skip
HEARTBEAT_PGN, HEARTBEAT_PERIOD_S = 126993, 60.0

# --- measurement --------------------------------------------------------------------------
RATE_WINDOW_S = 20.0
# A late loop only loses messages (the scheduler skips the ticks it missed), it never adds any,
# so "never more than scheduled" (at most 5 % over, ±1 message for the window edges) is judged
# on any machine. The lower bounds (at most 20 % under, median interval within ±10 % of the
# period) and the upper bounds on delays are real-time figures: judged only where the guest
# proves fast enough (the ECU needed at most half a vCPU, GuestSpeed.judges_real_time); else
# the figures are printed, with the reason.
INTERVAL_TOLERANCE = 0.10
RATE_TOLERANCE_BELOW, RATE_TOLERANCE_ABOVE = 0.20, 0.05
BROADCAST_TOLERANCE_BELOW = 0.35  # after the injection burst: "still broadcasting"
MIN_FRESH_FRACTION = 0.8  # of the 129029 in the window: RTK; the rest honest "no fix"
STALE_TIMEOUT_S = 0.5  # the default [output] stale_timeout_s
# After the injection burst (535 frames in ≈ 0.6 s): the ECU's work is ≈ 0.1 ms per frame on
# the host, the barrier is a request for address claim (Tr = 200 ms); the backlog drains
# through the ECU's CPU headroom (its CPU use measured over the rate window).
BURST_HOST_WORK_S = 535 * 1e-4 + 0.05


def burst_recovery_s(ecu_cpu_fraction: float | None) -> float:
    return SPEED.allow(0.2, BURST_HOST_WORK_S, ecu_cpu_fraction) + 5.0
CLAIM_WAIT_S = 0.250  # ISO 11783-5
LOSS_REACTION_S = 0.150  # how soon after losing its address the ECU must have gone quiet there
J1939_PGN_MAX = 0x3FFFF
CAN_J1939 = getattr(socket, "CAN_J1939", 7)
SOL_CAN_J1939 = getattr(socket, "SOL_CAN_BASE", 100) + CAN_J1939
J1939_NO_ADDR = getattr(socket, "J1939_NO_ADDR", 0xFF)
J1939_NO_NAME = getattr(socket, "J1939_NO_NAME", 0)
J1939_NO_PGN = getattr(socket, "J1939_NO_PGN", 0x40000)
SO_J1939_FILTER = getattr(socket, "SO_J1939_FILTER", 1)
SCM_J1939_DEST_ADDR = getattr(socket, "SCM_J1939_DEST_ADDR", 1)


# ============================================================================================
# the bus log


@dataclass(frozen=True)
class Frame:
    """One frame as candump printed it; J1939 fields for 29-bit ids (else -1)."""

    t: float
    can_id: int
    extended: bool
    data: bytes
    line: str
    pgn: int = -1
    sa: int = -1
    da: int = -1

    @classmethod
    def parse(cls, line: str) -> Frame | None:
        try:
            logged = next(parse_lines([line]), None)
        except ValueError:  # remote and CAN FD frames: candump prints them, parse_lines cannot
            return None
        if logged is None:
            return None
        if not logged.is_extended:
            return cls(logged.timestamp_s, logged.can_id, False, logged.data, line)
        j = J1939Id.from_can_id(logged.can_id)
        return cls(logged.timestamp_s, logged.can_id, True, logged.data, line, j.pgn, j.source,
                   j.destination)

    def __str__(self) -> str:
        return self.line


def is_claim(f: Frame, name: int | bytes | None = None, sa: int | None = None) -> bool:
    if f.pgn != PGN_CLAIM or len(f.data) != 8:
        return False
    if name is not None:
        want = name if isinstance(name, bytes) else name.to_bytes(8, "little")
        if f.data != want:
            return False
    return sa is None or f.sa == sa


def is_ours(f: Frame) -> bool:
    return is_claim(f, ECU_NAME_BYTES)


def tp_cm(f: Frame, control: int, pgn: int | None = None) -> bool:
    if f.pgn != PGN_TP_CM or len(f.data) != 8 or f.data[0] != control:
        return False
    return pgn is None or int.from_bytes(f.data[5:8], "little") == pgn


class BusLog:
    """``candump -L`` on the channel, read by a thread: every wait has a deadline."""

    def __init__(self, candump: str, channel: str) -> None:
        self.proc = subprocess.Popen(
            [candump, "-L", channel], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: list[str] = []
        self.frames: list[Frame] = []
        self._cond = threading.Condition()
        self._eof = False
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.rstrip("\n")
            frame = Frame.parse(line)
            with self._cond:
                self.lines.append(line)
                if frame is not None:
                    self.frames.append(frame)
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    def mark(self) -> int:
        """Index of the next frame: pass it as ``since`` to look only at what comes later."""
        with self._cond:
            return len(self.frames)

    def snapshot(self, since: int = 0) -> list[Frame]:
        with self._cond:
            return self.frames[since:]

    def wait_for(self, pred: Callable[[Frame], bool], timeout_s: float,
                 since: int = 0) -> Frame | None:
        """The first frame from index ``since`` on that satisfies ``pred``; None on timeout."""
        deadline = time.monotonic() + timeout_s
        i = since
        with self._cond:
            while True:
                while i < len(self.frames):
                    frame = self.frames[i]
                    i += 1
                    if pred(frame):
                        return frame
                remaining = deadline - time.monotonic()
                if self._eof or remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def expect(self, pred: Callable[[Frame], bool], what: str, since: int,
               timeout_s: float = RECV_TIMEOUT_S) -> Frame:
        frame = self.wait_for(pred, timeout_s, since)
        if frame is None:
            tail = "\n  ".join(f.line for f in self.snapshot(since)[-25:])
            pytest.fail(f"no {what} on the bus within {timeout_s:.1f} s; last frames:\n  {tail}")
        return frame

    def wait_until(self, t: float, timeout_s: float) -> None:
        """Until the log holds a frame stamped ``t`` or later (the ECU talks ≥ 40 frames/s)."""
        self.expect(lambda f: f.t >= t, f"frame stamped after {t:.3f}", 0, timeout_s)

    def close(self) -> None:
        stop(self.proc)


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> None:
    """End a subprocess we started: ``sig``, then SIGKILL if it does not go."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_until_candump_listens(log: BusLog, channel: str) -> None:
    """Handshake instead of a sleep: send 11-bit probes until candump prints one."""
    probe = can.Message(arbitration_id=0x7E5, is_extended_id=False, data=b"probe")
    with can.Bus(interface="socketcan", channel=channel) as bus:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            mark = log.mark()
            bus.send(probe)
            if log.wait_for(lambda f: f.can_id == 0x7E5 and not f.extended, 0.5, mark):
                return
    pytest.fail("candump printed no probe frame within 20 s")


class LineReader:
    """Lines of a subprocess's stdout, read by a thread so that every read can time out."""

    def __init__(self, stream) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()

        def pump() -> None:
            for line in stream:
                self._lines.put(line.rstrip("\n"))
            self._lines.put(None)

        threading.Thread(target=pump, daemon=True).start()

    def readline(self, timeout_s: float) -> str | None:
        """The next line, None at EOF; ``queue.Empty`` after the timeout."""
        return self._lines.get(timeout=timeout_s)


# ============================================================================================
# the ECU process and its module-wide fixtures


@dataclass
class Ecu:
    proc: subprocess.Popen
    log: BusLog
    output: Path
    started: float  # time.time() just before Popen
    claim: Frame | None = None
    first_position: Frame | None = None
    cpu_mark: tuple[float, float] | None = None  # (time.time(), ECU CPU seconds)
    rate_window_lines: list[str] = field(default_factory=list)
    rate_window_counts: dict[int, int] = field(default_factory=dict)

    cpu_fraction: float | None = None  # ECU CPU use over the rate window (of one vCPU)

    def check(self) -> None:
        """Fail the test if the ECU died (its simulated source never runs out)."""
        if self.proc.poll() is not None:
            pytest.fail(f"prism-ecu exited with {self.proc.returncode}:\n{self.tail()}")

    def cpu_seconds(self) -> float | None:
        """User + system CPU time of the ECU process so far (Linux /proc)."""
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def tail(self) -> str:
        return "\n".join(self.output.read_text(errors="replace").splitlines()[-30:])

    def address(self) -> int:
        """The SA of the ECU's latest claim (the address it holds or is claiming)."""
        claims = [f for f in self.log.snapshot() if is_ours(f) and f.sa != 254]
        assert claims, "the ECU has not claimed an address"
        return claims[-1].sa

    def barrier(self, channel: str, address: int, can_utils,
                timeout_s: float = BARRIER_TIMEOUT_S) -> Frame:
        """A request for address claim to the ECU, and its answer: everything sent before
        has been handled by then (the ECU processes received frames in order). Repeated every
        second: after a burst the ECU's socket may still be full and drop it."""
        mark = self.log.mark()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            cansend(can_utils, channel, f"18EA{address:02X}{INJECT_SA:02X}#00EE00")
            answer = self.log.wait_for(lambda f: is_ours(f), 1.0, mark)
            if answer is not None:
                return answer
        tail = "\n  ".join(f.line for f in self.log.snapshot(mark)[-25:])
        pytest.fail(f"no answer to a request for address claim within {timeout_s:.1f} s:\n  {tail}")


def ecu_executable() -> str:
    exe = Path(sys.executable).with_name("prism-ecu")
    if not exe.exists():
        pytest.fail(f"{exe} not found: the tier needs the project venv (make test-vcan)")
    return str(exe)


def cansend(can_utils, channel: str, frame: str) -> None:
    done = subprocess.run([can_utils["cansend"], channel, frame], capture_output=True, text=True,
                          timeout=20)
    assert done.returncode == 0, f"cansend {frame}: {done.stderr}"


@pytest.fixture(scope="module")
def cantools_decoder(vcan_ready):
    """``python -m cantools decode`` started early: its imports overlap the ECU's start-up.
    It loads the DBC and then waits for the candump lines on stdin."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "cantools", "decode", "-s", "-m", "0x3FFFF00", str(DBC_FILE)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    yield proc
    stop(proc)


@dataclass
class Peer:
    proc: subprocess.Popen
    stdout: LineReader


@pytest.fixture(scope="module")
def can_j1939_peer(vcan_ready):
    """The can-j1939 peer process, started early (imports); it waits for its orders."""
    proc = subprocess.Popen([sys.executable, str(PEER_SCRIPT)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    yield Peer(proc, LineReader(proc.stdout))
    stop(proc)


@pytest.fixture(scope="module")
def ecu(vcan_ready, can_utils, vcan_channel, vcan_measured, tmp_path_factory,
        cantools_decoder, can_j1939_peer) -> Iterator[Ecu]:
    """candump recording, then ``prism-ecu run``; yields once the ECU broadcasts 129025."""
    log = BusLog(can_utils["candump"], vcan_channel)
    ecu = None
    try:
        wait_until_candump_listens(log, vcan_channel)
        out = tmp_path_factory.mktemp("ecu") / "prism-ecu.out"
        started = time.time()
        with open(out, "w") as fh:
            proc = subprocess.Popen(
                [ecu_executable(), "run", "--sim", SIM, *SIM_PARAMS, "--seed", "1",
                 "--duration", str(ECU_DURATION_S), "--quiet",
                 "--set", f'attitude.estimator="{ESTIMATOR}"',
                 "-i", "socketcan", "-c", vcan_channel],
                stdout=fh, stderr=subprocess.STDOUT, cwd=REPO,
            )
        ecu = Ecu(proc, log, out, started)
        deadline = time.monotonic() + ECU_START_TIMEOUT_S
        while ecu.claim is None and time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail(f"prism-ecu exited with {proc.returncode} before claiming:\n"
                            f"{ecu.tail()}")
            ecu.claim = log.wait_for(lambda f: is_ours(f) and f.sa != 254, 2.0)
        if ecu.claim is None:
            pytest.fail(f"prism-ecu claimed no address within {ECU_START_TIMEOUT_S} s")
        vcan_measured["ECU start-up (Popen → address claim)"] = (
            f"{ecu.claim.t - started:.1f} s (imports + simulating '{SIM}'; deadline "
            f"{ECU_START_TIMEOUT_S:.0f} s)")
        ecu.first_position = log.wait_for(
            lambda f: f.pgn == 129025 and f.sa == ecu.claim.sa, FIRST_POSITION_TIMEOUT_S)
        if ecu.first_position is None:
            pytest.fail(f"no 129025 within {FIRST_POSITION_TIMEOUT_S} s of the claim")
        vcan_measured["claim → first 129025 (fusion calibration)"] = (
            f"{ecu.first_position.t - ecu.claim.t:.1f} s")
        cpu = ecu.cpu_seconds()
        ecu.cpu_mark = None if cpu is None else (time.time(), cpu)
        yield ecu
    finally:
        if ecu is not None:
            stop(ecu.proc, signal.SIGINT, timeout_s=20.0)  # KeyboardInterrupt: clean shutdown
        log.close()
    assert "Traceback" not in ecu.output.read_text(errors="replace"), (
        f"prism-ecu printed a traceback:\n{ecu.tail()}")


@pytest.fixture
def sender(vcan_channel) -> Iterator[can.BusABC]:
    """A python-can socket that only sends (a filter that matches nothing keeps it empty)."""
    with can.Bus(interface="socketcan", channel=vcan_channel,
                 can_filters=[{"can_id": 0x7FF, "can_mask": 0x1FFFFFFF, "extended": False}]) as b:
        yield b


def send(bus: can.BusABC, can_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=can_id, is_extended_id=True, data=data))


def ident(pgn: int, sa: int, da: int = 0xFF, priority: int = 6) -> int:
    return J1939Id(priority, pgn, sa, da).to_can_id()


# ============================================================================================
# A. traffic: claim first, then the broadcast PGNs at their rates


def test_only_address_claiming_until_the_claim(ecu, vcan_measured):
    ecu.check()
    frames = [f for f in ecu.log.snapshot() if f.extended]
    i = frames.index(ecu.claim)
    before = frames[:i]
    # Nothing but the request for address claim from the null address before the claim.
    assert before, "the claim was not preceded by a request for address claim"
    assert all(f.pgn == PGN_REQUEST and f.sa == 254 and f.da == 0xFF and f.data == b"\x00\xee\x00"
               for f in before), [f.line for f in before]
    assert ecu.claim.sa == PREFERRED_ADDRESS  # an empty bus: the preferred address
    assert ecu.claim.line.split()[-1] == f"18EEFF80#{ECU_NAME_BYTES.hex().upper()}"
    # The next frame from the claimed address is not a claim: the procedure ended there.
    after = next(f for f in frames[i + 1 :] if f.sa == ecu.claim.sa)
    assert not is_claim(after)
    vcan_measured["request for claim → claim"] = f"{(ecu.claim.t - before[-1].t) * 1e3:.0f} ms"
    vcan_measured["claim → first other frame (ISO: ≥ 250 ms)"] = (
        f"{(after.t - ecu.claim.t) * 1e3:.1f} ms")
    heartbeat = next(f for f in frames[i:] if f.sa == ecu.claim.sa and f.pgn == HEARTBEAT_PGN)
    assert heartbeat.t - ecu.claim.t < 5.0  # 126993 right after the claim, then every 60 s


def count_messages(frames: list[Frame]) -> Counter:
    """Messages per PGN: single frames counted as they are, fast packets reassembled."""
    counts: Counter = Counter()
    rx = FastPacketReceiver(FAST_PACKET_PGNS)
    for f in frames:
        if f.pgn in FAST_PACKET_PGNS:
            if rx.on_frame(CanFrame(f.can_id, f.data), f.t) is not None:
                counts[f.pgn] += 1
        else:
            counts[f.pgn] += 1
    return counts


def test_broadcasts_the_expected_pgns_at_their_rates(ecu, vcan_measured, guest_speed):
    ecu.check()
    sa = ecu.claim.sa
    t0 = ecu.first_position.t + 1.0
    t1 = t0 + RATE_WINDOW_S
    ecu.log.wait_until(t1, RATE_WINDOW_S + 30.0)
    window = [f for f in ecu.log.snapshot() if t0 <= f.t < t1]
    lines = [f.line for f in window]
    # The recorded log decodes with the project's candump reader...
    logged = list(parse_lines(lines))
    assert len(logged) == len(lines)
    assert all(f.is_extended and f.can_id & 0xFF == sa for f in logged), "foreign frames"
    ecu.rate_window_lines = lines
    counts = count_messages(window)
    ecu.rate_window_counts = dict(counts)
    cpu = ecu.cpu_seconds()
    cpu_use = None
    if cpu is not None and ecu.cpu_mark is not None:
        cpu_use = (cpu - ecu.cpu_mark[1]) / (time.time() - ecu.cpu_mark[0])
        vcan_measured["ECU CPU use after the first 129025"] = f"{cpu_use:.0%} of one vCPU"
    times = [f.t for f in window if f.pgn == 129025]
    gaps = sorted(b - a for a, b in itertools.pairwise(times))
    vcan_measured["129025 interval median / p95 / max"] = (
        f"{statistics.median(gaps) * 1e3:.1f} / {gaps[int(0.95 * len(gaps))] * 1e3:.1f} / "
        f"{gaps[-1] * 1e3:.1f} ms")
    vcan_measured[f"rates over {RATE_WINDOW_S:.0f} s (count/nominal)"] = ", ".join(
        f"{pgn} {counts[pgn] / RATE_WINDOW_S:.2f}/{hz:g}" for pgn, hz in EXPECTED_RATES_HZ.items())
    seen = set(counts)
    assert set(EXPECTED_RATES_HZ) <= seen, f"missing {set(EXPECTED_RATES_HZ) - seen}"
    assert seen <= set(EXPECTED_RATES_HZ) | {HEARTBEAT_PGN}, f"unexpected {seen}"
    for pgn, hz in EXPECTED_RATES_HZ.items():  # never more than scheduled, however slow
        expected = hz * RATE_WINDOW_S
        assert counts[pgn] <= expected + max(RATE_TOLERANCE_ABOVE * expected, 1.0), (
            f"PGN {pgn}: {counts[pgn]} messages in {RATE_WINDOW_S:.0f} s, expected {expected:.0f}")
    ecu.cpu_fraction = cpu_use
    real_time = guest_speed.judges_real_time(cpu_use)
    for pgn, hz in EXPECTED_RATES_HZ.items() if real_time else ():
        expected = hz * RATE_WINDOW_S
        assert counts[pgn] >= expected - max(RATE_TOLERANCE_BELOW * expected, 1.0), (
            f"PGN {pgn}: {counts[pgn]} messages in {RATE_WINDOW_S:.0f} s, expected {expected:.0f}"
            f" -{RATE_TOLERANCE_BELOW:.0%}")
        if pgn in FAST_PACKET_PGNS:
            starts = [f.t for f in window if f.pgn == pgn and f.data[0] & 0x1F == 0]
        else:
            starts = [f.t for f in window if f.pgn == pgn]
        if len(starts) >= 6:  # 129044 (every 5 s) has too few intervals in the window
            median = statistics.median(b - a for a, b in itertools.pairwise(starts))
            assert abs(median * hz - 1.0) <= INTERVAL_TOLERANCE, (
                f"PGN {pgn}: median interval {median * 1e3:.1f} ms, period {1e3 / hz:.0f} ms")

    # ...and every frame decodes: single frames through the DBC, 129029 through its codec.
    rapid, vehicle, gnss = [], [], []
    rx = FastPacketReceiver({129029})
    for f in window:
        frame = CanFrame(f.can_id, f.data)
        if f.pgn in dbc.pgns():
            pgn, values = dbc.decode(frame)
            if pgn == 129025:
                rapid.append((f.t, values["latitude"], values["longitude"]))
            elif pgn == 65267:
                vehicle.append((f.t, values["latitude"], values["longitude"]))
        elif f.pgn == 129029:
            msg = rx.on_frame(frame, f.t)
            if msg is not None:
                gnss.append((f.t, decode_129029(msg.payload)))
    assert rapid and all(lat is not None and lon is not None for _, lat, lon in rapid)
    lat0, lon0 = rapid[0][1], rapid[0][2]
    assert all(abs(lat - lat0) < 0.01 and abs(lon - lon0) < 0.01 for _, lat, lon in rapid)

    def nearest_rapid(t):
        return min(rapid, key=lambda r: abs(r[0] - t))

    for t, lat, lon in vehicle:  # 65267 carries the same POI as 129025 (1e-7° resolution)
        _, rlat, rlon = nearest_rapid(t)
        assert abs(lat - rlat) < 5e-5 and abs(lon - rlon) < 5e-5
    assert len(gnss) == counts[129029]
    # Honest quality: RTK (float until the estimator has converged) with a position and an
    # age within the stale timeout, or, when the loop stalled long enough for the RTS data to
    # go stale, method 0 without one. Never a stale position passed off as RTK.
    rtk = (GnssMethod.RTK_FIXED, GnssMethod.RTK_FLOAT)
    for t, g in gnss:
        age = g.reference_stations[0].age_s if g.reference_stations else None
        if g.method in rtk:
            assert age is not None and age <= STALE_TIMEOUT_S, g
            _, rlat, rlon = nearest_rapid(t)
            assert abs(g.latitude_deg - rlat) < 1e-3 and abs(g.longitude_deg - rlon) < 1e-3
        else:
            assert g.method == GnssMethod.NO_GNSS and g.latitude_deg is None, g
    fresh = sum(1 for _, g in gnss if g.method in rtk)
    vcan_measured["129029 in the window: RTK / no fix"] = f"{fresh} / {len(gnss) - fresh}"
    if not real_time:
        vcan_measured["rates: lower bounds"] = (
            f"not judged: the ECU needed {cpu_use if cpu_use is not None else float('nan'):.0%}"
            f" of a vCPU (> 50 %), so its rates measure the host's load; only 'never more than "
            f"scheduled' was checked (129025: {counts[129025]} in {RATE_WINDOW_S:.0f} s)")
    else:  # fresh data needs the loop in time: a starved one honestly says "no fix"
        assert fresh >= MIN_FRESH_FRACTION * len(gnss), f"only {fresh} of {len(gnss)} RTK"


def test_cantools_decode_cli_decodes_the_log(ecu, cantools_decoder, vcan_measured):
    """An outside decoder: ``python -m cantools decode -m 0x3FFFF00 dbc/prism_ecu.dbc``."""
    lines = ecu.rate_window_lines
    if not lines or not ecu.rate_window_counts:
        pytest.fail("needs the log and counts of test_broadcasts_the_expected_pgns_at_their_rates")
    t = time.monotonic()
    out, err = cantools_decoder.communicate("\n".join(lines) + "\n", timeout=180)
    vcan_measured["cantools decode of the 20 s log"] = (
        f"{len(lines)} lines, {time.monotonic() - t:.1f} s after start-up")
    assert cantools_decoder.returncode == 0, err
    decoded = out.splitlines()
    assert len(decoded) == len(lines)
    names = {pgn: dbc.message_for_pgn(pgn).name for pgn in dbc.pgns()}
    per_name: Counter = Counter()
    for line_in, line_out in zip(lines, decoded, strict=True):
        assert line_out.startswith(line_in + " :: ")
        frame = Frame.parse(line_in)
        assert frame is not None
        if frame.pgn in names:
            assert f" :: {names[frame.pgn]}(" in line_out, line_out
            per_name[frame.pgn] += 1
            if frame.pgn == 129025:
                _, values = dbc.decode(CanFrame(frame.can_id, frame.data))
                m = re.search(r"latitude: (-?[0-9.]+)", line_out)
                assert m and abs(float(m.group(1)) - values["latitude"]) < 1e-6, line_out
        else:
            # 129029 / 129044: fast packet, not in the DBC; 129542: fast packet whose DBC
            # message is the reassembled payload, so cantools sees its frames as too short
            assert ("Unknown frame id" in line_out
                    or (frame.pgn == 129542 and "Wrong data size" in line_out)), line_out
    for pgn in (129025, 129026, 127250, 65267, 65256, 126992, 127257):
        assert per_name[pgn] == ecu.rate_window_counts[pgn]


# ============================================================================================
# B. robustness: malformed and foreign frames; TP sequence checks


def random_frames(rng: random.Random, n: int, avoid_sa: int) -> list[str]:
    """candump -L lines of random frames, none that could legitimately move the ECU: no
    address claims (PF 0xEE), requests (0xEA) or TP (0xEB/0xEC), nothing from its address."""
    lines = []
    while len(lines) < n:
        data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
        if rng.random() < 0.3:
            ident_text = f"{rng.getrandbits(11):03X}"
        else:
            can_id = rng.getrandbits(29)
            if (can_id >> 16) & 0xFF in (0xEA, 0xEB, 0xEC, 0xEE) or can_id & 0xFF == avoid_sa:
                continue
            ident_text = f"{can_id:08X}"
        lines.append(f"(0.{len(lines):06d}) vcan0 {ident_text}#{data.hex().upper()}")
    return lines


def test_malformed_and_foreign_frames_do_not_disturb_the_ecu(ecu, can_utils, vcan_channel,
                                                            tmp_path, vcan_measured,
                                                            guest_speed):
    ecu.check()
    sa = ecu.address()
    X = f"{sa:02X}"
    N = f"{INJECT_SA:02X}"
    foreign_name = IsoName(identity_number=77, manufacturer_code=99, function=130,
                           device_class=25, industry_group=4).to_bytes().hex().upper()
    malformed = [
        f"18EA{X}{N}#EE", "18EAFF31#", f"18EA{X}{N}#00EE",  # requests of 1, 0 and 2 bytes
        # 129029 fast-packet frames out of order, orphaned, oversized, short
        f"0DF805{N}#2114FFFFFFFFFFFF", f"0DF805{N}#202F0040510EB905", f"0DF805{N}#2314FFFFFFFFFF",
        f"0DF805{N}#22FFFFFFFFFFFFFF", f"0DF805{N}#40FF000000000000", f"0DF805{N}#6101",
        # TP.DT with no session, empty, to us and to global
        f"1CEB{X}{N}#01DEADBEEFDEADBE", f"1CEBFF{N}#05FFFFFFFFFFFFFF", f"1CEB{X}{N}#",
        f"1CEBFF{N}#00",
        # TP.CM: short RTS/BAM, impossible BAM, CTS/EOMA/abort with no session, bad multiplexor
        f"1CEC{X}{N}#10", f"1CECFF{N}#2009000200D8FE", f"1CECFF{N}#20FFFF00FFD8FE00",
        f"1CEC{X}{N}#11FF01FFFF00EF00", f"1CEC{X}{N}#13100003FF00EF00",
        f"1CEC{X}{N}#FF03FFFFFF00EF00", f"1CEC{X}{N}#7710000300EF0000",
        # 11-bit, remote (11 and 29 bit), CAN FD frames
        "123#DEADBEEF", "7FF#", "000#0102030405060708", "123#R", f"18EEFF{X}#R",
        "123##1" + "AA" * 12, f"18EA{X}{N}##1" + "00EE00" + "FF" * 9,
    ]
    foreign = [
        f"18EEFF{N}#{foreign_name}",  # another node claims 0x31 (outside our range)
        f"09F801{N}#0060A4260040A706", f"09F802{N}#00FC6400C800FFFF",  # another GNSS
        "0CF00400#FFFFFF6823FFFFFF", f"1DF011{N}#60EA00C0FFFFFFFF",  # engine EEC1, heartbeat
        f"18EA40{N}#DAFE00",  # a request to some other node: not ours to answer
    ]
    answered = {
        "too big": f"1CEC{X}{N}#10F807FFFF00EF00",  # RTS of 2040 bytes → Abort(9)
        "unsupported": f"18EA{X}{N}#00EF00",  # request for 0xEF00 → NACK
    }
    mark = ecu.log.mark()
    for frame in malformed + foreign + list(answered.values()):
        cansend(can_utils, vcan_channel, frame)
    rng = random.Random(6)
    player_log = tmp_path / "random.log"
    player_log.write_text("\n".join(random_frames(rng, 500, sa)) + "\n")
    done = subprocess.run([can_utils["canplayer"], "-t", "-g", "1", "-I", str(player_log),
                           f"{vcan_channel}=vcan0"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    t_burst_end = time.time()
    barrier = ecu.barrier(vcan_channel, sa, can_utils,
                          timeout_s=burst_recovery_s(ecu.cpu_fraction))
    injected = ecu.log.snapshot(mark)
    t_after = barrier.t
    ecu.check()

    # The answers that ISO 11783-3/-5 asks for...
    abort = next((f for f in injected if f.sa == sa and f.da == INJECT_SA
                  and tp_cm(f, TP_ABORT, PGN_PROPRIETARY_A)), None)
    assert abort is not None and abort.data[1] == 9, "no Abort(9) for the 2040-byte RTS"
    nack = next((f for f in injected if f.sa == sa and f.pgn == PGN_ACK), None)
    assert nack is not None and nack.data[0] == 1 and nack.data[5:8] == b"\x00\xef\x00"
    assert nack.data[4] == INJECT_SA and nack.da in (INJECT_SA, 0xFF)
    # ...and nothing else: no answer to the request for another node, no TP sessions opened by
    # us, the address kept.
    assert not [f for f in injected if f.sa == sa and tp_cm(f, TP_BAM)]
    assert not [f for f in injected if is_ours(f) and f.sa != sa], "the ECU moved"
    assert barrier.sa == sa
    # It goes on broadcasting from its address (from 1 s after the barrier), never above its
    # rate; at its rate (−35 %) where the guest proves fast enough (a real-time figure).
    t_a, t_b = t_after + 1.0, t_after + 6.0
    ecu.log.wait_until(t_b, 30.0)
    n = sum(1 for f in ecu.log.snapshot(mark)
            if t_a <= f.t < t_b and f.pgn == 129025 and f.sa == sa)
    assert 1 <= n <= 50 * (1 + RATE_TOLERANCE_ABOVE) + 1, (
        f"{n} 129025 frames in 5 s after the injection")
    if guest_speed.judges_real_time(ecu.cpu_fraction):
        assert n >= 50 * (1 - BROADCAST_TOLERANCE_BELOW) - 1, (
            f"{n} 129025 frames in 5 s after the injection")
    request = next(f for f in injected if f.pgn == PGN_REQUEST and f.sa == INJECT_SA
                   and f.da == sa and f.data == b"\x00\xef\x00")
    vcan_measured["injection"] = (
        f"{len(malformed) + len(foreign) + len(answered)} cansend + 500 canplayer frames (1 ms "
        f"apart); request → NACK {(nack.t - request.t) * 1e3:.0f} ms; end of the burst → "
        f"answer to a request for claim {t_after - t_burst_end:.1f} s; "
        f"129025 at {n / 5.0:.1f} Hz afterwards")


def dt(sa: int, da: int, number: int, chunk: bytes) -> tuple[int, bytes]:
    return ident(PGN_TP_DT, sa, da, 7), bytes([number]) + chunk.ljust(7, b"\xff")


def test_tp_receive_checks_sequence_numbers(ecu, sender, vcan_measured):
    """RTS/CTS into the ECU: a skipped DT → Abort(7), a repeated DT → Abort(8), a clean
    session → EndOfMsgAck (ISO 11783-3, docs/transport.md)."""
    ecu.check()
    sa = ecu.address()
    payload = bytes(range(16))  # 3 packets
    rts = bytes([TP_RTS, 16, 0, 3, 0xFF]) + PGN_PROPRIETARY_A.to_bytes(3, "little")
    chunks = [payload[0:7], payload[7:14], payload[14:16]]
    latencies = []

    def session(numbers: list[int]) -> Frame:
        mark = ecu.log.mark()
        send(sender, ident(PGN_TP_CM, TP_TEST_SA, sa, 7), rts)
        cts = ecu.log.expect(lambda f: f.sa == sa and f.da == TP_TEST_SA and tp_cm(f, TP_CTS),
                             "CTS for our RTS", mark)
        assert cts.data[1:3] == bytes([3, 1])  # 3 packets from number 1
        ours = next(f for f in ecu.log.snapshot(mark) if f.sa == TP_TEST_SA and tp_cm(f, TP_RTS))
        latencies.append(cts.t - ours.t)
        for number in numbers:
            send(sender, *dt(TP_TEST_SA, sa, number, chunks[number - 1]))
        return ecu.log.expect(
            lambda f: f.sa == sa and f.da == TP_TEST_SA
            and (tp_cm(f, TP_ABORT) or tp_cm(f, TP_EOMA)), "abort or EOMA", mark)

    skipped = session([1, 3])
    assert tp_cm(skipped, TP_ABORT, PGN_PROPRIETARY_A) and skipped.data[1] == 7, skipped.line
    repeated = session([1, 1])
    assert tp_cm(repeated, TP_ABORT, PGN_PROPRIETARY_A) and repeated.data[1] == 8, repeated.line
    clean = session([1, 2, 3])
    assert tp_cm(clean, TP_EOMA, PGN_PROPRIETARY_A) and clean.data[1:4] == bytes([16, 0, 3])
    vcan_measured["RTS → CTS (ECU as TP receiver)"] = (
        ", ".join(f"{x * 1e3:.0f}" for x in latencies) + " ms")


def test_commanded_address_with_dts_out_of_order_is_ignored(ecu, sender, vcan_channel,
                                                           can_utils):
    """A BAM whose DTs arrive 2, 1 is not reassembled (ISO 11783-3 sequence check), so this
    Commanded Address for 0xB0 must not move the ECU."""
    ecu.check()
    sa = ecu.address()
    mark = ecu.log.mark()
    payload = ECU_NAME_BYTES + bytes([0xB0])
    send(sender, ident(PGN_TP_CM, TP_TEST_SA, 0xFF, 7),
         bytes([TP_BAM, 9, 0, 2, 0xFF]) + PGN_COMMANDED.to_bytes(3, "little"))
    send(sender, *dt(TP_TEST_SA, 0xFF, 2, payload[7:9]))
    send(sender, *dt(TP_TEST_SA, 0xFF, 1, payload[0:7]))
    barrier = ecu.barrier(vcan_channel, sa, can_utils)
    assert barrier.sa == sa
    assert not [f for f in ecu.log.snapshot(mark) if is_ours(f) and f.sa != sa], "ECU moved"


# ============================================================================================
# C. the kernel J1939 stack as a peer


def j1939_socket(channel: str, address: int, *, broadcast: bool = False,
                 pgns: tuple[int, ...] = ()) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, CAN_J1939)
    try:
        s.settimeout(RECV_TIMEOUT_S)
        if broadcast:  # needed to send to, and to receive from, the global address
            s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        if pgns:  # struct j1939_filter {u64 name, name_mask; u32 pgn, pgn_mask; u8 addr, mask}
            filters = b"".join(struct.pack("=QQIIBB6x", 0, 0, p, J1939_PGN_MAX, 0, 0)
                               for p in pgns)
            s.setsockopt(SOL_CAN_J1939, SO_J1939_FILTER, filters)
        # Static address: (interface, NAME, PGN, address); the kernel claims nothing.
        s.bind((channel, J1939_NO_NAME, J1939_NO_PGN, address))
    except OSError:
        s.close()
        raise
    return s


def j1939_recv(s: socket.socket, timeout_s: float) -> tuple[bytes, int, int, int]:
    """(payload, PGN, source, destination) of one message the kernel has reassembled."""
    s.settimeout(timeout_s)
    data, ancillary, _flags, addr = s.recvmsg(4096, socket.CMSG_SPACE(8) * 4)
    destination = 0xFF  # the kernel adds SCM_J1939_DEST_ADDR only for unicast
    for level, kind, value in ancillary:
        if level == SOL_CAN_J1939 and kind == SCM_J1939_DEST_ADDR:
            destination = value[0]
    _ifname, _name, pgn, source = addr  # CPython leaves the interface name '' (docs/vcan.md)
    return data, pgn, source, destination


def transfer_on_bus(frames: list[Frame], sa: int, da: int, pgn: int) -> tuple[Frame, list[Frame]]:
    """The TP.CM (BAM or RTS) and the TP.DTs of one transfer ``sa`` → ``da`` seen on the bus."""
    control = TP_BAM if da == 0xFF else TP_RTS
    cm = next((f for f in frames if f.sa == sa and f.da == da and tp_cm(f, control, pgn)), None)
    assert cm is not None, f"no TP.CM {control:#x} for PGN {pgn} {sa}→{da} on the bus"
    packets = cm.data[3]
    dts = [f for f in frames if f.pgn == PGN_TP_DT and f.sa == sa and f.da == da and f.t >= cm.t]
    return cm, dts[:packets]


def expected_software_id() -> tuple[str, ...]:
    return (f"prism-ecu {__version__}",)


def test_kernel_j1939_gets_software_id_by_rts_cts_on_a_destination_specific_request(
        ecu, vcan_channel, vcan_measured):
    ecu.check()
    sa = ecu.address()
    with j1939_socket(vcan_channel, KERNEL_SA, pgns=(PGN_SOFTWARE_ID,)) as s:
        mark = ecu.log.mark()
        s.sendto(PGN_SOFTWARE_ID.to_bytes(3, "little"),
                 (vcan_channel, J1939_NO_NAME, PGN_REQUEST, sa))
        try:
            data, pgn, source, destination = j1939_recv(s, BAM_TIMEOUT_S)
        except TimeoutError:
            answer = [f.line for f in ecu.log.snapshot(mark)
                      if f.sa == sa and f.pgn in (PGN_TP_CM, PGN_TP_DT)]
            pytest.fail(f"the kernel socket at {KERNEL_SA:#x} got no 65242 within "
                        f"{BAM_TIMEOUT_S:.1f} s; the ECU's TP frames: {answer}")
    assert (pgn, source, destination) == (PGN_SOFTWARE_ID, sa, KERNEL_SA)
    assert decode_65242(data) == expected_software_id()
    # The kernel has the message: its EOMA is on the bus, but candump (another process) may not
    # have printed it yet — wait for it in the log rather than read the log at once.
    ecu.log.expect(lambda f: f.sa == KERNEL_SA and f.da == sa and tp_cm(f, TP_EOMA),
                   "the kernel's EOMA in candump's log", mark)
    frames = ecu.log.snapshot(mark)
    rts, dts = transfer_on_bus(frames, sa, KERNEL_SA, PGN_SOFTWARE_ID)
    assert int.from_bytes(rts.data[1:3], "little") == len(data)
    assert [f.data[0] for f in dts] == list(range(1, rts.data[3] + 1))
    assert b"".join(f.data[1:] for f in dts)[: len(data)] == data
    cts = [f for f in frames if f.sa == KERNEL_SA and f.da == sa and tp_cm(f, TP_CTS)]
    eoma = [f for f in frames if f.sa == KERNEL_SA and f.da == sa and tp_cm(f, TP_EOMA)]
    assert cts and eoma  # the kernel did the receiver's side
    request = next(f for f in frames if f.pgn == PGN_REQUEST and f.sa == KERNEL_SA)
    vcan_measured["65242 by RTS/CTS: request → EOMA"] = f"{(eoma[0].t - request.t) * 1e3:.0f} ms"


def test_kernel_j1939_gets_software_and_ecu_id_by_bam_on_global_requests(
        ecu, vcan_channel, vcan_measured):
    ecu.check()
    sa = ecu.address()
    gaps: list[float] = []
    durations = []
    with j1939_socket(vcan_channel, KERNEL_SA, broadcast=True,
                      pgns=(PGN_SOFTWARE_ID, PGN_ECU_ID)) as s:
        for wanted in (PGN_SOFTWARE_ID, PGN_ECU_ID):  # one after the other: one BAM at a time
            mark = ecu.log.mark()
            s.sendto(wanted.to_bytes(3, "little"),
                     (vcan_channel, J1939_NO_NAME, PGN_REQUEST, J1939_NO_ADDR))
            deadline = time.monotonic() + BAM_TIMEOUT_S
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    pytest.fail(f"no {wanted} from the ECU within {BAM_TIMEOUT_S:.1f} s")
                data, pgn, source, destination = j1939_recv(s, remaining)
                if pgn == wanted and source == sa:
                    break
            assert destination == 0xFF
            if wanted == PGN_SOFTWARE_ID:
                assert decode_65242(data) == expected_software_id()
            else:
                ident_fields = decode_64965(data)
                assert ident_fields.part_number == "PRISM-ECU"
                assert ident_fields.manufacturer_name == "prism-ecu"
            # The same transfer, reassembled independently from the frames candump saw: wait
            # until candump (another process) has printed the last packet the kernel got.
            last = -(-len(data) // 7)
            ecu.log.expect(lambda f, last=last: f.pgn == PGN_TP_DT and f.sa == sa
                           and f.da == 0xFF and f.data[:1] == bytes([last]),
                           f"DT {last} of the BAM in candump's log", mark)
            frames = ecu.log.snapshot(mark)
            bam, dts = transfer_on_bus(frames, sa, 0xFF, wanted)
            assert int.from_bytes(bam.data[1:3], "little") == len(data)
            assert bam.data[3] == -(-len(data) // 7) == len(dts)
            assert [f.data[0] for f in dts] == list(range(1, len(dts) + 1))
            assert b"".join(f.data[1:] for f in dts)[: len(data)] == data
            times = [bam.t] + [f.t for f in dts]
            gaps += [b - a for a, b in itertools.pairwise(times)]
            request = next(f for f in frames if f.pgn == PGN_REQUEST and f.sa == KERNEL_SA)
            durations.append(dts[-1].t - request.t)
    # J1939-21's 50..200 ms between BAM packets (a receiver gives up after T1 = 750 ms) is
    # checked in test_real_time_timing_of_claims_and_bams: the kernel is more patient.
    vcan_measured["BAM (65242, 64965): DT gaps min / max"] = (
        f"{min(gaps) * 1e3:.0f} / {max(gaps) * 1e3:.0f} ms; request → last DT "
        + ", ".join(f"{d * 1e3:.0f}" for d in durations) + " ms")


def test_two_global_requests_back_to_back_are_both_answered(ecu, vcan_channel):
    ecu.check()
    sa = ecu.address()
    with j1939_socket(vcan_channel, KERNEL_SA, broadcast=True,
                      pgns=(PGN_SOFTWARE_ID, PGN_ECU_ID)) as s:
        for wanted in (PGN_SOFTWARE_ID, PGN_ECU_ID):
            s.sendto(wanted.to_bytes(3, "little"),
                     (vcan_channel, J1939_NO_NAME, PGN_REQUEST, J1939_NO_ADDR))
        got = set()
        deadline = time.monotonic() + 2 * BAM_TIMEOUT_S
        while got != {PGN_SOFTWARE_ID, PGN_ECU_ID}:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                pytest.fail(f"answered only {sorted(got)} of two back-to-back requests")
            try:
                _data, pgn, source, _dest = j1939_recv(s, remaining)
            except TimeoutError:
                continue
            if source == sa:
                got.add(pgn)


# ============================================================================================
# D. a can-j1939 ECU in another process


def test_can_j1939_peer_contends_requests_and_addresses_do_not_collide(
        ecu, can_j1939_peer, vcan_channel, vcan_measured):
    """The peer (a higher NAME) claims our address: we defend it, the peer moves (can-j1939
    takes "announced + 1"); its request for address claim gets our claim; nobody collides."""
    ecu.check()
    sa = ecu.address()
    peer = can_j1939_peer
    try:
        assert peer.stdout.readline(timeout_s=PEER_START_TIMEOUT_S) == "ready"
    except queue.Empty:
        pytest.fail(f"the can-j1939 peer did not start within {PEER_START_TIMEOUT_S:.0f} s")
    mark = ecu.log.mark()
    order = {"channel": vcan_channel, "name": PEER_NAME, "preferred": sa, "settle_s": 1.0,
             "listen_s": 1.5}
    assert peer.proc.stdin is not None
    peer.proc.stdin.write(json.dumps(order) + "\n")
    peer.proc.stdin.flush()
    try:
        line = peer.stdout.readline(timeout_s=PEER_REPORT_TIMEOUT_S)
    except queue.Empty:
        pytest.fail(f"the can-j1939 peer reported nothing within {PEER_REPORT_TIMEOUT_S:.0f} s")
    assert line, f"the peer exited: {peer.proc.stderr.read() if peer.proc.stderr else ''}"
    result = json.loads(line)
    final = result["address"]
    # The peer reports from its own socket; candump's log may not hold its last frames yet:
    # wait (bounded) for its request for address claim and for our answer to it, then read.
    request = ecu.log.wait_for(lambda f: f.pgn == PGN_REQUEST and f.sa == final
                               and f.data[:3] == b"\x00\xee\x00", RECV_TIMEOUT_S, mark)
    if request is not None:
        ecu.log.wait_for(lambda f: is_ours(f) and f.t > request.t, RECV_TIMEOUT_S, mark)
    frames = ecu.log.snapshot(mark)
    peer_claims = [f for f in frames if is_claim(f, PEER_NAME)]
    # The peer claimed our address first, and the ECU defended it at once.
    assert peer_claims and peer_claims[0].sa == sa, [f.line for f in peer_claims]
    defence = next((f for f in frames if is_ours(f) and f.t > peer_claims[0].t), None)
    assert defence is not None and defence.sa == sa
    # The peer ended at another address, holding it; its last claim says where.
    assert result["state"] == "NORMAL", result
    assert final not in (sa, 254, None) and peer_claims[-1].sa == final
    # Its request for address claim (global, from its address) got our claim from our address.
    assert request is not None, (
        f"the peer's request is not on the bus within {RECV_TIMEOUT_S:.1f} s of its report")
    answer = next((f for f in frames if is_ours(f) and f.t > request.t), None)
    assert answer is not None and answer.sa == sa
    seen_by_peer = [c for c in result["claims"]
                    if c[2] == ECU_NAME.to_int() and c[0] >= result["request_t"] - 0.001]
    assert seen_by_peer and seen_by_peer[0][1] == sa, result
    # The peer's address table: our NAME at our address, nobody at the peer's own address.
    assert result["table"].get(str(sa)) == ECU_NAME.to_int(), result["table"]
    assert str(final) not in result["table"]
    # The ECU never moved and never sent from the peer's address.
    assert not [f for f in frames if is_ours(f) and f.sa != sa]
    assert not [f for f in frames if f.sa == final and not is_claim(f, PEER_NAME)
                and f.pgn != PGN_REQUEST]
    ecu.log.expect(lambda f: f.pgn == 129025 and f.sa == sa, "129025 after the peer",
                   ecu.log.mark())
    vcan_measured["can-j1939 peer: its claim → our defence"] = (
        f"{(defence.t - peer_claims[0].t) * 1e3:.0f} ms; its request → our claim "
        f"{(answer.t - request.t) * 1e3:.0f} ms; peer ended at {final}")


# ============================================================================================
# E. address changes: commanded address, j1939acd


def test_commanded_address_from_kernel_j1939_moves_the_ecu(ecu, vcan_channel, vcan_measured):
    """The kernel sends 65240 (our NAME + 0xA0) by BAM; the ECU reassembles it and claims 0xA0."""
    ecu.check()
    old = ecu.address()
    target = COMMANDED_SA if old != COMMANDED_SA else COMMANDED_SA + 1
    mark = ecu.log.mark()
    with j1939_socket(vcan_channel, KERNEL_SA, broadcast=True) as s:
        s.sendto(ECU_NAME_BYTES + bytes([target]),
                 (vcan_channel, J1939_NO_NAME, PGN_COMMANDED, J1939_NO_ADDR))
    claim = ecu.log.expect(lambda f: is_ours(f) and f.sa == target, f"our claim from {target}",
                           mark)
    frames = ecu.log.snapshot(mark)
    bam, dts = transfer_on_bus(frames, KERNEL_SA, 0xFF, PGN_COMMANDED)  # the kernel used BAM
    assert bam.data[1:4] == bytes([9, 0, 2]) and len(dts) == 2
    position = ecu.log.expect(lambda f: f.pgn == 129025 and f.sa == target,
                              f"129025 from {target}", mark)
    frames = ecu.log.snapshot(mark)
    assert not [f for f in frames if f.sa == old and f.t > claim.t and f.extended], (
        "frames from the old address after the new claim")
    assert [f for f in frames if is_ours(f) and f.sa not in (old, target)] == []
    vcan_measured["commanded address: last DT → claim → 129025"] = (
        f"{(claim.t - dts[-1].t) * 1e3:.0f} ms, {(position.t - claim.t) * 1e3:.0f} ms")


@pytest.fixture
def j1939acd(can_utils, vcan_channel):
    """Starts ``j1939acd -r RANGE -a ADDR NAME vcan0``; stopped (SIGTERM) at the end."""
    procs = []

    def start(name: int, address: int, address_range: str) -> subprocess.Popen:
        proc = subprocess.Popen(
            [can_utils["j1939acd"], "-r", address_range, "-a", str(address), f"{name:016X}",
             vcan_channel], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        stop(proc)


def test_j1939acd_with_a_higher_name_leaves_our_address(ecu, j1939acd, vcan_measured):
    """j1939acd asks for claims first, sees ours at the address it wants, and (its NAME being
    higher) takes the other address of its range; the ECU keeps its address."""
    ecu.check()
    sa = ecu.address()
    mark = ecu.log.mark()
    daemon = j1939acd(HIGHER_NAME, sa, f"{sa},{J1939ACD_ALT_SA}")
    acd_claim = ecu.log.expect(lambda f: is_claim(f, HIGHER_NAME, J1939ACD_ALT_SA),
                               f"j1939acd's claim of {J1939ACD_ALT_SA}", mark,
                               timeout_s=J1939ACD_CLAIM_TIMEOUT_S)
    request = ecu.log.expect(lambda f: f.pgn == PGN_REQUEST and f.sa == 254,
                             "j1939acd's request for address claim", mark)
    answer = ecu.log.expect(lambda f: is_ours(f) and f.t > request.t,
                            "our claim after j1939acd's request", mark)
    assert answer.sa == sa  # we answered its request for claims
    frames = ecu.log.snapshot(mark)
    contested = [f for f in frames if is_claim(f, HIGHER_NAME) and f.sa == sa]
    for c in contested:  # had it claimed our address anyway, we must have repeated our claim
        assert any(is_ours(f) and f.sa == sa and f.t > c.t for f in frames)
    position = ecu.log.expect(lambda f: f.pgn == 129025 and f.sa == sa and f.t > acd_claim.t,
                              "129025 after j1939acd's claim", mark)
    assert daemon.poll() is None
    assert not [f for f in ecu.log.snapshot(mark) if is_ours(f) and f.sa != sa], "ECU moved"
    vcan_measured["j1939acd (higher NAME): its request → our claim"] = (
        f"{(answer.t - request.t) * 1e3:.0f} ms; it claimed {acd_claim.sa}; 129025 from "
        f"{position.sa} goes on")


def test_j1939acd_with_a_lower_name_takes_our_address_and_we_move(ecu, j1939acd,
                                                                 vcan_measured):
    """ISO 11783-5: the lower NAME wins; the ECU (self-configurable) claims another address of
    its range after the pseudo-random delay and broadcasts from there."""
    ecu.check()
    sa = ecu.address()
    mark = ecu.log.mark()
    daemon = j1939acd(LOWER_NAME, sa, f"{sa}")
    won = ecu.log.expect(lambda f: is_claim(f, LOWER_NAME, sa), f"j1939acd's claim of {sa}",
                         mark, timeout_s=J1939ACD_CLAIM_TIMEOUT_S)
    moved = ecu.log.expect(lambda f: is_ours(f) and f.sa not in (sa, 254),
                           "our claim of a new address", mark)
    assert moved.sa in ADDRESS_RANGE
    position = ecu.log.expect(lambda f: f.pgn == 129025 and f.sa == moved.sa,
                              f"129025 from {moved.sa}", mark)
    frames = ecu.log.snapshot(mark)
    late = [f.t - won.t for f in frames if f.sa == sa and f.t > won.t
            and not is_claim(f, LOWER_NAME) and not is_claim(f)]
    # Lenient here (the strict bound is in test_iso11783_5_timing_of_every_claim): the ECU has
    # stopped using the lost address within a second.
    assert not late or max(late) < 1.0, f"frames from the lost address {late} s after"
    assert not [f for f in frames if is_ours(f) and f.sa == sa and f.t > won.t], (
        "the ECU claimed the lost address again")
    assert daemon.poll() is None
    vcan_measured["j1939acd (lower NAME) took our address"] = (
        f"our last frame there +{max(late, default=0) * 1e3:.0f} ms, new claim of {moved.sa} "
        f"+{(moved.t - won.t) * 1e3:.0f} ms, 129025 from it +{(position.t - won.t) * 1e3:.0f} ms")


def test_real_time_timing_of_claims_and_bams(ecu, vcan_measured, guest_speed):
    """Over the whole log: after each of our claims ≥ 250 ms before anything else from that
    address (ISO 11783-5); ≥ 50 ms between the packets of each BAM we sent (J1939-21 /
    ISO 11783-3) — "never earlier than the standard allows", judged on any machine. The upper
    bounds (silence on a lost address within 150 ms, ≤ 200 ms between BAM packets) measure the
    loop's speed: judged where the guest proves fast enough (GuestSpeed.judges_real_time)."""
    real_time = guest_speed.judges_real_time(ecu.cpu_fraction)
    frames = [f for f in ecu.log.snapshot() if f.extended]
    gaps, reactions, bam_gaps, problems = [], [], [], []
    current = None
    ours_sa = set()
    for i, f in enumerate(frames):
        if is_ours(f) and f.sa != 254 and f.sa != current:
            current = f.sa
            ours_sa.add(f.sa)
            nxt = next((g for g in frames[i + 1 :] if g.sa == current and not is_claim(g)),
                       None)
            if nxt is not None:
                gaps.append(nxt.t - f.t)
                if nxt.t - f.t < CLAIM_WAIT_S:
                    problems.append(f"claim of {current}: {nxt.line} after "
                                    f"{(nxt.t - f.t) * 1e3:.1f} ms")
        elif is_claim(f) and not is_ours(f) and f.sa == current:
            rival = int.from_bytes(f.data, "little")
            if rival < ECU_NAME.to_int():
                lost, current = current, None
                late = [g.t - f.t for g in frames[i + 1 :]
                        if g.sa == lost and not is_claim(g) and g.t - f.t < 5.0]
                reactions.append(max(late, default=0.0))
                if late and max(late) > LOSS_REACTION_S and real_time:
                    problems.append(f"lost {lost}: still sending from it "
                                    f"{max(late) * 1e3:.0f} ms later")
    for i, f in enumerate(frames):
        if f.sa in ours_sa and f.da == 0xFF and tp_cm(f, TP_BAM):
            packets = f.data[3]
            dts = [g for g in frames[i + 1 :] if g.pgn == PGN_TP_DT and g.sa == f.sa
                   and g.da == 0xFF][:packets]
            times = [f.t] + [g.t for g in dts]
            for a, b in itertools.pairwise(times):
                bam_gaps.append(b - a)
                if b - a < 0.050 - 0.002 or (b - a > 0.200 and real_time):
                    problems.append(f"BAM of {int.from_bytes(f.data[5:8], 'little')} from "
                                    f"{f.sa}: {(b - a) * 1e3:.1f} ms between packets")
    vcan_measured["claim → first other frame, every claim"] = (
        ", ".join(f"{g * 1e3:.0f}" for g in gaps) + " ms")
    vcan_measured["lost address → last frame from it"] = (
        ", ".join(f"{r * 1e3:.0f}" for r in reactions) + " ms")
    if bam_gaps:
        vcan_measured["BAM packet gaps, all BAMs of the ECU"] = (
            f"{len(bam_gaps)} gaps, {min(bam_gaps) * 1e3:.1f}..{max(bam_gaps) * 1e3:.1f} ms")
    if not real_time:
        vcan_measured["claims/BAMs: upper bounds"] = (
            "not judged (the guest is too slow for real-time figures); lower bounds judged")
    assert len(gaps) >= 2 and reactions and bam_gaps, "the module saw too few events to judge"
    assert not problems, "\n".join(problems)
