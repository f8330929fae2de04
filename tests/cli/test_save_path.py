"""``prism-ecu config save`` as a user runs it: the ECU (``run --config``) and the tool in two
processes on the loopback bus; the tool prints the path the ECU wrote, the file keeps its
comments."""

from __future__ import annotations

import os
import subprocess

from procs import PRISM, bus, free_port, start_ecu, stop_ecu, wait_for_ecu

from prism_ecu.config.model import load_config

KEY_HEX = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"
CONFIG = """# field set-up of tractor 3
[geometry]
lever_arm_imu_to_prism_m = [0.0, 0.0, 0.0756]  # measured at the workshop
lever_arm_imu_to_poi_m = [0.0, 0.0, -0.992]

[geo]
mode = "enu"
origin = [48.4015, 11.7235, 490.0]  # the tractor scenario's

[security]
key_file = "prism.key"
"""


def test_config_save_prints_the_path_the_ecu_wrote(tmp_path):
    path = tmp_path / "site a" / "prism.toml"  # a space in the path on purpose
    path.parent.mkdir()
    path.write_text(CONFIG)
    (path.parent / "prism.key").write_text(KEY_HEX + "\n")
    port = free_port()
    ecu = start_ecu(port, "--config", str(path))
    try:
        assert wait_for_ecu(port).returncode == 0
        env = {**os.environ, "PRISM_ECU_KEY": KEY_HEX}

        def tool(*argv: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run([*PRISM, *argv, *bus(port), "--timeout", "3"], env=env,
                                  capture_output=True, text=True, timeout=60)

        got = tool("config", "set", "geometry.lever_arm_imu_to_poi_m", "0", "0", "-1.25")
        assert got.returncode == 0, got.stderr
        got = tool("config", "save")
        assert got.returncode == 0, got.stderr
        assert f"saved to {path}" in got.stdout  # the ECU's own (absolute) path
        assert load_config(path).geometry.lever_arm_imu_to_poi_m == (0.0, 0.0, -1.25)
        text = path.read_text()
        assert "# field set-up of tractor 3" in text and "# measured at the workshop" in text
        assert (path.parent / "prism.toml.bak").read_text() == CONFIG
        got = tool("config", "save", "--json")
        assert got.returncode == 0 and f'"path": "{path}"' in got.stdout
    finally:
        _, err = stop_ecu(ecu)
    assert "Traceback" not in err, err
