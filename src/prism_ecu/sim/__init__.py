"""Ground-truth simulator: scenarios producing time-stamped IMU and RTS streams plus exact truth.

``simulate("pole" | "tractor", seed, ideal=..., **params)`` returns a :class:`SimResult`;
``write_outputs`` writes it as the offline contract (imu.csv, rts.csv, truth.csv, config.toml).
Trajectories are analytic (``sim.pole``, ``sim.tractor``), kinematics derived in
``sim.trajectory``, sensor models in ``sim.imu_model`` and ``sim.rts_model``.
"""

from prism_ecu.sim.run import DEFAULTS, HelmertParams, SimResult, simulate, write_outputs
from prism_ecu.sim.trajectory import Trajectory
from prism_ecu.sim.truth import TRUTH_COLUMNS, Truth, truth_at

__all__ = [
    "DEFAULTS",
    "TRUTH_COLUMNS",
    "HelmertParams",
    "SimResult",
    "Trajectory",
    "Truth",
    "simulate",
    "truth_at",
    "write_outputs",
]
