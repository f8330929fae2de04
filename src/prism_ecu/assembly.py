"""The one place where a validated :class:`Config` becomes parts: the attitude estimator, the
Helmert transform, the pipeline and fusion geometry, the ECU's NAME and the geo-reference.

The ECU runtime, offline processing and the benchmarks all build their parts here, so a
configuration means the same thing everywhere.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from prism_ecu.config.model import Config
from prism_ecu.fusion.acf import AcfParams, AdaptiveComplementaryFilter, BiasCalibrationParams
from prism_ecu.fusion.attitude import AttitudeEstimator
from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.online import FusionGeometry
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.isobus.name import IsoName
from prism_ecu.nmea2000.geodesy import Geodesy, GeoReference


def _calibration(config: Config) -> BiasCalibrationParams:
    a = config.attitude
    return BiasCalibrationParams(n_samples=a.calibration_samples,
                                 gyro_motion_threshold_rad_s=a.calibration_gyro_threshold_rad_s,
                                 accel_motion_threshold_m_s2=a.calibration_accel_threshold_m_s2)


def eskf_options(config: Config) -> EskfOptions:
    """Settings of the ``eskf`` estimator from the configuration (the rest: defaults)."""
    a, r = config.attitude, config.rts
    # σ of a uniform ±latency_jitter_s, for the epochs derived from an arrival time (with
    # epoch = "arrival", and with "measured" where the input has no epoch: GSI, GeoCOM)
    jitter = r.latency_jitter_s / math.sqrt(3.0)
    defaults = EskfOptions()
    initial, validity = defaults.initial, defaults.validity
    if a.mode == "vehicle":  # the mount priors: vehicle only, the pole keeps its own (0.25°)
        initial = replace(initial, mount_rad=a.vehicle_mount_sigma_rad,
                          vehicle_mount_roll_rad=a.vehicle_mount_roll_sigma_rad)
    return EskfOptions(mode=a.mode,
                       gravity_m_s2=a.gravity_m_s2, calibration=_calibration(config),
                       epoch_jitter_s=jitter, initial=initial,
                       validity=replace(validity, poi_sigma_m=a.validity_poi_sigma_m),
                       vehicle_mount_states=a.vehicle_mount_states,
                       vehicle_mount_rpy_rad=a.vehicle_mount_rpy_rad,
                       vehicle_gyro_tilt_rad=a.vehicle_gyro_tilt_rad)


def native_eskf() -> Any:
    """The C ESKF module (``run_eskf_c``, ``CErrorStateKalmanFilter``); one clear line when it
    (or the whole C core) is not built."""
    from prism_ecu.native import NativeCoreUnavailableError, core

    core()  # the core itself missing: its own message
    try:
        from prism_ecu.native import eskf
    except ImportError:
        raise NativeCoreUnavailableError(
            "estimator \"eskf\" has no C implementation in this build: set [attitude] "
            "backend = \"python\"") from None
    return eskf


def make_estimator(config: Config) -> AttitudeEstimator:
    """The attitude estimator the configuration selects, set up with its constants, computed
    by the C core (``[attitude] backend = "c"``) or the Python reference (``"python"``)."""
    a = config.attitude
    if a.backend not in ("c", "python"):
        raise ValueError(f"unknown attitude backend {a.backend!r}")
    if a.estimator == "eskf":
        g = config.geometry
        eskf_class: Any = (native_eskf().CErrorStateKalmanFilter if a.backend == "c"
                           else ErrorStateKalmanFilter)
        eskf: AttitudeEstimator = eskf_class(g.lever_arm_imu_to_prism_m,
                                             g.lever_arm_imu_to_poi_m, eskf_options(config))
        return eskf
    if a.estimator != "acf":
        raise ValueError(f"unknown estimator {a.estimator!r}")
    acf_class: Any = AdaptiveComplementaryFilter
    if a.backend == "c":
        from prism_ecu.native.acf import CAdaptiveComplementaryFilter

        acf_class = CAdaptiveComplementaryFilter
    acf: AttitudeEstimator = acf_class(
        AcfParams(alpha_base=a.alpha_base, delta_a_threshold_m_s2=a.delta_a_threshold_m_s2,
                  gravity_m_s2=a.gravity_m_s2),
        _calibration(config),
        initial_yaw_rad=a.initial_yaw_rad,
        yaw_mode=a.yaw_mode,
    )
    return acf


def make_helmert(config: Config) -> Helmert:
    """The RTS → N transform of the configuration."""
    h = config.helmert
    return Helmert.from_parameters(h.scale, h.rotation_rad, h.translation_m,
                                   convention=h.convention)


def pipeline_options(config: Config) -> PipelineOptions:
    """Geometry, transform and time pairing of the configuration."""
    return PipelineOptions(
        lever_arm_imu_to_prism_m=config.geometry.lever_arm_imu_to_prism_m,
        lever_arm_imu_to_poi_m=config.geometry.lever_arm_imu_to_poi_m,
        helmert=make_helmert(config),
        pairing=config.attitude.pairing,
        epoch_source=config.rts.epoch,
        latency_s=config.rts.latency_s,
    )


def fusion_geometry(config: Config) -> FusionGeometry:
    """Lever arms, Helmert and pairing of the configuration (the live fusion's geometry)."""
    return FusionGeometry(config.geometry.lever_arm_imu_to_prism_m,
                          config.geometry.lever_arm_imu_to_poi_m, make_helmert(config),
                          pairing=config.attitude.pairing)


def iso_name_from_config(config: Config) -> IsoName:
    """The NAME of the configured preset and fields."""
    e = config.ecu
    return IsoName.gnss(e.name_preset, e.identity_number,
                        manufacturer_code=e.manufacturer_code, ecu_instance=e.ecu_instance,
                        function_instance=e.function_instance,
                        device_class_instance=e.device_class_instance,
                        industry_group=e.industry_group)


def geodesy_from_config(config: Config) -> Geodesy:
    """The configured geo-reference; the ECU cannot run without one."""
    if config.geo is None:
        raise ValueError("[geo] is required to run the ECU: set mode and origin (or epsg)")
    g = config.geo
    return Geodesy(GeoReference(mode=g.mode, origin=g.origin, epsg=g.epsg,
                                datum_code=g.datum_code))
