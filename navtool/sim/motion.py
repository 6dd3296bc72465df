"""Ground-truth motion: a car drive under bicycle-model kinematics (straights, turns, stops,
hills with pitch and roll) and the calibration sessions (tumble, turntable, sphere).

All motion is sampled on a uniform grid; speeds and steering follow C²-smooth
"smootherstep" transitions so that accelerations and angular rates are continuous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from navtool.sim.profiles import Vehicle

# suspension roll of the body in turns, rad per m/s² of lateral acceleration (~0.5°/m/s²)
BODY_ROLL_RAD_PER_MPS2 = 0.008


@dataclass
class Motion:
    """Truth of the vehicle frame on a uniform grid: time s, ENU position m of the frame
    origin, body→ENU rotation, and (for drives) speed m/s and road-wheel steering rad."""

    t_s: np.ndarray
    pos_n_m: np.ndarray
    rot_nv: Rotation
    speed_mps: np.ndarray | None = None
    steering_rad: np.ndarray | None = None
    static: np.ndarray | None = None  # bool: truly at rest (for calibration sessions)


def _smootherstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def _trapz(x: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative trapezoidal integral of a uniformly sampled signal, starting at 0."""
    return np.r_[0.0, np.cumsum(0.5 * (x[1:] + x[:-1]) * dt)]


def _profile(t: np.ndarray, steps: list[tuple[float, float, float]], v0: float = 0.0):
    """Sum of smooth steps (start s, duration s, change)."""
    out = np.full_like(t, v0)
    for ts, dur, dv in steps:
        out += dv * _smootherstep((t - ts) / max(dur, 1e-6))
    return out


def drive_script(
    rng: np.random.Generator,
    duration_s: float,
    veh: Vehicle,
    start_static_s: float = 15.0,
    v0: float = 0.0,
    reversing: bool = False,
):
    """Random but seeded manoeuvres → (speed steps, steering steps, static windows), from
    speed ``v0`` (then without the standstill). ``reversing``: the car backs out of its
    parking space after the first standstill and backs up at half of its stops (a parking
    lot's manoeuvres: a few metres at up to 2 m/s, steering on), as real drives start; drawn
    from a separate generator, so the rest of a seed's drive is the same."""
    sp: list[tuple[float, float, float]] = []
    st: list[tuple[float, float, float]] = []
    t = start_static_s if v0 <= 0 else 0.0
    v = v0
    stops = []
    rev = np.random.default_rng(rng.integers(2**31)) if reversing else None

    if rev is not None and v0 <= 0:
        t = _back_up(rev, sp, st, t)
    while t < duration_s - 30:
        kind = rng.choice(["cruise", "turn", "stop", "curve"], p=[0.35, 0.3, 0.15, 0.2])
        if v < 1.0 or kind == "cruise":
            target = rng.uniform(8, 25)
            dur = abs(target - v) / rng.uniform(1.0, 2.0)
            sp.append((t, dur, target - v))
            v = target
            t += dur + rng.uniform(10, 40)
        elif kind == "turn":
            target = rng.uniform(5, 9)
            dur = abs(target - v) / 1.5
            sp.append((t, dur, target - v))
            v = target
            t += dur + 1
            radius = rng.uniform(12, 30)
            delta = np.arctan(veh.wheelbase_m / radius) * rng.choice([-1, 1])
            ramp = 2.0
            hold = max(np.pi / 2 * radius / v - ramp, 0.5)
            t += _steer(st, t, ramp, hold, delta) + 2
        elif kind == "curve":
            radius = rng.uniform(150, 600)
            delta = np.arctan(veh.wheelbase_m / radius) * rng.choice([-1, 1])
            hold = rng.uniform(5, 25)
            t += _steer(st, t, 4.0, hold, delta) + 3
        else:  # stop
            t, v = t + _stop(rng, sp, stops, t, v, (1.5, 3.0), (4, 15)), 0.0
            if rev is not None and rev.uniform() < 0.5:
                t = _back_up(rev, sp, st, t)
    if v > 0:
        dur = v / 2.0
        sp.append((min(t, duration_s - dur - 5), dur, -v))
    return sp, st, stops


def _steer(st: list, t: float, ramp: float, hold: float, delta: float) -> float:
    """Steer to ``delta`` over ``ramp`` s at ``t``, hold ``hold`` s, steer back; returns the
    manoeuvre's length (s)."""
    st.append((t, ramp, delta))
    st.append((t + ramp + hold, ramp, -delta))
    return 2 * ramp + hold


def _stop(rng, sp: list, stops: list, t: float, v: float, decel, wait) -> float:
    """Brake from ``v`` at a rate drawn from ``decel`` (m/s²) and stand for a time drawn from
    ``wait`` (s), appended to the speed steps and standstills; returns its length (s)."""
    dur = v / rng.uniform(*decel)
    sp.append((t, dur, -v))
    w = rng.uniform(*wait)
    stops.append((t + dur, t + dur + w))
    return dur + w


def _back_up(rev: np.random.Generator, sp: list, st: list, t: float) -> float:
    """A reversing manoeuvre from rest at ``t`` (a few metres at 1-2 m/s, steering on),
    back to rest, appended to the speed and steering steps; returns its end."""
    vr = -rev.uniform(1.0, 2.0)
    hold = rev.uniform(1.5, 4.0)
    delta = rev.uniform(0.15, 0.4) * rev.choice([-1, 1])
    sp.append((t, 2.0, vr))
    sp.append((t + 2.0 + hold, 2.0, -vr))
    st.append((t + 0.5, 1.5, delta))
    st.append((t + 2.0 + hold, 2.0, -delta))
    return t + 4.0 + hold + rev.uniform(1.5, 3.0)


def lot_script(
    rng: np.random.Generator,
    duration_s: float,
    veh: Vehicle,
    start_static_s: float = 15.0,
    v0: float = 0.0,
    reversing: bool = False,
):
    """A parking lot's driving (speed steps, steering steps, static windows): aisles at
    3–6 m/s, right-angle turns and U-turns on 5–9 m radii at 2.5–4.5 m/s (yaw rates to
    ~50 °/s, lateral accelerations to ~4 m/s²), short stops; flat ground. ``reversing``:
    backing up at half of the stops (``_back_up``, its own generator)."""
    sp: list[tuple[float, float, float]] = []
    st: list[tuple[float, float, float]] = []
    stops = []
    rev = np.random.default_rng(rng.integers(2**31)) if reversing else None
    t = start_static_s if v0 <= 0 else 0.0
    v = v0
    while t < duration_s - 20:
        kind = rng.choice(["aisle", "turn", "uturn", "stop"], p=[0.35, 0.35, 0.15, 0.15])
        if v < 1.0 or kind == "aisle":
            target = rng.uniform(3.0, 6.0)
            dur = max(abs(target - v) / rng.uniform(0.8, 1.5), 0.5)
            sp.append((t, dur, target - v))
            v = target
            t += dur + rng.uniform(3, 10)
        elif kind in ("turn", "uturn"):
            target = rng.uniform(2.5, 4.5)
            dur = max(abs(target - v) / 1.2, 0.5)
            sp.append((t, dur, target - v))
            v = target
            t += dur + 0.5
            radius = rng.uniform(5.0, 9.0)
            delta = np.arctan(veh.wheelbase_m / radius) * rng.choice([-1, 1])
            ramp = 1.0
            angle = np.pi / 2 if kind == "turn" else np.pi
            hold = max(angle * radius / v - ramp, 0.3)
            t += _steer(st, t, ramp, hold, delta) + 1
        else:  # stop
            t, v = t + _stop(rng, sp, stops, t, v, (1.5, 2.5), (2, 8)), 0.0
            if rev is not None and rev.uniform() < 0.5:
                t = _back_up(rev, sp, st, t)
    if v > 0:
        dur = v / 2.0
        sp.append((min(t, duration_s - dur - 3), dur, -v))
    return sp, st, stops


def drive(
    rng: np.random.Generator,
    duration_s: float,
    veh: Vehicle,
    rate_hz: float = 100.0,
    start_static_s: float = 15.0,
    hills: bool = True,
    v0: float = 0.0,
    reversing: bool = False,
    lot: bool = False,
) -> Motion:
    """A car drive of ``duration_s``: bicycle model at the rear axle, hills, body roll;
    starting at rest or, with ``v0`` > 0, already moving at ``v0`` m/s (and accelerating);
    ``reversing``: with parking manoeuvres (``drive_script``; the speed is signed);
    ``lot``: a parking lot's tight turns at walking-to-jogging speeds on flat ground
    (``lot_script``)."""
    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s * rate_hz)) + 1) * dt
    if lot:
        sp, st, _ = lot_script(rng, duration_s, veh, start_static_s, v0, reversing)
        hills = False
    else:
        sp, st, _ = drive_script(rng, duration_s, veh, start_static_s, v0, reversing)
    v = _profile(t, sp, v0)
    # forward drives never go below 0; a reversing one only in its manoeuvres
    v = np.where(np.abs(v) < 1e-9, 0.0, v) if reversing else np.maximum(v, 0.0)
    delta = np.clip(_profile(t, st), -veh.max_steer_rad, veh.max_steer_rad)
    yaw_rate = v / veh.wheelbase_m * np.tan(delta)  # thesis eq. 4.3
    yaw0 = rng.uniform(-np.pi, np.pi)
    yaw = yaw0 + _trapz(yaw_rate, dt)
    s = _trapz(v, dt)
    if hills:
        lam = rng.uniform(400, 2500, 3)
        grade_max = rng.uniform(0.01, 0.02, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        amp = grade_max * lam / (2 * np.pi)
        z = np.sum(
            amp[:, None] * np.sin(2 * np.pi * s[None, :] / lam[:, None] + phase[:, None]), axis=0
        )
        z -= z[0]
        grade = np.sum(
            grade_max[:, None] * np.cos(2 * np.pi * s[None, :] / lam[:, None] + phase[:, None]),
            axis=0,
        )
    else:
        z = np.zeros_like(s)
        grade = np.zeros_like(s)
    pitch = np.arctan(grade)
    vh = v * np.cos(pitch)
    e, n = _trapz(vh * np.cos(yaw), dt), _trapz(vh * np.sin(yaw), dt)
    a_lat = v * yaw_rate
    roll = BODY_ROLL_RAD_PER_MPS2 * a_lat  # suspension roll
    # nose up is a negative rotation about y (left) in FLU
    rot = Rotation.from_euler("ZYX", np.c_[yaw, -pitch, roll])
    return Motion(t, np.c_[e, n, z], rot, v, delta, static=np.abs(v) < 1e-6)


def circles(
    rng: np.random.Generator,
    laps: float,
    veh: Vehicle,
    radius_m: float = 20.0,
    speed_mps: float = 6.0,
    rate_hz: float = 100.0,
) -> Motion:
    """Constant-radius circles on flat ground (the thesis's magnetometer session, 10.3)."""
    period = 2 * np.pi * radius_m / speed_mps
    dur = 10 + 6 + laps * period + 10
    dt = 1 / rate_hz
    t = np.arange(int(dur * rate_hz) + 1) * dt
    v = _profile(t, [(10, 6, speed_mps), (dur - 10, 4, -speed_mps)])
    delta = np.full_like(t, np.arctan(veh.wheelbase_m / radius_m))
    yaw_rate = v / veh.wheelbase_m * np.tan(delta)
    yaw = rng.uniform(-np.pi, np.pi) + _trapz(yaw_rate, dt)
    e, n = _trapz(v * np.cos(yaw), dt), _trapz(v * np.sin(yaw), dt)
    rot = Rotation.from_euler(
        "ZYX", np.c_[yaw, np.zeros_like(t), BODY_ROLL_RAD_PER_MPS2 * v * yaw_rate]
    )
    return Motion(t, np.c_[e, n, np.zeros_like(t)], rot, v, delta, static=v < 1e-6)


def pose_sequence(
    rots: Rotation, hold_s: np.ndarray, move_s: np.ndarray, rate_hz: float = 100.0
) -> Motion:
    """Hold each orientation for ``hold_s``, moving between them in ``move_s`` (smooth slerp)."""
    ts, rs, static = [], [], []
    t = 0.0
    dt = 1 / rate_hz
    for i in range(len(rots)):
        nh = int(hold_s[i] * rate_hz)
        ts.append(t + np.arange(nh) * dt)
        rs.append(np.repeat(rots[i].as_quat()[None], nh, axis=0))
        static.append(np.ones(nh, bool))
        t += nh * dt
        if i + 1 < len(rots):
            nm = int(move_s[i] * rate_hz)
            x = _smootherstep(np.arange(nm) / nm)
            sl = Slerp([0, 1], Rotation.from_quat([rots[i].as_quat(), rots[i + 1].as_quat()]))
            ts.append(t + np.arange(nm) * dt)
            rs.append(sl(x).as_quat())
            static.append(np.zeros(nm, bool))
            t += nm * dt
    tt = np.concatenate(ts)
    q = np.concatenate(rs)
    st = np.concatenate(static)
    st[1:-1] &= st[:-2] & st[2:]  # samples next to motion see it in the derivatives
    return Motion(tt, np.zeros((len(tt), 3)), Rotation.from_quat(q), static=st)


def tumble_rotations(rng: np.random.Generator, n_random: int = 12) -> Rotation:
    """Six faces (±x, ±y, ±z up) then random orientations (imu_tk's multi-position session)."""
    faces = Rotation.from_euler(
        "xyz",
        [[0, 0, 0], [180, 0, 0], [90, 0, 0], [-90, 0, 0], [0, 90, 0], [0, -90, 0]],
        degrees=True,
    )
    rnd = Rotation.random(n_random, random_state=int(rng.integers(2**31)))
    return Rotation.concatenate([faces, rnd])


def turntable_rotations(angle_deg: float = 90.0) -> tuple[Rotation, list[str]]:
    """Turns of a known angle about each body axis, forward and back (Analog Devices AN)."""
    seq = []
    labels = []
    base = {
        "z": Rotation.identity(),
        "x": Rotation.from_euler("y", -90, degrees=True),
        "y": Rotation.from_euler("x", 90, degrees=True),
    }
    for ax in "zxy":
        b = base[ax]
        # the device's ax-axis points up in b; turning about world up turns about it
        for ang in (0.0, angle_deg, 0.0):
            seq.append(Rotation.from_euler("z", ang, degrees=True) * b)
            labels.append(ax)
    return Rotation.concatenate(seq), labels


def flight(
    rng: np.random.Generator,
    duration_s: float,
    rate_hz: float = 100.0,
    rest_s: float = 10.0,
    ground: bool = False,
) -> Motion:
    """A multirotor's flight: at rest on the ground, a climb to 3–8 m, legs in any direction
    of the body (forward, sideways, diagonally) at 0.5–3 m/s with hovers between them and
    turns of the heading independent of the track, height changes, a descent and a rest.
    The attitude is the thrust's: body z along the specific force's direction (a + g up,
    the rotors' thrust with no aerodynamic drag), the heading as scripted. ``ground``: the
    same legs on flat ground, the body level (an omnidirectional, mecanum-wheeled base)."""
    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s * rate_hz)) + 1) * dt
    land = duration_s - rest_s - 6.0
    climb = rng.uniform(3.0, 8.0)
    vel = {k: [] for k in "enu"}
    vel["u"] += [(rest_s, 2.0, climb / 4.0), (rest_s + 4.0, 2.0, -climb / 4.0)]
    yaw_steps = []
    ts = rest_s + 7.0
    h = climb
    while ts + 12.0 < land:
        leg = rng.uniform(4.0, 9.0)
        ang = rng.uniform(-np.pi, np.pi)
        sp = rng.uniform(0.5, 3.0)
        for k, c in (("e", np.cos(ang)), ("n", np.sin(ang))):
            vel[k] += [(ts, 2.0, sp * c), (ts + leg, 2.0, -sp * c)]
        dz = float(np.clip(rng.uniform(-2.0, 2.0), 2.0 - h, 10.0 - h))
        vel["u"] += [(ts, 2.0, dz / leg), (ts + leg, 2.0, -dz / leg)]
        h += dz
        yaw_steps.append((ts + rng.uniform(0.0, leg), rng.uniform(2.0, 4.0),
                          rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)))  # fmt: skip
        ts += leg + 2.0 + rng.uniform(2.0, 4.0)
    vel["u"] += [(land, 2.0, -h / 5.0), (land + 5.0, 2.0, h / 5.0)]
    v = np.c_[[_profile(t, vel[k]) for k in "enu"]].T
    if ground:
        v[:, 2] = 0.0
    pos = np.c_[[_trapz(v[:, i], dt) for i in range(3)]].T
    pos[:, 2] = np.maximum(pos[:, 2], 0.0)  # (the ground: the integral's rounding below it)
    yaw = rng.uniform(-np.pi, np.pi) + _profile(t, yaw_steps)
    acc = np.gradient(v, dt, axis=0)
    z_b = (0.0 * acc if ground else acc) + np.array([0.0, 0.0, 9.81])
    z_b /= np.linalg.norm(z_b, axis=1, keepdims=True)
    x_c = np.c_[np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)]
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    rot = Rotation.from_matrix(np.stack([x_b, y_b, z_b], axis=2))
    still = (np.linalg.norm(v, axis=1) < 1e-6) & (np.abs(np.gradient(yaw, dt)) < 1e-6)
    return Motion(t, pos, rot, static=still)
