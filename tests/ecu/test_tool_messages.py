"""What the field engineer reads when something is refused: one line with the key, the allowed
range and unit, the lock, the wait; numbers as ``config get`` prints them are accepted back."""

import pytest

from prism_ecu.cli.main import build_parser
from prism_ecu.cli.tool import EXIT_NACK, EXIT_USAGE, execute


@pytest.fixture
def node(bench):
    """The tool node of the shared ECU bench (tests/ecu/conftest.py), with its harness."""
    h, n, _ = bench
    n.harness = h
    return n


def tool(node, *argv):
    args = build_parser(full=True).parse_args(list(argv))
    lines = []
    return execute(args, node, lines.append), "\n".join(lines)


def test_out_of_range_names_key_range_and_unit(node):
    code, out = tool(node, "config", "set", "output.rate_129025_hz", "1000")
    assert code == EXIT_NACK
    assert "output.rate_129025_hz" in out and "out of range" in out and "Hz" in out, out
    assert "detail" not in out and len(out.splitlines()) == 1


def test_exponent_and_negative_numbers_from_config_get_are_accepted(node):
    code, out = tool(node, "config", "set", "geometry.lever_arm_imu_to_poi_m",
                     "-5.0957e-05", "1e-3", "-2.9")
    assert code == 0, out
    lever = node.harness.rt.config.geometry.lever_arm_imu_to_poi_m
    assert lever == pytest.approx((-5.0957e-05, 1e-3, -2.9), abs=1e-4)
    code, out = tool(node, "helmert", "set", "--scale", "1.000002", "--rotation-rad",
                     "-5.0957e-05", "0", "1.2", "--translation-m", "-1e2", "5", "0")
    assert code == 0, out
    assert node.harness.rt.config.helmert.rotation_rad[0] == pytest.approx(-5.0957e-05)


def test_bad_number_and_unknown_key_are_one_line_usage_errors(node):
    code, out = tool(node, "config", "set", "output.rate_129025_hz", "fast")
    assert code == EXIT_USAGE and "'fast' is not a number" in out
    code, out = tool(node, "config", "get", "geometry.lever_arm")
    assert code == EXIT_USAGE and "unknown parameter 'geometry.lever_arm'" in out
    assert "geometry.lever_arm_imu_to_poi_m" in out  # the nearest names


def test_wrong_key_says_to_check_the_key(node, monkeypatch):
    monkeypatch.setenv("PRISM_ECU_KEY", "ff" * 32)
    code, out = tool(node, "config", "set", "output.rate_129025_hz", "5")
    assert code == EXIT_NACK and "wrong key" in out and "PRISM_ECU_KEY" in out, out
    code, out = tool(node, "config", "set", "output.rate_129025_hz", "5")  # no back-off wait
    assert code == EXIT_NACK and "wrong key" in out and "retry in" not in out, out


def test_status_shows_missing_ages_as_not_available(node):
    code, out = tool(node, "status")
    assert code == 0 and "4294967295" not in out
