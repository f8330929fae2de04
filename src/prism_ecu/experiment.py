"""Simulated accuracy experiments: simulate a scenario, run ``prism-ecu process`` in each
variant (paper pairing, interpolation, the floor with true attitude) and analyse each one.

Used by ``prism-ecu demo`` and ``benchmarks/accuracy.py``; goes through the same command-line
entry points a user would run, so the figures are those of the contract.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prism_ecu.cli.analyze import analyze_files
from prism_ecu.cli.main import main as cli_main
from prism_ecu.report.accuracy import AccuracyStats, accuracy_stats


@dataclass(frozen=True)
class Variant:
    """One way of processing the same data: extra ``process`` arguments and a label."""

    label: str
    process_args: tuple[str, ...]
    uses_truth_attitude: bool = False
    short: str = ""  # column header in benchmark tables


ACF = ("--set", 'attitude.estimator="acf"')
LATEST = ("--set", 'attitude.pairing="latest"')

VARIANTS = (
    Variant("acf latest-on-arrival", (*ACF, *LATEST), short="acf-latest"),
    Variant("acf interpolated (epoch)", ACF, short="acf-interp"),
    Variant("acf interpolated (arrival-latency)", (*ACF, "--set", 'rts.epoch="arrival"'),
            short="acf-interp-arr"),
    Variant("eskf (heading found automatically)", (), short="eskf"),
    Variant("true attitude latest-on-arrival", LATEST, uses_truth_attitude=True,
            short="true-latest"),
    Variant("floor: true attitude interpolated", (), uses_truth_attitude=True, short="floor"),
)


@dataclass(frozen=True)
class RunResult:
    """Statistics of one variant on one simulated run."""

    scenario: str
    seed: int
    variant: str
    stats: AccuracyStats
    poi_csv: Path


def run_experiment(workdir: Path, scenario: str, seed: int,
                   variants: tuple[Variant, ...] = VARIANTS, figures: bool = False,
                   quiet: bool = True, sim_params: tuple[str, ...] = ()) -> list[RunResult]:
    """Simulate ``scenario``/``seed`` into ``workdir`` and process it in every variant.

    ``sim_params`` are ``KEY=VALUE`` scenario parameters. All variants are scored on the same
    epochs: those where every variant has a valid POI (the estimator's calibration period is
    left out of the true-attitude rows too).
    """
    import contextlib
    import io

    workdir.mkdir(parents=True, exist_ok=True)
    sink = io.StringIO()
    redirect = contextlib.redirect_stdout(sink) if quiet else contextlib.nullcontext()
    errors = []
    sim_args = [a for kv in sim_params for a in ("--param", kv)]
    with redirect:
        if cli_main(["sim", "--scenario", scenario, "--seed", str(seed), "--out",
                     str(workdir), *sim_args]) != 0:
            raise RuntimeError(f"sim failed for {scenario} seed {seed}")
        for i, v in enumerate(variants):
            out = workdir / f"poi_{i}.csv"
            args = ["process", "--imu", str(workdir / "imu.csv"), "--rts",
                    str(workdir / "rts.csv"), "--config", str(workdir / "config.toml"),
                    "--out", str(out), *v.process_args]
            if v.uses_truth_attitude:
                args += ["--attitude", str(workdir / "truth.csv")]
            if cli_main(args) != 0:
                raise RuntimeError(f"process failed: {' '.join(args)}")
            if figures:
                cli_main(["analyze", str(out), "--truth", str(workdir / "truth.csv"),
                          "--label", f"{scenario} seed {seed}: {v.label}"])
            _, _, err = analyze_files(out, workdir / "truth.csv")
            errors.append((v.label, err, out))
    common = np.logical_and.reduce([np.isfinite(e).all(axis=1) for _, e, _ in errors])
    zero = np.zeros(3)
    return [RunResult(scenario, seed, label, accuracy_stats(e[common], zero), out)
            for label, e, out in errors]
