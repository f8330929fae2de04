"""The ECU runtime: one single-threaded loop, sources → fusion → position PGNs → bus.

The runtime owns the only clock. Each :meth:`EcuRuntime.step` takes a bounded number of
received frames into the network stack, runs the protocol timers, sends the outputs that are
due, feeds the source's samples to the fusion within a time budget, and pre-builds the rapid
outputs for their next slot. Validity is judged at the send instant on this clock, so a loop
that falls behind sends "no fix", never old data marked fixed. Nothing but address claiming
goes out before the address is held.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Protocol

import numpy as np

from prism_ecu import __version__
from prism_ecu.assembly import (
    fusion_geometry,
    geodesy_from_config,
    iso_name_from_config,
    make_estimator,
)
from prism_ecu.clock import Clock
from prism_ecu.config.model import Config
from prism_ecu.config.protocol import Counter, fix_type_code, sigma_h_count
from prism_ecu.config.security import ReplyBudget, SecurityPolicy, UnlockManager
from prism_ecu.config.service import ConfigService, ServiceHooks
from prism_ecu.config.store import ConfigStore
from prism_ecu.ecu.board_poi import BoardPoiFusion, board_commands
from prism_ecu.ecu.outputs import (
    FIXED_SIGMA_H_M,
    HEARTBEAT_PERIOD_S,
    OUTPUT_SPECS,
    RAPID_OUTPUTS,
    RATE_KEYS,
    Item,
    PositionOutputs,
    utc_mapper,
)
from prism_ecu.ecu.scheduler import RateScheduler
from prism_ecu.ecu.sinks import OutputSink
from prism_ecu.fusion.attitude import attitude_usable
from prism_ecu.fusion.online import OnlineFusion, PoiState, Propagation
from prism_ecu.isobus.frame import CanFrame
from prism_ecu.isobus.network import FAST_PACKET_PGNS, NetworkStack
from prism_ecu.isobus.requests import RequestResponder
from prism_ecu.nmea2000.j1939_ident import EcuIdentification, encode_64965, encode_65242
from prism_ecu.nmea2000.multiframe import ProductInfo, encode_126464, encode_126996
from prism_ecu.nmea2000.position_pgns import PositionFix, noise_statistics
from prism_ecu.sources.events import (
    BoardPoiEvent,
    ConfiguresBoard,
    Event,
    ImuEvent,
    PrestampedSource,
    ReportsLinkStatus,
    Source,
)

if TYPE_CHECKING:
    from prism_ecu.ecu.receivers import ReceiverGroup

PRODUCT_INFO_PGN = 126996
PGN_LIST_PGN = 126464
SOFTWARE_ID_PGN = 65242
ECU_ID_PGN = 64965
MODEL_ID = "prism-ecu Smart Prism"
IDLE_CAP_S = 0.02  # a simulated-source loop steps at least every 20 ms while TP sessions run
# … and, with nothing but outputs and claim timers to wake for (both in next_wake_s), every
# 100 ms: each wake-up costs a sleeping process its caches, the most of the ECU's real-time CPU
IDLE_CAP_QUIET_S = 0.1
LATENCY_LOG_MAX = 100_000  # keep at most this many latency samples (≈ 3 h at 10 Hz)
RX_FRAMES_PER_STEP = 8  # bounded receive work per step: a babbling node cannot starve outputs
FUSION_BUDGET_S = 0.004  # fusion work per step before the loop returns to the bus and outputs
SAMPLE_BACKLOG_MAX = 2000  # samples waiting for a starved fusion (≈ 20 s); older ones dropped
TP_PF = (0xEB, 0xEC)  # PDU format of TP.DT / TP.CM (docs/transport.md)
CLAIM_PF = (0xEE, 0xEA)  # PDU format of address claim / request (docs/network_management.md)
PREBUILD_LEAD_S = 0.005  # rapid outputs are built this long before their slot
LATE_REBUILD_S = 0.001  # a send later than this after its slot is rebuilt for the send instant
# A late rebuild targets the instant its frame will leave: now + the recent build-to-send time
# (exponential average, capped): at 5 m/s each ms between the target and the send is 5 mm.
LATE_BUILD_ALPHA = 0.2
LATE_BUILD_MAX_S = 0.005


@dataclass
class _Built:
    """One output's frames and what they were judged on (to reuse a pre-built one safely)."""

    items: list[Item]
    epochs: int
    t_epoch_s: float
    fresh: bool
    fixed: bool
    usable: bool
    t_due_s: float = math.nan


def _xyz3(v: Iterable[float]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


class FramePort(Protocol):
    """The bus as the runtime sees it (``prism_ecu.drivers.can_port.BusPort`` or a test double)."""

    def send(self, frame: CanFrame) -> bool:
        """Transmit one frame."""
        ...

    def recv(self, timeout_s: float, now_s: float) -> CanFrame | None:
        """One received frame or None."""
        ...


@dataclass(frozen=True)
class EcuStatus:
    """A snapshot for the live status line and monitoring."""

    address: int
    claim_state: str
    rates_hz: dict[str, float]
    rts_age_s: float | None
    attitude_rad: tuple[float, float, float] | None
    poi_n_m: tuple[float, float, float] | None
    fresh: bool
    converged: bool
    imu_samples: int
    rts_samples: int
    rts_rejected: int
    frames_sent: int
    frames_received: int
    inputs: str = ""  # the live/replay source's link status line (InputStatus.line())
    poi_sigma_h_m: float | None = None  # horizontal 1-σ of the POI (m), what gates method 4
    network: dict[str, int] | None = None  # NetworkStack.robustness_counters(): claim conflicts

    def line(self) -> str:
        """One human-readable status line."""
        age = "   -  " if self.rts_age_s is None else f"{self.rts_age_s:6.2f}"
        if self.attitude_rad is None:
            att = "attitude calibrating"
        else:
            r, p, y = np.degrees(self.attitude_rad)
            att = f"roll {r:6.2f}° pitch {p:6.2f}° yaw {y:7.2f}°"
        fix = ("NO FIX   " if not self.fresh else "RTK-fixed" if self.converged
               else "RTK-float")
        return (f"SA {self.address:3d} {self.claim_state:<16} {fix} RTS age {age} s  {att}  "
                f"tx {self.frames_sent} rx {self.frames_received}"
                + (f"  DUPLICATE NAME at SA {n['duplicate_name_address']}"
                   if (n := self.network) and n["duplicate_name_claims"] else "")
                + (f"\n    {self.inputs}" if self.inputs else ""))


class EcuRuntime:
    """The virtual GNSS receiver: claims an address and broadcasts the POI."""

    def __init__(self, config: Config, port: FramePort, clock: Clock, source: Source, *,
                 rng: random.Random | None = None, utc_start: datetime | None = None,
                 store: ConfigStore | None = None, security: SecurityPolicy | None = None,
                 loaded_from_backup: bool = False, propagation: Propagation = "auto",
                 sinks: Sequence[OutputSink] = (), fusion: OnlineFusion | None = None) -> None:
        self.config = config
        self._rng = rng
        self.port = port
        self.clock = clock
        self.source = source
        # optional members of the source, checked once (declared as Protocols in sources/events)
        self._fast_poll = not (isinstance(source, PrestampedSource) and not source.needs_fast_poll)
        self._link_status = source.status if isinstance(source, ReportsLinkStatus) else None
        self.fusion: OnlineFusion | BoardPoiFusion
        if fusion is not None:  # another receiver's (ecu/receivers.py: one fusion, N POIs)
            self.fusion = fusion
        elif config.attitude.source == "board":  # the board fuses; its POI is broadcast
            self.fusion = BoardPoiFusion(fusion_geometry(config))
            self._configure_board(config)
        else:
            self.fusion = OnlineFusion(make_estimator(config), fusion_geometry(config),
                                       propagation)
            if config.attitude.initial_yaw_sigma_rad > 0.0:  # a configured heading prior
                self.fusion.update_heading(config.attitude.initial_yaw_rad,
                                           config.attitude.initial_yaw_sigma_rad)
        self._geo = geodesy_from_config(config)
        now = clock.now_s()
        utc0 = utc_start or datetime.now(UTC)
        self.outputs = PositionOutputs(
            self._geo, config.output.stale_timeout_s,
            utc_mapper(utc0 - timedelta(seconds=source.source_time(now))))
        self.stack = NetworkStack(iso_name_from_config(config), config.ecu.preferred_address,
                                  config.ecu.address_range, rng, self._responder())
        self.scheduler = RateScheduler()
        self.frames_sent = 0
        self.output_errors = 0  # outputs skipped because a value did not fit the PGN
        self.last_output_error = ""
        self.imu_samples = 0
        self.rts_samples = 0
        self._epochs = 0
        self._epoch_fed_at_s = 0.0  # runtime time the newest epoch's RTS sample was fed
        self._epoch_reported = 0  # newest epoch already carried by a 129025
        self.rts_to_129025_latency_s: list[float] = []  # benchmark figure, bounded below
        self.send_lateness_s: deque[float] = deque(maxlen=LATENCY_LOG_MAX)  # send − slot
        self.samples_dropped = 0  # samples a starved fusion could not take (backlog full)
        self.prebuilt_sent = 0  # rapid outputs sent as pre-built for their slot
        self.poi_sigma_h_m: float | None = None  # newest horizontal POI σ (m), if reported
        self._sigma_key: tuple[int, int] | None = None
        self._samples: deque[Event] = deque()
        self._rx_backlog = False
        self._prebuilt: dict[str, _Built] = {}
        self._fix_key: tuple[float, float, int, int, bool, bool] | None = None
        self._late_build_s = 0.0  # recent build-to-send time of late rebuilds (s)
        self._fix_cached: tuple[PoiState | None, PositionFix | None] = (None, None)
        self.claimed_at_s: float | None = None  # runtime time the address was first held
        self._started = False
        self._next_heartbeat_s = now
        self._reclaim_pending = False
        self.identify_until_s = -1.0
        self.sinks: list[OutputSink] = list(sinks)  # outputs beside CAN (NMEA 0183)
        self.reply_budget = ReplyBudget()  # configuration replies to peers without the unlock
        self.config_service = ConfigService(
            config, UnlockManager(security or SecurityPolicy(),
                                  lambda: self.stack.claimer.name.to_int(),
                                  peer_name=self._peer_name),
            hooks=ServiceHooks(apply_config=self._apply_config, reset_yaw=self._reset_yaw,
                               identify=self._identify,
                               save_config=None if store is None else store.save,
                               runtime_counters=self._counters),
            loaded_from_backup=loaded_from_backup)
        self.receivers: ReceiverGroup | None = None  # [[poi]]: one receiver per further POI
        if fusion is None and len(config.poi) > 1:
            from prism_ecu.ecu.receivers import attach_receivers
            self.receivers = attach_receivers(self, store, security)

    def _peer_name(self, address: int) -> int | None:
        """The NAME that claimed ``address`` (the config unlock binds to it), None if none."""
        name = self.stack.claimer.address_table.get(address)
        return None if name is None else name.to_int()

    def _responder(self) -> RequestResponder:
        software = encode_65242([f"prism-ecu {__version__}"])
        ecu_id = encode_64965(EcuIdentification(
            part_number="PRISM-ECU", serial_number=str(self.config.ecu.identity_number),
            location="cab roof", ecu_type="Smart Prism", manufacturer_name="prism-ecu"))
        product = encode_126996(ProductInfo(
            product_code=1, model_id=MODEL_ID, software_version=__version__,
            model_version="sim", model_serial_code=str(self.config.ecu.identity_number)))
        r = RequestResponder(fast_packet_pgns=FAST_PACKET_PGNS)
        r.register(PRODUCT_INFO_PGN, lambda: product, priority=6)
        r.register(SOFTWARE_ID_PGN, lambda: software, priority=6)
        r.register(ECU_ID_PGN, lambda: ecu_id, priority=6)
        r.register(PGN_LIST_PGN, lambda: encode_126464(self.transmitted_pgns()), priority=6)
        return r

    def transmitted_pgns(self) -> list[int]:
        """Every PGN this ECU may transmit (126464's transmit list)."""
        periodic = [int(k) for k in RATE_KEYS]
        return sorted({*periodic, 126993, 60928, 59392, 126996, 126464, 65242, 64965})

    # --- the loop ----------------------------------------------------------------------------

    def start(self) -> None:
        """Configure rates and begin address claiming."""
        now = self.clock.now_s()
        for name, attr in RATE_KEYS.items():
            self.scheduler.set_rate(name, getattr(self.config.output, attr), now)
        self._send(self.stack.start(now))
        self._started = True

    def idle_timeout_s(self, fast_poll_s: float, cap_s: float = IDLE_CAP_S) -> float:
        """How long the real-time loop may block on the bus before the next step.

        Sources that stamp samples when they are read (serial links) are polled every
        ``fast_poll_s``; a simulated source needs a step only when an output (or its pre-build,
        ``PREBUILD_LEAD_S`` before it), the heartbeat or a protocol timer is due (at most
        ``cap_s`` apart) — a received frame wakes the loop at once either way. Zero while
        received frames or samples are still waiting (bounded work per step).
        """
        if self._rx_backlog or self._samples:
            return 0.0
        if self._fast_poll:
            return fast_poll_s
        transport = self.stack.transport
        if not (transport.active_sessions or transport.queued):
            cap_s = max(cap_s, IDLE_CAP_QUIET_S)  # no BAM to pace, no TP timer to run
        return max(0.0, min(cap_s, self.next_wake_s() - self.clock.now_s()))

    def next_wake_s(self) -> float:
        """The runtime instant of the next thing to do (outputs, pre-builds, heartbeat, claim
        timers; ``inf`` when nothing is scheduled): a simulated clock may jump straight to it."""
        due = math.inf
        if self.stack.can_transmit:
            due = min(self.scheduler.next_due_s(), self._next_heartbeat_s)
            for name in RAPID_OUTPUTS:
                t_slot = self.scheduler.next_due_of(name)
                pre = self._prebuilt.get(name)
                if pre is None or pre.t_due_s != t_slot:
                    due = min(due, t_slot - PREBUILD_LEAD_S)
        deadline = self.stack.claimer.next_deadline_s
        if deadline is not None:
            due = min(due, deadline)
        for sink in self.sinks:
            due = min(due, sink.next_due_s())
        return due

    def position_fix(self, with_noise: bool = False,
                     quantum_s: float = 0.01) -> tuple[PositionFix, float | None]:
        """The POI now as the rapid PGNs carry it (propagated and judged now; "no fix" before
        the first epoch) and its horizontal σ (m): what sinks send. "Now" is moved to the
        nearest whole ``quantum_s`` of UTC (NMEA 0183 times have 0.01 s), so the time a
        sentence states is exactly the instant its position describes. ``with_noise``: the fix
        also carries the newest epoch's noise statistics (as 129542), where the estimator has
        a covariance."""
        t = self.source.source_time(self.clock.now_s())
        quantum_us = round(quantum_s * 1e6)
        if quantum_us > 1:
            r = self.outputs.utc_of(t).microsecond % quantum_us
            t += (-r if 2 * r < quantum_us else quantum_us - r) / 1e6
        usable, fixed = self._quality()
        usable = usable and t - self.fusion.newest_imu_s <= self.outputs.stale_timeout_s
        state = self.fusion.state_at(t)
        if state is None:
            return self.outputs._no_fix(t, self._epochs), None
        fix = self.outputs.fix_at(state, t, usable, self._epochs, fixed)
        cov = self.fusion.poi_covariance_n_m2() if with_noise else None
        if cov is not None:
            fix = dataclasses.replace(fix, noise=noise_statistics(
                self.outputs.geo, cov, *_xyz3(state.poi_n_m)))
        return fix, self.poi_sigma_h_m

    def step(self, bus_timeout_s: float = 0.0) -> None:
        """One pass: bus in (bounded), protocol timers, due outputs, samples into the fusion
        (bounded), bus and due outputs again (when the fusion took samples, i.e. time passed), then
        pre-build the next rapid outputs.

        The clock is read afresh before each phase (a slow fusion never makes the timers or the
        outputs act on an old time); outputs that are due go out before any fusion work.
        """
        if not self._started:
            self.start()
        self._receive(bus_timeout_s)
        self._timers()
        self._send_due()
        if self._fuse():  # the clock moved on only if the fusion took samples
            self._receive(0.0)
            self._timers()
            self._send_due()
        for sink in self.sinks:  # after every CAN output of this pass
            sink.poll(self.clock.now_s(), self.position_fix)
        self._prebuild()

    def _receive(self, timeout_s: float) -> None:
        """At most ``RX_FRAMES_PER_STEP`` received frames; replies (claims) go out at once."""
        frame = self.port.recv(timeout_s, self.clock.now_s())
        n = 0
        while frame is not None:
            self._send(self.stack.on_frame(frame, self.clock.now_s()))
            n += 1
            if n >= RX_FRAMES_PER_STEP:
                self._rx_backlog = True
                return
            frame = self.port.recv(0.0, self.clock.now_s())
        self._rx_backlog = False

    def _timers(self) -> None:
        now = self.clock.now_s()
        self._send(self.stack.poll(now))
        for msg in self.stack.pop_messages():  # configuration protocol
            for r in self.config_service.handle(msg, now):  # within its share of the bus:
                if self.reply_budget.allow(r.destination, len(r.payload),
                                           self.config_service.security.owner(now), now):
                    self._send(self.stack.send(r.pgn, r.payload, r.priority, r.destination, now))
                else:  # over the share: 59392 Cannot Respond, itself bounded (no amplifier)
                    self._send(self.stack.cannot_respond(r.destination, r.pgn, now))
        owner = self.config_service.security.owner(now)  # its TP sessions are never evicted
        self.stack.trusted_addresses = set() if owner is None else {owner}
        if (self._reclaim_pending and self.stack.transport.active_sessions == 0
                and self.stack.transport.queued == 0):
            self._reclaim(now)  # new NAME/address: after the reply has left
        if self.stack.can_transmit and now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + HEARTBEAT_PERIOD_S
            self._send(self.stack.send_all([self.outputs.heartbeat()], now))

    def _fuse(self) -> int:
        """Feed the waiting samples to the fusion until it has used ``FUSION_BUDGET_S`` of the
        clock or an output falls due; the rest waits for the next step (bounded backlog).
        Returns how many samples were fed."""
        now = self.clock.now_s()
        self._samples.extend(self.source.poll(now))
        excess = len(self._samples) - SAMPLE_BACKLOG_MAX
        for _ in range(max(excess, 0)):
            self._samples.popleft()
            self.samples_dropped += 1
        next_due = self.scheduler.next_due_s() if self.stack.can_transmit else math.inf
        fed = 0
        while self._samples:
            self._feed(self._samples.popleft())
            fed += 1
            t = self.clock.now_s()
            if t - now >= FUSION_BUDGET_S or t >= next_due:
                break
        return fed

    def _quality(self) -> tuple[bool, bool]:
        """``(attitude usable, RTK fixed)``: fixed once the POI's horizontal σ is at most
        ``FIXED_SIGMA_H_M`` (estimators that report one), else once the estimator is ready."""
        est = self.fusion.estimator
        usable = attitude_usable(est) and self._imu_link_ok(self.clock.now_s())
        key = (self._epochs, self.imu_samples)
        if self._sigma_key != key:  # σ changes only with new samples: once per new sample
            self._sigma_key = key
            self.poi_sigma_h_m = self.fusion.poi_sigma_h_m()
        sigma = self.poi_sigma_h_m
        fixed = est.ready if sigma is None else sigma <= FIXED_SIGMA_H_M
        if isinstance(self.fusion, BoardPoiFusion):
            fixed = self.fusion.fixed  # the board's own grading passes through
        return usable, fixed

    def _build(self, name: str, t_target_s: float, t_send_s: float) -> _Built:
        """Output ``name`` carrying the POI propagated to source time ``t_target_s``, its
        validity judged at source time ``t_send_s``."""
        usable, fixed = self._quality()
        # an attitude is only as fresh as the newest IMU sample the fusion has taken
        usable = usable and t_send_s - self.fusion.newest_imu_s <= self.outputs.stale_timeout_s
        last = self.fusion.last_epoch
        fix = epoch_fix = None
        t_epoch = -math.inf if last is None else last.t_s
        seq = self._epochs
        # the outputs of one slot (129025, 129026, 127250 …) share one propagated state and fix
        key = (t_target_s, t_send_s, self._epochs, self.imu_samples, usable, fixed)
        try:
            if self._fix_key == key:
                state, fix = self._fix_cached
            else:
                self._fix_key, self._fix_cached = None, (None, None)
                state = self.fusion.state_at(t_target_s)
                if state is not None:
                    fix = self.outputs.fix_at(state, t_send_s, usable, seq, fixed)
                self._fix_key, self._fix_cached = key, (state, fix)
            if last is not None and OUTPUT_SPECS[name].at_epoch:
                v = (0.0, 0.0, 0.0) if state is None else _xyz3(state.poi_velocity_n_m_s)
                cov = self.fusion.poi_covariance_n_m2()  # 129029 / 129542: 1 Hz, not cached
                epoch_fix = self.outputs.fix_at_epoch(last, v, t_send_s, usable, seq, fixed, cov)
            items = self.outputs.build(name, fix, t_target_s, seq, epoch_fix)
        except ValueError as exc:  # a value the PGN cannot carry: skip, count, go on
            self.output_errors += 1
            self.last_output_error = f"{name}: {exc}"
            items = []
        fresh = self.outputs.is_fresh(t_epoch, t_send_s, usable)
        return _Built(items, self._epochs, t_epoch, fresh, fixed, usable)

    def _send_due(self) -> None:
        """Send every output whose slot has come: the pre-built frame when it is still right
        at this instant, else one built now for now."""
        if not self.stack.can_transmit:
            return
        now = self.clock.now_s()
        if self.claimed_at_s is None:
            self.claimed_at_s = now
        slots = self.scheduler.due_slots(now)
        if not slots:
            return
        slots.sort(key=lambda slot: slot[0] not in RAPID_OUTPUTS)  # pre-built ones first
        late: tuple[float, float] | None = None  # (target, send) source times of late rebuilds
        late_at = -math.inf  # runtime time ``late`` was set
        for name, t_slot in slots:
            now = self.clock.now_s()
            t_send = self.source.source_time(now)
            pre = self._prebuilt.pop(name, None)
            built = None
            if (pre is not None and pre.t_due_s == t_slot and pre.epochs == self._epochs
                    and now - t_slot <= LATE_REBUILD_S
                    and pre.fresh == self.outputs.is_fresh(pre.t_epoch_s, t_send, pre.usable)):
                built = pre
                self.prebuilt_sent += bool(pre.items)
            timed = False
            if built is None:
                # one target for the slot's late outputs (they share one propagated state),
                # renewed when it is older than LATE_REBUILD_S
                timed = late is None or now - late_at > LATE_REBUILD_S
                if timed:
                    late = (self.source.source_time(now + self._late_build_s), t_send)
                    late_at = now
                assert late is not None
                built = self._build(name, *late)
            t_build = now
            now = self.clock.now_s()
            self._send(self.stack.send_all(built.items, now))
            if timed and built.items and name in RAPID_OUTPUTS:
                self._late_build_s = min(LATE_BUILD_MAX_S, (1.0 - LATE_BUILD_ALPHA)
                                         * self._late_build_s + LATE_BUILD_ALPHA
                                         * (self.clock.now_s() - t_build))
            if built.items and name in RAPID_OUTPUTS:
                self.send_lateness_s.append(now - t_slot)
            if name == "129025" and built.items and self._epoch_reported < self._epochs:
                self._epoch_reported = self._epochs
                if len(self.rts_to_129025_latency_s) < LATENCY_LOG_MAX:
                    self.rts_to_129025_latency_s.append(now - self._epoch_fed_at_s)

    def _prebuild(self) -> None:
        """Build each rapid output due within ``PREBUILD_LEAD_S`` for its slot instant, so that
        at the slot only the send is left; rebuilt when a newer RTS epoch has come in."""
        if not self.stack.can_transmit:
            return
        now = self.clock.now_s()
        for name in RAPID_OUTPUTS:
            t_slot = self.scheduler.next_due_of(name)
            if not math.isfinite(t_slot) or t_slot - now > PREBUILD_LEAD_S:
                continue
            pre = self._prebuilt.get(name)
            if pre is not None and pre.t_due_s == t_slot and pre.epochs == self._epochs:
                continue
            t_src = self.source.source_time(t_slot)
            built = self._build(name, t_src, t_src)
            built.t_due_s = t_slot
            self._prebuilt[name] = built

    def _imu_link_ok(self, now: float) -> bool:
        """False while a live source reports its IMU (board) link silent: no attitude then."""
        status = self._link_status
        return True if status is None else bool(status(now).board_link_ok)

    def _feed(self, ev: Event) -> None:
        if isinstance(ev, ImuEvent):
            self.imu_samples += 1
            new = len(self.fusion.on_imu(ev.t_s, ev.gyro_rad_s, ev.accel_m_s2))
            if new:  # an RTS epoch that waited for this IMU sample
                self._epochs += new
                self._epoch_fed_at_s = self.clock.now_s()
            return
        if isinstance(ev, BoardPoiEvent):
            new = (len(self.fusion.on_board_poi(ev))
                   if isinstance(self.fusion, BoardPoiFusion) else 0)
            if new:
                self._epochs += new
                self._epoch_fed_at_s = self.clock.now_s()
            return
        self.rts_samples += 1
        t_epoch = ev.t_epoch_s
        from_arrival = self.config.rts.epoch == "arrival" or not np.isfinite(t_epoch)
        if from_arrival:
            t_epoch = ev.t_arrival_s - self.config.rts.latency_s
        new = len(self.fusion.on_rts(t_epoch, ev.t_arrival_s, ev.D_m, ev.Hz_rad, ev.V_rad,
                                     epoch_from_arrival=from_arrival))
        if new:
            self._epochs += new
            self._epoch_fed_at_s = self.clock.now_s()

    # --- configuration service hooks ----------------------------------------------------------

    def _apply_config(self, new: Config) -> None:
        """Put ``new`` in force at once (raises, changing nothing, if it cannot be used)."""
        old = self.config
        if new.geo != old.geo or new.attitude != old.attitude:
            raise ValueError("geo-reference and estimator changes need a restart")
        geometry = fusion_geometry(new)  # validates the Helmert before anything changes
        commands = board_commands(new) if isinstance(self.fusion, BoardPoiFusion) else None
        now = self.clock.now_s()
        self.fusion.set_geometry(geometry)
        if commands is not None:
            self._configure_board(new)
            # board POIs already read were computed with the old settings: never fed now
            self._samples = deque(e for e in self._samples if not isinstance(e, BoardPoiEvent))
        self._fix_key = None  # nothing built before the change is reused
        self.outputs.stale_timeout_s = new.output.stale_timeout_s
        if self._started:
            for name, attr in RATE_KEYS.items():
                if getattr(new.output, attr) != getattr(old.output, attr):
                    self.scheduler.set_rate(name, getattr(new.output, attr), now)
        self._reclaim_pending |= new.ecu != old.ecu
        self.config = new

    def _configure_board(self, config: Config) -> None:
        """Keep the board fusion's settings at ``config``'s (the source sends them until the
        board ACKs; its POIs are used only from then on)."""
        if not isinstance(self.source, ConfiguresBoard):
            raise ValueError('[attitude] source = "board" needs a live board link '
                             "(prism-ecu run --prism URL): this source has no board fusion")
        self.source.configure_board(board_commands(config))

    def _reclaim(self, now: float) -> None:
        """Claim again with the NAME and preferred address now in force."""
        self._reclaim_pending = False
        self.stack = NetworkStack(iso_name_from_config(self.config),
                                  self.config.ecu.preferred_address, self.config.ecu.address_range,
                                  self._rng, self._responder())
        self._send(self.stack.start(now))

    def _reset_yaw(self, yaw_rad: float) -> float:
        """The yaw reset command: the heading set (attitude ready), or, before an ``eskf`` knows
        its heading, the heading prior that starts it at rest (σ ``yaw_reset_sigma_rad``)."""
        est = self.fusion.estimator
        if (not attitude_usable(est) and isinstance(self.fusion, OnlineFusion)
                and self.fusion.update_heading(yaw_rad, self.config.attitude.yaw_reset_sigma_rad)):
            self._fix_key = None
            return float(yaw_rad)
        if not est.ready:
            raise RuntimeError("attitude not initialised yet")
        self.fusion.reset_yaw(yaw_rad)
        self._fix_key = None
        return float(self.fusion.estimator.attitude_rad()[2])

    def _identify(self, duration_s: float) -> None:
        self.identify_until_s = self.clock.now_s() + duration_s

    def _counters(self) -> dict[int, int]:
        c, st = self.stack.counters, self.status()
        return {Counter.FRAMES_RECEIVED: c.frames_in, Counter.FRAMES_SENT: self.frames_sent,
                Counter.FRAMES_UNDECODABLE: c.frames_undecodable,
                Counter.TP_SEND_ERRORS: c.tp_send_errors,
                Counter.SENDS_SUPPRESSED_NO_ADDRESS: c.sends_suppressed_no_address,
                Counter.IMU_SAMPLES: self.imu_samples, Counter.RTS_SAMPLES: self.rts_samples,
                Counter.RTS_REJECTED: self.fusion.rts_rejected,
                Counter.RTS_AGE_MS: 0xFFFFFFFF if st.rts_age_s is None
                else round(st.rts_age_s * 1000), Counter.FIX_VALID: int(st.fresh),
                Counter.POI_SIGMA_H: sigma_h_count(st.poi_sigma_h_m),
                Counter.FIX_TYPE: fix_type_code(st.fresh, st.converged),
                **self._network_counters()}

    def _network_counters(self) -> dict[int, int]:
        n = self.stack.robustness_counters()
        return {Counter.CLAIM_STATE: n["claim_state"], Counter.ADDRESS_LOSSES:
                n["address_losses"], Counter.DUPLICATE_NAME_CLAIMS: n["duplicate_name_claims"],
                Counter.DUPLICATE_NAME_ADDRESS: n["duplicate_name_address"],
                Counter.ANSWERS_DROPPED: n["answers_dropped"],
                Counter.CANNOT_RESPOND_SENT: n["cannot_respond_sent"],
                Counter.CANNOT_RESPOND_SUPPRESSED: n["cannot_respond_suppressed"]}

    def _send(self, frames: list[CanFrame]) -> None:
        for f in frames:
            if self.port.send(f):
                self.frames_sent += 1
                pf = (f.can_id >> 16) & 0xFF
                if pf in TP_PF:  # BAM pacing from the real send time
                    self.stack.transport.frame_sent(f, self.clock.now_s())
                elif pf in CLAIM_PF:  # the 250 ms after a claim, from the real send time
                    self.stack.claimer.frame_sent(f, self.clock.now_s())

    def status(self) -> EcuStatus:
        """The current status snapshot."""
        now = self.clock.now_s()
        t_src = self.source.source_time(now)
        state = self.fusion.state_at(t_src)
        ready = attitude_usable(self.fusion.estimator)
        _, fixed = self._quality()
        return EcuStatus(
            address=self.stack.address, claim_state=self.stack.claimer.state.name,
            rates_hz={k: self.scheduler.rate_hz(k) for k in RATE_KEYS},
            rts_age_s=None if state is None else state.rts_age_s,
            attitude_rad=self.fusion.estimator.attitude_rad() if ready else None,
            poi_n_m=None if state is None else _xyz3(state.poi_n_m),
            fresh=state is not None and self.outputs.is_fresh(state.t_epoch_s, t_src, ready),
            converged=fixed,
            imu_samples=self.imu_samples, rts_samples=self.rts_samples,
            rts_rejected=self.fusion.rts_rejected, frames_sent=self.frames_sent,
            frames_received=self.stack.counters.frames_in,
            inputs=status(now).line() if (status := self._link_status)
            else "", poi_sigma_h_m=self.poi_sigma_h_m,
            network=self.stack.robustness_counters())
