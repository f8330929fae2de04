"""The tractor scenario: straight passes joined by headland turns over uneven ground.

The path is planned in time from two smooth profiles, the ground speed v(t) and the yaw rate
r(t) (turns ramp the yaw rate up and down, i.e. clothoid entries, and turn exactly π); the
heading is the closed-form integral of r and the horizontal position the quadrature of
v·(cos ψ, sin ψ). The attitude is the physical frame of the wheel contact points on the terrain
h(x, y) (x forward from the rear to the front axle, y left across the track, z normal), plus a
small 1–2 Hz body oscillation that scales with speed. The POI is the rear-axle centre on the
ground. Body axes: x forward, y left, z up (docs/frames.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prism_ecu.sim.profiles import (
    BLEND_PEAK_SLOPE,
    BlendProfile,
    CumulativeIntegral,
    ProfileBuilder,
)
from prism_ecu.sim.trajectory import exp_so3, frame_from_x_and_y

Array = NDArray[np.float64]
DEG = np.pi / 180.0

LEVER_ARM_IMU_TO_PRISM_M = (0.0, 0.0, 0.08)
LEVER_ARM_IMU_TO_POI_M = (-0.6, 0.0, -2.9)
WHEELBASE_M = 2.7
TRACK_M = 1.8


class Terrain:
    """Smooth height field: base + general slope + sinusoidal undulations + Gaussian bumps."""

    def __init__(self, origin_xy_m: ArrayLike, base_m: float, slope: ArrayLike,
                 waves: Array, bumps: Array) -> None:
        """``waves`` rows ``(amplitude_m, kx, ky, phase)``; ``bumps`` rows ``(x, y, h, σ)``."""
        self.origin_xy_m = np.asarray(origin_xy_m, dtype=float)
        self.base_m = float(base_m)
        self.slope = np.asarray(slope, dtype=float)
        self.waves = np.asarray(waves, dtype=float).reshape(-1, 4)
        self.bumps = np.asarray(bumps, dtype=float).reshape(-1, 4)

    def height(self, xy: ArrayLike) -> Array:
        """Terrain height (m, frame N) at horizontal positions ``xy`` (..., 2)."""
        p = np.asarray(xy, dtype=float) - self.origin_xy_m
        h = self.base_m + p @ self.slope
        for a, kx, ky, ph in self.waves:
            h = h + a * np.sin(kx * p[..., 0] + ky * p[..., 1] + ph)
        for bx, by, bh, bs in self.bumps:
            d2 = (p[..., 0] - bx) ** 2 + (p[..., 1] - by) ** 2
            h = h + bh * np.exp(-0.5 * d2 / (bs * bs))
        return h


class PlanarPath:
    """Horizontal path from speed and yaw-rate profiles: heading and position at any time."""

    def __init__(self, speed: BlendProfile, yaw_rate: BlendProfile, heading0_rad: float,
                 xy0_m: ArrayLike) -> None:
        """Tabulate the position quadrature on the union of both profiles' knots."""
        self.speed = speed
        self.yaw_rate = yaw_rate
        self.heading0_rad = float(heading0_rad)
        self.xy0_m = np.asarray(xy0_m, dtype=float)
        knots = np.union1d(speed.times_s, yaw_rate.times_s)
        self._xy = CumulativeIntegral(self._velocity, knots, max_step_s=0.05)

    def heading(self, t_s: ArrayLike) -> Array:
        """Heading of the path (rad, CCW from +x_N)."""
        return self.heading0_rad + self.yaw_rate.integral(t_s)

    def _velocity(self, t: Array) -> Array:
        psi = self.heading(t)
        return self.speed.value(t)[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)

    def xy(self, t_s: ArrayLike) -> Array:
        """Horizontal position of the rear-axle centre (m, (n, 2))."""
        return self.xy0_m + self._xy(t_s)


class TractorTrajectory:
    """Tractor on :class:`Terrain` following a :class:`PlanarPath`; see the module docstring."""

    def __init__(self, path: PlanarPath, terrain: Terrain, osc_amplitude_rad: ArrayLike,
                 osc_freq_hz: ArrayLike, osc_phase_rad: ArrayLike, speed_ref_mps: float,
                 duration_s: float, idle_end_s: float) -> None:
        """Oscillation amplitudes/frequencies/phases are (roll, pitch) pairs."""
        self.path = path
        self.terrain = terrain
        self.osc_amplitude_rad = np.asarray(osc_amplitude_rad, dtype=float)
        self.osc_freq_hz = np.asarray(osc_freq_hz, dtype=float)
        self.osc_phase_rad = np.asarray(osc_phase_rad, dtype=float)
        self.speed_ref_mps = float(speed_ref_mps)
        self.duration_s = float(duration_s)
        self.idle_end_s = float(idle_end_s)

    def pose(self, t_s: ArrayLike) -> tuple[Array, Array]:
        """Attitude (n, 3, 3) and rear-axle ground point (n, 3) at ``t_s``."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        xy = self.path.xy(t)
        psi = self.path.heading(t)
        fwd = np.stack([np.cos(psi), np.sin(psi)], axis=1)
        left = np.stack([-np.sin(psi), np.cos(psi)], axis=1)
        h = self.terrain.height
        half = 0.5 * TRACK_M * left
        front_xy = xy + WHEELBASE_M * fwd
        z_rear = 0.5 * (h(xy + half) + h(xy - half))
        z_front = 0.5 * (h(front_xy + half) + h(front_xy - half))
        dz_left = 0.5 * ((h(xy + half) - h(xy - half)) + (h(front_xy + half) - h(front_xy - half)))
        x_dir = np.column_stack([WHEELBASE_M * fwd, z_front - z_rear])
        y_dir = np.column_stack([TRACK_M * left, dz_left])
        env = self.path.speed.value(t) / self.speed_ref_mps
        phase = 2 * np.pi * self.osc_freq_hz[None, :] * t[:, None] + self.osc_phase_rad
        osc = env[:, None] * self.osc_amplitude_rad * np.sin(phase)
        R = frame_from_x_and_y(x_dir, y_dir) @ exp_so3(np.column_stack([osc, np.zeros_like(t)]))
        return R, np.column_stack([xy, z_rear])


def _ramp_time(dv: float, max_accel: float) -> float:
    return max(2.0, BLEND_PEAK_SLOPE * abs(dv) / max_accel)


def plan_path(*, duration_s: float, idle_s: float, end_still_s: float, passes: int,
              speed_mps: float, turn_speed_mps: float, turn_radius_m: float,
              max_accel_m_s2: float, heading0_rad: float, xy0_m: ArrayLike
              ) -> tuple[PlanarPath, list[tuple[float, float]]]:
    """Speed/yaw-rate plan filling ``duration_s`` exactly; also returns the cruise intervals."""
    t_up = _ramp_time(speed_mps, max_accel_m_s2)
    t_turn_dv = _ramp_time(speed_mps - turn_speed_mps, max_accel_m_s2)
    r_max = turn_speed_mps / turn_radius_m
    t_yaw_ramp = 2.5
    t_yaw_hold = np.pi / r_max - t_yaw_ramp
    if t_yaw_hold < 0.0:
        raise ValueError("tractor: turn too tight for its speed (radius/speed)")
    t_turn = 2 * t_yaw_ramp + t_yaw_hold
    fixed = idle_s + end_still_s + (passes - 1) * t_turn
    fixed += 2 * t_up if passes == 1 else 2 * t_up + 2 * (passes - 1) * t_turn_dv
    t_cruise = (duration_s - fixed) / passes
    if t_cruise < 1.0:
        need = fixed + passes
        raise ValueError(f"tractor: duration_s={duration_s} too short for {passes} passes "
                         f"(needs ≥ {need:.0f} s)")
    v = ProfileBuilder(idle_s, 0.0)
    r = ProfileBuilder(idle_s, 0.0)
    cruises = []
    for i in range(passes):
        v.to(t_up if i == 0 else t_turn_dv, speed_mps)
        cruises.append((v.t, v.t + t_cruise))
        v.hold(t_cruise)
        last = i == passes - 1
        v.to(t_up if last else t_turn_dv, 0.0 if last else turn_speed_mps)
        r.hold(v.t - r.t)
        if not last:
            sign = 1.0 if i % 2 == 0 else -1.0
            r.to(t_yaw_ramp, sign * r_max)
            r.hold(t_yaw_hold)
            r.to(t_yaw_ramp, 0.0)
            v.hold(r.t - v.t)
    v.hold(duration_s - v.t)
    r.hold(duration_s - r.t)
    return PlanarPath(v.build(), r.build(), heading0_rad, xy0_m), cruises


def make_tractor(rng: np.random.Generator, *, duration_s: float, idle_s: float,
                 end_still_s: float, passes: int, speed_mps: float | None,
                 turn_speed_mps: float | None, turn_radius_m: float | None,
                 max_accel_m_s2: float, standoff_m: float | None,
                 instrument_height_m: float) -> tuple[TractorTrajectory, Array]:
    """Plan a field run; returns the trajectory and the RTS instrument position in N."""
    v_pass = rng.uniform(2.2, 2.8) if speed_mps is None else float(speed_mps)
    v_turn = rng.uniform(1.2, 1.8) if turn_speed_mps is None else float(turn_speed_mps)
    radius = rng.uniform(5.0, 8.0) if turn_radius_m is None else float(turn_radius_m)
    if not 0.0 < v_turn <= v_pass <= 3.0:
        raise ValueError("tractor: need 0 < turn_speed_mps ≤ speed_mps ≤ 3 m/s")
    if passes < 1:
        raise ValueError("tractor: passes must be ≥ 1")
    xy0 = rng.uniform(200.0, 800.0, size=2) * rng.choice([-1.0, 1.0], size=2)
    path, cruises = plan_path(duration_s=duration_s, idle_s=idle_s, end_still_s=end_still_s,
                              passes=passes, speed_mps=v_pass, turn_speed_mps=v_turn,
                              turn_radius_m=radius, max_accel_m_s2=max_accel_m_s2,
                              heading0_rad=rng.uniform(-np.pi, np.pi), xy0_m=xy0)
    slope_dir = rng.uniform(-np.pi, np.pi)
    slope = rng.uniform(0.015, 0.04) * np.array([np.cos(slope_dir), np.sin(slope_dir)])
    waves = np.empty((3, 4))
    for i in range(3):
        k = 2 * np.pi / rng.uniform(20.0, 50.0)
        d = rng.uniform(-np.pi, np.pi)
        waves[i] = (rng.uniform(0.5, 1.0) / k, k * np.cos(d), k * np.sin(d),
                    rng.uniform(0, 2 * np.pi))
    # scale the undulations so the steepest ground met along the path is 7–9.5°
    xy_run = path.xy(np.linspace(idle_s, duration_s, 2000)) - xy0
    arg = xy_run @ waves[:, 1:3].T + waves[:, 3]
    wave_grad = (waves[:, 0] * np.cos(arg)) @ waves[:, 1:3]
    target = np.tan(rng.uniform(7.0, 9.5) * DEG)
    waves[:, 0] *= (target - np.linalg.norm(slope)) / np.max(np.linalg.norm(wave_grad, axis=1))
    bumps = []
    for t0, t1 in cruises:
        for tb in rng.uniform(t0, t1, size=2):
            psi = path.heading(np.array([tb]))[0]
            side = rng.choice([-1.0, 1.0]) * 0.5 * TRACK_M
            at = path.xy(np.array([tb]))[0] + side * np.array([-np.sin(psi), np.cos(psi)]) - xy0
            bumps.append((at[0], at[1], rng.uniform(0.03, 0.06), rng.uniform(0.6, 1.0)))
    terrain = Terrain(xy0, rng.uniform(80.0, 300.0), slope, waves, np.array(bumps))
    traj = TractorTrajectory(path, terrain, rng.uniform(0.4, 0.9, size=2) * DEG,
                             rng.uniform(1.0, 2.0, size=2), rng.uniform(0, 2 * np.pi, size=2),
                             v_pass, duration_s, idle_s)
    # RTS off the field: beyond the field's extent by a stand-off of 20–60 m
    xy_run = path.xy(np.linspace(0.0, duration_s, 400))
    centre = 0.5 * (xy_run.min(axis=0) + xy_run.max(axis=0))
    extent = float(np.max(np.linalg.norm(xy_run - centre, axis=1)))
    off = rng.uniform(20.0, 60.0) if standoff_m is None else float(standoff_m)
    beta = rng.uniform(-np.pi, np.pi)
    st_xy = centre + (extent + off) * np.array([np.cos(beta), np.sin(beta)])
    station = np.array([*st_xy, float(terrain.height(st_xy)) + instrument_height_m])
    return traj, station
