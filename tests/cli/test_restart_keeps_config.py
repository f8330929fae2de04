"""A configuration set and saved over the bus is the one in force after the ECU process is
restarted (``prism-ecu run --config``, then ``config set`` + ``config save``, stop, start again,
``config get``): two ECU processes and the tool on the loopback bus."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from procs import PRISM, TRACTOR_SITE_TOML, bus, free_port, start_ecu, stop_ecu, wait_for_ecu

KEY_HEX = "5e" * 32
CONFIG = TRACTOR_SITE_TOML + '\n[security]\nkey_file = "prism.key"\n'


def test_set_and_saved_configuration_is_in_force_after_a_restart(tmp_path):
    path = tmp_path / "prism.toml"
    path.write_text(CONFIG)
    (tmp_path / "prism.key").write_text(KEY_HEX + "\n")
    port = free_port()
    env = {**os.environ, "PRISM_ECU_KEY": KEY_HEX}

    def tool(*argv: str) -> tuple[int, dict]:
        got = subprocess.run([*PRISM, *argv, *bus(port), "--timeout", "3", "--json",
                              "--address", "128"], env=env, capture_output=True, text=True,
                             timeout=60)
        lines = [ln for ln in got.stdout.splitlines() if ln.startswith("{")]
        assert lines, f"no JSON from {argv}: {got.stdout}\n{got.stderr}"
        return got.returncode, json.loads(lines[-1])

    ecu = start_ecu(port, "--config", str(path))
    try:
        assert wait_for_ecu(port).returncode == 0
        code, doc = tool("config", "set", "geometry.lever_arm_imu_to_poi_m", "0.01", "-0.02",
                         "-1.25")
        assert code == 0 and doc["value"] == pytest.approx([0.01, -0.02, -1.25]), doc
        code, doc = tool("config", "save")
        assert code == 0, doc
    finally:
        _, err = stop_ecu(ecu)
    assert "Traceback" not in err, err
    ecu = start_ecu(port, "--config", str(path))
    try:
        assert wait_for_ecu(port).returncode == 0
        code, doc = tool("config", "get", "geometry.lever_arm_imu_to_poi_m")
        assert code == 0 and doc["value"] == pytest.approx([0.01, -0.02, -1.25]), doc
        code, doc = tool("status")
        assert code == 0 and "KEY_CONFIGURED" in doc["flags"], doc
    finally:
        _, err = stop_ecu(ecu)
    assert "Traceback" not in err, err
