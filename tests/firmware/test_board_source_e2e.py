"""``prism-ecu run --prism socket://…`` with ``[attitude] source = "board"`` against the board
firmware on Linux (firmware/ports/host ``prism_board_host``): the board runs its own ESKF, the
host only broadcasts the board's POI.

The recording gives the board *no* geometry (its built-in defaults: zero lever arms, identity
Helmert, no RTS latency), so the board's POI is right only if the host's SET_FUSION /
SET_LEVER_ARMS / SET_HELMERT (the simulator's 0.0756 m / −0.992 m lever arms, 30 ms latency)
reached it and were applied. The pole tip (the POI) stands still, so every broadcast RTK-fixed
129029 is compared with that one truth point and with the host's own fusion of the same
recording (the offline path, ``source = "host"``, measured epochs).
"""

from __future__ import annotations

import re
import subprocess

import can
import numpy as np
import pytest
from test_host_port import BINARY, start, write_recording

from prism_ecu.cli.demo import metres_between
from prism_ecu.cli.main import main
from prism_ecu.config.model import parse_config
from prism_ecu.drivers.can_port import from_message
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import J1939Id
from prism_ecu.nmea2000.geodesy import GeoReference
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029
from prism_ecu.offline.process import process_streams
from prism_ecu.sim import simulate, truth_at

ROOT = BINARY.parents[3]
# 38 s of data: the board ESKF calibrates (10 s), finds its heading once the pole tilts, then
# ≈ 10 s of FIXED output; the whole test stays under a minute of wall time
SCENARIO = {"motion": "axes", "max_tilt_rate_deg_s": 15.0, "duration_s": 38.0}
SEED = 1
TRUTH_TOLERANCE_MM = 10.0  # every broadcast fix vs the true tip, 3D (board median ≈ 1 mm)
HOST_TOLERANCE_MM = 2.0  # board broadcast vs the host's own fusion: mean positions, 3D


@pytest.fixture(scope="module")
def binary():  # type: ignore[no-untyped-def]
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "host-port"], check=True)
    return BINARY


def board_defaults_recording(sim, path):  # type: ignore[no-untyped-def]
    """The recording without lever arms, Helmert or latency: the board starts on defaults."""
    write_recording(sim, path)
    rows = [r for r in path.read_text().splitlines()
            if not r.startswith(("lever ", "helmert ", "latency "))]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.slow  # ≈ 45 s of real time (the board is paced to the wall clock)
def test_run_with_the_board_source_broadcasts_the_board_poi(binary, tmp_path, capsys):  # type: ignore[no-untyped-def]
    sim = simulate("pole", SEED, **SCENARIO)
    cfg = dict(sim.config)
    cfg["attitude"] = {**cfg["attitude"], "source": "board"}
    cfg["rts"] = {**cfg["rts"], "latency_jitter_s": 0.0}  # a host-only ESKF option
    cfg["output"] = {**cfg.get("output", {}), "rate_129029_hz": 5.0}
    (tmp_path / "prism.toml").write_text(dump_toml(cfg))
    config = parse_config(cfg)
    rec = board_defaults_recording(sim, tmp_path / "rec.txt")
    proc, url = start(binary, rec, "--fusion", "eskf")
    peer = can.Bus(interface="virtual", channel="board-src-e2e")
    try:
        code = main(["run", "--config", str(tmp_path / "prism.toml"), "--prism", url,
                     "--duration", str(SCENARIO["duration_s"] + 2.0), "--quiet",
                     "-i", "virtual", "-c", "board-src-e2e"])
        out, _ = proc.communicate(timeout=30)
        frames = []
        while (m := peer.recv(0)) is not None:
            frames.append(from_message(m, m.timestamp))
    finally:
        peer.shutdown()
        if proc.poll() is None:
            proc.kill()
    assert code == 0, capsys.readouterr().err
    rx = FastPacketReceiver({129029})
    fixes = []
    for f in frames:
        if f is None or J1939Id.from_can_id(f.can_id).pgn != 129029:
            continue
        got = rx.on_frame(f, 0.0)
        if got is not None:
            d = decode_129029(got.payload)
            if d.method == GnssMethod.RTK_FIXED:
                fixes.append((d.latitude_deg, d.longitude_deg, d.altitude_m))
    board = re.search(r"rts_fused (\d+), poi_sent (\d+)", out)
    assert board and int(board.group(2)) > 0, out
    assert len(fixes) >= 20, f"{len(fixes)} RTK-fixed 129029 from the board's POI; {out}"
    geo = GeoReference(mode=config.geo.mode, origin=config.geo.origin)
    tip = truth_at(sim.trajectory, [0.0], sim.lever_arm_imu_to_prism_m,
                   sim.lever_arm_imu_to_poi_m).p_poi_n_m[0]  # the pole tip stands still
    from prism_ecu.nmea2000.geodesy import Geodesy
    g = Geodesy(geo)
    lat_t, lon_t, h_t = g.to_geodetic(*map(float, tip))

    def enu_mm(lat, lon, h):  # type: ignore[no-untyped-def]
        dn, de = metres_between(lat_t, lon_t, lat, lon)
        return 1000.0 * np.array([de, dn, h - h_t])

    err = np.array([enu_mm(*f) for f in fixes])
    err3 = np.linalg.norm(err, axis=1)
    # the host's own fusion of the same recording (source = "host"), its valid epochs
    host_cfg = parse_config({**cfg, "attitude": {**cfg["attitude"], "source": "host"}})
    cols = process_streams(host_cfg, sim.imu, sim.rts)
    ok = cols["valid"] > 0
    host_err = 1000.0 * (np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])[ok]
                         - tip)
    delta = np.linalg.norm(err.mean(axis=0) - host_err[len(host_err) // 2:].mean(axis=0))
    print(f"\nboard source e2e: {len(fixes)} RTK-fixed 129029 of the board's POI; 3D error vs "
          f"the true tip median {np.median(err3):.2f} mm, max {err3.max():.2f} mm; host path "
          f"(offline, settled half) median {np.median(np.linalg.norm(host_err, axis=1)):.2f} "
          f"mm; |mean board − mean host| {delta:.2f} mm")
    assert err3.max() <= TRUTH_TOLERANCE_MM
    assert delta <= HOST_TOLERANCE_MM
