"""A request flood on vcan0 against the real ECU process: ``cangen`` (can-utils, C) sends
requests for Product Information (126996) to the ECU from one address, paced as a wire would
carry them, while the configuration tool (this process, python-can socketcan) unlocks and
reads the status, and a reader thread records what the ECU sends.

Checked: the tool unlocks and reads the status within 2 s (plus the guest's slowdown on the
ECU's work); the ECU goes on broadcasting 129025; its answers to the flood stay within the
per-requester answer budget (docs/network_management.md), counted frame by frame.

Pacing: a 250 kbit/s bus carries ≈ 1 800 such frames a second. The guest runs the ECU's Python
``slowdown`` times slower than the host (guest_speed.py), so the flood runs at
1 800 ÷ slowdown frames a second: the ECU spends as much of its CPU on it as it would on a full
bus on the host. 129025's 10 Hz and 150 ms are judged in full only where the guest proves fast
enough (``GuestSpeed.judges_real_time``); elsewhere the rate must stay above half and the gaps
within the slowed deadline. Nothing sleeps to let time pass: every wait has a deadline.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import can
import pytest
from guest_speed import SPEED
from test_vcan_config import KEY_HEX, start_ecu, stop

from prism_ecu.clock import MonotonicClock
from prism_ecu.config import protocol as p
from prism_ecu.config.model import config_to_dict, parse_config
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.requests import REQUESTER_BURST_FRAMES, REQUESTER_RATE_FRAMES_PER_S
from prism_ecu.sim import simulate
from prism_ecu.tool.client import BusNode, ConfigClient

pytestmark = pytest.mark.vcan

ECU_SA, FLOOD_SA = 0x80, 0x10
PGN_CLAIM, PGN_POSITION, PGN_PRODUCT_INFO = 60928, 129025, 126996
BUS_FRAMES_PER_S = 1800.0
# cangen's gap is whole milliseconds (can-utils 2020.11), so the rate is 1000 / gap
FLOOD_GAP_MS = max(1, round(1000.0 / max(100.0, BUS_FRAMES_PER_S / SPEED.slowdown)))
FLOOD_FRAMES_PER_S = 1000.0 / FLOOD_GAP_MS
FLOOD_S = 12.0
UNLOCK_AFTER_S = 3.0  # into the flood
# request 126996 (PGN 0x01F014, little-endian) from FLOOD_SA to the ECU, priority 6
FLOOD_ID = J1939Id(6, 59904, FLOOD_SA, ECU_SA).to_can_id()
FIRST_POSITION_TIMEOUT_S = SPEED.allow(20.0, 1.0)
# The unlock: challenge + 20-byte TP reply, 52-byte TP response + ACK, then READ_STATUS
UNLOCK_TIMEOUT_S = SPEED.allow(2.0, 0.3)
GAP_LIMIT_S = 0.150


class Recorder:
    """Frames from the ECU's address only (a kernel filter: the flood never reaches Python),
    stamped by the kernel when they were sent."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="socketcan", channel=channel, can_filters=[
            {"can_id": ECU_SA, "can_mask": 0xFF, "extended": True}])
        self.seen: list[tuple[float, int, bytes]] = []  # (monotonic s, can id, data)
        self._cond = threading.Condition()
        self._stop = False
        self._wall_minus_mono_s = time.time() - time.monotonic()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop:
            m = self.bus.recv(0.1)
            if m is None or not m.is_extended_id:
                continue
            with self._cond:
                self.seen.append((m.timestamp - self._wall_minus_mono_s, m.arbitration_id,
                                  bytes(m.data)))
                self._cond.notify_all()

    def of_pgn(self, pgn: int, t0: float, t1: float) -> list[tuple[float, bytes]]:
        with self._cond:
            return [(t, d) for t, i, d in self.seen
                    if t0 <= t < t1 and J1939Id.from_can_id(i).pgn == pgn]

    def wait_pgn(self, pgn: int, timeout_s: float, after_s: float = 0.0) -> float:
        """The send time of the first ``pgn`` frame sent at or after ``after_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for t, i, _ in self.seen:
                    if t >= after_s and J1939Id.from_can_id(i).pgn == pgn:
                        return t
                left = deadline - time.monotonic()
                if left <= 0:
                    pytest.fail(f"no PGN {pgn} from the ECU within {timeout_s:.1f} s")
                self._cond.wait(left)

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5.0)
        self.bus.shutdown()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_tool_unlocks_and_129025_goes_on_through_a_request_flood(tmp_path, vcan_channel,
                                                                  vcan_measured):
    cangen = shutil.which("cangen")
    if cangen is None:
        pytest.fail("cangen (can-utils) not found")
    key = tmp_path / "prism.key"
    key.write_text(KEY_HEX + "\n")
    cfg = config_to_dict(parse_config(simulate("pole", seed=0, duration_s=40).config))
    cfg["security"] = {"key_file": "prism.key"}
    cfg["attitude"]["estimator"] = "acf"  # light enough for an emulated CPU
    path = tmp_path / "prism.toml"
    path.write_text(dump_toml(cfg))
    rec = Recorder(vcan_channel)
    # the tool hears what is addressed to it and the address claims, not the flood
    tool_bus = can.Bus(interface="socketcan", channel=vcan_channel, can_filters=[
        {"can_id": 0xF900, "can_mask": 0xFF00, "extended": True},
        {"can_id": 0xEE0000, "can_mask": 0xFF0000, "extended": True}])
    ecu = start_ecu(path, vcan_channel)
    flood = None
    try:
        rec.wait_pgn(PGN_POSITION, FIRST_POSITION_TIMEOUT_S)
        claims = [d for _, d in rec.of_pgn(PGN_CLAIM, 0.0, float("inf"))]
        assert claims, f"the ECU does not hold 0x{ECU_SA:02X}"
        ecu_name = IsoName.from_bytes(claims[-1])
        node = BusNode(tool_bus, MonotonicClock())
        node.claim()
        count = round(FLOOD_FRAMES_PER_S * FLOOD_S)
        cpu0 = _cpu_s(ecu.pid)
        t0 = time.monotonic()
        flood = subprocess.Popen([cangen, vcan_channel, "-e", "-I", f"{FLOOD_ID:08X}", "-L",
                                  "3", "-D", "14F001", "-g", str(FLOOD_GAP_MS), "-n", str(count),
                                  "-p", "10"], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        node.pump(UNLOCK_AFTER_S)
        client = ConfigClient(node, ECU_SA, ecu_name, timeout_s=UNLOCK_TIMEOUT_S)
        t_unlock = time.monotonic()
        client.unlock(bytes.fromhex(KEY_HEX), deadline_s=UNLOCK_TIMEOUT_S)
        status = client.status()
        unlock_s = time.monotonic() - t_unlock
        _, err = flood.communicate(timeout=FLOOD_S * 3 + 30)
        assert flood.returncode == 0, err
        t1 = time.monotonic()
        cpu = (_cpu_s(ecu.pid) - cpu0) / (t1 - t0)
        # the reader has everything sent before t1 once it has a 129025 sent after it
        rec.wait_pgn(PGN_POSITION, SPEED.allow(0.2, 0.1), after_s=t1)
        positions = [t for t, _ in rec.of_pgn(PGN_POSITION, t0, t1)]
        rate_hz = len(positions) / (t1 - t0)
        max_gap_s = max(b - a for a, b in itertools.pairwise([t0, *positions, t1]))
        answers = rec.of_pgn(PGN_PRODUCT_INFO, t0, t1)
        figures = (f"{FLOOD_FRAMES_PER_S:.0f} requests/s for {t1 - t0:.1f} s (slowdown "
                   f"×{SPEED.slowdown:.1f}): unlock + status {unlock_s:.2f} s; 129025 "
                   f"{rate_hz:.2f} Hz, max gap {1000 * max_gap_s:.0f} ms; 126996 answer frames "
                   f"{len(answers)}; ECU CPU {cpu:.2f} s/s")
        vcan_measured["request flood"] = figures
        print("\n" + figures)
        assert p.StatusFlag.UNLOCKED_BY_YOU in status.flags
        assert unlock_s <= UNLOCK_TIMEOUT_S
        # the answers stay within one requester's budget, whatever it asks
        assert len(answers) <= REQUESTER_BURST_FRAMES + REQUESTER_RATE_FRAMES_PER_S * (t1 - t0)
        assert answers, "the ECU answered nothing: the flood did not reach it"
        if SPEED.judges_real_time(cpu):
            assert rate_hz >= 9.5 and max_gap_s <= GAP_LIMIT_S
        else:
            assert rate_hz >= 5.0 and max_gap_s <= SPEED.allow(GAP_LIMIT_S, 0.05)
        assert ecu.poll() is None, "the ECU died under the flood"
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait()
        stop(ecu)
        tool_bus.shutdown()
        rec.close()
