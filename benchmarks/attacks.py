"""Hostile-node benchmark: each attack of a small registry run against the ECU runtime.

For every attack it prints, for the attack window: the 129025 rate and its largest gap, the
ECU's CPU per second of attack, the process's memory high-water mark, the share of a
250 kbit/s bus the ECU spends answering requests, whether a configuration tool can still
unlock (challenge, 52-byte TP response, READ_STATUS) and how long after the attack ended the
ECU broadcast 129025 again.

Simulated clock (default): ECU, tool and attacker share one python-can ``virtual`` channel in
this process; the clock steps 1 ms at a time, so frame counts and gaps are exact and CPU is the
ECU's own ``step`` time. Each attack runs in a fresh child process, so the memory high-water
mark (``ru_maxrss``) is that attack's.

``--real-time``: the ECU is a ``prism-ecu run --sim tractor`` child process on a private
udp_multicast group on the loopback, started through a probe (``--ecu-probe``) that times its
loop and its 129025 hand-overs; the attacker and the tool run in this process paced to 1 ms of
wall time, the attacker held to what a 250 kbit/s wire carries (``--unpaced``: not). CPU and
VmHWM are the child's (from /proc), drops per socket from /proc/net/udp, and the machine load
and both processes' niceness are printed with every figure (``--ecu-nice 0`` gives the ECU
child a normal priority while this process runs niced). What the counters showed, and the
figures: docs/attacks.md.

Usage::

    python benchmarks/attacks.py                 # every attack, simulated clock
    python benchmarks/attacks.py --list
    python benchmarks/attacks.py --attack tp_session_flood --attack-s 10
    python benchmarks/attacks.py --real-time --attack squat_fresh_lower_names
    python benchmarks/attacks.py --real-time --ecu-nice 0 --attack request_flood_126464

Adding an attack: write a class with ``tick`` and ``on_frame`` (see :class:`Attacker`) and
decorate its factory with ``@attack("name", "one line")``.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import random
import resource
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import can

from prism_ecu.clock import MonotonicClock, SimulatedClock
from prism_ecu.config import protocol as p
from prism_ecu.config.model import config_to_dict, parse_config, with_overrides
from prism_ecu.config.security import SecurityPolicy
from prism_ecu.drivers.can_port import BusPort, from_message, to_message
from prism_ecu.drivers.multicast import local_udp_multicast, pin_to_loopback
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.harness.simulated import SimulatedSource
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.isobus.address_claim import address_claim_frame
from prism_ecu.isobus.budget import TokenBucket
from prism_ecu.isobus.frame import GLOBAL_ADDRESS, CanFrame, J1939Id
from prism_ecu.isobus.name import ADDRESS_CLAIM_PGN, IsoName
from prism_ecu.isobus.pgns import (
    GNSS_POSITION_PGN,
    PGN_LIST_PGN,
    POSITION_RAPID_PGN,
    PRODUCT_INFO_PGN,
)
from prism_ecu.isobus.requests import request_frame
from prism_ecu.isobus.transport import TP_CM_PGN, TransportError, TransportProtocol
from prism_ecu.sim import simulate
from prism_ecu.tool.client import BusNode, ConfigClient, ToolError

BUS_FRAMES_PER_S = 1800.0  # ≈ 250 kbit/s ÷ ~139 bits per stuffed 29-bit 8-byte frame
# real time: frames the wire lets through at once after this process was descheduled: 20 ms of
# a full bus (a real controller's queue drains while the application sleeps; the average stays
# at BUS_FRAMES_PER_S)
WIRE_BURST_FRAMES = 0.020 * BUS_FRAMES_PER_S
TX_QUEUE_FRAMES = 256  # real time: the attacker's transmit queue behind the wire
STEP_S = 0.001
KEY = bytes(range(32))
TOOL_ADDRESS = 0xF9
# Frames the ECU sends only because someone asked (request answers, NACKs, address claims and
# the TP control/data frames that carry long answers).
ANSWER_PGNS = frozenset({PRODUCT_INFO_PGN, PGN_LIST_PGN, 126998, 65242, 64965, 59392,
                         ADDRESS_CLAIM_PGN})


class BusView(Protocol):
    """What an attacker may know: the ECU's address and NAME (from its claims) and the tool's."""

    @property
    def ecu_address(self) -> int: ...

    @property
    def ecu_name(self) -> IsoName: ...

    @property
    def tool_address(self) -> int: ...


class Attacker(Protocol):
    """A hostile node: frames to put on the bus each 1 ms tick, and reactions to frames. Only
    attackers that use nothing but :class:`BusView` run in ``--real-time`` too."""

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        """Frames to send at ``now_s`` (called every tick while the attack runs)."""
        ...

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        """Frames to send in reaction to one frame seen on the bus (while the attack runs)."""
        ...


@dataclass(frozen=True)
class Attack:
    """One registry entry: ``make()`` builds a fresh attacker for one run."""

    name: str
    summary: str
    make: Callable[[], Attacker]
    real_time: bool = True  # False: it reads the in-process ECU's state (simulated clock only)


ATTACKS: dict[str, Attack] = {}


def attack(name: str, summary: str, real_time: bool = True
           ) -> Callable[[Callable[[], Attacker]], Callable[[], Attacker]]:
    """Register an attacker factory under ``name`` (``real_time=False``: it needs the
    in-process ECU, so ``--real-time`` skips it)."""
    def register(make: Callable[[], Attacker]) -> Callable[[], Attacker]:
        if name in ATTACKS:
            raise ValueError(f"attack {name!r} registered twice")
        ATTACKS[name] = Attack(name, summary, make, real_time)
        return make
    return register


class _RecordingPort:
    """The ECU's bus port, remembering every frame it sent and when."""

    def __init__(self, inner: BusPort, clock: SimulatedClock) -> None:
        self._inner, self._clock = inner, clock
        self.sent: list[tuple[float, CanFrame]] = []

    def send(self, frame: CanFrame) -> bool:
        ok = self._inner.send(frame)
        if ok:
            self.sent.append((self._clock.now_s(), frame))
        return ok

    def recv(self, timeout_s: float, now_s: float) -> CanFrame | None:
        return self._inner.recv(timeout_s, now_s)


class World:
    """ECU, configuration tool, attacker and a monitor on one virtual channel, simulated clock."""

    def __init__(self, seed: int = 0) -> None:
        self.sim = simulate("tractor", seed=seed)
        cfg = with_overrides(parse_config(self.sim.config), {"attitude": {"estimator": "acf"}})
        chan = f"attacks-{seed}-{random.random()}"
        self.clock = SimulatedClock(1000.0)
        self._buses = [can.Bus(interface="virtual", channel=chan) for _ in range(3)]
        ecu_bus, self._attacker_bus, self._monitor_bus = self._buses
        source = SimulatedSource(self.sim.imu, self.sim.rts, self.clock.now_s(),
                                 hold_s=self.sim.still_tail_s)
        self.ecu_port = _RecordingPort(BusPort(ecu_bus), self.clock)
        self.ecu = EcuRuntime(cfg, self.ecu_port, self.clock, source,
                              rng=random.Random(seed), security=SecurityPolicy(key=KEY))
        self.attacker: Attacker | None = None
        self.ecu_cpu_s = 0.0
        self.seen: list[tuple[float, CanFrame]] = []  # every frame, with the sim time seen
        tool_bus = can.Bus(interface="virtual", channel=chan)
        self._buses.append(tool_bus)
        self.tool = BusNode(tool_bus, self.clock, preferred_address=TOOL_ADDRESS,
                            on_idle=self.tick, rng=random.Random(seed + 1))

    @property
    def ecu_address(self) -> int:
        """The ECU's claimed address (254 while none is held)."""
        return self.ecu.stack.address

    @property
    def ecu_name(self) -> IsoName:
        """The ECU's NAME."""
        return self.ecu.stack.claimer.name

    @property
    def tool_address(self) -> int:
        """The configuration tool's address."""
        return self.tool.stack.address

    def tick(self) -> None:
        """One 1 ms step: attacker frames, one ECU step, monitor, advance the clock."""
        now = self.clock.now_s()
        if self.attacker is not None:
            for f in self.attacker.tick(now, self):
                self._attacker_bus.send(to_message(f))
        t0 = time.process_time()
        self.ecu.step()
        self.ecu_cpu_s += time.process_time() - t0
        while (m := self._monitor_bus.recv(0)) is not None:
            f = from_message(m, now)
            if f is not None:
                self.seen.append((now, f))
        while (m := self._attacker_bus.recv(0)) is not None:
            f = from_message(m, now)
            if f is not None and self.attacker is not None:
                for r in self.attacker.on_frame(f, now, self):
                    self._attacker_bus.send(to_message(r))
        self.clock.advance(STEP_S)

    def run(self, seconds: float) -> None:
        """Step the world for ``seconds`` of simulated time with the tool live on the bus (as
        in real time: a tool that read nothing for seconds would later work through a backlog
        of stale TP frames and answer them into its own next transfer)."""
        self.tool.pump(seconds)

    def ecu_frame_count(self, t0: float, t1: float) -> int:
        """Frames the ECU sent in [t0, t1)."""
        return sum(1 for t, _ in self.ecu_port.sent if t0 <= t < t1)

    def ecu_frames(self, pgns: frozenset[int], t0: float, t1: float) -> list[float]:
        """Send times of the ECU's frames of ``pgns`` in [t0, t1)."""
        return [t for t, f in self.ecu_port.sent
                if t0 <= t < t1 and J1939Id.from_can_id(f.can_id).pgn in pgns]

    def close(self) -> None:
        """Shut the virtual buses."""
        for b in self._buses:
            b.shutdown()


PEER_PGNS = frozenset({p.PROPRIETARY_A_PGN, TP_CM_PGN, 0xEB00})


def peer_frames(sent: list[tuple[float, CanFrame]], tool_sa: int, t0: float, t1: float) -> int:
    """Frames in [t0, t1) of the configuration protocol and TP sent to an address other than
    the tool's (replies, RTS/DT, CTS, EOMA, aborts to the attacker's addresses)."""
    n = 0
    for t, f in sent:
        ident = J1939Id.from_can_id(f.can_id)
        if (t0 <= t < t1 and ident.pgn in PEER_PGNS and ident.destination != tool_sa
                and ident.destination != GLOBAL_ADDRESS):
            n += 1
    return n


def config_works(world: World | RtWorld) -> tuple[bool, float, str]:
    """Can the tool unlock and read the status? (ok, seconds it took, failure text)."""
    t0 = world.clock.now_s()
    try:
        client = ConfigClient(world.tool, world.ecu_address, world.ecu_name)
        client.unlock(KEY)
        client.call(p.Command.READ_STATUS)
    except ToolError as exc:
        return False, world.clock.now_s() - t0, str(exc)
    return True, world.clock.now_s() - t0, ""


@dataclass
class Figures:
    """What one run measured (printed as one block; JSON between processes)."""

    name: str
    attack_s: float
    rate_129025_hz: float = 0.0
    max_gap_129025_s: float = 0.0
    ecu_cpu_per_s: float = 0.0
    maxrss_mib: float = 0.0
    answer_frames_per_s: float = 0.0
    ecu_frames_per_s: float = 0.0  # everything the ECU sent during the attack
    peer_frames_per_s: float = 0.0  # configuration replies, TP CM/DT and aborts to others
    attack_frames_per_s: float | None = None  # real time: what the attacker really sent
    config_ok: bool = False
    config_s: float = 0.0
    config_error: str = ""
    recovered_after_s: float | None = None
    claim_state: str = ""
    load: str = ""  # machine load while it ran (real time: the machine is shared)
    notes: dict[str, int] = field(default_factory=dict)


def run_attack(name: str, attack_s: float, seed: int = 0) -> Figures:
    """Warm the ECU up until it broadcasts, run the attack, then measure the recovery."""
    world = World(seed)
    pos = frozenset({POSITION_RAPID_PGN})
    try:
        world.tool.claim()
        deadline = world.clock.now_s() + 60.0
        while not world.ecu_frames(pos, 0.0, 1e9) and world.clock.now_s() < deadline:
            world.run(0.5)
        world.run(2.0)
        ecu_sa = world.ecu_address
        fig = Figures(name, attack_s)
        attacker = ATTACKS[name].make()
        before = getattr(attacker, "before", None)  # what the tool reads before, if it asks
        if before is not None:
            before(world)
        world.attacker = attacker
        t0, cpu0 = world.clock.now_s(), world.ecu_cpu_s
        world.run(attack_s / 2)
        fig.config_ok, fig.config_s, fig.config_error = config_works(world)
        world.run(max(0.0, t0 + attack_s - world.clock.now_s()))
        t1 = world.clock.now_s()
        fig.ecu_cpu_per_s = (world.ecu_cpu_s - cpu0) / (t1 - t0)
        world.attacker = None
        times = world.ecu_frames(pos, t0, t1)
        fig.rate_129025_hz = len(times) / (t1 - t0)
        edges = [t0, *times, t1]
        fig.max_gap_129025_s = max(b - a for a, b in itertools.pairwise(edges))
        fig.answer_frames_per_s = len(world.ecu_frames(ANSWER_PGNS, t0, t1)) / (t1 - t0)
        fig.ecu_frames_per_s = world.ecu_frame_count(t0, t1) / (t1 - t0)
        fig.peer_frames_per_s = peer_frames(world.ecu_port.sent, world.tool_address,
                                            t0, t1) / (t1 - t0)
        fig.claim_state = world.ecu.stack.claimer.state.name
        if fig.max_gap_129025_s > 1.0:  # silenced: how long until it broadcasts again
            for _ in range(120):
                world.run(0.5)
                after = world.ecu_frames(pos, t1, 1e9)
                if after:
                    fig.recovered_after_s = after[0] - t1
                    break
        fig.maxrss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        fig.notes = _counters(world, ecu_sa)
        report = getattr(attacker, "report", None)  # an attack's own figures, if it has any
        if report is not None:
            fig.notes.update(report(world))
        return fig
    finally:
        world.close()


def _counters(world: World, ecu_sa: int) -> dict[str, int]:
    stack = world.ecu.stack
    out = {"frames_in": stack.counters.frames_in, "first_sa": ecu_sa,
           "final_sa": stack.address}
    for obj in (stack.fast_rx.counters, stack.transport.counters):
        for k, v in vars(obj).items():
            if isinstance(v, int) and v and k in _INTERESTING:
                out[k] = v
    return out


_INTERESTING = frozenset({"partials_evicted", "sessions_evicted", "rts_rejected",
                          "answers_dropped", "frames_received"})


def print_figures(fig: Figures, real_time: bool = False) -> None:
    """One block per attack."""
    cfg = (f"unlock + status in {fig.config_s:.2f} s" if fig.config_ok
           else f"FAILED after {fig.config_s:.2f} s: {fig.config_error}")
    rec = ("n/a (not silenced)" if fig.max_gap_129025_s <= 1.0
           else "not within 60 s" if fig.recovered_after_s is None
           else f"{fig.recovered_after_s:.2f} s")
    clock = "real time, prism-ecu run child" if real_time else "simulated clock"
    print(f"{fig.name}  ({fig.attack_s:.0f} s, {clock})")
    print(f"  129025: {fig.rate_129025_hz:.2f} Hz, max gap {1000 * fig.max_gap_129025_s:.0f} ms;"
          f" first 129025 after the attack: {rec}; claim state {fig.claim_state}")
    mem = "ECU VmHWM" if real_time else "maxrss"
    print(f"  ECU CPU {fig.ecu_cpu_per_s:.3f} s per s of attack; {mem} {fig.maxrss_mib:.0f} MiB;"
          f" answers {fig.answer_frames_per_s:.1f} frames/s = "
          f"{100 * fig.answer_frames_per_s / BUS_FRAMES_PER_S:.2f} % of the bus; all ECU frames "
          f"{fig.ecu_frames_per_s:.0f}/s")
    print(f"  configuration replies + TP frames to other peers {fig.peer_frames_per_s:.1f} "
          f"frames/s = {100 * fig.peer_frames_per_s / BUS_FRAMES_PER_S:.2f} % of the bus")
    print(f"  configuration: {cfg}")
    if fig.load:
        print(f"  {fig.load}")
    if fig.attack_frames_per_s is not None:
        print(f"  the attacker (this Python process) sent {fig.attack_frames_per_s:.0f} frames/s")
    print(f"  counters: {fig.notes}")


# --- the attacks --------------------------------------------------------------------------


class _Periodic:
    """Sends ``make(k)`` for k = 0, 1, … at ``rate_hz`` (several per tick if needed)."""

    def __init__(self, rate_hz: float, make: Callable[[int, World], CanFrame]) -> None:
        self._rate_hz, self._make, self._k = rate_hz, make, 0
        self._t0_s: float | None = None

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        if self._t0_s is None:
            self._t0_s = now_s
        due = int((now_s - self._t0_s) * self._rate_hz) + 1
        out = [self._make(k, world) for k in range(self._k, due)]
        self._k = due
        return out

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        return []


def _attacker_sa(k: int, world: World) -> int:
    """Source addresses 0..250 in turn, skipping the ECU's and the tool's."""
    taken = {world.ecu_address, world.tool_address}
    sa = k % 251
    while sa in taken:
        sa = (sa + 1) % 251
    return sa


class _Quiet:
    """No attack: the reference figures."""

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        return []

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        return []


@attack("baseline", "no attacker (reference figures)")
def _baseline() -> Attacker:
    return _Quiet()


@attack("fast_packet_flood", "3000 frame-0s/s of 129029 from every SA and sequence, never finished")
def _fast_packet_flood() -> Attacker:
    rng = random.Random(1)

    def frame(k: int, world: World) -> CanFrame:
        ident = J1939Id(3, GNSS_POSITION_PGN, _attacker_sa(k, world), GLOBAL_ADDRESS)
        seq = rng.randrange(8) << 5
        return CanFrame(ident.to_can_id(), bytes([seq, 43, 1, 2, 3, 4, 5, 6]))
    return _Periodic(3000.0, frame)


@attack("tp_session_flood", "200 SAs each renewing an RTS of 1785 bytes to the ECU every 0.5 s")
def _tp_session_flood() -> Attacker:
    def frame(k: int, world: World) -> CanFrame:
        sa = 0x10 + k % 200
        while sa in (world.ecu_address, world.tool_address):
            sa += 200
        ident = J1939Id(7, TP_CM_PGN, sa % 251, world.ecu_address)
        pgn = p.PROPRIETARY_A_PGN
        return CanFrame(ident.to_can_id(),
                        bytes([16, 0xF9, 0x06, 255, 255, pgn & 0xFF, pgn >> 8, pgn >> 16]))
    return _Periodic(400.0, frame)


@attack("request_flood_126996", "3000 requests/s for product information addressed to the ECU")
def _request_flood_126996() -> Attacker:
    return _Periodic(3000.0, lambda k, w: request_frame(PRODUCT_INFO_PGN, _attacker_sa(k, w),
                                                        w.ecu_address))


@attack("request_flood_126464", "3000 global requests/s for the PGN list")
def _request_flood_126464() -> Attacker:
    return _Periodic(3000.0, lambda k, w: request_frame(PGN_LIST_PGN, _attacker_sa(k, w)))


@attack("request_flood_60928", "3000 global requests/s for address claim")
def _request_flood_60928() -> Attacker:
    return _Periodic(3000.0, lambda k, w: request_frame(ADDRESS_CLAIM_PGN, _attacker_sa(k, w)))


def _low_name(k: int) -> IsoName:
    """A NAME far below any real one (the 64-bit value k): it wins every contention."""
    return IsoName.from_bytes(k.to_bytes(8, "little"))


class _Squatter:
    """Answers every claim of the ECU's NAME with a claim of that address by a lower NAME:
    a new, ever lower NAME each time (``fresh``) or always the same one."""

    def __init__(self, fresh: bool) -> None:
        self._fresh = fresh
        self._started = False
        self._next_id = 1000
        self._fixed = _low_name(1)

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        if self._started:
            return []
        self._started = True  # take the ECU's address once; then answer each of its claims
        return [address_claim_frame(_low_name(0), world.ecu_address)]

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        ident = J1939Id.from_can_id(frame.can_id)
        if (ident.pgn != ADDRESS_CLAIM_PGN or ident.source >= 254
                or frame.data != world.ecu_name.to_bytes()):
            return []
        name = self._fixed
        if self._fresh:
            self._next_id -= 1
            name = _low_name(self._next_id)
        return [address_claim_frame(name, ident.source)]


@attack("squat_fresh_lower_names", "every ECU claim answered by a new lower NAME at that address")
def _squat_fresh() -> Attacker:
    return _Squatter(fresh=True)


@attack("squat_one_lower_name", "every ECU claim answered by the same lower NAME")
def _squat_one() -> Attacker:
    return _Squatter(fresh=False)


class _DuplicateName:
    """Claims another address with the ECU's own NAME once a second."""

    def __init__(self) -> None:
        self._next_s: float | None = None

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        if self._next_s is not None and now_s < self._next_s:
            return []
        self._next_s = now_s + 1.0
        return [address_claim_frame(world.ecu_name, 0x90)]

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        return []


@attack("duplicate_name", "a node claims SA 0x90 with the ECU's exact NAME once a second")
def _duplicate_name() -> Attacker:
    return _DuplicateName()


# --- real time: the ECU as a `prism-ecu run` child process on a private multicast bus ---------


class RtWorld:
    """This process as attacker, monitor and tool on the ECU child's udp_multicast group."""

    def __init__(self, group: str, wire_frames_per_s: float | None = BUS_FRAMES_PER_S) -> None:
        # the monitor only receives; the attacker sends on a socket of its own that is never
        # read (an echo-free bus would scan thousands of remembered sends per received frame)
        self._bus = local_udp_multicast(can.Bus(interface="udp_multicast", channel=group),
                                        group)
        self._attack_bus = can.Bus(interface="udp_multicast", channel=group)
        pin_to_loopback(self._attack_bus, group)
        _stop_hearing(self._attack_bus, group)
        self._ecu_addresses: set[int] = set()
        self.attack_frames_sent = 0  # what the attacker really got out (Python, real time)
        tool_bus = local_udp_multicast(can.Bus(interface="udp_multicast", channel=group), group)
        self.clock = MonotonicClock()
        self.attacker: Attacker | None = None
        self.seen: list[tuple[float, CanFrame]] = []
        self.tool = BusNode(tool_bus, self.clock, preferred_address=TOOL_ADDRESS,
                            on_idle=self.tick, rng=random.Random(1))
        self._ecu_name: IsoName | None = None
        self._ecu_address = 254
        self._next_tick_s = self.clock.now_s()
        # the kernel stamps each datagram on arrival (python-can asks for SO_TIMESTAMP), i.e.
        # when the ECU sent it: gaps are the ECU's, not this process's reading latency
        self._wall_minus_mono_s = time.time() - time.monotonic()
        self.inodes = {"monitor": {_bus_inode(self._bus)}, "tool": {_bus_inode(tool_bus)},
                       "attacker": {_bus_inode(self._attack_bus)}}
        self.late_ticks = 0  # 1 ms ticks that began more than 5 ms late (this process starved)
        # A real 250 kbit/s bus carries ≈ BUS_FRAMES_PER_S frames; an attacker asking for more
        # waits in its controller's transmit queue. The wire: a token bucket at that rate
        # (WIRE_BURST_FRAMES) in front of a queue of TX_QUEUE_FRAMES; what overflows is counted.
        self._wire = (None if wire_frames_per_s is None
                      else TokenBucket(wire_frames_per_s, WIRE_BURST_FRAMES))
        self._tx_queue: deque[CanFrame] = deque()
        self.attack_frames_unsent = 0

    @property
    def ecu_address(self) -> int:
        return self._ecu_address

    @property
    def ecu_name(self) -> IsoName:
        if self._ecu_name is None:
            raise RuntimeError("the ECU has not claimed yet")
        return self._ecu_name

    @property
    def tool_address(self) -> int:
        return self.tool.stack.address

    def tick(self) -> None:
        """One 1 ms period of real time: attacker frames, everything received, then wait."""
        now = self.clock.now_s()
        if self.attacker is not None:
            self._queue(self.attacker.tick(now, self))  # type: ignore[arg-type]  # a BusView
        self._transmit(now)
        while (m := self._bus.recv(0)) is not None:
            f = from_message(m, now)
            if f is None:
                continue
            t_sent = m.timestamp - self._wall_minus_mono_s if m.timestamp else now
            self.seen.append((min(t_sent, now), f))
            self._watch(f)
            if self.attacker is not None:
                self._queue(self.attacker.on_frame(f, now, self))  # type: ignore[arg-type]
        if now - self._next_tick_s > 0.005:
            self.late_ticks += 1
        self._next_tick_s = max(self._next_tick_s + STEP_S, now)
        pause = self._next_tick_s - self.clock.now_s()
        if pause > 0:
            time.sleep(pause)

    def _queue(self, frames: list[CanFrame]) -> None:
        for f in frames:
            if len(self._tx_queue) >= TX_QUEUE_FRAMES:
                self.attack_frames_unsent += 1
            else:
                self._tx_queue.append(f)

    def _transmit(self, now_s: float) -> None:
        """The attacker's queued frames, as many as the wire takes by ``now_s``."""
        while self._tx_queue and (self._wire is None or self._wire.take(now_s)):
            self._attack_bus.send(to_message(self._tx_queue.popleft()))
            self.attack_frames_sent += 1

    def _watch(self, f: CanFrame) -> None:
        ident = J1939Id.from_can_id(f.can_id)
        if ident.pgn != ADDRESS_CLAIM_PGN or len(f.data) != 8:
            return
        name = IsoName.from_bytes(f.data)
        if name == self.tool.name:
            return
        if self._ecu_name is None and ident.source < 254:
            self._ecu_name = name
        if name == self._ecu_name:
            self._ecu_address = ident.source
            if ident.source < 254:
                self._ecu_addresses.add(ident.source)

    def run(self, seconds: float) -> None:
        """Real time passes with the tool live on the bus (it drains its socket: a UDP buffer
        left unread for seconds overflows and drops the replies the tool waits for later)."""
        self.tool.pump(seconds)

    def ecu_frames(self, pgns: frozenset[int], t0: float, t1: float) -> list[float]:
        """Times of frames of ``pgns`` from any address but the tool's and the attacker's."""
        return [t for t, f in self.seen if t0 <= t < t1
                and J1939Id.from_can_id(f.can_id).pgn in pgns
                and J1939Id.from_can_id(f.can_id).source != self.tool_address
                and self._is_ecu(f)]

    def ecu_frame_count(self, t0: float, t1: float) -> int:
        """Frames seen from the ECU in [t0, t1) (not the tool's, not the attacker's)."""
        return sum(1 for t, f in self.seen if t0 <= t < t1 and self._is_ecu(f)
                   and J1939Id.from_can_id(f.can_id).source != self.tool_address)

    def _is_ecu(self, f: CanFrame) -> bool:
        ident = J1939Id.from_can_id(f.can_id)
        if ident.pgn == ADDRESS_CLAIM_PGN:
            return self._ecu_name is not None and f.data == self._ecu_name.to_bytes()
        # the attacker never sends anything but claims from an address the ECU claimed
        return ident.source in self._ecu_addresses

    def close(self) -> None:
        self._bus.shutdown()
        self._attack_bus.shutdown()
        self.tool.bus.shutdown()


def _stop_hearing(bus: can.BusABC, group: str) -> None:
    """Leave the group on the loopback: the attacker's socket only sends (a member that never
    reads would make the kernel queue, then drop, a copy of every frame for it)."""
    sock: socket.socket = bus._multicast._socket  # type: ignore[attr-defined]
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP,
                    socket.inet_aton(group) + socket.inet_aton("127.0.0.1"))


def _socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets process ``pid`` holds open (``/proc/<pid>/fd`` links)."""
    out: set[int] = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def udp_drops(inodes: set[int]) -> int:
    """Datagrams the kernel dropped on these UDP sockets (full receive buffer): the last
    column of ``/proc/net/udp``, summed."""
    total = 0
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if len(cols) >= 13 and int(cols[9]) in inodes:
            total += int(cols[-1])
    return total


def _bus_inode(bus: can.BusABC) -> int:
    inner: Any = getattr(bus, "_inner", bus)  # an EchoFreeBus wraps the python-can bus
    return os.fstat(inner._multicast._socket.fileno()).st_ino


def load_text() -> str:
    """The machine's load, printed with every real-time figure (the machine is shared)."""
    one, five, _ = os.getloadavg()
    return f"load {one:.1f}/{five:.1f} (1/5 min) on {os.cpu_count()} cores"


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_hwm_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def ecu_probe_main(out_path: str, argv: list[str]) -> int:
    """Run ``prism-ecu`` with ``argv`` in this process, recording the ECU loop's step times and
    the instants its stack handed 129025 to the bus (``time.monotonic``, the same clock in
    every process); written as JSON to ``out_path`` when the run ends or gets SIGTERM."""
    import atexit
    import signal

    from prism_ecu.cli.main import main as cli_main

    steps: dict[int, list[float]] = {}  # whole second → [steps, max step s, max step-to-step s]
    sent_129025: list[float] = []
    last = [math.nan]
    step, send, port_send = EcuRuntime.step, EcuRuntime._send, BusPort.send
    tx = {"failed": 0, "slow": 0, "max_ms": 0.0}  # the driver's send: failures, ≥ 5 ms ones

    def timed_port_send(self: BusPort, frame: CanFrame) -> bool:
        t = time.monotonic()
        ok = port_send(self, frame)
        d = time.monotonic() - t
        tx["failed"] += int(not ok)
        tx["slow"] += int(d >= 0.005)
        tx["max_ms"] = max(tx["max_ms"], 1000 * d)
        return ok

    def timed_step(self: EcuRuntime, bus_timeout_s: float = 0.0) -> None:
        t = time.monotonic()
        step(self, bus_timeout_s)
        d = time.monotonic() - t
        b = steps.setdefault(int(t), [0, 0.0, 0.0])
        b[0] += 1
        b[1] = max(b[1], d)
        if last[0] == last[0]:
            # a step may block up to its bus time-out waiting for a frame: that is idle time
            b[2] = max(b[2], t - last[0] - bus_timeout_s)
        last[0] = t + d

    def recorded_send(self: EcuRuntime, frames: list[CanFrame]) -> None:
        for f in frames:
            if J1939Id.from_can_id(f.can_id).pgn == POSITION_RAPID_PGN:
                sent_129025.append(time.monotonic())
        send(self, frames)

    def dump() -> None:
        Path(out_path).write_text(json.dumps({"steps": steps, "sent_129025": sent_129025,
                                              "tx": tx}))

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    EcuRuntime.step = timed_step  # type: ignore[method-assign]
    EcuRuntime._send = recorded_send  # type: ignore[method-assign]
    BusPort.send = timed_port_send  # type: ignore[method-assign]
    atexit.register(dump)
    signal.signal(signal.SIGTERM, on_term)
    return cli_main(argv)


def probe_figures(path: Path, t0: float, t1: float) -> dict[str, int]:
    """The probe's figures for [t0, t1): steps, slowest step, longest stall between steps and
    the largest gap between 129025 hand-overs, as the ECU itself saw them (ms)."""
    data = json.loads(path.read_text())
    rows = [v for k, v in data["steps"].items() if t0 <= int(k) < t1]
    sent = [t for t in data["sent_129025"] if t0 <= t < t1]
    gaps = [b - a for a, b in itertools.pairwise([t0, *sent, t1])]
    return {"ecu_steps": sum(int(r[0]) for r in rows),
            "ecu_max_step_ms": round(1000 * max((r[1] for r in rows), default=0.0)),
            "ecu_max_stall_ms": round(1000 * max((r[2] for r in rows), default=0.0)),
            "ecu_129025_sent": len(sent), "ecu_129025_max_gap_ms": round(1000 * max(gaps)),
            # whole run, warm-up included: sends that failed or blocked ≥ 5 ms, slowest
            "ecu_tx_failed": data["tx"]["failed"], "ecu_tx_slow": data["tx"]["slow"],
            "ecu_tx_max_ms": round(data["tx"]["max_ms"])}


def _ecu_frames_received(world: RtWorld) -> int | None:
    """The ECU's own count of frames its stack received (READ_STATUS, a free read)."""
    try:
        st = ConfigClient(world.tool, world.ecu_address, world.ecu_name).status()
    except ToolError as exc:
        print(f"READ_STATUS failed: {exc}", file=sys.stderr)
        return None
    return st.counters.get(p.Counter.FRAMES_RECEIVED)


def _proc_nice(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def run_attack_real_time(name: str, attack_s: float, seed: int = 0, unpaced: bool = False,
                         attacker_nice: int = 0, ecu_nice: int | None = None) -> Figures:
    """The same measurement against ``prism-ecu run --sim tractor`` in real time; the
    attacker is paced to what a 250 kbit/s bus carries unless ``unpaced``; this process (the
    attacker, tool and monitor) lowers its priority by ``attacker_nice`` after starting the
    ECU child, which keeps its own; ``ecu_nice`` sets the ECU child's niceness (lowering it
    needs CAP_SYS_NICE: the figures print the niceness each process really had)."""
    tmp = Path(tempfile.mkdtemp(prefix="prism-attacks-"))
    key_file = tmp / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    key_file.chmod(0o600)
    cfg = config_to_dict(parse_config(simulate("tractor", seed=seed).config))
    cfg["security"] = {"key_file": key_file.name}  # the key is read only from a config file
    cfg["attitude"]["estimator"] = "acf"
    cfg_file = tmp / "prism.toml"
    cfg_file.write_text(dump_toml(cfg))
    group = f"239.74.{random.randrange(1, 255)}.{random.randrange(1, 255)}"
    probe = tmp / "probe.json"
    cmd = [sys.executable, __file__, "--ecu-probe", str(probe), "run", "--sim", "tractor", "--seed",
           str(seed), "--quiet", "--duration", str(attack_s + 150.0), "--config", str(cfg_file),
           "-i", "udp_multicast", "-c", group]
    world = RtWorld(group, None if unpaced else BUS_FRAMES_PER_S)
    log = tmp / "prism-ecu.log"
    with open(log, "w") as fh:  # a file, not a pipe nobody drains
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if ecu_nice is not None:
        with contextlib.suppress(PermissionError):
            os.setpriority(os.PRIO_PROCESS, proc.pid, ecu_nice)
    if attacker_nice:
        os.nice(attacker_nice)
    pos = frozenset({POSITION_RAPID_PGN})
    try:
        world.tool.claim()
        deadline = world.clock.now_s() + 90.0
        while not world.ecu_frames(pos, 0.0, 1e18) and world.clock.now_s() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"prism-ecu exited: {log.read_text()[-2000:]}")
            world.run(0.5)
        world.run(2.0)
        fig = Figures(name, attack_s)
        inodes = dict(world.inodes, ecu=_socket_inodes(proc.pid))
        rx0 = _ecu_frames_received(world)
        attacker = ATTACKS[name].make()
        before = getattr(attacker, "before", None)  # what the tool reads before, if it asks
        if before is not None:
            before(world)  # it uses the BusView and the tool only
        drops0 = {k: udp_drops(v) for k, v in inodes.items()}
        world.attacker = attacker
        t0, cpu0 = world.clock.now_s(), _proc_cpu_s(proc.pid)
        sent0, late0 = world.attack_frames_sent, world.late_ticks
        world.run(attack_s / 2)
        fig.config_ok, fig.config_s, fig.config_error = config_works(world)
        world.run(max(0.0, t0 + attack_s - world.clock.now_s()))
        t1 = world.clock.now_s()
        fig.ecu_cpu_per_s = (_proc_cpu_s(proc.pid) - cpu0) / (t1 - t0)
        fig.attack_frames_per_s = (world.attack_frames_sent - sent0) / (t1 - t0)
        world.attacker = None
        fig.notes = {f"udp_drops_{k}": udp_drops(v) - drops0[k]
                     for k, v in inodes.items()}
        fig.notes["attacker_frames_sent"] = world.attack_frames_sent - sent0
        fig.notes["attacker_frames_held_back_by_wire"] = world.attack_frames_unsent
        fig.notes["this_process_late_ticks"] = world.late_ticks - late0
        rx1 = _ecu_frames_received(world)
        if rx0 is not None and rx1 is not None:
            fig.notes["ecu_frames_received"] = rx1 - rx0  # attack + tool + status reads
        report = getattr(attacker, "report", None)  # an attack's own figures, if it has any
        if report is not None:
            fig.notes.update(report(world))
        fig.load = (f"{load_text()}; nice: ECU child {_proc_nice(proc.pid)}, attacker "
                    f"{_proc_nice(os.getpid())}")
        times = world.ecu_frames(pos, t0, t1)
        fig.rate_129025_hz = len(times) / (t1 - t0)
        fig.max_gap_129025_s = max(b - a for a, b in itertools.pairwise([t0, *times, t1]))
        fig.answer_frames_per_s = len(world.ecu_frames(ANSWER_PGNS, t0, t1)) / (t1 - t0)
        fig.ecu_frames_per_s = world.ecu_frame_count(t0, t1) / (t1 - t0)
        fig.peer_frames_per_s = peer_frames([(t, f) for t, f in world.seen if world._is_ecu(f)],
                                            world.tool_address, t0, t1) / (t1 - t0)
        if fig.max_gap_129025_s > 1.0:
            end = t1 + 60.0
            while world.clock.now_s() < end:
                world.run(0.5)
                after = world.ecu_frames(pos, t1, 1e18)
                if after:
                    fig.recovered_after_s = after[0] - t1
                    break
        fig.maxrss_mib = _proc_hwm_mib(proc.pid)
        fig.claim_state = "(child process)"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        world.close()
    if probe.exists() and "t1" in locals():
        fig.notes.update(probe_figures(probe, t0, t1))
    return fig


# --- configuration attacks: spoofed writes, unlock spam (docs/config_protocol.md §6) --------


def _header(world: World) -> p.Header:
    """The configuration header of the ECU, from the NAME in its claim (what any node knows)."""
    return p.Header(world.ecu_name.manufacturer_code)


def _tool_view(world: World) -> tuple[dict[str, int], tuple[float, ...] | None]:
    """What the tool reads without the unlock (free reads, no session): the ECU's security
    counters and the POI lever arm in force; empty if a read fails."""
    client = ConfigClient(world.tool, world.ecu_address, world.ecu_name)
    try:
        c = client.status().counters
        poi = client.read_param("geometry.lever_arm_imu_to_poi_m")
    except ToolError as exc:
        print(f"tool read failed: {exc}", file=sys.stderr)
        return {}, None
    names = {p.Counter.MAC_FAILURES: "mac_failures", p.Counter.REPLAYS: "replays",
             p.Counter.UNLOCK_FAILURES: "unlock_failures",
             p.Counter.UNLOCK_FAILURES_MINUTE: "unlock_failures_last_60s"}
    counters = {n: int(c[k]) for k, n in names.items() if c.get(k) is not None}
    return counters, tuple(float(v) for v in poi) if isinstance(poi, tuple | list) else None


class _ConfigSpoofer:
    """Sends configuration requests with any source address, without claiming it: single frames
    directly, longer ones by its own TP sender per address (it sees the ECU's CTS to that
    address like every node on the bus), and counts the ECU's replies to its own requests.
    Uses nothing but :class:`BusView` (header from the ECU's NAME), so it runs in real time
    too; before and after the attack it reads the ECU through the tool (:func:`_tool_view`)."""

    command: int | None = None  # count only replies to this command (None: any)

    def __init__(self) -> None:
        self._tp: dict[int, TransportProtocol] = {}
        self._tids: set[tuple[int, int]] = set()
        self.sent = 0
        self.replies: dict[str, int] = {}
        self._before: dict[str, int] = {}
        self._poi0: tuple[float, ...] | None = None

    def before(self, world: World) -> None:
        """The ECU as the tool reads it before the attack."""
        self._before, self._poi0 = _tool_view(world)

    def _report_counters(self, world: World) -> dict[str, int]:
        after, poi = _tool_view(world)
        out = {f"{k}_during": v - self._before.get(k, 0) for k, v in after.items()}
        if poi is not None and self._poi0 is not None:
            out["poi_lever_arm_moved"] = int(poi != self._poi0)
        return out

    def _send(self, sa: int, payload: bytes, world: World, now_s: float) -> list[CanFrame]:
        if len(payload) <= 8:
            ident = J1939Id(p.CONFIG_PRIORITY, p.PROPRIETARY_A_PGN, sa, world.ecu_address)
            out = [CanFrame(ident.to_can_id(), payload.ljust(8, b"\xff"))]
        else:
            tp = self._tp.setdefault(sa, TransportProtocol(lambda sa=sa: sa))
            try:
                tp.send(p.PROPRIETARY_A_PGN, payload, world.ecu_address, p.CONFIG_PRIORITY,
                        now_s=now_s)
            except TransportError:
                return []  # our previous transfer from this address still runs
            out = tp.pop_outgoing()
        self.sent += 1
        self._tids.add((sa, payload[3]))
        return out

    def _flush(self, now_s: float) -> list[CanFrame]:
        out: list[CanFrame] = []
        for tp in self._tp.values():
            tp.poll(now_s)
            out += tp.pop_outgoing()
        return out

    def on_frame(self, frame: CanFrame, now_s: float, world: World) -> list[CanFrame]:
        ident = J1939Id.from_can_id(frame.can_id)
        if ident.source != world.ecu_address:
            return []
        tp = self._tp.get(ident.destination)
        if tp is not None and ident.pgn in (TP_CM_PGN, 0xEB00):
            tp.on_frame(frame, now_s)
            return tp.pop_outgoing()
        if ident.pgn == p.PROPRIETARY_A_PGN and (ident.destination, frame.data[3]) in self._tids:
            r = p.decode_reply(_header(world), frame.data)
            if r is not None and self.command in (None, r.command):
                key = "acked" if r.ok else f"nack_{p.Nack(r.nack).name.lower()}"
                self.replies[key] = self.replies.get(key, 0) + 1
        return []


class _SpoofedWrites(_ConfigSpoofer):
    """From the tool's address: a SET_LEVER_ARMS moving the POI 2 m above the lever arm in
    force (as the tool read it) with a forged authenticator every ``period_s``; the tool
    unlocks half-way through (config_works), so half the forgeries meet an open session."""

    command = p.Command.SET_LEVER_ARMS

    def __init__(self, period_s: float = 0.05) -> None:
        super().__init__()
        self._period_s, self._next_s, self._k = period_s, -1.0, 0
        self._rng = random.Random(3)

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        out: list[CanFrame] = []
        if now_s >= self._next_s:
            x, y, z = self._poi0 if self._poi0 is not None else (0.0, 0.0, -1.0)
            body = p.pack_lever_arms((0.0, 0.0, 0.0756), (x, y, z + 2.0)) + self._rng.randbytes(12)
            self._k += 1
            payload = p.encode_request(_header(world), p.Command.SET_LEVER_ARMS,
                                       self._k & 0xFF, body)
            sent = self._send(world.tool_address, payload, world, now_s)
            if sent:
                self._next_s = now_s + self._period_s
            out += sent
        return out + self._flush(now_s)

    def report(self, world: World) -> dict[str, int]:
        return {"spoofed_writes_sent": self.sent, **{f"spoofed_{k}": v for k, v in
                                                     self.replies.items()},
                **self._report_counters(world)}


@attack("spoofed_write", "forged SET_LEVER_ARMS (POI +2 m) from the tool's SA, 20/s, no claim")
def _spoofed_write() -> Attacker:
    return _SpoofedWrites()


class _UnlockSpam(_ConfigSpoofer):
    """Challenge + wrong 52-byte response, again and again, from ``addresses`` (which claim an
    address each with their own NAME first, unless they spoof the tool's)."""

    def __init__(self, spoof_tool: bool, count: int = 1, period_s: float = 0.05) -> None:
        super().__init__()
        self._spoof_tool, self._count, self._period_s = spoof_tool, count, period_s
        self._next_s = -1.0
        self._k = 0
        self._claimed = False
        self._rng = random.Random(4)

    def _addresses(self, world: World) -> list[int]:
        if self._spoof_tool:
            return [world.tool_address]
        taken = {world.ecu_address, world.tool_address}
        return [sa for sa in range(0x10, 0xF0) if sa not in taken][:self._count]

    def tick(self, now_s: float, world: World) -> list[CanFrame]:
        out: list[CanFrame] = []
        if not self._claimed and not self._spoof_tool:  # own NAMEs: one per address
            for sa in self._addresses(world):
                name = IsoName(identity_number=0x5000 + sa, function=130, industry_group=2,
                               self_configurable=True)
                out.append(address_claim_frame(name, sa))
            self._claimed = True
            self._next_s = now_s + 0.3
            return out
        if now_s >= self._next_s:  # one message at a time, the addresses in turn
            addresses = self._addresses(world)
            sa = addresses[self._k % len(addresses)]
            nth = self._k // len(addresses)
            self._k += 1
            cmd, body = ((p.Command.UNLOCK_CHALLENGE, b"") if nth % 3 == 0 else
                         (p.Command.UNLOCK_RESPONSE, self._rng.randbytes(48)))
            out += self._send(sa, p.encode_request(_header(world), cmd, nth & 0xFF, body), world,
                              now_s)
            self._next_s = now_s + self._period_s / len(addresses)
        return out + self._flush(now_s)

    def report(self, world: World) -> dict[str, int]:
        return {"spam_sent": self.sent, **{f"spam_{k}": v for k, v in self.replies.items()},
                **self._report_counters(world)}


@attack("unlock_spam_tool_sa", "challenge + wrong unlock response from the tool's SA, 20/s")
def _unlock_spam_tool_sa() -> Attacker:
    return _UnlockSpam(spoof_tool=True)


@attack("unlock_spam_100_sas", "100 claimed SAs, own NAMEs: challenge + wrong response, 2/s each")
def _unlock_spam_100() -> Attacker:
    return _UnlockSpam(spoof_tool=False, count=100, period_s=0.5)


def _child(name: str, attack_s: float, seed: int, real_time: bool = False,
           extra: tuple[str, ...] = ()) -> Figures:
    proc = subprocess.run([sys.executable, __file__, "--attack", name, "--attack-s",
                           str(attack_s), "--seed", str(seed), "--json",
                           *(["--real-time"] if real_time else []), *extra],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{name}: {proc.stderr.strip()[-2000:]}")
    return Figures(**json.loads(proc.stdout.strip().splitlines()[-1]))


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--ecu-probe":  # the ECU child of --real-time
        return ecu_probe_main(sys.argv[2], sys.argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attack", action="append", help="run only these (repeatable)")
    ap.add_argument("--attack-s", type=float, default=10.0, help="attack length (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--list", action="store_true", help="list the attacks and exit")
    ap.add_argument("--real-time", action="store_true",
                    help="against a `prism-ecu run` child process in real time (udp_multicast)")
    ap.add_argument("--unpaced", action="store_true",
                    help="real time: let the attacker send faster than a 250 kbit/s bus carries")
    ap.add_argument("--attacker-nice", type=int, default=0, metavar="N",
                    help="real time: run the attacker/tool/monitor process N nice steps lower "
                         "than the ECU child (separates machine load from the ECU's code)")
    ap.add_argument("--ecu-nice", type=int, default=None, metavar="N",
                    help="real time: the ECU child's niceness (e.g. 0 while this process runs "
                         "under `nice`; needs CAP_SYS_NICE to go below this process's)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.list:
        for a in ATTACKS.values():
            print(f"{a.name:28s} {a.summary}")
        return 0
    names = args.attack or [n for n, a in ATTACKS.items() if a.real_time or not args.real_time]
    unknown = [n for n in names if n not in ATTACKS]
    if unknown:
        ap.error(f"unknown attack(s) {', '.join(unknown)}; --list shows them")
    if args.real_time and (sim_only := [n for n in names if not ATTACKS[n].real_time]):
        ap.error(f"{', '.join(sim_only)} read the in-process ECU: simulated clock only")
    if args.json:
        from dataclasses import asdict
        fig = (run_attack_real_time(names[0], args.attack_s, args.seed, args.unpaced,
                                    args.attacker_nice, args.ecu_nice) if args.real_time
               else run_attack(names[0], args.attack_s, args.seed))
        print(json.dumps(asdict(fig)))
        return 0
    print(f"bus share is of ≈{BUS_FRAMES_PER_S:.0f} frames/s (250 kbit/s, 29-bit ids, 8 bytes)")
    extra = (*(["--unpaced"] if args.unpaced else []),
             *(["--attacker-nice", str(args.attacker_nice)] if args.attacker_nice else []),
             *(["--ecu-nice", str(args.ecu_nice)] if args.ecu_nice is not None else []))
    for n in names:
        print_figures(_child(n, args.attack_s, args.seed, args.real_time, extra),
                      args.real_time)
    return 0


if __name__ == "__main__":
    sys.exit(main())
