"""``prism-ecu analyze``: the paper's accuracy table for poi.csv against truth, and a figure."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from prism_ecu.io.csv_files import read_columns
from prism_ecu.report.accuracy import (
    AccuracyStats,
    accuracy_stats,
    format_table,
    interpolate_truth,
)

XYZ = ("x", "y", "z")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("analyze", help="accuracy table (mm) and PNG figure of a poi.csv")
    p.add_argument("poi", type=Path, help="poi.csv written by 'prism-ecu process'")
    p.add_argument("--truth", type=Path, required=True, help="truth.csv of the simulation")
    p.add_argument("--figure", type=Path,
                   help="PNG to write (default: next to poi.csv, same name with .png)")
    p.add_argument("--label", default=None, help="row label (default: the poi file name)")
    p.set_defaults(func=run)


def analyze_files(poi_path: Path, truth_path: Path) -> tuple[AccuracyStats, dict, np.ndarray]:
    """Stats of the valid POI rows against truth interpolated at their epochs."""
    poi = read_columns(poi_path, ("t", "valid", *(f"poi_{a}" for a in XYZ)))
    truth = read_columns(truth_path, ("t", *(f"poi_{a}" for a in XYZ)))
    valid = poi["valid"] > 0.5
    est = np.column_stack([poi[f"poi_{a}"] for a in XYZ])
    true = interpolate_truth(truth["t"], np.column_stack([truth[f"poi_{a}"] for a in XYZ]),
                             poi["t"])
    est[~valid] = np.nan
    return accuracy_stats(est, true), poi, est - true


def run(args: argparse.Namespace) -> int:
    """Print the table, write the figure."""
    from prism_ecu.report.figure import write_error_figure

    stats, poi, err = analyze_files(args.poi, args.truth)
    print(format_table([(args.label or args.poi.name, stats)]))
    fig = args.figure or args.poi.with_suffix(".png")
    write_error_figure(fig, poi["t"], poi.get("roll", np.full(len(err), np.nan)),
                       poi.get("pitch", np.full(len(err), np.nan)), err,
                       title=str(args.label or args.poi.name))
    print(f"figure → {fig}")
    return 0 if stats.n > 0 else 1
