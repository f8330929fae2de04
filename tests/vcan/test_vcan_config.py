"""`prism-ecu run` and the terminal tool as separate processes on vcan0, one ECU session for the
whole module (an ECU start costs the guest about a minute):

1. a wrong Helmert written with `prism-ecu helmert set`, then the right one: no fix on the bus
   (129029 with its 129542 σ) is ever wrong by more than 3σ for the transform in force, and the
   fix is RTK again within the heading-convergence time, at the scenario's true tip;
2. a request flood while a tool unlocks and reads the status (in this process);
3. configure with the real CLI (scan, set, an out-of-range set, get, status, save) while two
   attacker processes send spoofed writes with the tool's address: refused, counted, nothing
   changed; the saved file holds what was set. (That a saved configuration is in force after an
   ECU restart is bus-independent: tests/cli/test_restart_keeps_config.py.)

The tests run in file order: the recovery needs the scenario's motion (the pole is rocked from
15 s to 87 s; the heading search needs motion), the flood needs the fix the lever-arm change of
test 3 restarts. A reader thread in this process records what the ECU sends (a kernel filter on
its address); every wait has a deadline sized by the guest's measured slowdown (guest_speed.py).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
from guest_speed import SPEED

from prism_ecu.clock import MonotonicClock
from prism_ecu.config import protocol as p
from prism_ecu.config.model import HelmertConfig, config_to_dict, parse_config
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName
from prism_ecu.isobus.requests import REQUESTER_BURST_FRAMES, REQUESTER_RATE_FRAMES_PER_S
from prism_ecu.nmea2000 import dbc
from prism_ecu.nmea2000.geodesy import Geodesy, GeoReference
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029
from prism_ecu.sim import simulate
from prism_ecu.tool.client import BusNode, ConfigClient

pytestmark = pytest.mark.vcan

KEY_HEX = "5e" * 32
ECU_SA, TOOL_SA = 0x80, 0xF9  # the ECU's preferred address, the tool's (service tool #1)
PGN_CLAIM, PGN_POSITION, PGN_PRODUCT_INFO = 60928, 129025, 126996
PGN_GNSS, PGN_NOISE = 129029, 129542
# 129542 goes out right after the 129029 of the same SID, both at 1 Hz: a 129542 of that SID
# within this of it is its pair (the next 129029 has the next SID)
PAIR_S = 0.9
HERE = Path(__file__).resolve().parent
ATTACKER = HERE / "attacker_spoof_write.py"
# The ECU's scenario: `run --sim pole --seed 0` (90 s, the tip fixed, the rod still until
# 14.8 s, then rocked with pauses ≤ 1.5 s until 86.7 s). The test's own copy of it gives the
# configuration and the true tip (same seed: the same tip and configuration at any length).
SIM_SEED = 0
ECU_DURATION_S = 1200  # the ECU ends by itself after this, whatever happens to the test run

# Deadlines: protocol + the work at host speed × the measured slowdown (guest_speed.py).
# ECU start: imports and a 90 s pole simulation (≈ 1 s on the host, 9p costs counted as 4 s),
# then the 500 ms of the claim procedure.
STARTUP_S = SPEED.allow(0.5, 4.0)
# One tool command: its imports (≈ 0.3 s on the host), its own address claim (250 ms + the
# request), then one request/answer (TP both ways for the larger ones).
TOOL_TIMEOUT_S = SPEED.allow(0.5 + 1.25, 1.5)
# The tool's per-reply time-out (--timeout): a TP session T1..T3 ≤ 1.25 s, plus the ECU's work.
# With --address the tool stops listening for the ECU's claim as soon as it has heard it.
TOOL_REPLY_S = SPEED.allow(1.25, 0.2)
# `scan` listens this long, twice (claims, then 126996): each answer is due within J1939-21's
# Tr = 200 ms plus the ECU's work for it.
SCAN_LISTEN_S = SPEED.allow(0.2, 0.1)
# Claim → first valid fix: the idle calibration lasts the scenario's still start (14.8 s of
# data, real time at any CPU speed), the ESKF's heading search then needs ≈ 2 s of motion
# (docs/eskf.md "Initial heading"); 129029 comes at 1 Hz.
FIRST_FIX_S = SPEED.allow(14.8 + 5.0 + 1.0, 1.0)
# The right Helmert back → RTK again: the heading-convergence time, the same bound as the
# simulated-clock recovery test (tests/fusion/test_recovery.py: 15 s of data; 3.4 s measured,
# docs/eskf.md "Configuration changes"), plus one 129029 period; the ECU's work is the commit
# and catching up on the samples that arrived meanwhile.
RECOVER_S = SPEED.allow(15.0 + 1.0, 0.5)
FIXES_COMPARED = 3  # valid 129029 before the change and after the recovery
SIGMAS = 3.0  # no fix may be wrong by more than this many of its stated σ
SAME_FIX_M = 0.01  # the mean fix after the recovery vs before the change (pole: ≈ 1 mm RMS)
# The wrong transform: 25° about the vertical and 0.5 m off (a set-up from the wrong
# backsight and control point); the right one is the scenario's (identity).
WRONG_ROTATION_RAD = (0.0, 0.0, math.radians(25.0))
WRONG_TRANSLATION_M = (0.5, -0.3, 0.0)
# --- the request flood (test 2) ---
# cangen sends requests for Product Information (126996) to the ECU from FLOOD_SA, paced as a
# wire would carry them: a 250 kbit/s bus carries ≈ 1 800 such frames a second, the guest runs
# the ECU's Python `slowdown` times slower, so the flood runs at 1 800 ÷ slowdown frames a
# second (the ECU spends as much of its CPU on it as on a full bus on the host). cangen's gap
# is whole milliseconds (can-utils 2020.11), so the rate is 1000 / gap.
FLOOD_SA = 0x10
BUS_FRAMES_PER_S = 1800.0
FLOOD_GAP_MS = max(1, round(1000.0 / max(100.0, BUS_FRAMES_PER_S / SPEED.slowdown)))
FLOOD_FRAMES_PER_S = 1000.0 / FLOOD_GAP_MS
FLOOD_S = 12.0
UNLOCK_AFTER_S = 3.0  # into the flood
FLOOD_ID = J1939Id(6, 59904, FLOOD_SA, ECU_SA).to_can_id()  # request 126996, priority 6
# The unlock: challenge + 20-byte TP reply, 52-byte TP response + ACK, then READ_STATUS
UNLOCK_TIMEOUT_S = SPEED.allow(2.0, 0.3)
GAP_LIMIT_S = 0.150
# --- spoofed writes (test 3) ---
NOT_AUTHENTIC, MAC_WRONG = 0x11, 1
# The attacker: python + python-can imports, then one TP transfer and the one-frame NACK.
ATTACK_TIMEOUT_S = SPEED.allow(1.25 + 1.25, 1.5)


def prism(*argv: str) -> list[str]:
    return [sys.executable, "-m", "prism_ecu.cli.main", *argv]


def tool(channel: str, *argv: str, address: int | None = ECU_SA,
         timeout_s: float = TOOL_REPLY_S) -> tuple[int, dict]:
    """One `prism-ecu` tool command as typed in a shell: (exit status, its --json document).
    ``address=None`` lets the tool find the GNSS device itself (it listens out --timeout)."""
    target = ("--address", str(address)) if address is not None else ()
    r = subprocess.run(prism(*argv, *target, "--json", "--timeout", f"{timeout_s:.1f}", "-i",
                             "socketcan", "-c", channel),
                       capture_output=True, text=True, timeout=TOOL_TIMEOUT_S + 2 * timeout_s,
                       env={**os.environ, "PRISM_ECU_KEY": KEY_HEX})
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"no JSON from {argv}: {r.stdout}\n{r.stderr}"
    return r.returncode, json.loads(lines[-1])


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


@dataclass(frozen=True)
class Fix:
    """One 129029 with the σ of its 129542 (same SID); position None for "no fix"."""

    t: float  # wall-clock time the 129029's last frame was sent (kernel stamp)
    method: int
    lat_deg: float | None
    lon_deg: float | None
    h_m: float | None
    sigma_lat_m: float | None
    sigma_lon_m: float | None
    sigma_alt_m: float | None

    @property
    def rtk(self) -> bool:
        return self.method in (GnssMethod.RTK_FIXED, GnssMethod.RTK_FLOAT)


class Recorder:
    """Frames from the ECU's address only (a kernel filter: a flood never reaches Python),
    stamped by the kernel when they were sent (wall clock), kept per PGN."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="socketcan", channel=channel, can_filters=[
            {"can_id": ECU_SA, "can_mask": 0xFF, "extended": True}])
        self._by_pgn: dict[int, list[tuple[float, int, bytes]]] = {}
        self._cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop:
            m = self.bus.recv(0.1)
            if m is None or not m.is_extended_id:
                continue
            pgn = J1939Id.from_can_id(m.arbitration_id).pgn
            with self._cond:
                self._by_pgn.setdefault(pgn, []).append((m.timestamp, m.arbitration_id,
                                                         bytes(m.data)))
                self._cond.notify_all()

    def of_pgn(self, pgn: int, t0: float = 0.0, t1: float = math.inf) -> list[tuple[float, bytes]]:
        with self._cond:
            return [(t, d) for t, _, d in self._by_pgn.get(pgn, ()) if t0 <= t < t1]

    def wait_pgn(self, pgn: int, timeout_s: float, after_s: float = 0.0) -> float:
        """The send time of the first ``pgn`` frame sent at or after ``after_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for t, _, _ in self._by_pgn.get(pgn, ()):
                    if t >= after_s:
                        return t
                left = deadline - time.monotonic()
                if left <= 0:
                    pytest.fail(f"no PGN {pgn} from the ECU within {timeout_s:.1f} s")
                self._cond.wait(left)

    def fixes(self, t0: float = 0.0) -> list[Fix]:
        """Every 129029 sent since ``t0``, reassembled, with its 129542 σ (None if none)."""
        with self._cond:
            frames = sorted(f for pgn in (PGN_GNSS, PGN_NOISE)
                            for f in self._by_pgn.get(pgn, ()) if f[0] >= t0)
        rx = FastPacketReceiver({PGN_GNSS, PGN_NOISE})
        gnss, noise = [], []
        for t, can_id, data in frames:
            msg = rx.on_frame(CanFrame(can_id, data), t)
            if msg is None:
                continue
            if msg.pgn == PGN_GNSS:
                gnss.append((t, decode_129029(msg.payload)))
            else:
                noise.append((t, dbc.decode_payload(PGN_NOISE, msg.payload)))
        out = []
        for i, (t, g) in enumerate(gnss):  # its 129542: the same SID, sent right after it
            near = [(abs(tn - t), n) for tn, n in noise if n["sid"] == g.sid
                    and abs(tn - t) < PAIR_S]
            if not near and i == len(gnss) - 1:
                break  # the newest 129029's 129542 is not in yet: not a complete fix so far
            n = min(near, key=lambda x: x[0])[1] if near else {}
            out.append(Fix(t, int(g.method), g.latitude_deg, g.longitude_deg, g.altitude_m,
                           n.get("std_lat_error"), n.get("std_lon_error"),
                           n.get("std_alt_error")))
        return out

    def wait_fixes(self, count: int, timeout_s: float, after_s: float,
                   pred: Callable[[Fix], bool] = lambda f: f.rtk) -> list[Fix]:
        """The first ``count`` fixes sent after ``after_s`` that satisfy ``pred``."""
        deadline = time.monotonic() + timeout_s
        while True:
            got = [f for f in self.fixes(after_s) if pred(f)]
            if len(got) >= count:
                return got[:count]
            if time.monotonic() > deadline:
                seen = [(round(f.t - after_s, 1), f.method) for f in self.fixes(after_s)]
                pytest.fail(f"{len(got)} of {count} RTK fixes within {timeout_s:.1f} s; "
                            f"129029 seen (s, method): {seen}")
            time.sleep(0.5)  # polling the recorder; each fix comes at 1 Hz

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5.0)
        self.bus.shutdown()


@dataclass
class PoleEcu:
    """The module's ECU process (`prism-ecu run --sim pole --config ...`) and what it sent."""

    proc: subprocess.Popen
    rec: Recorder
    config_path: Path
    output: Path
    t_claim: float  # wall-clock time of its address claim
    geo: Geodesy
    tip_n_m: np.ndarray  # the scenario's true tip (POI), frame N (ENU), m

    def check(self) -> None:
        """Fail the test if the ECU died (its simulated source never runs out)."""
        if self.proc.poll() is not None:
            tail = "\n".join(self.output.read_text(errors="replace").splitlines()[-30:])
            pytest.fail(f"prism-ecu exited with {self.proc.returncode}:\n{tail}")

    def error_m(self, fix: Fix, p_n_m: np.ndarray) -> np.ndarray:
        """The fix minus ``p_n_m``: north, east, up in m (local scale of the geo-reference)."""
        assert fix.lat_deg is not None and fix.lon_deg is not None and fix.h_m is not None
        lat, lon, h = self.geo.to_geodetic(*p_n_m)
        lat_n, _, _ = self.geo.to_geodetic(p_n_m[0], p_n_m[1] + 1.0, p_n_m[2])
        _, lon_e, _ = self.geo.to_geodetic(p_n_m[0] + 1.0, p_n_m[1], p_n_m[2])
        return np.array([(fix.lat_deg - lat) / (lat_n - lat),
                         (fix.lon_deg - lon) / (lon_e - lon), fix.h_m - h])

    def error_sigmas(self, fix: Fix, p_n_m: np.ndarray) -> float:
        """The fix's largest error against ``p_n_m`` per axis, in its own stated σ."""
        errors = self.error_m(fix, p_n_m)
        sigmas = (fix.sigma_lat_m, fix.sigma_lon_m, fix.sigma_alt_m)
        assert all(s is not None and s > 0 for s in sigmas), f"no σ (129542) for {fix}"
        return max(abs(e) / s for e, s in zip(errors, sigmas, strict=True))  # type: ignore[operator]


@pytest.fixture(scope="module")
def pole(tmp_path_factory, vcan_ready, vcan_channel) -> Iterator[PoleEcu]:
    """One ECU for the module: the pole scenario's configuration with a key, the ESKF (the
    scenario's estimator: its restart on a new Helmert is what test 1 checks; on the C core
    it costs about as much CPU as the ACF the other tier ECUs run, docs/vcan.md)."""
    folder = tmp_path_factory.mktemp("pole")
    (folder / "prism.key").write_text(KEY_HEX + "\n")
    sim = simulate("pole", seed=SIM_SEED, duration_s=40)
    config = parse_config(sim.config)
    assert config.attitude.estimator == "eskf" and config.helmert == HelmertConfig()
    cfg = config_to_dict(config)
    cfg["security"] = {"key_file": "prism.key"}
    path = folder / "prism.toml"
    path.write_text(dump_toml(cfg))
    assert config.geo is not None
    geo = Geodesy(GeoReference(mode=config.geo.mode, origin=config.geo.origin,
                               epsg=config.geo.epsg, datum_code=config.geo.datum_code))
    tip = np.asarray(sim.truth.p_poi_n_m)
    assert np.ptp(tip, axis=0).max() < 1e-9  # the pole stands on its tip
    rec = Recorder(vcan_channel)
    output = folder / "ecu.out"
    with output.open("w") as out:
        proc = subprocess.Popen(prism("run", "--sim", "pole", "--seed", str(SIM_SEED), "--config",
                                      str(path), "--duration", str(ECU_DURATION_S), "--quiet",
                                      "-i", "socketcan", "-c", vcan_channel),
                                stdout=out, stderr=subprocess.STDOUT, text=True)
    try:
        t_claim = rec.wait_pgn(PGN_CLAIM, STARTUP_S)
        yield PoleEcu(proc, rec, path, output, t_claim, geo, tip[0])
    finally:
        stop(proc)
        rec.close()


def test_wrong_then_right_helmert_through_the_tool(pole, vcan_channel, vcan_measured):
    pole.check()
    rec, right = pole.rec, pole.tip_n_m
    wrong = Helmert.from_parameters(1.0, WRONG_ROTATION_RAD, WRONG_TRANSLATION_M).apply(right)
    before = rec.wait_fixes(FIXES_COMPARED, FIRST_FIX_S, pole.t_claim)
    t_wrong_sent = time.time()
    code, doc = tool(vcan_channel, "helmert", "set", "--scale", "1", "--rotation-rad",
                     *map(str, WRONG_ROTATION_RAD), "--translation-m",
                     *map(str, WRONG_TRANSLATION_M))
    t_wrong_done = time.time()
    assert code == 0 and doc["helmert"]["rotation_rad"] == pytest.approx(WRONG_ROTATION_RAD), doc
    # the wrong transform is in force while the next command's process starts and unlocks
    t_right_sent = time.time()
    code, doc = tool(vcan_channel, "helmert", "set", "--scale", "1", "--rotation-rad", "0", "0",
                     "0", "--translation-m", "0", "0", "0")
    t_right_done = time.time()
    assert code == 0 and doc["helmert"]["translation_m"] == [0.0, 0.0, 0.0], doc
    after = rec.wait_fixes(FIXES_COMPARED, RECOVER_S, t_right_done)
    pole.check()
    recovered_s = after[0].t - t_right_done

    # Every fix with a position, from the first on, is within 3σ of the tip in the frame in
    # force: the right one, the wrong one, and either while a command is under way.
    def frames_at(t: float) -> list[np.ndarray]:
        if t < t_wrong_sent or t >= t_right_done:
            return [right]
        if t_wrong_done <= t < t_right_sent:
            return [wrong]
        return [right, wrong]

    fixes = [f for f in rec.fixes(pole.t_claim) if f.t < after[-1].t + 0.5]
    worst = {}
    for f in fixes:
        if f.lat_deg is None:
            assert not f.rtk, f  # "no fix" carries no position, and a position is RTK
            continue
        k = min(pole.error_sigmas(f, ref) for ref in frames_at(f.t))
        worst[f.t] = k
        assert k <= SIGMAS, (f"a fix {k:.1f} σ from the tip in force, {f.t - t_wrong_sent:+.1f} "
                             f"s from the wrong Helmert: {f}")
    during = [f for f in fixes if t_wrong_sent <= f.t < t_right_done]
    at_wrong = [f for f in during if f.rtk and pole.error_sigmas(f, wrong) <= SIGMAS]
    vcan_measured["Helmert wrong → right (tool)"] = (
        f"129029 from the wrong Helmert sent to the right one returned: {len(during)} in "
        f"{t_right_done - t_wrong_sent:.1f} s, no fix {sum(not f.rtk for f in during)}, RTK at "
        f"the wrong frame's tip {len(at_wrong)}; RTK again {recovered_s:.1f} s after the tool "
        f"returned (bound {RECOVER_S:.0f} s); worst fix {max(worst.values()):.2f} σ (bound "
        f"{SIGMAS:g})")
    # the positions are right again: the tip, and where the fix was before the change
    for f in [*before, *after]:
        assert pole.error_sigmas(f, right) <= SIGMAS, f
    was = np.mean([pole.error_m(f, right) for f in before], axis=0)
    now = np.mean([pole.error_m(f, right) for f in after], axis=0)
    assert np.linalg.norm(now - was) < SAME_FIX_M, (was, now)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_tool_unlocks_and_129025_goes_on_through_a_request_flood(pole, vcan_channel,
                                                                  vcan_measured):
    """``cangen`` floods the ECU with requests for 126996 while the tool (this process) unlocks
    and reads the status; 129025 goes on and the answers stay within the per-requester budget
    (docs/network_management.md), counted frame by frame. 129025's 10 Hz and 150 ms are judged
    in full only where the guest proves fast enough (``GuestSpeed.judges_real_time``);
    elsewhere the rate must stay above half and the gaps within the slowed deadline."""
    cangen = shutil.which("cangen")
    if cangen is None:
        pytest.fail("cangen (can-utils) not found")
    pole.check()
    rec = pole.rec
    # the tool hears what is addressed to it and the address claims, not the flood
    tool_bus = can.Bus(interface="socketcan", channel=vcan_channel, can_filters=[
        {"can_id": 0xF900, "can_mask": 0xFF00, "extended": True},
        {"can_id": 0xEE0000, "can_mask": 0xFF0000, "extended": True}])
    flood = None
    try:
        rec.wait_pgn(PGN_POSITION, RECOVER_S, after_s=time.time())
        claims = [d for _, d in rec.of_pgn(PGN_CLAIM)]
        assert claims, f"the ECU does not hold 0x{ECU_SA:02X}"
        ecu_name = IsoName.from_bytes(claims[-1])
        node = BusNode(tool_bus, MonotonicClock())
        node.claim()
        count = round(FLOOD_FRAMES_PER_S * FLOOD_S)
        cpu0 = _cpu_s(pole.proc.pid)
        t0 = time.time()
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
        t1 = time.time()
        cpu = (_cpu_s(pole.proc.pid) - cpu0) / (t1 - t0)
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
        pole.check()
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait()
        tool_bus.shutdown()


def test_configure_through_the_tool_and_spoofed_writes_are_refused(pole, vcan_channel,
                                                                    can_utils):
    """Scan, set, spoofed writes, out-of-range set, get, status, save. While the tool (a
    `prism-ecu config set` process) holds the unlock at its address, two attacker processes
    send writes with that source address — a one-frame YAW_RESET by `cansend` and a
    SET_LEVER_ARMS by TP RTS/CTS with a forged authenticator (attacker_spoof_write.py,
    python-can). Both are refused NOT_AUTHENTIC, counted in the status, and the lever arm in
    force (the POI the tractor steers by) stays as the tool set it (docs/config_protocol.md
    §6.2)."""
    pole.check()
    code, doc = tool(vcan_channel, "scan", address=None, timeout_s=SCAN_LISTEN_S)
    assert code == 0 and any(d["address"] == ECU_SA and d["function"] == 145
                             for d in doc["devices"]), doc
    code, doc = tool(vcan_channel, "config", "set", "geometry.lever_arm_imu_to_poi_m",
                     "0.01", "-0.02", "-1.25")
    assert code == 0 and doc["value"] == pytest.approx([0.01, -0.02, -1.25]), doc
    # the tool at 0xF9 now holds the unlock (60 s)
    # attacker 1: one frame from 0xF9, YAW_RESET to pi/2 without any authenticator
    yaw = f"18EF{ECU_SA:02X}{TOOL_SA:02X}#0058121551D85C09"
    done = subprocess.run([can_utils["cansend"], vcan_channel, yaw], capture_output=True,
                          text=True, timeout=20)
    assert done.returncode == 0, done.stderr
    # attacker 2: a TP write from 0xF9 moving the POI, with a forged MAC
    r = subprocess.run([sys.executable, str(ATTACKER), vcan_channel, hex(ECU_SA),
                        hex(TOOL_SA), f"{ATTACK_TIMEOUT_S:.1f}"], capture_output=True,
                       text=True, timeout=ATTACK_TIMEOUT_S + 30)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert r.returncode == 0 and lines, f"attacker: {r.stdout}\n{r.stderr}"
    reply = json.loads(lines[-1])
    assert reply.get("ok") is False, reply
    assert (reply["nack"], reply["detail"]) == (NOT_AUTHENTIC, MAC_WRONG), reply
    code, doc = tool(vcan_channel, "config", "set", "geometry.lever_arm_imu_to_poi_m",
                     "0", "0", "-25")  # out of range: NACK, nothing changes
    assert code == 1 and doc["reason"] == "OUT_OF_RANGE", doc
    code, doc = tool(vcan_channel, "config", "get", "geometry.lever_arm_imu_to_poi_m")
    assert code == 0 and doc["value"] == pytest.approx([0.01, -0.02, -1.25]), doc
    code, doc = tool(vcan_channel, "status")
    assert code == 0 and "KEY_CONFIGURED" in doc["flags"], doc
    assert doc["counters"]["mac_failures"] == 2, doc  # both attacks, nothing else
    assert doc["counters"]["replays"] == 0, doc
    code, doc = tool(vcan_channel, "config", "save")
    assert code == 0, doc
    assert "-1.25" in pole.config_path.read_text()
    pole.check()
