"""The terminal tool's subcommands: ``scan``, ``monitor``, ``status``, ``identify``,
``config get|set|save|revert``, ``yaw reset``, ``helmert set|fit``.

Same python-can bus flags as ``run``. Targets by ``--address`` or ``--name`` (hex NAME); the
unlock key comes from ``--key-file`` or ``$PRISM_ECU_KEY`` (hex). ``--json`` prints one JSON
document; exit status (``prism_ecu.cli.errors``): 0 success, 1 NACK, 2 bad input, 3 no answer
(time-out, nothing answered a scan), 4 bus cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prism_ecu.cli.busargs import (
    add_bus_arguments,
    announce_bus,
    bus_hint,
    open_bus,
    resolve_bus_args,
)
from prism_ecu.cli.errors import EXIT_REFUSED, EXIT_TIMEOUT, EXIT_USAGE
from prism_ecu.cli.screen import LiveScreen
from prism_ecu.clock import MonotonicClock
from prism_ecu.config import protocol as p
from prism_ecu.config.protocol import Command
from prism_ecu.config.security import SecurityError, load_key_file, parse_key
from prism_ecu.isobus.name import IsoName
from prism_ecu.tool.client import BusNode, ConfigClient, Device, ToolError
from prism_ecu.tool.explain import NOT_AVAILABLE_U32, unknown_parameter

KEY_ENV = "PRISM_ECU_KEY"
EXIT_NACK = EXIT_REFUSED
GNSS_FUNCTIONS = (145, 23)  # NMEA 2000 Ownship Position (GNSS); ISO Vehicle Navigation


def _common(with_target: bool, with_key: bool) -> argparse.ArgumentParser:
    c = argparse.ArgumentParser(add_help=False)
    c.add_argument("--json", action="store_true", help="machine-readable output")
    c.add_argument("--timeout", type=float, default=1.5, help="reply time-out, s")
    if with_target:
        c.add_argument("--address", type=lambda s: int(s, 0), help="target source address")
        c.add_argument("--name", type=lambda s: int(s, 16), help="target NAME (hex)")
    if with_key:
        c.add_argument("--key-file", type=Path, help=f"hex key file (else ${KEY_ENV})")
    add_bus_arguments(c)
    return c


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register every tool subcommand."""
    plain, target, writer = _common(False, False), _common(True, False), _common(True, True)
    s = sub.add_parser("scan", parents=[plain], help="list every device on the bus")
    s.set_defaults(func=run, action="scan")
    m = sub.add_parser("monitor", parents=[plain], help="live view of every position source")
    m.add_argument("--duration", type=float, default=None, help="seconds (default: forever)")
    m.set_defaults(func=run, action="monitor")
    for name, helptext in (("status", "status and fault counters"),
                           ("identify", "make the ECU identify itself")):
        q = sub.add_parser(name, parents=[target], help=helptext)
        q.set_defaults(func=run, action=name)
    cfg = sub.add_parser("config", help="read or change the ECU configuration")
    csub = cfg.add_subparsers(dest="config_action", required=True, metavar="ACTION")
    g = csub.add_parser("get", parents=[target], help="whole configuration, or one PARAM")
    g.add_argument("param", nargs="?", help="section.key, e.g. geometry.lever_arm_imu_to_poi_m")
    st = csub.add_parser("set", parents=[writer], help="set PARAM to VALUE (several numbers "
                                                       "for a vector)")
    st.add_argument("param")
    st.add_argument("values", nargs="+")
    csub.add_parser("save", parents=[writer], help="save the configuration in force")
    csub.add_parser("revert", parents=[writer], help="back to the saved configuration")
    for c in csub.choices.values():
        c.set_defaults(func=run, action="config")
    yaw = sub.add_parser("yaw", help="yaw reset")
    ysub = yaw.add_subparsers(dest="yaw_action", required=True, metavar="ACTION")
    yr = ysub.add_parser("reset", parents=[writer], help="set yaw to 0 or --deg V")
    yr.add_argument("--deg", type=float, default=0.0)
    yr.set_defaults(func=run, action="yaw")
    hm = sub.add_parser("helmert", help="RTS → navigation-frame transform")
    hsub = hm.add_subparsers(dest="helmert_action", required=True, metavar="ACTION")
    hs = hsub.add_parser("set", parents=[writer], help="set the seven parameters")
    hs.add_argument("--scale", type=float, required=True)
    hs.add_argument("--rotation-rad", type=float, nargs=3, required=True, metavar=("RX", "RY",
                                                                                   "RZ"))
    hs.add_argument("--translation-m", type=float, nargs=3, required=True,
                    metavar=("TX", "TY", "TZ"))
    hs.add_argument("--convention", default="position_vector",
                    choices=("position_vector", "coordinate_frame"))
    hf = hsub.add_parser("fit", parents=[writer], help="fit from control points and upload")
    hf.add_argument("points", type=Path, help="CSV: x_rts,y_rts,z_rts,x_n,y_n,z_n (m)")
    hf.add_argument("--dry-run", action="store_true", help="fit and print, upload nothing")
    hf.add_argument("--yes", action="store_true", help="upload without asking")
    hf.add_argument("--fix-scale", action="store_true", help="scale fixed at 1")
    for c in hsub.choices.values():
        c.set_defaults(func=run, action="helmert")


def run(args: argparse.Namespace) -> int:
    """Open the bus, run the action, map failures to exit codes."""
    args.bus_where = resolve_bus_args(args)
    bus = open_bus(args)
    if args.action in ("scan", "monitor"):
        announce_bus(args.command, args.bus_where)
    args.screen = True  # the monitor draws on the terminal (tests pass their own ``out``)
    try:
        node = BusNode(bus, MonotonicClock())
        return execute(args, node, print, err=lambda text: print(text, file=sys.stderr))
    finally:
        bus.shutdown()


def execute(args: argparse.Namespace, node: BusNode, out: Callable[[str], None],
            err: Callable[[str], None] | None = None) -> int:
    """Run one tool action on ``node`` (injectable for tests); returns the exit status. An
    error is one line on ``err`` (default ``out``), or the JSON document on ``out``."""
    fail = out if args.json or err is None else err
    try:
        result = _dispatch(args, node, out)
    except ToolError as exc:
        _emit(args, fail, {"ok": False, "error": str(exc), "reason": exc.reason},
              f"{_prog(args)}: error: {exc}")
        return EXIT_TIMEOUT if exc.reason == "timeout" else EXIT_NACK
    except (ValueError, SecurityError, OSError) as exc:
        text = (f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.strerror
                else str(exc))
        _emit(args, fail, {"ok": False, "error": text, "reason": "usage"},
              f"{_prog(args)}: error: {text}")
        return EXIT_USAGE
    if result is not None:
        _emit(args, out, {"ok": True, **result[0]}, result[1])
    return 0


def _prog(args: argparse.Namespace) -> str:
    """``prism-ecu config set`` etc.: the command as the user typed it, for error lines."""
    sub = getattr(args, f"{args.action}_action", None) if args.action != "scan" else None
    return " ".join(["prism-ecu", args.command] + ([sub] if isinstance(sub, str) else []))


def _emit(args: argparse.Namespace, out: Callable[[str], None], doc: dict, text: str) -> None:
    out(json.dumps(doc, default=_jsonable) if args.json else text)


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple) or hasattr(v, "tolist"):  # tuples and numpy arrays
        return list(v)
    return str(v)


def _key(args: argparse.Namespace) -> bytes:
    if args.key_file is not None:
        return load_key_file(args.key_file)
    text = os.environ.get(KEY_ENV)
    if not text:
        raise ValueError(f"no key: give --key-file or set ${KEY_ENV}")
    return parse_key(text)


def _target(args: argparse.Namespace, node: BusNode) -> ConfigClient:
    """The ECU to talk to: by --address or --name as soon as its claim is heard, else the one
    GNSS device answering within --timeout (listened out in full: there may be several)."""
    def wanted(sa: int, name: IsoName) -> bool:
        return sa == args.address if args.address is not None else name.to_int() == args.name

    known = args.address is not None or args.name is not None
    devices = node.scan(listen_s=args.timeout, product_info=False,
                        stop_when=wanted if known else None)
    if args.address is not None:
        match = [d for d in devices if d.address == args.address]
    elif args.name is not None:
        match = [d for d in devices if d.name.to_int() == args.name]
    else:
        match = [d for d in devices if d.name.function in GNSS_FUNCTIONS]
        if len(match) > 1:
            raise ValueError("several GNSS devices: choose one with --address or --name: "
                             + ", ".join(f"0x{d.address:02X}" for d in match))
    if not match:
        which = (f"address 0x{args.address:02X}" if args.address is not None
                 else f"NAME {args.name:016X}" if args.name is not None else "a GNSS device")
        raise ToolError(f"{which} not found on {getattr(args, 'bus_where', 'the bus')} (no "
                        f"address claim within {args.timeout:g} s); try: {bus_hint(args)}")
    return ConfigClient(node, match[0].address, match[0].name, timeout_s=args.timeout,
                        notify=lambda text: print(f"{_prog(args)}: {text}", file=sys.stderr))


def _dispatch(args: argparse.Namespace, node: BusNode,
              out: Callable[[str], None]) -> tuple[dict, str] | None:
    action = args.action
    if action == "scan":
        devices = node.scan(listen_s=args.timeout)
        if not devices:
            raise ToolError(f"no device answered on {getattr(args, 'bus_where', 'the bus')} "
                            f"within {args.timeout:g} s; try: {bus_hint(args)}")
        return _scan(devices)
    if action == "monitor":
        return _monitor(args, node, out)
    if action == "config" and args.config_action == "set":
        param = p.PARAM_BY_NAME.get(args.param)
        if param is None:
            raise ValueError(unknown_parameter(args.param))
        _parse_values(param, args.values)  # a bad number is refused before any bus traffic
    client = _target(args, node)
    if action == "status":
        s = client.status()
        flags = [str(f.name) for f in p.StatusFlag if f in s.flags]
        counters = {_counter_name(k): None if v == NOT_AVAILABLE_U32 else v
                    for k, v in s.counters.items()}
        fix, sigma_m = _fix_and_sigma(s.counters)
        doc = {"address": client.target, "flags": flags, "owner": s.owner,
               "revision": s.revision, "staged": s.staged, "fix_type": fix,
               "poi_sigma_h_m": sigma_m, "counters": counters}
        text = "\n".join([f"ECU 0x{client.target:02X}  revision {s.revision}  flags "
                          + ",".join(flags), "  " + fix_line(s.counters)]
                         + [f"  {k:<28} {'n/a' if v is None else v}"
                            for k, v in counters.items()])
        return doc, text
    if action == "identify":
        client.call(Command.IDENTIFY, p.pack_fields("B", 10), args.timeout)
        return {"address": client.target}, f"ECU 0x{client.target:02X} identifying for 10 s"
    if action == "config" and args.config_action == "get":
        if args.param is None:
            text = client.read_all_toml()
            return {"config": text}, text.rstrip()
        value = client.read_param(args.param)
        return {"param": args.param, "value": value}, f"{args.param} = {_show(value)}"
    client.unlock(_key(args))
    if action == "config":
        if args.config_action == "set":
            param = p.PARAM_BY_NAME.get(args.param)
            if param is None:
                raise ValueError(unknown_parameter(args.param))
            now = client.set_param(args.param, _parse_values(param, args.values))
            return {"param": args.param, "value": now}, f"{args.param} = {_show(now)}"
        if args.config_action == "revert":
            client.call(Command.REVERT)
            return {"action": "revert"}, "reverted to the saved configuration"
        revision, path = p.unpack_save_reply(client.call(Command.SAVE).body)
        done = (f"saved to {path} (revision {revision}; the previous copy is kept as .bak)"
                if path is not None else
                f"saved (revision {revision}): the ECU did not say where; its file is the path "
                "its `prism-ecu run` printed at start (the previous copy is kept as .bak)")
        return {"action": "save", "revision": revision, "path": path}, done
    if action == "yaw":
        body = client.call(Command.YAW_RESET, p.YAW.encode(math.radians(args.deg))).body
        yaw = p.YAW.decode(body[:p.YAW.size])
        return {"yaw_rad": yaw}, f"yaw now {math.degrees(yaw):.4f}°"
    if args.helmert_action == "set":
        h = p.HelmertParams(args.scale, tuple(args.rotation_rad), tuple(args.translation_m),
                            args.convention)
        now = p.unpack_helmert(client.call(Command.SET_HELMERT, p.pack_helmert(h)).body)
        return {"helmert": now.__dict__}, _show_helmert(now)
    return _fit(args, client, out)


def _scan(devices: list[Device]) -> tuple[dict, str]:
    rows, docs = [], []
    for d in devices:
        n = d.name
        product = d.product.model_id if d.product else ""
        rows.append(f"0x{d.address:02X} ({d.address:3d})  NAME {n.to_int():016X}  "
                    f"IG {n.industry_group} class {n.device_class} function {n.function} "
                    f"mfr {n.manufacturer_code}"
                    f" id {n.identity_number}  {product}")
        docs.append({"address": d.address, "name": f"{n.to_int():016X}",
                     "industry_group": n.industry_group, "device_class": n.device_class,
                     "function": n.function, "manufacturer_code": n.manufacturer_code,
                     "identity_number": n.identity_number,
                     "product": d.product.__dict__ if d.product else None})
    return {"devices": docs}, "\n".join(rows) if rows else "no device answered"


def _monitor(args: argparse.Namespace, node: BusNode,
             out: Callable[[str], None]) -> tuple[dict, str]:
    from prism_ecu.tool.monitor import BusMonitor

    mon = BusMonitor()
    node.add_frame_listener(mon.feed)
    t_start = node.clock.now_s()
    t_end = math.inf if args.duration is None else t_start + args.duration
    where = getattr(args, "bus_where", "the bus")
    screen = LiveScreen() if getattr(args, "screen", False) and not args.json else None
    try:
        while node.clock.now_s() < t_end:
            node.pump(min(1.0, t_end - node.clock.now_s()))
            now = node.clock.now_s()
            lines = [f"prism-ecu monitor on {where}   {now - t_start:6.1f} s   "
                     f"{mon.frames} frames   (Ctrl-C: stop)", *mon.render(now)]
            if args.json:
                out(json.dumps({sa: {str(k): v for k, v in view.values.items()}
                                for sa, view in mon.sources.items()}, default=_jsonable))
            elif screen is not None:
                screen.show(lines)
            else:
                out("\n".join(lines) + "\n")
    except KeyboardInterrupt:
        pass  # the normal way to stop a live view: the summary follows
    finally:
        if screen is not None:
            screen.close()
    seconds = node.clock.now_s() - t_start
    sources = ", ".join(f"0x{sa:02X}" for sa in sorted(mon.sources)) or "none"
    return ({"frames": mon.frames, "seconds": seconds, "sources": sorted(mon.sources)},
            f"monitor: {mon.frames} frames in {seconds:.1f} s from sources {sources}")


def _fit(args: argparse.Namespace, client: ConfigClient,
         out: Callable[[str], None]) -> tuple[dict, str] | None:
    import numpy as np  # only here: the tool's other commands start without numpy

    from prism_ecu.fusion.helmert import fit_helmert
    from prism_ecu.io.csv_files import read_columns

    cols = read_columns(args.points, ("x_rts", "y_rts", "z_rts", "x_n", "y_n", "z_n"))
    src = np.column_stack([cols["x_rts"], cols["y_rts"], cols["z_rts"]])
    dst = np.column_stack([cols["x_n"], cols["y_n"], cols["z_n"]])
    local = fit_helmert(src, dst, fix_scale=args.fix_scale)
    scale, rot, trans = local.transform.parameters()
    lines = [f"local fit of {len(src)} points: scale {scale:.9f}  rotation_rad "
             f"{rot.tolist()}  translation_m {trans.tolist()}  RMS {local.rms_m * 1000:.2f} mm"]
    lines += [f"  point {i}: residual {r * 1000:.2f} mm"
              for i, r in enumerate(local.residual_norms_m)]
    out("\n".join(lines)) if not args.json else None
    if args.dry_run:
        return ({"scale": scale, "rotation_rad": rot, "translation_m": trans,
                 "rms_m": local.rms_m, "residuals_m": local.residual_norms_m},
                "dry run: nothing uploaded")
    if not args.yes:
        sys.stdout.write("upload to the ECU and apply? [y/N] ")
        sys.stdout.flush()
        if sys.stdin.readline().strip().lower() not in ("y", "yes"):
            return {"uploaded": False}, "not uploaded"
    pairs = [((float(a[0]), float(a[1]), float(a[2])), (float(b[0]), float(b[1]), float(b[2])))
             for a, b in zip(src, dst, strict=True)]
    fit = client.upload_and_fit(pairs, args.fix_scale, dry_run=False)
    return ({"uploaded": True, "helmert": fit.helmert.__dict__, "rms_m": fit.rms_m,
             "residuals_m": fit.residuals_m},
            f"ECU fitted and applied: {_show_helmert(fit.helmert)}  RMS {fit.rms_m * 1000:.2f} mm")


def _parse_values(param: p.Param, values: list[str]) -> Any:
    codec = param.codec
    if isinstance(codec, p.Numbers):
        n = len(codec.per_unit)
        if len(values) != n:
            raise ValueError(f"{param.name} takes {n} value(s), got {len(values)}")
        nums = [_number(param.name, v, codec.integer) for v in values]
        return nums[0] if n == 1 else tuple(nums)
    if len(values) != 1:
        raise ValueError(f"{param.name} takes one value")
    if isinstance(codec, p.Flag):
        if values[0] not in ("true", "false"):
            raise ValueError(f"{param.name}: {values[0]!r} is not true or false")
        return values[0] == "true"
    return values[0]


def _number(name: str, text: str, integer: bool) -> float:
    """A value as typed (``-5.0957e-05``, ``1e3``, ``12``); ValueError saying what is wrong."""
    try:
        x = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{name}: {text!r} is not {kind}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: {text!r} is not a finite number")
    return x


def _show(v: Any) -> str:
    return " ".join(f"{x:.10g}" for x in v) if isinstance(v, tuple) else str(v)


def _show_helmert(h: p.HelmertParams) -> str:
    return (f"scale {h.scale:.12f} rotation_rad {_show(h.rotation_rad)} translation_m "
            f"{_show(h.translation_m)} ({h.convention})")


def _fix_and_sigma(counters: dict[int, int]) -> tuple[str | None, float | None]:
    """Fix type name and POI σ_h (m) from the status gauges; None where the ECU sent none."""
    code = counters.get(p.Counter.FIX_TYPE)
    fix = None if code is None else p.FIX_TYPE_NAMES.get(code, f"fix type {code}")
    return fix, p.sigma_h_m(counters.get(p.Counter.POI_SIGMA_H))


def fix_line(counters: dict[int, int]) -> str:
    """``fix RTK fixed  σ_h 12.3 mm (POI, 1-σ)  RTS age 80 ms``: a GNSS console's first line."""
    fix, sigma_m = _fix_and_sigma(counters)
    if fix is None:  # an ECU without the FIX_TYPE gauge: FIX_VALID says valid or not
        valid = counters.get(p.Counter.FIX_VALID)
        fix = "n/a" if valid is None else "valid" if valid else "NO FIX"
    sigma = "n/a" if sigma_m is None else f"{sigma_m * 1000:.1f} mm"
    age = counters.get(p.Counter.RTS_AGE_MS)
    age_text = "n/a" if age is None or age == NOT_AVAILABLE_U32 else f"{age} ms"
    return f"fix {fix}  σ_h {sigma} (POI, horizontal 1-σ)  RTS age {age_text}"


def _counter_name(k: int) -> str:
    try:
        return p.Counter(k).name.lower()
    except ValueError:
        return f"counter_{k:#04x}"
