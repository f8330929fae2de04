"""``prism-ecu mount-calibration IMU_CSV --park1 T0 T1 --park2 T2 T3``: the two-way installation
calibration of a vehicle's IMU mount from one recorded ``imu.csv`` (e.g. ``prism-ecu export`` of
the session log of the installation: park, turn 180° in the same tracks, park again).

The two still windows give the mount's roll and pitch, the samples between them (the turn) the
heading change and the gyro's own tilt; it prints the ``[attitude]`` lines to put into the
configuration (docs/eskf.md, Installation), or one line saying why the windows do not qualify.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("mount-calibration",
                       help="two-way IMU mount calibration from a recorded imu.csv: TOML lines")
    p.add_argument("imu", type=Path, help="imu.csv of the installation session")
    p.add_argument("--park1", type=float, nargs=2, metavar=("T0", "T1"), required=True,
                   help="first still window, s (the imu.csv clock)")
    p.add_argument("--park2", type=float, nargs=2, metavar=("T2", "T3"), required=True,
                   help="second still window after the turn, s")
    p.add_argument("--yaw-rad", type=float, default=0.0,
                   help="the mount's yaw to keep (not calibrated here; default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Cut the windows, calibrate, print the lines."""
    import numpy as np

    from prism_ecu.fusion.mount_calibration import (
        MountCalibrationError,
        gyro_tilt_from_turn,
        park_from_samples,
        two_way_mount,
    )
    from prism_ecu.io.csv_files import read_imu_csv

    (t0, t1), (t2, t3) = args.park1, args.park2
    if not (t0 < t1 <= t2 < t3):
        raise MountCalibrationError("--park1 T0 T1 --park2 T2 T3: needs T0 < T1 ≤ T2 < T3")
    imu = read_imu_csv(args.imu)
    t = imu.t_s

    def window(a: float, b: float) -> np.ndarray:
        return np.flatnonzero((t >= a) & (t <= b))

    k1, k2, turn = window(t0, t1), window(t2, t3), window(t1, t2)
    if len(turn) < 2:
        raise MountCalibrationError(f"no samples of the turn between {t1} s and {t2} s")
    bias = imu.gyro_rad_s[k1].mean(axis=0) if len(k1) else np.zeros(3)
    tt, gz = t[turn], imu.gyro_rad_s[turn, 2] - bias[2]
    dpsi = float(np.sum(0.5 * (gz[1:] + gz[:-1]) * np.diff(tt)))
    first = park_from_samples(t[k1], imu.gyro_rad_s[k1], imu.accel_m_s2[k1], 0.0)
    second = park_from_samples(t[k2], imu.gyro_rad_s[k2], imu.accel_m_s2[k2], dpsi)
    cal = gyro_tilt_from_turn(tt, imu.gyro_rad_s[turn], bias,
                              two_way_mount(first, second, yaw_rad=args.yaw_rad))
    print(f"# {args.imu}: parks of {first.duration_s:.1f} s and {second.duration_s:.1f} s, "
          f"turned {math.degrees(cal.heading_difference_rad):.1f}°")
    print(f"# terrain under the first park: roll {math.degrees(cal.terrain_roll_rad):.2f}°, "
          f"pitch {math.degrees(cal.terrain_pitch_rad):.2f}°; misfit "
          f"{cal.residual_m_s2:.4f} m/s², σ {math.degrees(cal.tilt_sigma_rad):.4f}°")
    for line in cal.toml_lines():
        print(line)
    return 0
