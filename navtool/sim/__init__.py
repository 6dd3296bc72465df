"""Seeded, deterministic simulator of drives and calibration sessions.

``simulate(kind, seed=…)`` returns a ``Recording`` whose ``references`` hold the ground
truth (``/ground_truth/odom``) and whose ``metadata["navtool.sim_truth"]`` holds the true
sensor parameters, so every estimator can be checked against what made the data.

Kinds: ``drive`` (car, GNSS with outages and outliers, wheel speed and steering, IMU, mag),
``tumble`` (six faces + random poses), ``gyro-turns`` (known-angle turns about each axis),
``mag-sphere`` (orientations covering the sphere), ``circles`` (a car turning circles),
``static`` (IMU at rest, for Allan variance).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from navtool import __version__
from navtool.errors import ConfigError
from navtool.geodesy import normal_gravity
from navtool.model import Origin, Recording
from navtool.sim import motion as mo
from navtool.sim.profiles import PROFILES, SensorProfile, Vehicle, draw_params
from navtool.sim.sensors import (
    EarthField,
    baro_samples,
    body_odometry_samples,
    gnss_samples,
    imu_samples,
    mag_samples,
    truth_trajectory,
    wheel_samples,
)

KINDS = (
    "drive", "lot", "tumble", "gyro-turns", "mag-sphere", "circles", "static", "flight",
    "omni",
)  # fmt: skip
TURIN = Origin(45.07, 7.68, 240.0)
T0_NS = 1_767_225_600 * 1_000_000_000  # 2026-01-01T00:00:00Z


def _outage_windows(rng, m: mo.Motion, n: int, dur: tuple[float, float]):
    """``n`` windows of random length while the car moves, spread over the drive."""
    if n <= 0:
        return []
    total = m.t_s[-1]
    if m.speed_mps is not None:
        moving = m.speed_mps > 3.0
    else:  # (a flight: its speed from the track)
        v = np.gradient(m.pos_n_m, m.t_s, axis=0)
        moving = np.linalg.norm(v, axis=1) > 0.4
    wins = []
    slots = np.linspace(60, total - dur[1] - 30, n + 1)
    for k in range(n):
        for _ in range(50):
            a = rng.uniform(slots[k], max(slots[k + 1] - dur[1], slots[k] + 1))
            d = rng.uniform(*dur)
            i = np.searchsorted(m.t_s, [a, a + d])
            seg = moving[i[0] : i[1]]
            if len(seg) and seg.mean() > 0.8:
                wins.append((float(a), float(d)))
                break
    return wins


def simulate(
    kind: str = "drive",
    seed: int = 0,
    duration_s: float = 600.0,
    profile: str | SensorProfile = "calibrated",
    n_outages: int = 2,
    outage_s: tuple[float, float] = (30.0, 60.0),
    outages: list[tuple[float, float]] | None = None,
    origin: Origin = TURIN,
    vehicle: Vehicle | None = None,
    imu_rate_hz: float | None = None,
    gnss_vel_sigma_mps: float | None = None,
) -> Recording:
    """Simulate one log. Times in the result are epoch ns from 2026-01-01 (``T0_NS``)."""
    if kind not in KINDS:
        raise ConfigError(f"unknown simulation kind '{kind}'; use one of {', '.join(KINDS)}")
    if isinstance(profile, str) and profile not in PROFILES:
        raise ConfigError(f"unknown profile '{profile}'; use {', '.join(PROFILES)}")
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    veh = vehicle or Vehicle()
    rng = np.random.default_rng(seed)
    par = draw_params(rng, prof, veh)
    rate = imu_rate_hz or prof.imu_rate_hz
    field = EarthField()
    streams: dict = {}
    extra: dict = {}
    if kind in ("drive", "lot", "circles"):
        m = (
            mo.circles(rng, 3, veh, rate_hz=rate)
            if kind == "circles"
            else mo.drive(
                rng, duration_s, veh, rate, v0=prof.start_speed_mps, reversing=prof.reversing,
                lot=kind == "lot",
            )
        )  # fmt: skip
        wins = (
            outages
            if outages is not None
            else (_outage_windows(rng, m, n_outages, outage_s) if kind != "circles" else [])
        )
        streams["wheel"] = wheel_samples(rng, m, prof, par, T0_NS)
        streams["gnss"], extra["gnss"] = gnss_samples(
            rng, m, origin, veh, prof, wins, T0_NS, gnss_vel_sigma_mps
        )
        extra["outages_s"] = wins
        extra["distance_m"] = float(np.sum(np.linalg.norm(np.diff(m.pos_n_m, axis=0), axis=1)))
    elif kind in ("flight", "omni"):
        # a multirotor (the IMU in the airframe's axes, as an autopilot's, at its centre) or
        # an omnidirectional base with the IMU at its centre
        par.mounting_xyzw = np.array([0.0, 0, 0, 1])
        veh = Vehicle(
            imu_lever_m=(0, 0, 0), gnss_lever_m=(0, 0, 0.1), imu_mounting_rpy_deg=(0, 0, 0)
        )
        m = mo.flight(rng, duration_s, rate, ground=kind == "omni")
        wins = outages if outages is not None else _outage_windows(rng, m, n_outages, outage_s)
        streams["wheel"] = body_odometry_samples(rng, m, prof, T0_NS)
        if kind == "flight":
            streams["baro"] = baro_samples(rng, m, origin, T0_NS)
        streams["gnss"], extra["gnss"] = gnss_samples(
            rng, m, origin, veh, prof, wins, T0_NS, gnss_vel_sigma_mps
        )
        extra["outages_s"] = wins
        extra["distance_m"] = float(np.sum(np.linalg.norm(np.diff(m.pos_n_m, axis=0), axis=1)))
    else:
        # calibration sessions: the IMU frame is the moving frame (no vehicle, no mounting)
        par.mounting_xyzw = np.array([0.0, 0, 0, 1])
        veh = Vehicle(imu_lever_m=(0, 0, 0), gnss_lever_m=(0, 0, 0), imu_mounting_rpy_deg=(0, 0, 0))
        if kind == "tumble":
            rots = mo.tumble_rotations(rng)
            m = mo.pose_sequence(
                rots, rng.uniform(4, 6, len(rots)), rng.uniform(2, 3, len(rots)), rate
            )
        elif kind == "gyro-turns":
            rots, labels = mo.turntable_rotations(90.0)
            m = mo.pose_sequence(rots, np.full(len(rots), 4.0), np.full(len(rots), 5.0), rate)
            extra["turn_axes"] = labels
        elif kind == "mag-sphere":
            rots = Rotation.random(60, random_state=int(rng.integers(2**31)))
            m = mo.pose_sequence(rots, np.full(60, 0.5), np.full(60, 1.5), rate)
        else:  # static
            m = mo.pose_sequence(Rotation.identity(1), np.array([duration_s]), np.zeros(1), rate)
        extra["static_windows"] = _static_windows(m)
    streams["imu"], extra["imu"] = imu_samples(rng, m, origin, veh, prof, par, T0_NS)
    if kind == "flight":
        streams["imu"] = _rotor_vibration(rng, streams["imu"], m)
    if kind == "omni":  # (a ground base's odometry has no vertical velocity or height)
        w = streams["wheel"]
        streams["wheel"] = replace(w, vel_up_mps=None, height_m=None)
    if kind != "static":
        streams["mag"] = mag_samples(rng, m, veh, prof, par, T0_NS, field)
    truth = par.to_json()
    truth.update(
        {
            "kind": kind,
            "seed": str(seed),
            "profile": json.dumps(prof.__dict__),
            "vehicle": json.dumps(veh.__dict__),
            "earth_field": json.dumps(field.__dict__),
            "gravity_mps2": repr(float(normal_gravity(origin.lat_deg, origin.alt_m))),
            "extra": json.dumps(extra),
            "navtool_version": __version__,
        }
    )
    refs = {}
    if kind in ("drive", "lot", "circles", "flight", "omni"):
        refs["/ground_truth/odom"] = truth_trajectory(m, origin, T0_NS)
    prov = {
        "sources": [f"navtool simulate {kind} --seed {seed}"],
        "notes": [],
        "origin_source": "simulator",
    }
    return Recording(
        origin=origin,
        references=refs,
        provenance=prov,
        metadata={"navtool.sim_truth": truth},
        **streams,
    )


ROTOR_VIBRATION = (0.8, 0.03)  # m/s², rad/s RMS per axis while the rotors turn


def _rotor_vibration(rng, imu, m: mo.Motion):
    """A multirotor's IMU shakes while its rotors turn (an autopilot's log: ~1 m/s² and a few
    0.01 rad/s RMS at the rotor's frequency, aliased; none landed with the motors off): white
    at the sampling rate, off the ground only."""
    fly = m.pos_n_m[:, 2] > 0.01
    fly |= ~m.static
    a, g = ROTOR_VIBRATION
    n = (len(imu), 3)
    return replace(
        imu,
        accel_b_mps2=imu.accel_b_mps2 + rng.normal(0, a, n) * fly[:, None],
        gyro_b_rps=imu.gyro_b_rps + rng.normal(0, g, n) * fly[:, None],
    )


def _static_windows(m: mo.Motion) -> list[tuple[float, float]]:
    s = m.static.astype(int)
    edges = np.diff(np.r_[0, s, 0])
    a = np.nonzero(edges == 1)[0]
    b = np.nonzero(edges == -1)[0]
    return [(float(m.t_s[i]), float(m.t_s[j - 1])) for i, j in zip(a, b)]


def sim_truth(rec: Recording) -> dict:
    """The decoded ``navtool.sim_truth`` record (arrays as numpy)."""
    raw = rec.metadata.get("navtool.sim_truth")
    if raw is None:
        raise ConfigError("this recording carries no simulator truth (navtool.sim_truth)")
    out = {}
    for k, v in raw.items():
        try:
            val = json.loads(v)
        except (json.JSONDecodeError, TypeError):
            val = v
        out[k] = np.asarray(val) if isinstance(val, list) else val
    return out
