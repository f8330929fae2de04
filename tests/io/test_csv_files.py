"""The offline CSV contract: exact round trips and errors that name the file and row."""

import numpy as np
import pytest

from prism_ecu.fusion.samples import ImuSamples, RtsObservations
from prism_ecu.io.csv_files import (
    CsvFormatError,
    read_columns,
    read_imu_csv,
    read_rts_csv,
    write_columns,
    write_imu_csv,
    write_rts_csv,
)


def test_imu_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    imu = ImuSamples(t_s=np.arange(50) * 0.01 + 1e-7, gyro_rad_s=rng.normal(size=(50, 3)),
                     accel_m_s2=rng.normal(size=(50, 3)))
    write_imu_csv(tmp_path / "imu.csv", imu)
    assert (tmp_path / "imu.csv").read_text().splitlines()[0] == "t,gx,gy,gz,ax,ay,az"
    back = read_imu_csv(tmp_path / "imu.csv")
    assert np.array_equal(back.t_s, imu.t_s) and np.array_equal(back.gyro_rad_s, imu.gyro_rad_s)
    assert np.array_equal(back.accel_m_s2, imu.accel_m_s2)


def test_rts_round_trip_with_missing_epochs(tmp_path):
    rts = RtsObservations(t_s=np.array([1.0, np.nan]), D_m=np.array([10.0, 10.1]),
                          Hz_rad=np.array([0.1, 0.2]), V_rad=np.array([1.5, 1.6]),
                          t_arrival_s=np.array([1.03, 1.23]))
    write_rts_csv(tmp_path / "rts.csv", rts)
    back = read_rts_csv(tmp_path / "rts.csv")
    assert back.t_s[0] == 1.0 and np.isnan(back.t_s[1])
    assert np.array_equal(back.t_arrival_s, rts.t_arrival_s)


@pytest.mark.parametrize(("text", "match"), [
    ("t,gx,gy,gz,ax,ay\n", "missing column"),
    ("", "empty file"),
    ("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5\n", r"imu.csv:2: 6 fields"),
    ("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,x\n", r"imu.csv:2: not a number"),
    ("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n0,1,2,,4,5,6\n", r"imu.csv:3: missing"),
    ("t,gx,gy,gz,ax,ay,az\n1,1,2,3,4,5,6\n0,1,2,3,4,5,6\n", "increase"),
])
def test_bad_imu_files(tmp_path, text, match):
    p = tmp_path / "imu.csv"
    p.write_text(text)
    with pytest.raises(CsvFormatError, match=match):
        read_imu_csv(p)


def test_rts_row_without_any_time_is_rejected(tmp_path):
    p = tmp_path / "rts.csv"
    p.write_text("t,D,Hz,V\n1,10,0.1,1.5\n,10,0.1,1.5\n")
    with pytest.raises(CsvFormatError, match=r"rts.csv:3: neither t nor t_arrival"):
        read_rts_csv(p)


def test_columns_must_have_equal_length(tmp_path):
    with pytest.raises(ValueError, match="differ in length"):
        write_columns(tmp_path / "x.csv", {"a": [1, 2], "b": [1]})
    write_columns(tmp_path / "x.csv", {"a": [1.5, np.nan]})
    c = read_columns(tmp_path / "x.csv")
    assert c["a"][0] == 1.5 and np.isnan(c["a"][1])
