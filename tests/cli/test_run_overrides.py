"""``prism-ecu run --set security.*``: an override reaches the write-security policy exactly as
the configuration file's line would (the key is read from the overridden key_file)."""

from __future__ import annotations

from procs import TRACTOR_SITE_TOML, bus, free_port, prism

from prism_ecu.cli.errors import EXIT_USAGE
from prism_ecu.cli.run import load_with_store, sim_config

KEY_A = "00112233445566778899aabbccddeeff"
KEY_B = "ffeeddccbbaa99887766554433221100ffeeddccbbaa9988"
CONFIG = TRACTOR_SITE_TOML


def site(tmp_path, with_key_line: bool):
    """A configuration folder with two key files; the file names key A or no key at all."""
    (tmp_path / "a.key").write_text(KEY_A + "\n")
    (tmp_path / "b.key").write_text(KEY_B + "\n")
    path = tmp_path / "prism.toml"
    path.write_text(CONFIG + ('\n[security]\nkey_file = "a.key"\n' if with_key_line else ""))
    return path


def test_set_key_file_loads_that_key_relative_to_the_configuration(tmp_path, monkeypatch):
    path = site(tmp_path, with_key_line=False)
    monkeypatch.chdir(tmp_path.parent)  # relative to the configuration's folder, not the cwd
    config, kwargs = load_with_store(path, overrides=["security.key_file=b.key"])
    assert config.security.key_file == "b.key"
    assert kwargs["security"].key == bytes.fromhex(KEY_B)


def test_set_key_file_replaces_the_files_key(tmp_path):
    path = site(tmp_path, with_key_line=True)
    assert load_with_store(path)[1]["security"].key == bytes.fromhex(KEY_A)
    _, kwargs = load_with_store(path, overrides=['security.key_file="b.key"',
                                                 "security.unlock_timeout_s=30"])
    assert kwargs["security"].key == bytes.fromhex(KEY_B)
    assert kwargs["security"].unlock_timeout_s == 30


def test_set_key_file_without_a_configuration_file(tmp_path):
    site(tmp_path, with_key_line=False)
    data = {"geometry": {"lever_arm_imu_to_prism_m": [0.0, 0.0, 0.0756],
                         "lever_arm_imu_to_poi_m": [0.0, 0.0, -0.992]}}
    assert sim_config(data)[1] == {}
    _, kwargs = sim_config(data, [f"security.key_file={tmp_path / 'b.key'}"])
    assert kwargs["security"].key == bytes.fromhex(KEY_B)


def test_run_uses_the_overridden_key(tmp_path):
    path = site(tmp_path, with_key_line=False)
    plain = prism("run", "--sim", "pole", "--config", str(path), "--fast", "--duration", "1",
                  "--quiet", *bus(free_port()))
    assert plain.returncode == 0, plain.stderr
    assert "no [security] key_file" in plain.stderr
    got = prism("run", "--sim", "pole", "--config", str(path), "--set", "security.key_file=b.key",
                "--fast", "--duration", "1", "--quiet", *bus(free_port()))
    assert got.returncode == 0, got.stderr
    assert "no [security] key_file" not in got.stderr


def test_run_refuses_an_override_naming_a_missing_key_file(tmp_path):
    path = site(tmp_path, with_key_line=False)
    got = prism("run", "--sim", "pole", "--config", str(path), "--set",
                "security.key_file=nope.key", "--fast", "--duration", "1", *bus(free_port()))
    assert got.returncode == EXIT_USAGE, got.stderr
    lines = [line for line in got.stderr.strip().splitlines()
             if not line.startswith("prism-ecu run: configuration ")]
    assert len(lines) == 1 and "Traceback" not in got.stderr, got.stderr
    assert lines[0].startswith("prism-ecu run: error:") and "nope.key" in lines[0]
