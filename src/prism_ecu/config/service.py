"""The ECU side of the configuration protocol: one reply per request, atomic changes, unlock,
and an authenticator (freshness + MAC) checked on every write before anything else of it.

Three configurations (docs/config_protocol.md): **in force** (what the fusion uses; replaced
whole, through ``apply_config``), the **staged** overrides of an open transaction (validated
as a whole at each step, in force only at COMMIT), and **saved** (on disk; REVERT goes back to
it). Sans-I/O: messages and ``now_s`` in, ``Outbound`` replies out; the runtime frames them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from prism_ecu.config import protocol as p
from prism_ecu.config.model import Config, ConfigError, with_overrides
from prism_ecu.config.protocol import Command, Counter, Nack, StatusFlag
from prism_ecu.config.security import REPLY_AUTH_FLAG, Refused, UnlockManager, UnlockSession
from prism_ecu.config.store import config_toml
from prism_ecu.fusion.helmert import HelmertError, fit_helmert
from prism_ecu.isobus.frame import GLOBAL_ADDRESS, MAX_UNICAST_ADDRESS

RETRY_WINDOW_S = 5.0  # a repeat of (tid, bytes) within this time is a retransmission
TRANSACTION_TIMEOUT_S = 60.0  # an open transaction without activity is discarded
MAX_IDENTIFY_S = 255.0
YAW_LIMIT_RAD = 2.0 * math.pi
Overrides = dict[str, dict[str, Any]]


class InboundMessage(Protocol):
    """What the service reads of a received message (``CompletedMessage`` fits)."""

    @property
    def pgn(self) -> int: ...
    @property
    def source(self) -> int: ...
    @property
    def destination(self) -> int: ...
    @property
    def payload(self) -> bytes: ...


class Outbound(NamedTuple):
    """One reply for the network stack: ``stack.send(pgn, payload, priority, destination)``."""

    pgn: int
    payload: bytes
    destination: int
    priority: int


@dataclass
class ServiceHooks:
    """What the runtime does for the service; every hook may raise to refuse."""

    apply_config: Callable[[Config], None] | None = None  # swap in force atomically
    reset_yaw: Callable[[float], float] | None = None  # returns the yaw now in force
    identify: Callable[[float], None] | None = None  # show "identify" for so many seconds
    save_config: Callable[[Config], object] | None = None  # ConfigStore.save: returns the path
    runtime_counters: Callable[[], Mapping[int, int]] | None = None  # Counter ids 0x40..


@dataclass
class _Transaction:
    owner: int
    number: int
    last_s: float
    overrides: Overrides = field(default_factory=dict)
    count: int = 0


def _merge(base: Overrides, extra: Mapping[str, Mapping[str, Any]]) -> Overrides:
    out = {s: dict(kv) for s, kv in base.items()}
    for s, kv in extra.items():
        out.setdefault(s, {}).update(kv)
    return out


def _pid_of(exc: ConfigError) -> int:
    """The parameter a validation error is about (detail of OUT_OF_RANGE), else NO_DETAIL."""
    param = p.PARAM_BY_NAME.get(exc.key) if exc.key is not None else None
    return p.NO_DETAIL if param is None else param.pid


class ConfigService:
    """Configuration protocol handler of one ECU."""

    def __init__(self, config: Config, security: UnlockManager, *,
                 hooks: ServiceHooks | None = None, saved: Config | None = None,
                 loaded_from_backup: bool = False, manufacturer_code: int | None = None,
                 industry_group: int = p.INDUSTRY_GROUP_AGRICULTURE,
                 retry_window_s: float = RETRY_WINDOW_S,
                 transaction_timeout_s: float = TRANSACTION_TIMEOUT_S) -> None:
        code = config.ecu.manufacturer_code if manufacturer_code is None else manufacturer_code
        self.header = p.Header(code, industry_group)  # fixed for the service's lifetime
        self.security = security
        self.hooks = hooks or ServiceHooks()
        self._in_force = config
        self._saved = config if saved is None else saved
        self.loaded_from_backup = loaded_from_backup
        self.revision = 0
        self.counters = {c: 0 for c in Counter if c < 0x40}
        self._retry_window_s = retry_window_s
        self._txn_timeout_s = transaction_timeout_s
        self._txn: _Transaction | None = None
        self._points: list[tuple[p.Vec3, p.Vec3]] = []
        self._points_owner: int | None = None
        self._identify_until_s = -math.inf
        self._last: dict[int, tuple[int, bytes, float, list[Outbound]]] = {}
        self._seal_with: UnlockSession | None = None  # the request in hand proved authentic
        # the last sealed exchange (source, request, time, reply): its copy is a retransmission
        # even after a node spoofing the tool's address sent requests in between
        self._last_sealed: tuple[int, bytes, float, list[Outbound]] | None = None
        self._handlers: dict[int, Callable[[int, bytes, float], bytes]] = {
            Command.IDENTIFY: self._identify, Command.READ_STATUS: self._status,
            Command.READ_ALL: self._read_all, Command.READ_PARAM: self._read_param,
            Command.SET_PARAM: self._set_param, Command.SET_LEVER_ARMS: self._set_lever_arms,
            Command.YAW_RESET: self._yaw_reset, Command.SET_HELMERT: self._set_helmert,
            Command.UPLOAD_POINTS: self._upload_points, Command.FIT_HELMERT: self._fit,
            Command.BEGIN: self._begin, Command.COMMIT: self._commit, Command.ABORT: self._abort,
            Command.SAVE: self._save, Command.REVERT: self._revert,
            Command.UNLOCK_CHALLENGE: self._challenge, Command.UNLOCK_RESPONSE: self._respond,
            Command.LOCK: self._lock,
        }

    # --- what the runtime reads ---------------------------------------------------------------

    @property
    def config(self) -> Config:
        """The configuration in force."""
        return self._in_force

    @property
    def saved(self) -> Config:
        """The configuration on disk (as last loaded or saved)."""
        return self._saved

    @property
    def staged(self) -> Overrides:
        """The open transaction's overrides (a copy; empty if none)."""
        return _merge({}, self._txn.overrides) if self._txn else {}

    def follow(self, in_force: Config, saved: Config | None = None) -> None:
        """The configuration was changed (or saved) through another receiver of the same ECU
        (docs/multi_poi.md): take it as in force (and as saved), like a local change."""
        if in_force != self._in_force:
            self._in_force = in_force
            self.revision = (self.revision + 1) & 0xFFFF
        if saved is not None:
            self._saved = saved

    def identify_active(self, now_s: float) -> bool:
        """True while an IDENTIFY asks the runtime to show itself."""
        return now_s < self._identify_until_s

    def flags(self, now_s: float, source: int | None = None) -> StatusFlag:
        """Status bits (as seen by ``source``)."""
        self.poll(now_s)
        sec, owner = self.security, self.security.owner(now_s)
        f = StatusFlag(0)
        for cond, bit in ((sec.key_configured, StatusFlag.KEY_CONFIGURED),
                          (sec.insecure, StatusFlag.INSECURE_WRITES),
                          (owner is not None, StatusFlag.UNLOCKED),
                          (owner is not None and owner == source, StatusFlag.UNLOCKED_BY_YOU),
                          (self._txn is not None, StatusFlag.TRANSACTION_OPEN),
                          (self._in_force != self._saved, StatusFlag.UNSAVED_CHANGES),
                          (self.identify_active(now_s), StatusFlag.IDENTIFY_ACTIVE),
                          (self.loaded_from_backup, StatusFlag.LOADED_FROM_BACKUP)):
            if cond:
                f |= bit
        return f

    def poll(self, now_s: float) -> None:
        """Drop a transaction whose owner lost write access or went quiet."""
        t = self._txn
        if t is not None and (self.security.write_refusal(t.owner, now_s) is not None
                              or now_s - t.last_s > self._txn_timeout_s):
            self._txn = None

    def forget_source(self, address: int) -> None:
        """Another node now uses ``address``: end its unlock, transaction and uploads."""
        self.security.forget(address)
        self._last.pop(address, None)
        if self._last_sealed is not None and self._last_sealed[0] == address:
            self._last_sealed = None
        if self._txn is not None and self._txn.owner == address:
            self._txn = None
        if self._points_owner == address:
            self._points, self._points_owner = [], None

    # --- the one entry point -------------------------------------------------------------------

    def handle(self, msg: InboundMessage, now_s: float) -> list[Outbound]:
        """Exactly one reply to a request addressed to us; nothing for anything else."""
        payload = bytes(msg.payload)
        if (msg.pgn != p.PROPRIETARY_A_PGN or msg.destination == GLOBAL_ADDRESS
                or msg.source > MAX_UNICAST_ADDRESS):
            return []
        req = p.decode_request(self.header, payload)
        if req is None:
            return []
        self.counters[Counter.REQUESTS] += 1
        last = self._last.get(msg.source)
        if (last is not None and last[0] == req.tid and last[1] == payload
                and now_s - last[2] <= self._retry_window_s):
            self.counters[Counter.RETRANSMISSIONS] += 1
            return list(last[3])
        sealed = self._last_sealed
        if (sealed is not None and sealed[0] == msg.source and sealed[1] == payload
                and now_s - sealed[2] <= self._retry_window_s):
            self.counters[Counter.RETRANSMISSIONS] += 1
            return list(sealed[3])
        self.poll(now_s)
        self._seal_with = None  # set by _dispatch once the request proved authentic (§6.6)
        reply = self._dispatch(req, msg.source, payload, now_s)
        if self._seal_with is not None:  # the tool asked for authenticated replies
            reply = self.security.seal_reply(self._seal_with, payload, reply)
        out = [Outbound(p.PROPRIETARY_A_PGN, reply, msg.source, p.CONFIG_PRIORITY)]
        self._last[msg.source] = (req.tid, payload, now_s, out)
        if self._seal_with is not None:
            self._last_sealed = (msg.source, payload, now_s, out)
        return out

    def _dispatch(self, req: p.Request, source: int, payload: bytes, now_s: float) -> bytes:
        handler = self._handlers.get(req.command)
        try:
            if handler is None:
                raise Refused(Nack.UNKNOWN_COMMAND)
            if len(payload) < p.PREFIX_BYTES:
                raise Refused(Nack.BAD_LENGTH)
            body = req.body
            if req.command not in p.NO_UNLOCK_COMMANDS:
                body = self._authentic(source, req.command, body, now_s)
                self._seal_with = self.security.reply_session(source, now_s)
            elif req.command in p.READ_COMMANDS:
                body, self._seal_with = self.security.open_read(source, req.command, body, now_s)
            body = handler(source, body, now_s)
            return p.encode_ack(self.header, req.command, req.tid, body)
        except p.ProtocolError:
            reason, detail = Nack.BAD_LENGTH, p.NO_DETAIL
        except Refused as r:
            reason, detail = r.reason, r.detail
        self.counters[Counter.NACKS] += 1
        return p.encode_nack(self.header, req.command, req.tid, reason, detail)

    # --- permission, change and apply ---------------------------------------------------------

    def _authentic(self, source: int, command: int, body: bytes, now_s: float) -> bytes:
        """A write's body without its authenticator: permission first (NO_KEY, LOCKED, BUSY),
        then MAC and freshness (NOT_AUTHENTIC); nothing of the body is looked at before."""
        if self.security.insecure:
            return body
        reason = self.security.write_refusal(source, now_s)
        if reason is not None:
            raise Refused(reason)
        return self.security.verify_write(source, command, body, now_s)

    def _writable(self, source: int, now_s: float) -> None:
        reason = self.security.write_refusal(source, now_s)
        if reason is not None:
            raise Refused(reason)
        if self._txn is not None and self._txn.owner != source:
            raise Refused(Nack.BUSY, self._txn.owner)

    def _apply(self, new: Config) -> None:
        if new == self._in_force:
            return
        if self.hooks.apply_config is not None:
            try:
                self.hooks.apply_config(new)
            except Exception:
                self.counters[Counter.APPLY_FAILURES] += 1
                raise Refused(Nack.APPLY_FAILED) from None
        self._in_force = new
        self.revision = (self.revision + 1) & 0xFFFF

    def _change(self, overrides: Overrides, now_s: float) -> Config:
        """Stage (transaction open) or apply ``overrides``; the config it results in."""
        t = self._txn
        merged = _merge(t.overrides, overrides) if t is not None else overrides
        try:
            view = with_overrides(self._in_force, merged)
        except ConfigError as exc:
            raise Refused(Nack.OUT_OF_RANGE, _pid_of(exc)) from None
        if t is not None:
            t.overrides, t.count, t.last_s = merged, t.count + 1, now_s
        else:
            self._apply(view)
        return view

    # --- reads ---------------------------------------------------------------------------------

    def _identify(self, source: int, body: bytes, now_s: float) -> bytes:
        duration = min(float(p.unpack_fields("B", body)[0]), MAX_IDENTIFY_S)
        self._identify_until_s = now_s + duration
        if self.hooks.identify is not None:
            try:
                self.hooks.identify(duration)
            except Exception:
                raise Refused(Nack.NOT_READY) from None
        return p.pack_identify(int(self.flags(now_s, source)), self.revision)

    def _status(self, source: int, body: bytes, now_s: float) -> bytes:
        p.exact(body, 0)
        counters: dict[int, int] = {int(k): v for k, v in self.counters.items()}
        counters[Counter.UNLOCKS] = self.security.unlocks
        counters[Counter.UNLOCK_FAILURES] = self.security.failures
        counters[Counter.MAC_FAILURES] = self.security.mac_failures
        counters[Counter.REPLAYS] = self.security.replays
        counters[Counter.UNLOCK_FAILURES_MINUTE] = self.security.failures_last_window(now_s)
        if self.hooks.runtime_counters is not None:
            try:
                extra = dict(self.hooks.runtime_counters())
            except Exception:
                extra = {}  # status must answer even if the runtime's counters fail
            counters.update({int(k): int(v) for k, v in extra.items() if 0 <= int(k) <= 0xFF})
        flags = self.flags(now_s, source)
        return p.pack_status(p.Status(
            flags, self.security.owner(now_s), math.ceil(self.security.remaining_s(now_s)),
            self.revision, self._txn.count if self._txn else 0, counters))

    def _read_all(self, source: int, body: bytes, now_s: float) -> bytes:
        fmt, page = p.unpack_fields("BB", body)
        if fmt == p.FORMAT_BINARY:
            blob = p.pack_param_list(self._in_force)
        elif fmt == p.FORMAT_TOML:
            blob = config_toml(self._in_force, p.HIDDEN_SECTIONS).encode("utf-8")
        else:
            raise Refused(Nack.OUT_OF_RANGE)
        pages = p.paginate(blob, fmt, self.revision)
        if page >= len(pages):
            raise Refused(Nack.OUT_OF_RANGE, len(pages))
        return p.pack_page(pages[page])

    def _param(self, body: bytes) -> p.Param:
        if len(body) < 2:
            raise p.ProtocolError("no parameter id")
        pid = int.from_bytes(body[:2], "little")
        if pid not in p.PARAMS:
            raise Refused(Nack.UNKNOWN_PARAMETER, pid)
        return p.PARAMS[pid]

    def _read_param(self, source: int, body: bytes, now_s: float) -> bytes:
        param = self._param(p.exact(body, 2))
        value = p.config_value(self._in_force, param)
        if value is None:
            raise Refused(Nack.NOT_SET, param.pid)
        try:
            return p.pack_param(param.pid, value)
        except ValueError:
            raise Refused(Nack.OUT_OF_RANGE, param.pid) from None

    # --- writes --------------------------------------------------------------------------------

    def _set_param(self, source: int, body: bytes, now_s: float) -> bytes:
        param = self._param(body)
        p.exact(body[2:], param.codec.size, before=2)
        if not param.writable:
            raise Refused(Nack.READ_ONLY, param.pid)
        self._writable(source, now_s)
        try:
            _, value = p.unpack_param(body)
        except ValueError:
            raise Refused(Nack.OUT_OF_RANGE, param.pid) from None
        view = self._change({param.section: {param.key: value}}, now_s)
        return p.pack_param(param.pid, p.config_value(view, param))

    def _set_lever_arms(self, source: int, body: bytes, now_s: float) -> bytes:
        prism, poi = p.unpack_lever_arms(body)
        self._writable(source, now_s)
        g = self._change({"geometry": {"lever_arm_imu_to_prism_m": list(prism),
                                       "lever_arm_imu_to_poi_m": list(poi)}}, now_s).geometry
        return p.pack_lever_arms(g.lever_arm_imu_to_prism_m, g.lever_arm_imu_to_poi_m)

    def _yaw_reset(self, source: int, body: bytes, now_s: float) -> bytes:
        yaw = p.YAW.decode(p.exact(body, p.YAW.size))
        self._writable(source, now_s)
        if abs(yaw) > YAW_LIMIT_RAD:
            raise Refused(Nack.OUT_OF_RANGE)
        if self.hooks.reset_yaw is None:
            raise Refused(Nack.NOT_READY)
        try:
            return p.YAW.encode(float(self.hooks.reset_yaw(yaw)))
        except Exception:
            raise Refused(Nack.NOT_READY) from None

    def _helmert_overrides(self, h: p.HelmertParams) -> Overrides:
        return {"helmert": {"scale": h.scale, "rotation_rad": list(h.rotation_rad),
                            "translation_m": list(h.translation_m), "convention": h.convention}}

    def _helmert_reply(self, view: Config) -> p.HelmertParams:
        h = view.helmert
        return p.HelmertParams(h.scale, h.rotation_rad, h.translation_m, h.convention)

    def _set_helmert(self, source: int, body: bytes, now_s: float) -> bytes:
        p.exact(body, p.HELMERT_BYTES)
        self._writable(source, now_s)
        try:
            h = p.unpack_helmert(body)
        except ValueError:
            raise Refused(Nack.OUT_OF_RANGE, p.PARAM_BY_NAME["helmert.convention"].pid) from None
        return p.pack_helmert(self._helmert_reply(self._change(self._helmert_overrides(h),
                                                                now_s)))

    def _upload_points(self, source: int, body: bytes, now_s: float) -> bytes:
        first, pairs = p.unpack_points(body)
        self._writable(source, now_s)
        if first != 0 and (first != len(self._points) or self._points_owner != source):
            raise Refused(Nack.BAD_SEQUENCE, len(self._points))
        if first + len(pairs) > p.MAX_POINTS:
            raise Refused(Nack.OUT_OF_RANGE, p.MAX_POINTS)
        if first == 0:
            self._points = []
        self._points += pairs
        self._points_owner = source
        return bytes([len(self._points)])

    def _fit(self, source: int, body: bytes, now_s: float) -> bytes:
        flags = p.unpack_fields("B", body)[0]
        self._writable(source, now_s)
        if self._points_owner != source:
            raise Refused(Nack.FIT_FAILED)
        src = np.array([s for s, _ in self._points], dtype=float).reshape(-1, 3)
        dst = np.array([d for _, d in self._points], dtype=float).reshape(-1, 3)
        try:
            fit = fit_helmert(src, dst, fix_scale=bool(flags & p.FIT_FIX_SCALE))
        except HelmertError:
            raise Refused(Nack.FIT_FAILED) from None
        convention = self._in_force.helmert.convention
        scale, a, t = fit.transform.parameters(convention)
        fitted = p.HelmertParams(float(scale), (float(a[0]), float(a[1]), float(a[2])),
                                 (float(t[0]), float(t[1]), float(t[2])), convention)
        if flags & p.FIT_DRY_RUN:
            try:
                with_overrides(self._in_force, self._helmert_overrides(fitted))
            except ConfigError as exc:
                raise Refused(Nack.OUT_OF_RANGE, _pid_of(exc)) from None
        else:
            fitted = self._helmert_reply(self._change(self._helmert_overrides(fitted), now_s))
        return p.pack_fit(p.FitReply(fitted, fit.rms_m,
                                     tuple(float(r) for r in fit.residual_norms_m)))

    # --- transaction, storage ------------------------------------------------------------------

    def _begin(self, source: int, body: bytes, now_s: float) -> bytes:
        number = p.unpack_fields("B", body)[0]
        self._writable(source, now_s)
        if self._txn is not None:
            raise Refused(Nack.BAD_SEQUENCE, self._txn.number)
        self._txn = _Transaction(source, number, now_s)
        return bytes([number])

    def _open_txn(self, source: int, number: int, now_s: float) -> _Transaction:
        self._writable(source, now_s)
        t = self._txn
        if t is None or t.number != number:
            raise Refused(Nack.BAD_SEQUENCE, p.NO_DETAIL if t is None else t.number)
        return t

    def _commit(self, source: int, body: bytes, now_s: float) -> bytes:
        number, expected = p.unpack_fields("BB", body)
        t = self._open_txn(source, number, now_s)
        if expected != t.count & 0xFF:
            raise Refused(Nack.BAD_SEQUENCE, t.count)
        self._txn = None  # a failed commit discards the transaction: nothing changes
        try:
            new = with_overrides(self._in_force, t.overrides)
        except ConfigError as exc:
            raise Refused(Nack.OUT_OF_RANGE, _pid_of(exc)) from None
        self._apply(new)
        self.counters[Counter.COMMITS] += 1
        return p.pack_fields("BBH", number, t.count & 0xFF, self.revision)

    def _abort(self, source: int, body: bytes, now_s: float) -> bytes:
        number = p.unpack_fields("B", body)[0]
        t = self._open_txn(source, number, now_s)
        self._txn = None
        return p.pack_fields("BB", number, t.count & 0xFF)

    def _save(self, source: int, body: bytes, now_s: float) -> bytes:
        p.exact(body, 0)
        self._writable(source, now_s)
        if self.hooks.save_config is None:
            raise Refused(Nack.NOT_READY)
        try:
            where = self.hooks.save_config(self._in_force)
        except Exception:
            self.counters[Counter.SAVE_FAILURES] += 1
            raise Refused(Nack.SAVE_FAILED) from None
        self._saved = self._in_force
        self.counters[Counter.SAVES] += 1
        path = os.fspath(where) if isinstance(where, str | os.PathLike) else None
        return p.pack_save_reply(self.revision, None if path is None else str(path))

    def _revert(self, source: int, body: bytes, now_s: float) -> bytes:
        p.exact(body, 0)
        self._writable(source, now_s)
        self._apply(self._saved)
        self._txn = None
        return p.pack_fields("H", self.revision)

    # --- unlock --------------------------------------------------------------------------------

    def _challenge(self, source: int, body: bytes, now_s: float) -> bytes:
        p.exact(body, 0)
        return self.security.challenge(source, now_s)

    def _respond(self, source: int, body: bytes, now_s: float) -> bytes:
        flags = None
        if len(body) == p.UNLOCK_RESPONSE_BYTES + 1:  # the optional flags byte (§6.6)
            body, flags = body[:-1], body[-1]
            if flags != REPLY_AUTH_FLAG:
                raise Refused(Nack.OUT_OF_RANGE, flags)
        body = p.exact(body, p.UNLOCK_RESPONSE_BYTES)
        valid_s = self.security.respond(source, body[:p.NONCE_BYTES],
                                        body[p.NONCE_BYTES:p.UNLOCK_RESPONSE_BYTES], now_s, flags)
        self._seal_with = self.security.reply_session(source, now_s)  # None without the flag
        if self._points_owner not in (None, source):
            self._points, self._points_owner = [], None
        return p.pack_fields("H", min(math.ceil(valid_s), 0xFFFF))

    def _lock(self, source: int, body: bytes, now_s: float) -> bytes:
        if self.security.holds_session(source, now_s):  # a spoofed LOCK must not end it
            body = self.security.verify_write(source, Command.LOCK, body, now_s)
            self._seal_with = self.security.reply_session(source, now_s)  # before it ends
        p.exact(body, 0)
        self.security.lock(source)
        if self._txn is not None and self._txn.owner == source:
            self._txn = None
        return b""
