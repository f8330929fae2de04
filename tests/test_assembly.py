"""The one place a Config becomes parts: each part follows its configuration values."""

import numpy as np
import pytest

from prism_ecu.assembly import (
    eskf_options,
    fusion_geometry,
    geodesy_from_config,
    iso_name_from_config,
    make_estimator,
    make_helmert,
    pipeline_options,
)
from prism_ecu.config.model import parse_config
from prism_ecu.fusion.acf import AdaptiveComplementaryFilter
from prism_ecu.fusion.eskf import ErrorStateKalmanFilter

BASE = {
    "geometry": {"lever_arm_imu_to_prism_m": [0, 0, 0.0756],
                 "lever_arm_imu_to_poi_m": [0, 0, -0.992]},
    "helmert": {"scale": 1.000002, "rotation_rad": [0, 0, 1.2],
                "translation_m": [100.0, -20.0, 3.0]},
    "geo": {"mode": "enu", "origin": [48.4, 11.7, 450.0]},
}


def config(**sections):
    return parse_config({**BASE, **sections})


@pytest.mark.parametrize(("preset", "device_class", "function"),
                         [("nmea2000", 60, 145), ("isobus", 0, 23)])
def test_both_name_presets_carry_every_configured_field(preset, device_class, function):
    name = iso_name_from_config(config(ecu={
        "name_preset": preset, "identity_number": 4242, "manufacturer_code": 7,
        "ecu_instance": 3, "function_instance": 5, "device_class_instance": 2,
        "industry_group": 4}))
    assert (name.device_class, name.function) == (device_class, function)
    assert (name.identity_number, name.manufacturer_code, name.ecu_instance,
            name.function_instance, name.device_class_instance, name.industry_group) == (
        4242, 7, 3, 5, 2, 4)
    assert name.self_configurable


def test_the_estimator_follows_the_configuration():
    from prism_ecu.native.acf import CAdaptiveComplementaryFilter
    from prism_ecu.native.eskf import CErrorStateKalmanFilter

    python = {"backend": "python"}
    assert isinstance(make_estimator(config(attitude={"estimator": "acf", **python})),
                      AdaptiveComplementaryFilter)
    assert isinstance(make_estimator(config(attitude={"estimator": "eskf", **python})),
                      ErrorStateKalmanFilter)
    # The default backend is the C core.
    assert isinstance(make_estimator(config(attitude={"estimator": "acf"})),
                      CAdaptiveComplementaryFilter)
    assert isinstance(make_estimator(config(attitude={"estimator": "eskf"})),
                      CErrorStateKalmanFilter)


def test_helmert_pipeline_and_geometry_share_one_transform():
    c = config(attitude={"pairing": "latest"}, rts={"epoch": "arrival", "latency_s": 0.05})
    p_rts = np.array([10.0, 5.0, 1.0])
    expected = make_helmert(c).apply(p_rts)
    options = pipeline_options(c)
    geometry = fusion_geometry(c)
    np.testing.assert_allclose(options.helmert.apply(p_rts), expected)
    np.testing.assert_allclose(geometry.helmert.apply(p_rts), expected)
    assert (options.pairing, options.epoch_source, options.latency_s) == ("latest", "arrival",
                                                                          0.05)
    assert geometry.pairing == "latest"


def test_the_ecu_needs_a_geo_reference():
    assert geodesy_from_config(config()).ref.origin == (48.4, 11.7, 450.0)
    no_geo = {k: v for k, v in BASE.items() if k != "geo"}
    with pytest.raises(ValueError, match=r"\[geo\] is required"):
        geodesy_from_config(parse_config(no_geo))


@pytest.mark.parametrize("epoch", ["measured", "arrival"])
def test_the_latency_jitter_reaches_the_eskf_whatever_the_epoch_source(epoch):
    """With ``measured`` the epochs the input lacks (all, on real links) come from arrival and
    carry the jitter: the estimator needs its σ in both modes (it applies it per epoch)."""
    opts = eskf_options(config(rts={"latency_s": 0.03, "latency_jitter_s": 0.01,
                                    "epoch": epoch}))
    assert opts.epoch_jitter_s == pytest.approx(0.01 / np.sqrt(3.0))
