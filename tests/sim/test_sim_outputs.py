"""write_outputs: the offline contract files and a config.toml that processes them."""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

import numpy as np
import pytest

from prism_ecu.io.csv_files import read_columns, read_imu_csv, read_rts_csv
from prism_ecu.sim import TRUTH_COLUMNS, SimResult, write_outputs

EXPECTED_KEYS = {
    "geometry": {"lever_arm_imu_to_prism_m", "lever_arm_imu_to_poi_m"},
    "attitude": {"estimator", "mode", "initial_yaw_rad"},
    "rts": {"latency_s", "latency_jitter_s"},
    "helmert": {"scale", "rotation_rad", "translation_m", "convention"},
    "geo": {"mode", "origin"},
}


def _header(path: Path) -> list[str]:
    with open(path, newline="") as fh:
        return next(csv.reader(fh))


@pytest.mark.parametrize("name", ["pole_noisy", "tractor_noisy"])
def test_files_and_columns(name: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    r: SimResult = request.getfixturevalue(name)
    out = tmp_path / "run"
    write_outputs(r, out)
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "imu.csv", "rts.csv",
                                                     "truth.csv"]
    assert _header(out / "imu.csv") == ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    assert _header(out / "rts.csv") == ["t", "D", "Hz", "V", "t_arrival"]
    assert _header(out / "truth.csv") == list(TRUTH_COLUMNS)
    assert list(TRUTH_COLUMNS) == ["t", "roll", "pitch", "yaw", "imu_x", "imu_y", "imu_z",
                                   "prism_x", "prism_y", "prism_z", "poi_x", "poi_y", "poi_z"]
    imu = read_imu_csv(out / "imu.csv")
    np.testing.assert_array_equal(imu.gyro_rad_s, r.imu.gyro_rad_s)
    rts = read_rts_csv(out / "rts.csv")
    np.testing.assert_array_equal(rts.Hz_rad, r.rts.Hz_rad)
    assert rts.t_arrival_s is not None and r.rts.t_arrival_s is not None
    np.testing.assert_array_equal(rts.t_arrival_s, r.rts.t_arrival_s)
    truth = read_columns(out / "truth.csv")
    np.testing.assert_array_equal(truth["yaw"], r.truth.yaw_rad)
    np.testing.assert_array_equal(truth["poi_z"], r.truth.p_poi_n_m[:, 2])


@pytest.mark.parametrize("name", ["pole_noisy", "tractor_ideal"])
def test_config_toml(name: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    r: SimResult = request.getfixturevalue(name)
    write_outputs(r, tmp_path)
    text = (tmp_path / "config.toml").read_text()
    assert text.startswith("#") and r.scenario in text.splitlines()[0]
    assert f"seed {r.seed}" in text.splitlines()[0]
    cfg = tomllib.loads(text)
    assert {k: set(v) for k, v in cfg.items()} == EXPECTED_KEYS
    assert cfg["geometry"]["lever_arm_imu_to_prism_m"] == list(r.lever_arm_imu_to_prism_m)
    assert cfg["geometry"]["lever_arm_imu_to_poi_m"] == list(r.lever_arm_imu_to_poi_m)
    mode = "pole" if r.scenario == "pole" else "vehicle"
    assert cfg["attitude"] == {"estimator": "eskf", "mode": mode,
                               "initial_yaw_rad": r.initial_yaw_rad}
    assert cfg["rts"]["latency_s"] == (0.0 if r.ideal else 0.030)
    h = cfg["helmert"]
    assert h["convention"] == "position_vector"
    assert h["scale"] == r.helmert.scale
    assert h["rotation_rad"] == list(r.helmert.rotation_rad)
    assert h["translation_m"] == list(r.helmert.translation_m)


def test_config_is_accepted_by_the_config_model(pole_noisy: SimResult, tmp_path: Path) -> None:
    model = pytest.importorskip("prism_ecu.config.model")
    write_outputs(pole_noisy, tmp_path)
    cfg = model.load_config(tmp_path / "config.toml")
    assert cfg.attitude.initial_yaw_rad == pole_noisy.initial_yaw_rad
