"""[attitude] vehicle mount keys: parsed, validated, refused out of range or where they would be
ignored, carried into the ESKF's options and over the configuration protocol."""

import math

import pytest

from prism_ecu import assembly
from prism_ecu.config import protocol as p
from prism_ecu.config.model import ConfigError, config_to_dict, parse_config, with_overrides
from prism_ecu.fusion.eskf.options import EskfOptions

GEOMETRY = {"lever_arm_imu_to_prism_m": [-0.1, 0.0, 0.08],
            "lever_arm_imu_to_poi_m": [-0.7, 0.0, -2.9]}
VEHICLE = {"estimator": "eskf", "backend": "python", "mode": "vehicle"}


def config(**attitude):
    return parse_config({"geometry": GEOMETRY, "attitude": {**VEHICLE, **attitude}})


def test_defaults_leave_the_estimator_as_before():
    o, d = assembly.eskf_options(config()), EskfOptions()
    assert o.vehicle_mount_states is False
    assert o.validity == d.validity
    # the config keeps the priors on the bus's 1e-9 rad steps
    assert o.initial.mount_rad == pytest.approx(d.initial.mount_rad, abs=1e-9)
    assert o.initial.vehicle_mount_roll_rad == pytest.approx(d.initial.vehicle_mount_roll_rad,
                                                             abs=1e-9)


def test_the_keys_reach_the_eskf_options_and_the_filter_layout():
    c = config(vehicle_mount_states=True, vehicle_mount_sigma_rad=math.radians(0.5),
               vehicle_mount_roll_sigma_rad=math.radians(0.02), validity_poi_sigma_m=0.006)
    o = assembly.eskf_options(c)
    assert o.vehicle_mount_states is True
    assert o.initial.mount_rad == pytest.approx(math.radians(0.5))
    assert o.initial.vehicle_mount_roll_rad == pytest.approx(math.radians(0.02))
    assert o.validity.poi_sigma_m == 0.006
    est = assembly.make_estimator(c)
    assert est.layout.mount  # the three mount states are in the error state
    assert not assembly.make_estimator(config()).layout.mount


def test_c_backend_builds_the_same_layout():
    pytest.importorskip("prism_ecu.native._sp_core")
    c = config(vehicle_mount_states=True, backend="c")
    assert assembly.make_estimator(c).layout.mount


def test_pole_mode_keeps_its_own_mount_prior():
    c = parse_config({"geometry": GEOMETRY, "attitude": {
        "estimator": "eskf", "mode": "pole", "vehicle_mount_sigma_rad": 0.01,
        "validity_poi_sigma_m": 0.004}})
    o = assembly.eskf_options(c)
    assert o.initial == EskfOptions().initial  # the vehicle priors are vehicle-only
    assert o.validity.poi_sigma_m == 0.004  # the validity limit is for every mode


@pytest.mark.parametrize(("key", "value", "match"), [
    ("vehicle_mount_states", "yes", "expected true or false"),
    ("vehicle_mount_states", 1, "expected true or false"),
    ("vehicle_mount_sigma_rad", 0.0, r"out of range \(0.0, 0.0872665\]"),
    ("vehicle_mount_sigma_rad", 0.1, "out of range"),
    ("vehicle_mount_roll_sigma_rad", -1e-4, "out of range"),
    ("vehicle_mount_roll_sigma_rad", float("inf"), "finite"),
    ("validity_poi_sigma_m", 0.0, "out of range"),
    ("validity_poi_sigma_m", 0.06, r"out of range \(0.0, 0.05\]"),
    ("vehicle_mount_rpy_rad", [0.0, 0.0873, 0.0], r"each finite and within ±0.0872665 rad"),
    ("vehicle_mount_rpy_rad", [-0.1, 0.0, 0.0], "within"),
    ("vehicle_mount_rpy_rad", [0.0, 0.0], "expected a list of 3 numbers"),
    ("vehicle_mount_rpy_rad", 0.01, "expected a list of 3 numbers"),
    ("vehicle_mount_rpy_rad", [0.0, "1", 0.0], "expected a number"),
    ("vehicle_mount_rpy_rad", [0.0, float("nan"), 0.0], "finite"),
    ("vehicle_gyro_tilt_rad", [0.0, 0.0, 0.0], r"expected \[roll, pitch\]"),
    ("vehicle_gyro_tilt_rad", [0.09, 0.0], r"each within ±0.0872665 rad"),
    ("vehicle_gyro_tilt_rad", [0.0, float("inf")], "finite"),
])
def test_out_of_range_values_are_refused_naming_the_key(key, value, match):
    with pytest.raises(ConfigError, match=match) as exc:
        config(**{key: value})
    assert exc.value.key == f"attitude.{key}"
    assert f"attitude.{key}" in str(exc.value)


@pytest.mark.parametrize("attitude", [
    {"mode": "pole"}, {"mode": "free"}, {"estimator": "acf"}, {"source": "board"},
])
def test_mount_states_where_they_would_be_ignored_are_refused(attitude):
    with pytest.raises(ConfigError, match='needs estimator = "eskf", mode = "vehicle"') as exc:
        config(vehicle_mount_states=True, **attitude)
    assert exc.value.key == "attitude.vehicle_mount_states"


@pytest.mark.parametrize("attitude", [
    {"mode": "pole"}, {"mode": "free"}, {"estimator": "acf"}, {"source": "board"},
])
def test_a_configured_mount_where_it_would_be_ignored_is_refused(attitude):
    with pytest.raises(ConfigError, match='a mount other than zero needs estimator = "eskf"') as e:
        config(vehicle_mount_rpy_rad=[0.0, 0.01, 0.0], **attitude)
    assert e.value.key == "attitude.vehicle_mount_rpy_rad"
    with pytest.raises(ConfigError, match="vehicle_gyro_tilt_rad: a mount other") as e:
        config(vehicle_gyro_tilt_rad=[0.001, 0.0], **attitude)
    assert e.value.key == "attitude.vehicle_gyro_tilt_rad"
    assert config(vehicle_mount_rpy_rad=[0.0, 0.0, 0.0], **attitude)  # zero: nothing to ignore


@pytest.mark.parametrize("backend", ["python", "c"])
def test_the_configured_mount_reaches_the_filter(backend):
    if backend == "c":
        pytest.importorskip("prism_ecu.native._sp_core")
    rpy = (0.01, -0.02, 0.003)
    c = config(vehicle_mount_rpy_rad=list(rpy), vehicle_gyro_tilt_rad=[0.002, -0.001],
               backend=backend)
    assert c.attitude.vehicle_mount_rpy_rad == rpy
    assert assembly.eskf_options(c).vehicle_mount_rpy_rad == rpy
    assert assembly.eskf_options(c).vehicle_gyro_tilt_rad == (0.002, -0.001)
    assert assembly.eskf_options(config()).vehicle_mount_rpy_rad == (0.0, 0.0, 0.0)
    est = assembly.make_estimator(c)
    assert est.options.vehicle_mount_rpy_rad == rpy


def test_a_refused_override_changes_nothing():
    c = config(validity_poi_sigma_m=0.005)
    with pytest.raises(ConfigError):
        with_overrides(c, {"attitude": {"validity_poi_sigma_m": 0.004, "mode": "pole",
                                        "vehicle_mount_states": True}})
    assert c.attitude.validity_poi_sigma_m == 0.005 and c.attitude.mode == "vehicle"


def test_the_keys_go_over_the_configuration_protocol_and_back():
    c = config(vehicle_mount_states=True, vehicle_mount_sigma_rad=0.0123456789,
               validity_poi_sigma_m=0.0061234)
    back = p.unpack_param_list(p.pack_param_list(c))["attitude"]
    assert back["vehicle_mount_states"] is True
    assert back["vehicle_mount_sigma_rad"] == pytest.approx(0.0123456789, abs=1e-9)
    assert back["validity_poi_sigma_m"] == pytest.approx(0.0061234, abs=1e-6)
    data = config_to_dict(c)
    data["attitude"] = {**data["attitude"], **back}
    again = parse_config(data).attitude  # what the bus shows parses again
    assert again.vehicle_mount_states is True
    assert again.validity_poi_sigma_m == pytest.approx(0.0061234, abs=1e-6)
    c = config(vehicle_mount_rpy_rad=[0.0123456789, -0.001, 0.0],
               vehicle_gyro_tilt_rad=[-0.000123456789, 0.002])
    back = p.unpack_param_list(p.pack_param_list(c))["attitude"]
    assert back["vehicle_mount_rpy_rad"] == pytest.approx([0.0123456789, -0.001, 0.0], abs=1e-9)
    assert back["vehicle_gyro_tilt_rad"] == pytest.approx([-0.000123456789, 0.002], abs=1e-9)
    assert parse_config({"geometry": GEOMETRY, "attitude": {**VEHICLE, **back}})  # parses again
    assert p.PARAM_BY_NAME["attitude.vehicle_mount_rpy_rad"].writable is False
    with pytest.raises(ValueError, match="neither 0 nor 1"):
        p.Flag().decode(b"\x02")
    with pytest.raises(ValueError, match="not true or false"):
        p.Flag().encode(1)
