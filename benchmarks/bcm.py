"""Sending on the slot on SocketCAN: the ECU's own write at the slot against the kernel's
broadcast manager (CAN_BCM), measured on vcan0 with an independent receiver.

Two send modes, switched in interleaved blocks inside one ECU session (same process, same
machine state, same fix), each block under two conditions (``idle``: the ECU as it is;
``busy``: every 13th IMU sample costs ``--busy-ms`` more, an uninterruptible fusion step that
now and then straddles a slot):

- ``direct``: today's path. The rapid PGN is pre-built 5 ms before its slot and written to the
  CAN_RAW socket when the loop reaches the slot (rebuilt for the send instant when late).
- ``bcm``: a CAN_BCM cyclic task per rapid PGN (python-can ``send_periodic``), started by the
  first slot's send (the kernel sends that frame at once and then every period), its data
  replaced with ``modify_data`` at every build (the pre-build 5 ms before the slot, and any
  late rebuild). The kernel sends whatever it holds when its timer fires.

A BCM task cannot be armed for a later instant: TX_SETUP with STARTTIMER always sends the
frame at once (net/can/bcm.c, ``bcm_tx_setup``: "spec: send CAN frame when starting timer"),
so a one-shot "send this pre-built frame at the slot" is not possible with it; its phase is
that of the send that started it.

The receiver is ``candump -L`` in its own process (kernel receive timestamps). Per block it
reports 129025's intervals (mean, sd, p99 |Δ − 100 ms|), its send lateness against the slot
grid of the runtime (p50/p99/max), the frames that repeated the previous payload (stale data
re-sent), and the error of each 129025 against the simulator's truth at its bus timestamp.

Runs only where vcan0 exists (the QEMU guest: ``scripts/vcan-run``). The scenario (tractor,
20 Hz RTS, seed 0, heading prior so the fix comes after the 10 s calibration) is simulated on
the host first (``--prepare``: the guest is ×16–55 slower):

    .venv/bin/python benchmarks/bcm.py --prepare
    scripts/vcan-run .venv/bin/python benchmarks/bcm.py \
        --block 8 --repeats 3 [--only-129025] [--save build/bcm.pkl]

``PRISM_VCAN_HOST_WORKLOAD_S`` (printed by ``--prepare``) makes the slowdown line exact;
``BCM_HOST_LOAD`` is printed as the host's load. The figures and why the direct path was kept
are in docs/pgns.md ("Why not the SocketCAN broadcast manager").
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from can.interfaces.socketcan.socketcan import (
    CyclicSendTask,
)

from prism_ecu.clock import MonotonicClock
from prism_ecu.config.model import parse_config
from prism_ecu.drivers.can_port import BusPort, to_message
from prism_ecu.ecu.outputs import OUTPUT_SPECS, RAPID_OUTPUTS
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.harness.simulated import SimulatedSource
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.sim import SimResult, simulate

ROOT = Path(__file__).resolve().parents[1]
SIM_PICKLE = ROOT / "build" / "bcm_sim.pkl"
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests" / "vcan"))

MODES = ("direct", "bcm")
CONDITIONS = ("idle", "busy")
PERIOD_129025_S = 0.1
@dataclass
class PortStats:
    """What the port did with the rapid frames."""

    written: int = 0  # CAN_RAW writes (direct) or task starts (bcm: the kernel sends at once)
    handed: int = 0  # bcm: modify_data calls (TX_SETUP with new data, timer untouched)
    absorbed: int = 0  # bcm: sends of a frame the task holds already


class BcmBenchPort(BusPort):
    """The ECU's bus port with a switchable send mode for the rapid PGNs (see the module
    docstring). Non-rapid frames are always written directly."""

    def __init__(self, bus: can.BusABC, channel: str, periods_s: dict[int, float]) -> None:
        super().__init__(bus)
        self.mode = "direct"
        self.periods_s = periods_s  # rapid PGN → period
        self.stats = PortStats()
        self._bus, self._channel = bus, channel
        self._tasks: dict[int, CyclicSendTask] = {}  # can id → cyclic task (mode bcm)
        self._held: dict[int, bytes] = {}  # can id → data the kernel holds

    def _rapid_pgn(self, frame: CanFrame) -> int | None:
        pgn = J1939Id.from_can_id(frame.can_id).pgn
        return pgn if pgn in self.periods_s else None

    def set_mode(self, mode: str) -> None:
        """Switch modes; every kernel task of the old one is deleted first."""
        self.stop_all()
        self.mode = mode

    def stop_all(self) -> None:
        """TX_DELETE every kernel op (the kernel would go on sending their last data)."""
        for can_id in list(self._tasks):
            self.stop(can_id)

    def stop(self, can_id: int) -> None:
        """Delete one op (a stale or invalid fix must not keep leaving)."""
        self._held.pop(can_id, None)
        task = self._tasks.pop(can_id, None)
        if task is not None:
            task.stop()

    def hand_over(self, frame: CanFrame) -> None:
        """A frame just (pre-)built: in bcm mode it replaces the data of its running task
        (``modify_data``); before the task runs, the slot's own send starts it."""
        if self.mode != "bcm" or self._rapid_pgn(frame) is None:
            return
        task = self._tasks.get(frame.can_id)
        if task is not None and self._held.get(frame.can_id) != frame.data:
            task.modify_data(to_message(frame))
            self._held[frame.can_id] = frame.data
            self.stats.handed += 1

    def send(self, frame: CanFrame) -> bool:
        """Direct mode and non-rapid frames: a CAN_RAW write. Bcm mode: the first frame of a
        rapid PGN starts its cyclic task (python-can ``send_periodic``: the kernel sends it at
        once and then every period); later ones replace the task's data unless it holds
        them already."""
        pgn = self._rapid_pgn(frame)
        if self.mode == "direct" or pgn is None:
            if pgn is not None:
                self.stats.written += 1
            return super().send(frame)
        task = self._tasks.get(frame.can_id)
        if task is None:
            task = self._bus.send_periodic(to_message(frame), self.periods_s[pgn])
            self._tasks[frame.can_id] = task  # type: ignore[assignment]
            self._held[frame.can_id] = frame.data
            self.stats.written += 1
        elif self._held.get(frame.can_id) == frame.data:
            self.stats.absorbed += 1
        else:
            task.modify_data(to_message(frame))
            self._held[frame.can_id] = frame.data
            self.stats.handed += 1
        self.counters.tx += 1
        return True


class BenchRuntime(EcuRuntime):
    """The runtime with two benchmark hooks: pre-built rapid frames go to the port's
    ``hand_over`` (a no-op in direct mode), and an optional extra cost per IMU sample."""

    busy_s = 0.0
    busy_every = 13
    _imu_seen = 0
    _handed: dict[str, tuple[float, int]]

    def _prebuild(self) -> None:
        super()._prebuild()
        port = self.port
        assert isinstance(port, BcmBenchPort)
        handed = self.__dict__.setdefault("_handed", {})
        now = self.clock.now_s()
        for name, pre in self._prebuilt.items():
            key = (pre.t_due_s, pre.epochs)
            if handed.get(name) == key:
                continue
            handed[name] = key
            frames = self.stack.send_all(pre.items, now)
            if not frames:  # not valid at its slot: the kernel must not keep old data
                for can_id in list(port._tasks):
                    if J1939Id.from_can_id(can_id).pgn == OUTPUT_SPECS[name].pgn:
                        port.stop(can_id)
            for f in frames:
                port.hand_over(f)

    def _feed(self, ev):  # type: ignore[no-untyped-def]
        if self.busy_s > 0.0 and type(ev).__name__ == "ImuEvent":
            self._imu_seen += 1
            if self._imu_seen % self.busy_every == 0:
                t_end = time.perf_counter() + self.busy_s
                while time.perf_counter() < t_end:
                    pass
        super()._feed(ev)


@dataclass
class Block:
    """One interleaved block: mode, condition, runtime-clock span, ECU thread CPU."""

    mode: str
    condition: str
    t0_s: float
    t1_s: float = math.nan
    cpu_s: float = 0.0
    stats: PortStats = field(default_factory=PortStats)


def prepare() -> None:
    """Simulate the scenario on the host (the guest is far slower) and store it."""
    sim = simulate("tractor", seed=0, rts_rate_hz=20)
    SIM_PICKLE.parent.mkdir(exist_ok=True)
    with open(SIM_PICKLE, "wb") as fh:
        pickle.dump(sim, fh)
    from guest_speed import workload_s
    print(f"wrote {SIM_PICKLE}; host workload {workload_s():.4f} s "
          f"(pass it as PRISM_VCAN_HOST_WORKLOAD_S)")


def _config(sim: SimResult, only_129025: bool):  # type: ignore[no-untyped-def]
    cfg = dict(sim.config)
    cfg["attitude"] = {**cfg["attitude"], "initial_yaw_rad": float(sim.truth.yaw_rad[0]),
                       "initial_yaw_sigma_rad": math.radians(0.5)}
    if only_129025:  # the light case: the ECU's other outputs off (more CPU headroom)
        cfg["output"] = {**cfg.get("output", {}), **{
            spec.rate_key: 0.0 for spec in OUTPUT_SPECS.values() if spec.pgn != 129025}}
    return parse_config(cfg)


def _read_candump(path: Path) -> list[tuple[float, int, bytes]]:
    out = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            continue
        ident, data = parts[2].split("#", 1)
        if len(ident) != 8 or data.startswith("R"):
            continue
        out.append((float(parts[0].strip("()")), int(ident, 16), bytes.fromhex(data)))
    return out


def _stats(ts: np.ndarray, payloads: list[bytes], anchor_s: float, period_s: float
           ) -> dict[str, float]:
    d = np.diff(ts) * 1000.0
    dev = np.abs(d - period_s * 1000.0)
    late = ((ts - anchor_s + 0.5 * period_s) % period_s - 0.5 * period_s) * 1000.0
    late_raw = ((ts - anchor_s) % period_s) * 1000.0  # 0 … period: a frame never precedes
    late = np.where(late < -1.0, late_raw, late)  # its slot by more than the clock error
    repeats = sum(a == b for a, b in itertools.pairwise(payloads))
    return {"n": len(ts), "mean": float(d.mean()), "sd": float(d.std()),
            "p99": float(np.percentile(dev, 99)), "max": float(dev.max()),
            "late50": float(np.percentile(late, 50)), "late99": float(np.percentile(late, 99)),
            "latemax": float(late.max()), "repeats": repeats}


def run(args: argparse.Namespace) -> int:
    """The interleaved session in the guest, then the table."""
    from guest_speed import measure  # tests/vcan/guest_speed.py

    from output import score_bus  # benchmarks/output.py
    speed = measure()
    with open(SIM_PICKLE, "rb") as fh:
        sim: SimResult = pickle.load(fh)
    config = _config(sim, args.only_129025)
    periods = {OUTPUT_SPECS[n].pgn: 1.0 / getattr(config.output, OUTPUT_SPECS[n].rate_key)
               for n in RAPID_OUTPUTS if getattr(config.output, OUTPUT_SPECS[n].rate_key) > 0}
    log_path = Path(tempfile.mkdtemp()) / "candump.log"
    with open(log_path, "w") as fh:
        dump = subprocess.Popen(["candump", "-L", args.channel], stdout=fh)
    time.sleep(0.5)
    bus = can.Bus(interface="socketcan", channel=args.channel)
    port = BcmBenchPort(bus, args.channel, periods)
    clock = MonotonicClock()
    offset_s = time.time() - time.monotonic()
    source = SimulatedSource(sim.imu, sim.rts, clock.now_s())
    rt = BenchRuntime(config, port, clock, source)
    plan = [(m, c) for _ in range(args.repeats) for c in args.conditions for m in args.modes]
    blocks: list[Block] = []
    load0 = os.getloadavg()
    sys.setswitchinterval(0.0005)  # as run_source_session does in real time
    t_start = clock.now_s()
    try:
        rt.start()
        # warm-up: until 129025 flows (fix valid) plus 2 s
        t_valid = math.inf
        while clock.now_s() - t_start < args.max_warmup:
            rt.step(rt.idle_timeout_s(0.002))
            if rt.send_lateness_s and math.isinf(t_valid):  # a rapid PGN went out
                t_valid = clock.now_s()
            if (clock.now_s() - t_valid > 2.0
                    and source.source_time(clock.now_s()) > args.start_source_s):
                break
        print(f"warm-up {clock.now_s() - t_start:.1f} s (claim → valid fix "
              f"{t_valid - (rt.claimed_at_s or t_start):.1f} s)", flush=True)
        for mode, cond in plan:
            port.set_mode(mode)
            rt.busy_s = args.busy_ms / 1000.0 if cond == "busy" else 0.0
            before = PortStats(**port.stats.__dict__)
            block = Block(mode, cond, clock.now_s() + args.settle)
            cpu0 = time.thread_time()
            while clock.now_s() < block.t0_s - args.settle + args.block:
                rt.step(rt.idle_timeout_s(0.002))
            block.t1_s = clock.now_s()
            block.cpu_s = time.thread_time() - cpu0
            block.stats = PortStats(*(getattr(port.stats, k) - getattr(before, k)
                                      for k in before.__dict__))
            blocks.append(block)
        port.stop_all()
    finally:
        time.sleep(0.3)
        dump.terminate()
        dump.wait(5)
        bus.shutdown()
    frames = _read_candump(log_path)
    if args.save:  # the raw figures, for a second look on the host
        with open(args.save, "wb") as fh:
            pickle.dump({"frames": frames, "offset_s": offset_s, "blocks": blocks,
                         "anchor_s": rt.scheduler.next_due_of("129025"),
                         "sa": rt.stack.address}, fh)
    sa = rt.stack.address
    anchor = rt.scheduler.next_due_of("129025")
    utc0 = rt.outputs.utc_of(0.0).timestamp()
    load1 = os.getloadavg()
    print(f"\n## benchmarks/bcm.py on {args.channel}: 129025 (10 Hz), tractor 20 Hz RTS, "
          f"{'129025 only' if args.only_129025 else 'every output'}, "
          f"{args.block:.0f} s blocks ×{args.repeats} interleaved, busy = +{args.busy_ms:g} ms "
          f"every {rt.busy_every}th IMU sample")
    print(f"guest: {speed.line()}")
    print(f"load average in the guest before {load0[0]:.2f}, after {load1[0]:.2f}; host load "
          f"average (from the host side): {os.environ.get('BCM_HOST_LOAD', 'not given')}")
    print("mode     cond  n    interval mean  sd     p99|Δ−100|  max|Δ−100|  late p50  p99"
          "     max    repeats  err RMS  p99   max (mm)  ECU CPU  written/handed/absorbed")
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    for b in blocks:
        sel = [(t, i, d) for t, i, d in frames if b.t0_s <= t - offset_s < b.t1_s
               and J1939Id.from_can_id(i).source == sa]
        f25 = [(t, d) for t, i, d in sel if J1939Id.from_can_id(i).pgn == 129025]
        if len(f25) < 5:
            print(f"{b.mode:8s} {b.condition:5s} only {len(f25)} frames of 129025")
            continue
        ts = np.array([t - offset_s for t, _ in f25])
        st = _stats(ts, [d for _, d in f25], anchor, PERIOD_129025_S)
        only = [(t, i, d) for t, i, d in sel if J1939Id.from_can_id(i).pgn == 129025]
        scorer, _, _ = score_bus(only, rt, sim, utc0,
                                 lambda t_bus: source.source_time(t_bus - offset_s))
        err = 1000.0 * np.array(scorer.errors.get("129025 horizontal (mm)", [math.nan]))  # m
        st |= {"rms": float(np.sqrt(np.mean(err ** 2))), "e99": float(np.percentile(err, 99)),
               "emax": float(err.max()), "cpu": 100.0 * b.cpu_s / (b.t1_s - b.t0_s + args.settle)}
        rows.setdefault((b.mode, b.condition), []).append(st)
        s = b.stats
        print(f"{b.mode:8s} {b.condition:5s} {st['n']:4.0f} {st['mean']:9.2f} {st['sd']:8.2f} "
              f"{st['p99']:9.2f} {st['max']:10.2f} {st['late50']:9.2f} {st['late99']:6.2f} "
              f"{st['latemax']:7.2f} {st['repeats']:6d} {st['rms']:9.1f} {st['e99']:6.1f} "
              f"{st['emax']:6.1f} {st['cpu']:7.1f} %  {s.written}/{s.handed}/{s.absorbed}")
    print("\npooled per mode and condition (blocks concatenated; p99 over the blocks' p99):")
    for (mode, cond), sts in rows.items():
        n = sum(s["n"] for s in sts)
        print(f"  {mode:8s} {cond:5s} n {n:5.0f}  interval sd "
              f"{np.mean([s['sd'] for s in sts]):6.2f}"
              f"  p99|Δ−100| {max(s['p99'] for s in sts):7.2f}  late p50 "
              f"{np.median([s['late50'] for s in sts]):6.2f} p99 "
              f"{max(s['late99'] for s in sts):7.2f}  repeats "
              f"{sum(s['repeats'] for s in sts):4.0f}  err RMS "
              f"{math.sqrt(np.mean([s['rms'] ** 2 for s in sts])):6.1f} mm  max "
              f"{max(s['emax'] for s in sts):6.1f} mm  ECU CPU "
              f"{np.mean([s['cpu'] for s in sts]):5.1f} %")
    return 0


def main() -> int:
    """Prepare on the host or run in the guest."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prepare", action="store_true", help="simulate on the host and store it")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--modes", nargs="*", default=list(MODES), choices=MODES)
    ap.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=CONDITIONS)
    ap.add_argument("--block", type=float, default=10.0, help="seconds per block")
    ap.add_argument("--settle", type=float, default=0.5, help="seconds ignored after a switch")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--busy-ms", type=float, default=2.0)
    ap.add_argument("--start-source-s", type=float, default=18.0,
                    help="blocks start once the scenario is here (the tractor moves from 15 s)")
    ap.add_argument("--save", type=Path, default=None, help="pickle the raw frames and blocks")
    ap.add_argument("--only-129025", action="store_true",
                    help="every other output off: the send path with CPU headroom")
    ap.add_argument("--max-warmup", type=float, default=120.0)
    args = ap.parse_args()
    if args.prepare:
        prepare()
        return 0
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
