"""Address-claim attacks against the real ECU process on vcan0 (docs/network_management.md).

One ``prism-ecu run --sim tractor`` process (real time, the light settings of
tests/vcan/test_vcan_ecu.py) is shared by the module; the attacker is this test process on a
python-can socketcan bus, and a reader thread on another socket records what went over the
kernel's vcan0. In file order:

  1  a node claims another address with the ECU's exact NAME: the ECU keeps its address,
     re-asserts it, never sends from the other one and goes on broadcasting 129025;
  2  a squatter takes the ECU's address, then answers every claim of the ECU with a new lower
     NAME at that address: the ECU moves through its range, sends Cannot Claim, sends nothing
     else meanwhile; once the squatter stops it re-learns the bus and broadcasts 129025 again
     within 30 s.

Every wait has a deadline sized by the measured guest speed (guest_speed.py); nothing sleeps
to let time pass.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from guest_speed import SPEED
from test_vcan_ecu import SIM_PARAMS

from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.name import IsoName

pytestmark = pytest.mark.vcan

REPO = Path(__file__).resolve().parents[2]
ECU_NAME = IsoName.gnss_nmea2000(identity_number=1, manufacturer_code=0)  # run's default
ECU_NAME_BYTES = ECU_NAME.to_bytes()
ADDRESS_RANGE = range(128, 236)  # 128..235, industry group 2
PGN_CLAIM, PGN_REQUEST, PGN_POSITION = 60928, 59904, 129025
DUPLICATE_SA = 0x90
BACK_ON_BUS_TARGET_S = 30.0  # the target after a squatting attack ends
RELEARN_INTERVAL_S = 10.0  # address_claim.RELEARN_INTERVAL_S

# Deadlines: protocol time + the ECU's host work scaled by the guest's slowdown.
ECU_START_TIMEOUT_S = SPEED.allow(0.5, 5.0)
FIRST_POSITION_TIMEOUT_S = SPEED.allow(20.0, 1.0)
RECV_TIMEOUT_S = SPEED.allow(0.2 + 0.153 + 0.25, 0.1)  # one answer of the ECU
# 108 addresses, each lost after the 0..153 ms delay and the squatter's answer
CANNOT_CLAIM_TIMEOUT_S = SPEED.allow(len(ADDRESS_RANGE) * 0.153 + 1.0,
                                     len(ADDRESS_RANGE) * 0.01)
BACK_TIMEOUT_S = BACK_ON_BUS_TARGET_S + SPEED.allow(0.0, 1.0)


@dataclass(frozen=True)
class Seen:
    """One frame read from vcan0, with the monotonic time it was read."""

    t: float
    frame: CanFrame

    @property
    def ident(self) -> J1939Id:
        return J1939Id.from_can_id(self.frame.can_id)


def is_ecu_claim(s: Seen, unicast: bool = True) -> bool:
    """A claim with the ECU's NAME (from a unicast SA, or from 254 = Cannot Claim)."""
    return (s.ident.pgn == PGN_CLAIM and s.frame.data == ECU_NAME_BYTES
            and (s.ident.source < 254) == unicast)


class Recorder:
    """Reads vcan0 on its own socket in a thread; ``on_frame`` hooks let the attacker react."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="socketcan", channel=channel)
        self.seen: list[Seen] = []
        self.hooks: list[Callable[[Seen], None]] = []
        self._cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop:
            m = self.bus.recv(0.1)
            if m is None or not m.is_extended_id or m.is_error_frame:
                continue
            s = Seen(time.monotonic(), CanFrame(m.arbitration_id, bytes(m.data)))
            for hook in list(self.hooks):
                hook(s)
            with self._cond:
                self.seen.append(s)
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.seen)

    def since(self, index: int) -> list[Seen]:
        with self._cond:
            return self.seen[index:]

    def wait_for(self, pred: Callable[[Seen], bool], timeout_s: float, since: int) -> Seen:
        deadline = time.monotonic() + timeout_s
        i = since
        with self._cond:
            while True:
                while i < len(self.seen):
                    s = self.seen[i]
                    i += 1
                    if pred(s):
                        return s
                left = deadline - time.monotonic()
                if left <= 0:
                    tail = "\n  ".join(f"{x.ident} {x.frame.data.hex()}"
                                       for x in self.seen[-20:])
                    pytest.fail(f"nothing matching within {timeout_s:.1f} s; last:\n  {tail}")
                self._cond.wait(left)

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5.0)
        self.bus.shutdown()


def claim_frame(name_int: int, source: int) -> can.Message:
    ident = J1939Id(6, PGN_CLAIM, source, 0xFF)
    return can.Message(arbitration_id=ident.to_can_id(), is_extended_id=True,
                       data=name_int.to_bytes(8, "little"))


@pytest.fixture(scope="module")
def ecu(vcan_ready, vcan_channel, tmp_path_factory):
    exe = Path(sys.executable).with_name("prism-ecu")
    if not exe.exists():
        pytest.fail(f"{exe} not found: the tier needs the project venv")
    rec = Recorder(vcan_channel)
    attacker = can.Bus(interface="socketcan", channel=vcan_channel)
    out = tmp_path_factory.mktemp("ecu") / "prism-ecu.out"
    with open(out, "w") as fh:
        proc = subprocess.Popen(
            [str(exe), "run", "--sim", "tractor", *SIM_PARAMS, "--seed", "1", "--duration", "900",
             "--quiet",
             "--set", 'attitude.estimator="acf"', "-i", "socketcan", "-c", vcan_channel],
            stdout=fh, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        rec.wait_for(is_ecu_claim, ECU_START_TIMEOUT_S, 0)
        rec.wait_for(lambda s: s.ident.pgn == PGN_POSITION, FIRST_POSITION_TIMEOUT_S, 0)
        yield rec, attacker
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        attacker.shutdown()
        rec.close()


def current_address(rec: Recorder) -> int:
    claims = [s for s in rec.since(0) if is_ecu_claim(s)]
    return claims[-1].ident.source


def held_by_the_rules(seen: list[Seen], data: Seen) -> bool:
    """Whether the ECU's last claim of ``data``'s address before it went unanswered by another
    claim of that address for 250 ms (then the ECU held it when it sent ``data``)."""
    sa = data.ident.source
    ours = [s for s in seen if is_ecu_claim(s) and s.ident.source == sa and s.t <= data.t]
    if not ours:
        return False
    t_claim = ours[-1].t
    rivals = [s.t for s in seen if s.ident.pgn == PGN_CLAIM and s.ident.source == sa
              and s.frame.data != ECU_NAME_BYTES and s.t >= t_claim]
    return not rivals or rivals[0] - t_claim > 0.25


def test_duplicate_name_from_another_address(ecu):
    rec, attacker = ecu
    sa = current_address(rec)
    mark = rec.mark()
    attacker.send(claim_frame(ECU_NAME.to_int(), DUPLICATE_SA))
    # our own duplicate is on the log too (another socket): wait for the ECU's answer
    answer = rec.wait_for(lambda s: is_ecu_claim(s) and s.ident.source != DUPLICATE_SA,
                          RECV_TIMEOUT_S, mark)
    assert answer.ident.source == sa  # re-asserted where it is, not at the duplicate's SA
    rec.wait_for(lambda s: s.ident.pgn == PGN_POSITION and s.ident.source == sa,
                 RECV_TIMEOUT_S, rec.mark())  # still broadcasting from its address
    from_duplicate_sa = [s for s in rec.since(mark) if s.ident.source == DUPLICATE_SA]
    assert len(from_duplicate_sa) == 1  # only the attacker's claim: nothing from the ECU


def test_squatter_until_cannot_claim_then_back_within_30_s(ecu):
    rec, attacker = ecu
    sa = current_address(rec)
    fresh = itertools.count(1)  # NAME values 1, 2, …: far below any real NAME
    active = threading.Event()
    active.set()

    def squat(s: Seen) -> None:
        if active.is_set() and is_ecu_claim(s):
            attacker.send(claim_frame(next(fresh), s.ident.source))

    rec.hooks.append(squat)
    mark = rec.mark()
    attacker.send(claim_frame(0, sa))  # take its address
    t_attack = time.monotonic()
    cannot = rec.wait_for(lambda s: is_ecu_claim(s, unicast=False), CANNOT_CLAIM_TIMEOUT_S,
                          mark)
    # a re-learn round (its own request from 254) comes within the interval, and the
    # squatter drives it to Cannot Claim again; the attack ends right after that, the worst
    # moment (the next re-learn is a whole interval away)
    i_cannot = rec.since(0).index(cannot)
    relearn = rec.wait_for(lambda s: s.ident.pgn == PGN_REQUEST and s.ident.source == 254,
                           RELEARN_INTERVAL_S + RECV_TIMEOUT_S, i_cannot + 1)
    again = rec.wait_for(lambda s: is_ecu_claim(s, unicast=False), CANNOT_CLAIM_TIMEOUT_S,
                         rec.since(0).index(relearn) + 1)
    active.clear()
    t_end = time.monotonic()
    stop_mark = rec.mark()
    back = rec.wait_for(lambda s: s.ident.pgn == PGN_POSITION, BACK_TIMEOUT_S, stop_mark)
    held = back.ident.source
    assert held in ADDRESS_RANGE
    during = rec.since(mark)[: stop_mark - mark]
    # Never from an address it does not hold: a data frame from an address is allowed only in
    # flight right after the first theft, or if the ECU held that address by the rules (its
    # claim stood unanswered for the 250 ms window, a slow guest loop may see it so).
    assert not [s for s in during if s.ident.source in ADDRESS_RANGE
                and s.ident.pgn != PGN_CLAIM and s.t > t_attack + RECV_TIMEOUT_S
                and not held_by_the_rules(during, s)]
    print(f"\nsquatter: Cannot Claim after {cannot.t - t_attack:.1f} s, re-learn "
          f"{relearn.t - cannot.t:.1f} s later, Cannot Claim again {again.t - relearn.t:.1f} s "
          f"after it; {next(fresh) - 1} squatter claims; 129025 again {back.t - t_end:.1f} s "
          f"after the attack ended, from SA {held}")
    assert back.t - t_end <= BACK_TIMEOUT_S
