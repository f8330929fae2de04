"""``[[poi]]`` and ``--poi`` as a user runs them: a bad entry is one line (exit 2); a run with
two POIs sends both receivers' PGNs (two source addresses), the further one's NMEA 0183
stream reads with pynmea2, and the per-second view names both."""

from __future__ import annotations

import socket

import pynmea2
import pytest
from procs import bus, drain, free_port, prism

from prism_ecu.cli.errors import EXIT_USAGE
from prism_ecu.config.model import parse_config
from prism_ecu.config.store import config_toml
from prism_ecu.sim import simulate


@pytest.mark.parametrize(("pois", "says"), [
    (["a", "a"], "poi[1].name: 'a' is already"),
    (["a", "b=1,2"], "three numbers"),
    (["a", "b=0,0,-40"], "exceeds 20.0 m")])
def test_a_bad_poi_is_one_line_and_exit_2(pois, says):
    flags = [f for p in pois for f in ("--poi", p)]
    got = prism("demo", "--fast", "--duration", "1", *flags, *bus(free_port()))
    assert got.returncode == EXIT_USAGE, got.stderr
    lines = [ln for ln in got.stderr.strip().splitlines() if "error" in ln]
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in got.stderr


def test_two_pois_from_the_config_file_two_receivers_and_a_stream(tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.0)
    data = dict(simulate("tractor", seed=0).config)
    rear = data["geometry"].pop("lever_arm_imu_to_poi_m")
    data["poi"] = [{"name": "rear axle", "lever_arm_imu_to_poi_m": rear},
                   {"name": "front hitch", "lever_arm_imu_to_poi_m": [2.4, 0.0, -2.6],
                    "nmea0183_destination": f"udp://127.0.0.1:{rx.getsockname()[1]}",
                    "nmea0183_talker": "GN"}]
    cfg = tmp_path / "prism.toml"
    cfg.write_text(config_toml(parse_config(data)))
    log = tmp_path / "bus.log"
    try:
        got = prism("run", "--sim", "tractor", "--fast", "--duration", "25", "--config",
                    str(cfg), "--bus-log", str(log), *bus(free_port()), timeout=240)
        assert got.returncode == 0, got.stderr
        datagrams = drain(rx)
    finally:
        rx.close()
    assert "NMEA 0183 (GN) of POI 'front hitch' to udp://127.0.0.1:" in got.stderr
    assert "POI 'front hitch': SA 129 CLAIMED" in got.stdout
    ids = [ln.split()[2].split("#")[0] for ln in log.read_text().splitlines()]
    for sa in ("80", "81"):  # 129029 (0x1F805) and 129025 (0x1F801) from both receivers
        assert f"0DF805{sa}" in ids and f"09F801{sa}" in ids
    msgs = [pynmea2.parse(d.decode().strip(), check=True) for d in datagrams]
    ggas = [m for m in msgs if m.sentence_type == "GGA"]
    assert len(ggas) >= 200 and all(m.talker == "GN" for m in msgs)
    assert any(m.gps_qual == 4 for m in ggas)
