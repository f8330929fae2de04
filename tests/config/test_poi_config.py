"""[[poi]] entries: parsed as a whole, one clear error naming the entry, saved and read back."""

import tomllib

import pytest

from prism_ecu.config.model import (
    MAX_POIS,
    ConfigError,
    config_to_dict,
    parse_config,
    poi_addresses,
    with_overrides,
)
from prism_ecu.config.protocol import HIDDEN_SECTIONS
from prism_ecu.config.store import ConfigStore, config_toml

BASE = {"geometry": {"lever_arm_imu_to_prism_m": [0, 0, 1.5]}}
REAR = {"name": "rear axle", "lever_arm_imu_to_poi_m": [0, 0, -2.9]}
HITCH = {"name": "front hitch", "lever_arm_imu_to_poi_m": [2.5, 0, -2.0]}


def cfg(*pois, **sections):
    return parse_config({**BASE, **sections, "poi": list(pois)})


def test_two_pois_parse_and_the_first_is_the_geometry_poi():
    c = cfg(REAR, HITCH)
    assert [p.name for p in c.poi] == ["rear axle", "front hitch"]
    assert c.geometry.lever_arm_imu_to_poi_m == (0.0, 0.0, -2.9)
    assert c.poi[1].lever_arm_imu_to_poi_m == (2.5, 0.0, -2.0)
    assert poi_addresses(c.poi, c.ecu) == [128, 129]


def test_no_poi_is_todays_config():
    c = parse_config({"geometry": {"lever_arm_imu_to_prism_m": [0, 0, 1],
                                   "lever_arm_imu_to_poi_m": [0, 0, -1]}})
    assert c.poi == () and "poi" not in config_to_dict(c)


@pytest.mark.parametrize(("pois", "extra", "match"), [
    ([REAR, {**HITCH, "name": "rear axle"}], {}, r"poi\[1\]\.name: 'rear axle' is already"),
    ([REAR, {**HITCH, "lever_arm_imu_to_poi_m": [0, 0, -25]}], {},
     r"poi\[1\]\.lever_arm_imu_to_poi_m: .*exceeds"),
    ([REAR, {"name": "x"}], {}, r"poi\[1\]\.lever_arm_imu_to_poi_m"),
    ([REAR, {**HITCH, "lever": 1}], {}, r"poi\[1\]: unknown key"),
    ([REAR, {**HITCH, "name": ""}], {}, r"poi\[1\]\.name"),
    ([REAR, {**HITCH, "preferred_address": 128}], {}, r"poi\[1\]\.preferred_address: 128 is also"),
    ([REAR, {**HITCH, "preferred_address": 300}], {}, r"poi\[1\]\.preferred_address"),
    ([{**REAR, "preferred_address": 140}, HITCH], {}, r"poi\[0\]\.preferred_address"),
    ([REAR, HITCH], {"ecu": {"function_instance": 31}}, r"function instances 31\.\.32"),
    ([REAR, {**HITCH, "nmea0183_talker": "gp"}], {}, r"poi\[1\]\.nmea0183_talker"),
    ([REAR, HITCH], {"attitude": {"source": "board"}}, "need the ECU's own fusion"),
    ([{**REAR, "name": f"p{i}"} for i in range(MAX_POIS + 1)], {}, "at most 8"),
])
def test_bad_entries_get_one_error_naming_them(pois, extra, match):
    with pytest.raises(ConfigError, match=match):
        cfg(*pois, **extra)


def test_poi_must_be_an_array_of_tables():
    with pytest.raises(ConfigError, match=r"\[\[poi\]\]: expected an array of tables"):
        parse_config({**BASE, "poi": {"name": "x"}})


def test_a_geometry_poi_contradicting_the_first_entry_is_refused():
    data = {"geometry": {"lever_arm_imu_to_prism_m": [0, 0, 1.5],
                         "lever_arm_imu_to_poi_m": [0, 0, -1.0]}, "poi": [REAR, HITCH]}
    with pytest.raises(ConfigError, match="contradicts poi") as e:
        parse_config(data)
    assert e.value.key == "geometry.lever_arm_imu_to_poi_m"
    data["geometry"]["lever_arm_imu_to_poi_m"] = [0, 0, -2.9]  # the same value is fine
    assert parse_config(data) == cfg(REAR, HITCH)


def test_a_new_geometry_poi_moves_the_first_entry_only():
    c = with_overrides(cfg(REAR, HITCH), {"geometry": {"lever_arm_imu_to_poi_m": [0, 0, -3]}})
    assert c.poi[0].lever_arm_imu_to_poi_m == (0.0, 0.0, -3.0)
    assert c.poi[1].lever_arm_imu_to_poi_m == (2.5, 0.0, -2.0)
    assert c.geometry.lever_arm_imu_to_poi_m == (0.0, 0.0, -3.0)


def test_pois_round_trip_through_the_canonical_text_and_the_store(tmp_path):
    c = cfg(REAR, {**HITCH, "preferred_address": 140, "nmea0183_destination": "udp://x:1"})
    assert parse_config(tomllib.loads(config_toml(c))) == c
    assert "poi" not in tomllib.loads(config_toml(c, HIDDEN_SECTIONS))  # not on the bus
    store = ConfigStore(tmp_path / "p.toml")
    store.save(c)
    assert store.load().config == c
    # a hand-kept file keeps its comments; the [[poi]] entries are rewritten whole
    (tmp_path / "h.toml").write_text(
        '# mine\n[geometry]\nlever_arm_imu_to_prism_m = [0, 0, 1.5]  # measured\n\n'
        '[[poi]]\nname = "rear axle"\nlever_arm_imu_to_poi_m = [0, 0, -2.9]\n')
    s2 = ConfigStore(tmp_path / "h.toml")
    c2 = with_overrides(s2.load().config, {"output": {"rate_129025_hz": 5.0}})
    s2.save(c2)
    text = (tmp_path / "h.toml").read_text()
    assert "# measured" in text and "[[poi]]" in text
    assert s2.load().config == c2
