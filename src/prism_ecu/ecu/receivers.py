"""Several points of interest: one fusion, one virtual GNSS receiver per ``[[poi]]`` entry.

The ECU's own :class:`~prism_ecu.ecu.runtime.EcuRuntime` is receiver 0 (the ``[ecu]`` NAME and
address, ``poi[0]``'s lever arm). Each further POI is a full receiver of its own — NAME with
the next function instance, own address claim, request answers, configuration service and
output schedule — built on a :class:`PoiFusionView` of the one fusion: its POI is the same
prism plus ``R·`` its own lever arm, from the same state at the same instant. Receivers share
the bus through :class:`SharedPort`, which also hands each receiver the frames the others
send (CAN controllers do not receive their own frames), so every claimer keeps the others in
its address table and contends with them by the ordinary ISO 11783-5 rules.
Why NAMEs and not NMEA 2000 instances: docs/multi_poi.md.
"""

from __future__ import annotations

import dataclasses
import random
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from prism_ecu.config.model import Config, ConfigError, config_to_dict, parse_config, poi_addresses
from prism_ecu.config.protocol import Command
from prism_ecu.fusion.online import FusionGeometry, OnlineFusion, PoiEpoch, PoiState
from prism_ecu.fusion.poi import (
    lever_arm_prism_to_poi_body_m,
    poi_of_lever_n_m,
    poi_velocity_of_lever_n_m_s,
)
from prism_ecu.fusion.rotation import R_body_to_nav_zyx
from prism_ecu.isobus.frame import CanFrame
from prism_ecu.sources.events import Event

if TYPE_CHECKING:
    from prism_ecu.config.security import SecurityPolicy
    from prism_ecu.config.store import ConfigStore
    from prism_ecu.ecu.sinks import FixReport, OutputSink
    from prism_ecu.fusion.attitude import AttitudeEstimator
    from prism_ecu.sources.events import Source

# The runtime (ecu/runtime.py, which builds the group) is typed Any here: this module never
# imports it, so the two form no import circle.
EcuRuntime = Any
Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]


class FramePort(Protocol):
    """The bus as a receiver sees it (the runtime's FramePort)."""

    def send(self, frame: CanFrame) -> bool:
        """Transmit one frame."""
        ...

    def recv(self, timeout_s: float, now_s: float) -> CanFrame | None:
        """One received frame or None."""
        ...
TP_PACE_S = 0.02  # a receiver with a TP session is stepped at least this often (runtime IDLE_CAP_S)
LOOPBACK_QUEUE_MAX = 4096  # frames waiting for one receiver; beyond that the oldest are lost


# --- configuration views ----------------------------------------------------------------------

def receiver_config(config: Config, index: int) -> Config:
    """The single-POI configuration receiver ``index`` runs on: ``poi[index]``'s lever arm as
    ``geometry.lever_arm_imu_to_poi_m``, function instance ``[ecu] function_instance + index``,
    its preferred address; no ``[[poi]]`` (it is one receiver)."""
    if index == 0:
        return config
    e = config.ecu
    return dataclasses.replace(
        config, poi=(),
        geometry=dataclasses.replace(
            config.geometry, lever_arm_imu_to_poi_m=config.poi[index].lever_arm_imu_to_poi_m),
        ecu=dataclasses.replace(e, function_instance=e.function_instance + index,
                                preferred_address=poi_addresses(config.poi, e)[index]))


def full_config(view: Config, index: int, current: Config) -> Config:
    """The whole configuration after receiver ``index`` put ``view`` in force (inverse of
    :func:`receiver_config`), validated as a whole (:class:`ConfigError` if it cannot be)."""
    if index == 0:
        return view
    pois = list(current.poi)
    old = pois[index]
    address = view.ecu.preferred_address
    keep = address == poi_addresses(current.poi, current.ecu)[index]
    pois[index] = dataclasses.replace(
        old, lever_arm_imu_to_poi_m=view.geometry.lever_arm_imu_to_poi_m,
        preferred_address=old.preferred_address if keep else address)
    instance = view.ecu.function_instance - index
    if instance < 0:
        raise ConfigError(f"ecu.function_instance: receiver {index} needs at least {index}",
                          key="ecu.function_instance")
    new = dataclasses.replace(
        view, poi=tuple(pois),
        geometry=dataclasses.replace(
            view.geometry,
            lever_arm_imu_to_poi_m=current.geometry.lever_arm_imu_to_poi_m),
        ecu=dataclasses.replace(view.ecu, function_instance=instance,
                                preferred_address=current.ecu.preferred_address))
    return parse_config(config_to_dict(new))


# --- the fusion as one receiver sees it -------------------------------------------------------

class PoiFusionView:
    """The one :class:`OnlineFusion` seen through another POI's lever arm (read-only apart
    from a yaw reset, which is the fusion's): epochs, propagated states and σ of that POI."""

    def __init__(self, fusion: OnlineFusion, lever_arm_imu_to_poi_m: Vec3) -> None:
        self.fusion = fusion
        self.lever_arm_imu_to_poi_m = lever_arm_imu_to_poi_m

    @property
    def geometry(self) -> FusionGeometry:
        """The fusion's geometry with this POI's lever arm."""
        return dataclasses.replace(self.fusion.geometry,
                                   lever_arm_imu_to_poi_m=self.lever_arm_imu_to_poi_m)

    @property
    def estimator(self) -> AttitudeEstimator:
        """The one attitude estimator."""
        return self.fusion.estimator

    @property
    def rts_rejected(self) -> int:
        """RTS points the fusion refused."""
        return self.fusion.rts_rejected

    @property
    def newest_imu_s(self) -> float:
        """Time of the newest IMU sample the fusion took."""
        return self.fusion.newest_imu_s

    def _lever_b(self) -> Array:
        return lever_arm_prism_to_poi_body_m(self.fusion.geometry.lever_arm_imu_to_prism_m,
                                             self.lever_arm_imu_to_poi_m)

    @property
    def last_epoch(self) -> PoiEpoch | None:
        """The newest epoch with this POI: its prism + R(epoch attitude)·this lever."""
        e = self.fusion.last_epoch
        if e is None:
            return None
        R = R_body_to_nav_zyx(e.roll_rad, e.pitch_rad, e.yaw_rad)
        g = self.fusion.geometry
        return dataclasses.replace(e, poi_n_m=poi_of_lever_n_m(
            e.prism_n_m, R, g.lever_arm_imu_to_prism_m, self.lever_arm_imu_to_poi_m))

    def state_at(self, t_s: float) -> PoiState | None:
        """The fusion's state at ``t_s`` with this POI: same prism, same attitude, this lever;
        its velocity the reference POI's plus ``R·(ω × ΔL)``."""
        s = self.fusion.state_at(t_s)
        if s is None:
            return None
        R = R_body_to_nav_zyx(s.roll_rad, s.pitch_rad, s.yaw_rad)
        g = self.fusion.geometry
        poi = poi_of_lever_n_m(s.prism_n_m, R, g.lever_arm_imu_to_prism_m,
                               self.lever_arm_imu_to_poi_m)
        omega = self.fusion._body_rate_rad_s()
        v = poi_velocity_of_lever_n_m_s(s.poi_velocity_n_m_s, R, omega,
                                        g.lever_arm_imu_to_poi_m, self.lever_arm_imu_to_poi_m)
        return dataclasses.replace(s, poi_n_m=poi, poi_velocity_n_m_s=v)

    def poi_covariance_n_m2(self) -> Array | None:
        """This POI's 3×3 N covariance (its lever arm carries the attitude σ differently)."""
        return self.fusion.poi_covariance_n_m2(self._lever_b())

    def poi_sigma_h_m(self) -> float | None:
        """This POI's horizontal 1-σ (m)."""
        return self.fusion.poi_sigma_h_m(self._lever_b())

    def set_geometry(self, geometry: FusionGeometry) -> None:
        """Take this POI's new lever arm (the Helmert and the prism arm are the fusion's, put in
        force by receiver 0 first)."""
        x, y, z = (float(v) for v in geometry.lever_arm_imu_to_poi_m)
        self.lever_arm_imu_to_poi_m = (x, y, z)

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """A yaw reset is the one fusion's (every receiver follows it)."""
        self.fusion.reset_yaw(yaw_rad)


# --- the bus, shared -------------------------------------------------------------------------

class SharedPort:
    """One bus for several receivers: each received frame reaches every receiver once, and
    what one receiver sends reaches the others as if received (counted in :attr:`dropped` when
    a receiver's queue overflows)."""

    def __init__(self, base: FramePort) -> None:
        self.base = base
        self._queues: list[deque[CanFrame]] = []
        self.dropped = 0

    def port(self) -> _ReceiverPort:
        """A port for the next receiver."""
        self._queues.append(deque())
        return _ReceiverPort(self, len(self._queues) - 1)

    def pending(self, index: int) -> bool:
        """True while frames wait for receiver ``index``."""
        return bool(self._queues[index])

    def _to_others(self, frame: CanFrame, index: int) -> None:
        for j, q in enumerate(self._queues):
            if j != index:
                if len(q) >= LOOPBACK_QUEUE_MAX:
                    q.popleft()
                    self.dropped += 1
                q.append(frame)

    def send(self, frame: CanFrame, index: int) -> bool:
        ok = self.base.send(frame)
        if ok:
            self._to_others(frame, index)
        return ok

    def recv(self, timeout_s: float, now_s: float, index: int) -> CanFrame | None:
        q = self._queues[index]
        if q:
            return q.popleft()
        frame = self.base.recv(timeout_s, now_s)
        if frame is not None:
            self._to_others(frame, index)
        return frame


class _ReceiverPort:
    """One receiver's view of the :class:`SharedPort` (a ``FramePort``)."""

    def __init__(self, shared: SharedPort, index: int) -> None:
        self.shared = shared
        self.index = index

    @property
    def counters(self) -> Any:
        """The bus port's counters (the CLI's summary reads them)."""
        return getattr(self.shared.base, "counters", None)

    def send(self, frame: CanFrame) -> bool:
        """Transmit (and hand the frame to the other receivers)."""
        return self.shared.send(frame, self.index)

    def recv(self, timeout_s: float, now_s: float) -> CanFrame | None:
        """A frame another receiver sent, else one from the bus."""
        return self.shared.recv(timeout_s, now_s, self.index)


class _NoSamples:
    """The ECU's source as a further receiver sees it: the same clock, no samples (the one
    fusion takes them in receiver 0)."""

    needs_fast_poll = False

    def __init__(self, source: Source) -> None:
        self._source = source

    def poll(self, now_s: float) -> list[Event]:
        return []

    def source_time(self, now_s: float) -> float:
        return self._source.source_time(now_s)

    @property
    def finished(self) -> bool:
        return self._source.finished


# --- the receivers, stepped by receiver 0 ------------------------------------------------------

class PoiSink:
    """An output sink for the receiver of POI ``poi_index`` (the runtime hands it over)."""

    def __init__(self, sink: OutputSink, poi_index: int) -> None:
        self.sink = sink
        self.poi_index = poi_index


class _Stepper:
    """Steps one further receiver from receiver 0's loop (an ``OutputSink`` of it)."""

    def __init__(self, group: ReceiverGroup, index: int) -> None:
        self.group = group
        self.index = index

    def next_due_s(self) -> float:
        """Now while frames wait for it; within ``TP_PACE_S`` while it has a TP session to
        pace (receiver 0's loop may otherwise sleep longer); else its own next event."""
        r = self.group.receivers[self.index]
        now = r.clock.now_s()
        if self.group.shared.pending(self.index) or r._rx_backlog:
            return now
        due: float = r.next_wake_s()
        transport = r.stack.transport
        if transport.active_sessions or transport.queued:
            due = min(due, now + TP_PACE_S)
        return due

    def poll(self, now_s: float, report: FixReport) -> None:
        self.group.step(self.index)


class ReceiverGroup:
    """Receiver 0 (the ECU's runtime) and one receiver per further POI; keeps their
    configurations one: a change through any of them is put in force in all, or in none."""

    def __init__(self, primary: EcuRuntime, shared: SharedPort,
                 store: ConfigStore | None) -> None:
        self.primary = primary
        self.shared = shared
        self.store = store
        self.receivers: list[EcuRuntime] = [primary]
        self.names = [p.name for p in primary.config.poi]
        self._reverting = False

    def revert_handler(self, plain: Callable[[int, bytes, float], bytes],
                       ) -> Callable[[int, bytes, float], bytes]:
        """A further receiver's REVERT: ``plain`` with :meth:`apply_from` taking the whole
        saved configuration (its service only knows its own view of it)."""
        def revert(source: int, body: bytes, now_s: float) -> bytes:
            self._reverting = True
            try:
                return plain(source, body, now_s)
            finally:
                self._reverting = False
        return revert

    def step(self, index: int) -> None:
        """One step of receiver ``index`` on receiver 0's samples and epochs."""
        p, r = self.primary, self.receivers[index]
        r.imu_samples, r.rts_samples = p.imu_samples, p.rts_samples
        r._epochs, r._epoch_fed_at_s = p._epochs, p._epoch_fed_at_s
        r.step(0.0)

    def apply_from(self, index: int, new: Config) -> None:
        """Receiver ``index``'s configuration service puts ``new`` (its view) in force; during
        a REVERT through it, the whole saved configuration (every POI's, not only its own)."""
        if self._reverting:
            full = self.primary.config_service.saved
        else:
            full = full_config(new, index, self.primary.config)
        views = [receiver_config(full, i) for i in range(len(self.receivers))]
        for v in views[1:]:
            if v.geo != self.primary.config.geo or v.attitude != self.primary.config.attitude:
                raise ValueError("geo-reference and estimator changes need a restart")
        if dataclasses.replace(full, poi=()) != dataclasses.replace(self.primary.config, poi=()):
            self.primary._apply_config(full)  # validates the Helmert before anything changes
        else:  # only another POI's entry changed: receiver 0 and the fusion stay as they are
            self.primary.config = full
        for i, r in enumerate(self.receivers):
            if i:
                r._apply_config(views[i])
            if i != index:
                r.config_service.follow(views[i])

    def save_from(self, index: int, view: Config) -> object:
        """SAVE through receiver ``index``: the whole configuration goes to the file."""
        assert self.store is not None
        full = self.primary.config
        where = self.store.save(full)
        for i, r in enumerate(self.receivers):
            if i != index:
                r.config_service.follow(receiver_config(full, i), receiver_config(full, i))
        return where


def attach_receivers(primary: EcuRuntime, store: ConfigStore | None,
                     security: SecurityPolicy | None) -> ReceiverGroup:
    """Give ``primary`` (built on a config with several ``[[poi]]``) one receiver per further
    POI, of its own class; they are stepped from its loop as sinks, and ``PoiSink`` sinks go
    to their POI."""
    make = type(primary)
    if not isinstance(primary.fusion, OnlineFusion):
        raise ValueError("[[poi]]: several points of interest need the ECU's own fusion "
                         "(this attitude source sends one POI)")
    config = primary.config
    shared = SharedPort(primary.port)
    primary.port = shared.port()
    group = ReceiverGroup(primary, shared, store)
    rng = primary._rng
    own: list[OutputSink] = []
    theirs: dict[int, list[OutputSink]] = {}
    for s in primary.sinks:
        if isinstance(s, PoiSink):
            (own if s.poi_index == 0 else theirs.setdefault(s.poi_index, [])).append(s.sink)
        else:
            own.append(s)
    primary.sinks = own
    for i in range(1, len(config.poi)):
        view = receiver_config(config, i)
        fusion = PoiFusionView(primary.fusion, view.geometry.lever_arm_imu_to_poi_m)
        r = make(view, shared.port(), primary.clock, _NoSamples(primary.source),
                       rng=None if rng is None else random.Random(rng.getrandbits(64)),
                       security=security, sinks=theirs.get(i, ()),
                       fusion=cast(OnlineFusion, fusion))
        r.outputs.utc_of = primary.outputs.utc_of
        r._link_status = primary._link_status
        r._fast_poll = False
        group.receivers.append(r)
        primary.sinks.append(_Stepper(group, i))
    for i, r in enumerate(group.receivers):
        hooks = r.config_service.hooks
        if i:
            hooks.reset_yaw = primary._reset_yaw  # the one estimator's, as receiver 0 does it
            svc = r.config_service
            svc._handlers[Command.REVERT] = group.revert_handler(svc._handlers[Command.REVERT])
            svc.loaded_from_backup = primary.config_service.loaded_from_backup
        hooks.apply_config = lambda new, i=i: group.apply_from(i, new)
        hooks.save_config = None if store is None else (
            lambda cfg, i=i: group.save_from(i, cfg))
    return group
