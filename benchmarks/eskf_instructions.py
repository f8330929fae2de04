"""Instructions and time per IMU sample of the C ESKF batch path (sp_eskf_run) alone, outside
Python: the pole and tractor recordings of benchmarks/core_eskf.py are dumped (an initialised
sp_eskf_t from the binding + the run's input arrays), benchmarks/eskf_batch_driver.c is built
with the binding's flags (gcc -std=c99 -O2) against firmware/core, timed (best of 20) and, when
valgrind is installed, counted by callgrind (instructions inside sp_eskf_run only).

    .venv/bin/python benchmarks/eskf_instructions.py [--seconds 60] [--keep DIR]

``--keep DIR`` leaves the recordings, the driver and each run's outputs there: outputs of two
builds of the core can then be compared byte for byte (``cmp``).

With valgrind and PyPI imufusion (x-io Fusion's C AHRS) installed, the same IMU samples are
fed to ``imufusion.Ahrs`` in a Python loop (set_sample_period, update_no_magnetometer,
get_quaternion, as benchmarks/core_eskf.py times it) under callgrind, twice: ``AHRS C`` counts
the instructions inside those three Fusion C functions only (comparable with sp_eskf_run's
count), ``AHRS call`` the whole loop minus the same loop without the three calls (so the
Python call overhead that core_eskf.py's imufusion column includes, but not the loop itself);
``Ir/AHRS call`` is the ESKF's count over that one (the target of firmware/core: <= 1).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.fusion.timealign import rts_epochs_s
from prism_ecu.native import eskf as native_eskf
from prism_ecu.sim import SimResult, simulate

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "core"


def dump(s: SimResult, opts: EskfOptions, path: Path) -> int:
    """Write the recording as eskf_batch_driver.c reads it (inputs ordered as run_eskf_c feeds
    them); returns the number of IMU samples."""
    po = PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                         tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                         s.helmert.transform())
    ffi, _, f, _, _ = native_eskf._new_filter(po.lever_arm_imu_to_prism_m,
                                              po.lever_arm_imu_to_poi_m, opts)
    imu, rts = s.imu, s.rts
    t_epoch = rts_epochs_s(rts.t_s, rts.t_arrival_s, po.epoch_source, po.latency_s)
    t_arr = t_epoch.copy() if rts.t_arrival_s is None else np.asarray(rts.t_arrival_s, float)
    t_arr = np.where(np.isfinite(t_arr), t_arr, t_epoch)
    feed = np.searchsorted(imu.t_s, np.where(np.isfinite(t_arr), t_arr, np.inf),
                           side="right") - 1
    order = np.argsort(feed, kind="stable")
    state = bytes(ffi.buffer(f))
    h = po.helmert
    with path.open("wb") as fh:
        np.array([len(state), len(imu), len(rts)], np.int64).tofile(fh)
        fh.write(state)
        for a in (imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, t_epoch[order], t_arr[order],
                  rts.D_m[order], rts.Hz_rad[order], rts.V_rad[order]):
            np.ascontiguousarray(np.asarray(a, float)).tofile(fh)
        feed[order].astype(np.int64).tofile(fh)
        np.array([float(h.scale)], float).tofile(fh)
        np.asarray(h.R, float).reshape(9).tofile(fh)
        np.asarray(h.t_m, float).reshape(3).tofile(fh)
    return len(imu)


_AHRS_LOOP = """
import sys
import numpy as np
import imufusion
d = np.load(sys.argv[1])
deg, acc, dt = d["deg"], d["acc"], d["dt"]
ahrs = imufusion.Ahrs()
calls = sys.argv[2] == "1"
for i in range(1, len(dt)):
    g, a, p = deg[i], acc[i], float(dt[i])
    if calls:
        ahrs.set_sample_period(p)
        ahrs.update_no_magnetometer(g, a)
        ahrs.get_quaternion()
"""


def _callgrind_ir(grind: str, args: list[str], collect: list[str], out: Path) -> int:
    """Instructions callgrind counts for a run (only inside ``collect`` if given)."""
    opts = [f"--toggle-collect={c}" for c in collect]
    res = subprocess.run([grind, "--tool=callgrind", f"--callgrind-out-file={out}", *opts,
                          *args], check=True, capture_output=True, text=True,
                         env={"PYTHONHASHSEED": "0", "PATH": "/usr/bin:/bin"})
    refs = re.search(r"refs:\s+([\d,]+)", res.stderr)
    return int(refs.group(1).replace(",", "")) if refs else -1


def imufusion_ir(grind: str, s: SimResult, g_m_s2: float, work: Path) -> tuple[float, float]:
    """(AHRS C, AHRS call) instructions per sample of imufusion on the recording's IMU samples,
    or NaNs without imufusion."""
    try:
        import imufusion  # type: ignore[import-not-found]  # noqa: F401
    except ImportError:
        return float("nan"), float("nan")
    imu = s.imu
    rec = work / "ahrs.npz"
    np.savez(rec, deg=np.degrees(imu.gyro_rad_s), acc=imu.accel_m_s2 / g_m_s2,
             dt=np.diff(imu.t_s, prepend=imu.t_s[0]))
    script = work / "ahrs_loop.py"
    script.write_text(_AHRS_LOOP)
    n = len(imu) - 1
    py = [sys.executable, str(script), str(rec)]
    fusion = ["FusionAhrsSetSamplePeriod", "FusionAhrsUpdateNoMagnetometer",
              "FusionAhrsGetQuaternion"]
    c_ir = _callgrind_ir(grind, [*py, "1"], fusion, work / "ahrs_c.callgrind") / n
    with_calls = _callgrind_ir(grind, [*py, "1"], [], work / "ahrs_on.callgrind")
    without = _callgrind_ir(grind, [*py, "0"], [], work / "ahrs_off.callgrind")
    return c_ir, (with_calls - without) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="motion per scenario (s)")
    ap.add_argument("--keep", type=Path, default=None, help="directory to keep the files in")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="eskf_instr_"))
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "eskf_batch_driver"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-I{CORE / 'include'}",
                    str(ROOT / "benchmarks" / "eskf_batch_driver.c"),
                    *map(str, sorted((CORE / "src").glob("*.c"))), "-lm", "-o", str(exe)],
                   check=True)
    cases = [("pole", simulate("pole", 0, motion="circling", idle_s=12.0,
                               duration_s=args.seconds + 12.0), "pole"),
             ("tractor", simulate("tractor", 0, passes=2, duration_s=max(args.seconds, 80.0)),
              "vehicle")]
    grind = shutil.which("valgrind")
    print(f"{'scenario':8} {'samples':>7} {'µs/sample':>9} {'Ir/sample':>9} {'AHRS C':>7} "
          f"{'AHRS call':>9} {'Ir/AHRS call':>12}")
    for name, s, mode in cases:
        rec = work / f"{name}.bin"
        n = dump(s, EskfOptions(mode=mode), rec)
        out = subprocess.run([str(exe), str(rec), str(work / f"{name}.out"), "20"],
                             check=True, capture_output=True, text=True).stdout
        us = float(out.split(":")[1].split()[0])
        ir = ahrs_c = ahrs_call = float("nan")
        if grind:
            ahrs_c, ahrs_call = imufusion_ir(grind, s, EskfOptions().gravity_m_s2, work)
            res = subprocess.run([grind, "--tool=callgrind", "--toggle-collect=sp_eskf_run",
                                  f"--callgrind-out-file={work / (name + '.callgrind')}",
                                  str(exe), str(rec), "/dev/null", "1"],
                                 check=True, capture_output=True, text=True)
            refs = re.search(r"refs:\s+([\d,]+)", res.stderr)
            if refs:
                ir = int(refs.group(1).replace(",", "")) / n
        print(f"{name:8} {n:7d} {us:9.2f} {ir:9.0f} {ahrs_c:7.0f} {ahrs_call:9.0f} "
              f"{ir / ahrs_call:12.2f}")
    if args.keep is None:
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
