"""The pole scenario (paper section 6.3): a hand-held rod tilted about its fixed tip.

The rod's attitude is built physically, never from ZYX angles: the tilt is a signed angle τ
towards the azimuth α (CCW from +x_N), i.e. the rod axis is the minimal rotation of +z_N by τ
about ``ẑ × (cos α, sin α, 0)``; that is composed with a rotation about the rod axis by the
initial heading ψ₀, the hand's twist and a *no-spin* term. The no-spin term
``∫(1 − cos τ)·α̇ dt`` cancels the spin that the minimal rotation alone would have while the rod
circles, so with ``twist_deg = 0`` the body rate about the rod axis (ω·z_B) is exactly zero,
as for a rod that is only tilted, never turned. ZYX yaw still changes then (geometry).

Motions "axes", "diagonal", "circling" and "mixed" are the historical ones (their draws are
unchanged). The motions a person makes with a pole are added on top: "rocking" (quick swings
in one plane), "wander" (slow drifting tilts), "pumping" (small quick tilts about a leaning
pole), "pauses" (a move, then holding still for seconds), "walkaround" (the operator walks
round the pole holding it, so the rod turns about its own axis with the tilt azimuth) and
"person" (all of them and circling in random order). Twist is added to any of them.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prism_ecu.sim.profiles import (
    BLEND_PEAK_SLOPE,
    BlendProfile,
    CumulativeIntegral,
    ProfileBuilder,
)
from prism_ecu.sim.trajectory import exp_so3, rot_z_stack

Array = NDArray[np.float64]
DEG = np.pi / 180.0

MOTIONS = ("axes", "diagonal", "circling", "mixed", "rocking", "wander", "pumping", "pauses",
           "walkaround", "person")
PERSON_MOTIONS = ("rocking", "wander", "pumping", "pauses", "walkaround")
LEVER_ARM_IMU_TO_PRISM_M = (0.0, 0.0, 0.0756)
LEVER_ARM_IMU_TO_POI_M = (0.0, 0.0, -0.992)


class PoleTrajectory:
    """Rod with its tip (the POI) fixed at ``poi_n_m``; see the module docstring."""

    def __init__(self, tilt: BlendProfile, heading_rad: float, poi_n_m: ArrayLike,
                 twist_amplitude_rad: float, twist_envelope: BlendProfile,
                 twist_freqs_hz: tuple[float, float], twist_phases_rad: tuple[float, float],
                 duration_s: float, idle_end_s: float,
                 follow: BlendProfile | None = None,
                 tip_moves: tuple[tuple[float, float, float, float], ...] = ()) -> None:
        """``tilt`` is a 2-vector profile ``(τ, α)`` in rad; the twist is two sinusoids under
        ``twist_envelope`` (0 while idle); ``follow`` an extra turn about the rod axis (rad),
        e.g. of an operator walking round the pole (None: none); ``tip_moves`` the operator
        carrying the pole to a new point, see :func:`tip_offset_m`."""
        self.follow = follow
        self.tip_moves = tuple(tip_moves)
        self.tilt = tilt
        self.heading_rad = float(heading_rad)
        self.poi_n_m = np.asarray(poi_n_m, dtype=float).reshape(3)
        self.twist_amplitude_rad = float(twist_amplitude_rad)
        self.twist_envelope = twist_envelope
        self.twist_freqs_hz = twist_freqs_hz
        self.twist_phases_rad = twist_phases_rad
        self.duration_s = float(duration_s)
        self.idle_end_s = float(idle_end_s)
        self._no_spin = CumulativeIntegral(self._no_spin_rate, tilt.times_s)

    def _no_spin_rate(self, t: Array) -> Array:
        tau = self.tilt.value(t)[..., 0]
        alpha_dot = self.tilt.derivative(t)[..., 1]
        return 2.0 * np.sin(0.5 * tau) ** 2 * alpha_dot  # (1 − cos τ)·α̇

    def twist_rad(self, t_s: ArrayLike) -> Array:
        """The hand's rotation of the rod about its own axis (rad) at ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        (f1, f2), (p1, p2) = self.twist_freqs_hz, self.twist_phases_rad
        dt = t - self.idle_end_s
        wave = (0.6 * np.sin(2 * np.pi * f1 * dt + p1) + 0.4 * np.sin(2 * np.pi * f2 * dt + p2))
        return self.twist_amplitude_rad * self.twist_envelope.value(t) * wave

    def pose(self, t_s: ArrayLike) -> tuple[Array, Array]:
        """Attitude (n, 3, 3) and the fixed POI (n, 3) at ``t_s``."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        ta = self.tilt.value(t)
        tau, alpha = ta[:, 0], ta[:, 1]
        tilt_vec = tau[:, None] * np.stack([-np.sin(alpha), np.cos(alpha), np.zeros_like(tau)],
                                           axis=1)
        spin = self.heading_rad + self._no_spin(t) + self.twist_rad(t)
        if self.follow is not None:
            spin = spin + self.follow.value(t)
        R = exp_so3(tilt_vec) @ rot_z_stack(spin)
        return R, self.poi_n_m + tip_offset_m(self.tip_moves, t)


TIP_LIFT_M = 0.1
"""How high the tip is carried while the operator walks to the next point."""


def tip_offset_m(tip_moves: tuple[tuple[float, float, float, float], ...], t_s: Array
                 ) -> Array:
    """Tip displacement (n, 3) from the first point after ``tip_moves``.

    Each move ``(t_start_s, duration_s, dx_m, dy_m)`` carries the tip (lifted by
    :data:`TIP_LIFT_M` half-way) to a point ``(dx, dy)`` further along a minimum-jerk path
    ``10u³ − 15u⁴ + 6u⁵`` (zero velocity and acceleration at both ends: the tip is set down
    and stays there), so the IMU sees the walk's accelerations; the rod keeps its hand motion.
    """
    out = np.zeros((t_s.size, 3))
    for t0, dur, dx, dy in tip_moves:
        u = np.clip((t_s - t0) / dur, 0.0, 1.0)
        s = u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
        out[:, 0] += dx * s
        out[:, 1] += dy * s
        out[:, 2] += TIP_LIFT_M * 64.0 * (u * (1.0 - u)) ** 3  # C² bump, 1 at u = ½
    return out


# --- motion planning --------------------------------------------------------------------------

def _swings(rng: np.random.Generator, azimuths: tuple[float, ...], max_tilt: float,
            first_min: float) -> list[tuple[float, float]]:
    """Back-and-forth along each azimuth: +A, −A, 0 (the rod passes through vertical)."""
    out: list[tuple[float, float]] = []
    for k, az in enumerate(azimuths):
        lo = first_min if k == 0 else 20.0 * DEG
        out += [(0.0, az), (rng.uniform(lo, max_tilt), az),
                (-rng.uniform(20.0 * DEG, max_tilt), az), (0.0, az)]
    return out


def _circles(rng: np.random.Generator, max_tilt: float) -> list[tuple[float, float]]:
    """Tilt up, circle ≥ 1 turn one way, change the tilt, circle ≥ 1 turn back, come upright."""
    top = min(40.0 * DEG, max_tilt)
    a0 = rng.uniform(-np.pi, np.pi)
    t1, t2 = rng.uniform(10.0 * DEG, top, size=2)
    a1 = a0 + 2 * np.pi * rng.uniform(1.0, 1.25) * rng.choice([-1.0, 1.0])
    a2 = a1 - np.sign(a1 - a0) * 2 * np.pi * rng.uniform(1.0, 1.25)
    return [(0.0, a0), (t1, a0), (t1, a1), (t2, a1), (t2, a2), (0.0, a2)]


def _wander(rng: np.random.Generator, max_tilt: float, first_min: float
            ) -> list[tuple[float, float]]:
    """Free hand moves between random tilt states, then upright."""
    a = rng.uniform(-np.pi, np.pi)
    out = [(0.0, a)]
    for k in range(int(rng.integers(3, 6))):
        a += rng.uniform(-100.0, 100.0) * DEG
        out.append((rng.uniform(first_min if k == 0 else 10.0 * DEG, max_tilt), a))
    return [*out, (0.0, a)]


Target = tuple[float, ...]
"""(τ, α) of the historical motions, or (τ, α, min move s, hold s, follow turn rad)."""


def _rocking(rng: np.random.Generator, max_tilt: float) -> list[Target]:
    """Quick swings to both sides in one vertical plane, through upright."""
    a = rng.uniform(-np.pi, np.pi)
    amp = rng.uniform(8.0 * DEG, min(35.0 * DEG, max_tilt))
    out: list[Target] = []
    for _ in range(int(rng.integers(3, 8))):
        out += [(amp * rng.uniform(0.7, 1.0), a, 0.5, 0.0, 0.0),
                (-amp * rng.uniform(0.7, 1.0), a, 0.5, 0.0, 0.0)]
    return [*out, (0.0, a, 0.5, 0.0, 0.0)]


def _slow_wander(rng: np.random.Generator, max_tilt: float) -> list[Target]:
    """Slow drifts of a lightly held pole: small tilts, seconds per move."""
    a = rng.uniform(-np.pi, np.pi)
    out: list[Target] = []
    for _ in range(int(rng.integers(3, 7))):
        a += rng.uniform(-60.0, 60.0) * DEG
        out.append((rng.uniform(2.0 * DEG, min(25.0 * DEG, max_tilt)), a,
                    rng.uniform(2.0, 4.0), 0.0, 0.0))
    return [*out, (0.0, a, 2.0, 0.0, 0.0)]


def _pumping(rng: np.random.Generator, max_tilt: float) -> list[Target]:
    """Small quick tilts (±3–8°) about a leaning pole, about 1 Hz."""
    a = rng.uniform(-np.pi, np.pi)
    base = rng.uniform(5.0 * DEG, min(30.0 * DEG, max_tilt))
    d = rng.uniform(3.0 * DEG, 8.0 * DEG)
    out: list[Target] = [(base, a, 1.0, 0.0, 0.0)]
    for _ in range(int(rng.integers(4, 10))):
        out += [(min(base + d, max_tilt), a, 0.35, 0.0, 0.0), (base - d, a, 0.35, 0.0, 0.0)]
    return [*out, (0.0, a, 1.0, 0.0, 0.0)]


def _pauses(rng: np.random.Generator, max_tilt: float) -> list[Target]:
    """Move to a tilt and hold it still for 1–4 s, a few times."""
    a = rng.uniform(-np.pi, np.pi)
    out: list[Target] = []
    for _ in range(int(rng.integers(2, 5))):
        a += rng.uniform(-90.0, 90.0) * DEG
        out.append((rng.uniform(5.0 * DEG, max_tilt), a, 1.2, rng.uniform(1.0, 4.0), 0.0))
    return [*out, (0.0, a, 1.2, rng.uniform(1.0, 3.0), 0.0)]


def _walkaround(rng: np.random.Generator, max_tilt: float) -> list[Target]:
    """The operator walks round the pole holding it: the tilt azimuth and the rod turn along."""
    a = rng.uniform(-np.pi, np.pi)
    tau = rng.uniform(3.0 * DEG, min(15.0 * DEG, max_tilt))
    turn = rng.uniform(np.pi, 2.2 * np.pi) * rng.choice([-1.0, 1.0])
    walk_s = BLEND_PEAK_SLOPE * abs(turn) / (40.0 * DEG)  # ≤ 40 °/s about the rod
    return [(tau, a, 1.5, 0.0, 0.0), (tau, a + turn, walk_s, 0.0, turn),
            (0.0, a + turn, 1.5, 0.0, 0.0)]


def _person_block(rng: np.random.Generator, name: str, max_tilt: float) -> list[Target]:
    if name == "rocking":
        return _rocking(rng, max_tilt)
    if name == "wander":
        return _slow_wander(rng, max_tilt)
    if name == "pumping":
        return _pumping(rng, max_tilt)
    if name == "pauses":
        return _pauses(rng, max_tilt)
    if name == "walkaround":
        return _walkaround(rng, max_tilt)
    return [(*t, 1.2, 0.0, 0.0) for t in _circles(rng, max_tilt)]


def _targets(rng: np.random.Generator, motion: str, heading: float, max_tilt: float
             ) -> Iterator[Target]:
    """Endless stream of (τ, α) targets for ``motion``."""
    q = np.pi / 4.0
    strong = min(45.0 * DEG, max_tilt)
    while True:
        if motion == "axes":
            yield from _swings(rng, (heading, heading + 2 * q), max_tilt, strong)
        elif motion == "diagonal":
            yield from _swings(rng, (heading + q, heading - q), max_tilt, strong)
        elif motion == "circling":
            yield from _circles(rng, max_tilt)
        elif motion in PERSON_MOTIONS:
            yield from _person_block(rng, motion, max_tilt)
        elif motion == "person":
            for k in rng.permutation(len(PERSON_MOTIONS) + 1):
                name = PERSON_MOTIONS[k] if k < len(PERSON_MOTIONS) else "circling"
                yield from _person_block(rng, name, max_tilt)
        else:
            for block in rng.permutation(4):
                if block == 0:
                    axes = (heading, heading + 2 * q)[:: int(rng.choice([-1, 1]))]
                    yield from _swings(rng, axes, max_tilt, strong)
                elif block == 1:
                    yield from _swings(rng, (heading + q, heading - q), max_tilt, strong)
                elif block == 2:
                    yield from _circles(rng, max_tilt)
                else:
                    yield from _wander(rng, max_tilt, strong)


def _move_time(a: Array, b: Array, rate: float) -> float:
    """Blend duration keeping the rod axis' angular speed ≤ ``rate`` (≥ 0.4 s)."""
    path = abs(b[0] - a[0]) + np.sin(max(abs(a[0]), abs(b[0]))) * abs(b[1] - a[1])
    return max(0.4 if path == 0.0 else 1.2, BLEND_PEAK_SLOPE * path / rate)


def plan_tilt(rng: np.random.Generator, motion: str, heading_rad: float, idle_s: float,
              motion_end_s: float, max_tilt_rad: float, max_rate_rad_s: float
              ) -> tuple[BlendProfile, BlendProfile | None]:
    """Tilt profile ``(τ, α)``: upright to ``idle_s``, hand moves, upright by ``motion_end_s``.

    Also returns the follow-turn profile (knots at the same times) when the motion has one,
    else None.
    """
    b = ProfileBuilder(idle_s, [0.0, heading_rad])
    follow = [0.0]
    targets = _targets(rng, motion, heading_rad, max_tilt_rad)
    while True:
        raw = next(targets)
        tgt = np.array(raw[:2])
        rate = rng.uniform(min(30.0 * DEG, max_rate_rad_s), max_rate_rad_s)
        pause = rng.uniform(0.0, 0.6) if rng.random() < 0.4 else 0.0
        if len(raw) == 2:  # historical motions: unchanged timing
            t_move, hold_s, turn = _move_time(b.last, tgt, rate), 0.0, 0.0
        else:
            path = abs(tgt[0] - b.last[0]) + np.sin(max(abs(tgt[0]), abs(b.last[0]))) * abs(
                tgt[1] - b.last[1])
            t_move = max(raw[2], BLEND_PEAK_SLOPE * path / max_rate_rad_s)
            hold_s, turn = raw[3], raw[4]
        t_back = _move_time(tgt, np.array([0.0, tgt[1]]), max_rate_rad_s)
        if b.t + pause + t_move + hold_s + t_back > motion_end_s:
            break
        for dt, value, f in ((pause, None, 0.0), (t_move, tgt, turn), (hold_s, None, 0.0)):
            n_before = len(b.times)
            if value is None:
                b.hold(dt)
            else:
                b.to(dt, value)
            if len(b.times) > n_before:
                follow.append(follow[-1] + f)
    if b.last[0] != 0.0:
        back = np.array([0.0, b.last[1]])
        b.to(_move_time(b.last, back, max_rate_rad_s), back)
        follow.append(follow[-1])
    if motion_end_s - b.t > 0.0:
        b.hold(motion_end_s - b.t)
        follow.append(follow[-1])
    profile = b.build()
    if not any(follow):
        return profile, None
    return profile, BlendProfile(profile.times_s, np.asarray(follow))


def make_pole(rng: np.random.Generator, *, motion: str, duration_s: float, idle_s: float,
              end_still_s: float, twist_deg: float, max_tilt_deg: float,
              max_tilt_rate_deg_s: float, poi_n_m: ArrayLike,
              tip_moves: tuple[tuple[float, float, float, float], ...] = ()) -> PoleTrajectory:
    """Plan a pole run; all randomness (heading, moves, twist phases) comes from ``rng``."""
    if motion not in MOTIONS:
        raise ValueError(f"pole: motion must be one of {MOTIONS}, got {motion!r}")
    if not 0.0 < max_tilt_deg <= 80.0:
        raise ValueError(f"pole: max_tilt_deg must be in (0, 80], got {max_tilt_deg}")
    motion_end = duration_s - end_still_s
    if motion_end - idle_s < 5.0:
        raise ValueError("pole: duration_s leaves < 5 s of motion after idle_s and end_still_s")
    heading = rng.uniform(-np.pi, np.pi)
    tilt, follow = plan_tilt(rng, motion, heading, idle_s, motion_end, max_tilt_deg * DEG,
                             max_tilt_rate_deg_s * DEG)
    ramp = min(2.0, 0.25 * (motion_end - idle_s))
    env = BlendProfile([idle_s, idle_s + ramp, motion_end - ramp, motion_end],
                       [0.0, 1.0, 1.0, 0.0])
    freqs = (float(rng.uniform(0.08, 0.2)), float(rng.uniform(0.3, 0.5)))
    phases = (float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi)))
    for move in tip_moves:
        if len(move) != 4 or not all(np.isfinite(move)):
            raise ValueError(f"pole: a tip move is (t_start_s, duration_s, dx_m, dy_m), "
                             f"got {move!r}")
        if not (idle_s < move[0] and move[1] > 0.0 and move[0] + move[1] <= motion_end):
            raise ValueError(f"pole: tip move {move!r} must start after idle_s and end before "
                             "duration_s − end_still_s, with duration_s > 0")
    moves = tuple((float(m[0]), float(m[1]), float(m[2]), float(m[3])) for m in tip_moves)
    return PoleTrajectory(tilt, heading, poi_n_m, twist_deg * DEG, env, freqs, phases,
                          duration_s, idle_s, follow, moves)
