"""``prism-ecu mount-calibration``: from one imu.csv of a simulated installation session (park,
turn, park) it prints the [attitude] lines, which parse as configuration and equal the library's
calibration; windows that do not qualify give one error line and exit code 2."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from prism_ecu.cli.main import main
from prism_ecu.fusion.mount_calibration import gyro_tilt_from_turn, park_from_samples, two_way_mount
from prism_ecu.fusion.samples import ImuSamples
from prism_ecu.io.csv_files import write_imu_csv
from prism_ecu.sim.imu_model import PESSIMISTIC, draw_imu_errors
from prism_ecu.sim.installation import simulate_installation


@pytest.fixture(scope="module")
def session_csv(tmp_path_factory: pytest.TempPathFactory):
    errors = draw_imu_errors(np.random.default_rng(3), PESSIMISTIC, 12_000, 100.0,
                             np.random.default_rng(4))
    s = simulate_installation(errors, 7)
    parts = (s.first, s.turn, s.second)
    imu = ImuSamples(np.concatenate([p.t_s for p in parts]),
                     np.concatenate([p.gyro_rad_s for p in parts]),
                     np.concatenate([p.accel_m_s2 for p in parts]))
    path = tmp_path_factory.mktemp("install") / "imu.csv"
    write_imu_csv(path, imu)
    return path, s


def test_prints_the_attitude_lines(session_csv, capsys) -> None:
    path, s = session_csv
    t1, t2 = float(s.first.t_s[-1]), float(s.second.t_s[0])
    assert main(["mount-calibration", str(path), "--park1", str(float(s.first.t_s[0])),
                 str(t1), "--park2", str(t2), str(float(s.second.t_s[-1]))]) == 0
    out = capsys.readouterr().out
    toml = "\n".join(line for line in out.splitlines() if not line.startswith("#"))
    att = tomllib.loads(toml)["attitude"]
    a = park_from_samples(s.first.t_s, s.first.gyro_rad_s, s.first.accel_m_s2, 0.0)
    b = park_from_samples(s.second.t_s, s.second.gyro_rad_s, s.second.accel_m_s2,
                          s.heading_difference_rad)
    ref = gyro_tilt_from_turn(s.turn.t_s, s.turn.gyro_rad_s, s.first.gyro_rad_s.mean(axis=0),
                              two_way_mount(a, b))
    # the CLI integrates the heading change from the gyro itself (the session states its own
    # figure for it): within 0.01° of each other
    assert att["vehicle_mount_rpy_rad"][:2] == pytest.approx([ref.roll_rad, ref.pitch_rad],
                                                             abs=2e-4)
    assert abs(att["vehicle_mount_rpy_rad"][0]) > 1e-3  # a real roll to be found
    assert att["vehicle_gyro_tilt_rad"] == pytest.approx(list(ref.gyro_tilt_rad), abs=2e-4)
    assert "turned" in out and "terrain under the first park" in out
    assert math.isfinite(att["vehicle_mount_rpy_rad"][2])


def test_windows_that_do_not_qualify_are_one_error_line(session_csv, capsys) -> None:
    path, s = session_csv
    t0 = float(s.first.t_s[0])
    # both windows in the first park: no turn
    assert main(["mount-calibration", str(path), "--park1", str(t0), str(t0 + 12),
                 "--park2", str(t0 + 14), str(t0 + 28)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not turned 180°" in err[0], err
    assert main(["mount-calibration", str(path), "--park1", str(t0), str(t0 + 3),
                 "--park2", str(t0 + 14), str(t0 + 28)]) == 2
    assert "too short" in capsys.readouterr().err
    assert main(["mount-calibration", str(path), "--park1", "5", "4", "--park2", "6", "7"]) == 2
    assert "needs T0 < T1 ≤ T2 < T3" in capsys.readouterr().err
