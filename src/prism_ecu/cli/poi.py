"""``--poi NAME[=X,Y,Z]`` for ``run --sim`` and ``demo``, and the further receivers' lines in
their live views (docs/multi_poi.md)."""

from __future__ import annotations

import argparse
import re
from typing import Any

from prism_ecu.config.model import Config, config_to_dict, parse_config


def add_argument(p: argparse.ArgumentParser) -> None:
    """The repeatable flag: each one a ``[[poi]]`` entry, in order (the first is the ECU's)."""
    p.add_argument("--poi", dest="pois", action="append", default=[],
                   metavar="NAME[=X,Y,Z]",
                   help="broadcast this point of interest as its own receiver: IMU → POI lever "
                        "arm in m, body frame (docs/frames.md); repeatable, the first is the "
                        "ECU's own NAME and address; without =X,Y,Z the configuration's "
                        "geometry.lever_arm_imu_to_poi_m, e.g. --poi 'rear axle' "
                        "--poi 'front hitch=2.4,0,-2.6'")


def parse_poi(text: str, default_lever_m: tuple[float, float, float]) -> dict[str, Any]:
    """One ``--poi`` value as a ``[[poi]]`` table (ValueError, one line, if malformed)."""
    name, sep, arm = text.partition("=")
    if not name.strip():
        raise ValueError(f"--poi {text!r}: expected NAME or NAME=X,Y,Z")
    if not sep:
        return {"name": name.strip(), "lever_arm_imu_to_poi_m": list(default_lever_m)}
    parts = [s for s in re.split(r"[,\s]+", arm.strip()) if s]
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) != 3:
        raise ValueError(f"--poi {text!r}: the lever arm must be three numbers X,Y,Z (m)")
    return {"name": name.strip(), "lever_arm_imu_to_poi_m": values}


def with_pois(config: Config, pois: list[str]) -> Config:
    """``config`` with ``[[poi]]`` from the ``--poi`` values (unchanged without any); the whole
    configuration validated again (duplicate names, too many, lever arm range)."""
    if not pois:
        return config
    entries = [parse_poi(t, config.geometry.lever_arm_imu_to_poi_m) for t in pois]
    data = config_to_dict(config)
    data["geometry"] = {k: v for k, v in data["geometry"].items()
                        if k != "lever_arm_imu_to_poi_m"}
    data["poi"] = entries
    return parse_config(data)


def receiver_lines(runtime: Any) -> list[str]:
    """One line per further receiver: its POI, address and claim state, fix and POI."""
    group = getattr(runtime, "receivers", None)
    if group is None:
        return []
    out = [f"POI {group.names[0]!r}: the ECU's receiver above (SA {runtime.stack.address})"]
    for name, r in zip(group.names[1:], group.receivers[1:], strict=True):
        st = r.status()
        fix = "NO FIX   " if not st.fresh else "RTK-fixed" if st.converged else "RTK-float"
        where = ("" if st.poi_n_m is None
                 else "  POI N {:.3f} {:.3f} {:.3f} m".format(*st.poi_n_m))
        sigma = "" if st.poi_sigma_h_m is None else f"  σ_h {st.poi_sigma_h_m * 1000:.1f} mm"
        out.append(f"POI {name!r}: SA {st.address:3d} {st.claim_state:<16} {fix}{sigma}{where}")
    return out


def label_sources(lines: list[str], runtime: Any) -> list[str]:
    """The bus monitor's ``source N (0xNN)`` headers with the POI of our receiver there."""
    group = getattr(runtime, "receivers", None)
    if group is None:
        return lines
    names = {r.stack.address: n for n, r in zip(group.names, group.receivers, strict=True)}
    out = []
    for line in lines:
        m = re.match(r"source (\d+) \(0x[0-9A-F]{2}\)$", line)
        if m and int(m.group(1)) in names:
            line += f"  POI {names[int(m.group(1))]!r}"
        out.append(line)
    return out
