"""What carries the IMU (``[vehicle] kind``): a ground vehicle — a car or a robot, held by the
no-sideslip constraint — or an aircraft or a hand, which are not. Said by the log itself
(an autopilot's MAV_TYPE or firmware, an aircraft driver's topics), by its odometry
(vertical motion no ground vehicle makes), or by the IMU: a multirotor's or a plane's
specific force turns with its body (thrust, lift), a ground vehicle's does not, and a hand
turns about every axis."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.model import Recording, seconds
from navtool.nav.config import FuseConfig, VehicleConfig
from navtool.nav.inputs import NavInputs
from navtool.nav.selfcheck import _moving_average
from navtool.nav.so3 import horizontal_axes
from navtool.nav.standstill import samples_still

# words in a topic that only an aircraft's driver publishes under (ardrone_autonomy,
# bebop_autonomy, tello_driver, dji_sdk, crazyflie_ros, MAVROS — mostly multirotors, though
# ArduRover speaks MAVLink too: said, with the kind that says otherwise)
AERIAL_TOPIC_WORDS = ("ardrone", "bebop", "tello", "dji_sdk", "crazyflie", "mavros", "uav",
                      "drone", "quadrotor", "multirotor", "hexacopter")  # fmt: skip
CLIMB_MPS = 0.3  # an odometry's vertical velocity (RMS while moving) no ground vehicle has


THRUST_TILT_MIN_RAD = np.radians(1.5)  # the body's tilt changes (RMS) that say anything
THRUST_RATIO_MAX = 0.5  # the specific force's share of them: an aircraft's below this


def thrust_aligned(
    t_s: np.ndarray, accel: np.ndarray, gyro: np.ndarray
) -> tuple[float, float] | None:
    """How the specific force turns with the body: (its direction's tilt changes over the
    gyro's, RMS; the gyro's, rad), or None for a log under 30 s. Both about the mean
    vertical's two horizontal axes, high-passed over 10 s (which takes a gyro bias's ramp
    out of the integrated rate). A ground vehicle or a hand tilts with gravity fixed: the
    specific force turns opposite to the body, as far or further (its accelerations add) —
    a ratio near or above 1. A multirotor's thrust and a plane's lift act along the body's z
    axis whatever it does: it tilts to accelerate, and the specific force stays with it —
    a ratio near 0 (drag adds a little). A car hardly tilts: the gyro's share stays under
    ``THRUST_TILT_MIN_RAD`` and nothing is concluded. Measured: simulated flights with rotor
    vibration 0.2–0.3, the real ground logs in ``tests/data`` 1.4–16, a hand-moved IMU 0.9."""
    t = np.asarray(t_s, float)
    if len(t) < 100 or t[-1] - t[0] < 30.0:
        return None
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-4)
    acc, gyr = np.asarray(accel, float), np.asarray(gyro, float)
    up = np.median(acc, axis=0)
    up /= max(float(np.linalg.norm(up)), 1e-9)
    E = np.c_[horizontal_axes(up)]  # (3, 2) the horizontal axes
    dt = np.r_[0.0, np.diff(t)]
    tilt = np.cumsum((gyr @ E) * dt[:, None], axis=0)
    ang = (acc @ E) / max(float(np.linalg.norm(np.median(acc, axis=0))), 1e-9)
    # both through the same 1 s average (a rotor's vibration out of the specific force: a
    # multirotor's 0.8 m/s² at 50 Hz through a quarter second left a ratio of 0.52 for its
    # tilt's 3° RMS, through a second 0.3) and the same 10 s high-pass (a noise correction
    # from the first differences took a rough-riding Husky's 1.7 to 0: its bumps are no
    # white noise)
    m, n = int(rate), int(10.0 * rate)
    keep = slice(n // 2 + m, len(t) - n // 2 - m)
    tilt, ang = _moving_average(tilt, m), _moving_average(ang, m)
    tilt = (tilt - _moving_average(tilt, n))[keep]
    ang = (ang - _moving_average(ang, n))[keep]
    g = float(np.sqrt(np.mean(np.sum(tilt**2, axis=1))))
    fr = float(np.sqrt(np.mean(np.sum(ang**2, axis=1))))
    return fr / max(g, 1e-12), g


def aerial_evidence(rec: Recording) -> str | None:
    """Why the log is an aircraft's, or None: a topic under an aircraft driver's name, a
    specific force that turns with the IMU (``thrust_aligned``), an odometry that moves
    vertically in its own frame (a ground vehicle's body follows the
    road: its vertical velocity stays near zero on any hill). (Not the fixes' heights: a
    consumer receiver's wander at a stop climbed 3 m in 5 s "in place" on a simulated car.)"""
    streams = [x for x in (rec.imu, rec.mag, rec.wheel, rec.gnss) if x is not None]
    for x in streams:
        topic = (x.topic or "").lower()
        word = next((w for w in AERIAL_TOPIC_WORDS if w in topic), None)
        if word:
            return f"its topic {x.topic} is an aircraft driver's ('{word}')"
    w = rec.wheel
    imu = rec.imu
    # (an IMU that never moves makes an odometry's "velocity" no motion: a static Xsens
    # MTi-G's own filter velocity, 0.4 m/s of noise, "moved vertically")
    moves = imu is None or not samples_still(
        seconds(imu.t_ns, int(imu.t_ns[0])), imu.accel_b_mps2, imu.gyro_b_rps
    )
    if w is not None and w.vel_up_mps is not None and moves:
        up = np.asarray(w.vel_up_mps, float)
        sp = np.sqrt(np.asarray(w.speed_mps, float) ** 2 + up**2)
        m = np.isfinite(up) & (sp > 0.3)
        if m.sum() >= 20 and float(np.sqrt(np.mean(up[m] ** 2))) > CLIMB_MPS:
            rms = float(np.sqrt(np.mean(up[m] ** 2)))
            return f"{w.topic or 'its odometry'} moves vertically ({rms:.2f} m/s RMS while moving)"
    # (not beside a wheel speed: a leaning motorcycle's specific force stays in its plane of
    # symmetry as an aircraft's in its turns, and its wheels say what it is)
    wheeled = w is not None and w.vel_left_mps is None and w.vel_up_mps is None
    if imu is not None and len(imu) >= 100 and not wheeled:
        th = thrust_aligned(seconds(imu.t_ns, int(imu.t_ns[0])), imu.accel_b_mps2, imu.gyro_b_rps)
        if th is not None and th[1] > THRUST_TILT_MIN_RAD and th[0] < THRUST_RATIO_MAX:
            return (
                f"its specific force turns with the IMU (thrust or lift: {th[0]:.2f} of the "
                f"{np.degrees(th[1]):.1f}° RMS the IMU tilts; a ground vehicle's or a hand's "
                "turns as far the other way)"
            )
    return None


def aircraft_levers(cfg: FuseConfig, warnings: list[str]) -> FuseConfig:
    """A drone's lever arms at 0 when they are a car's defaults (IMU 1.2 m ahead of and
    0.5 m above a rear axle): an aircraft's IMU sits at its centre, the frame its pose is
    given for (an autopilot's, an aircraft driver's odometry), and the antenna's offset,
    unknown, is estimated from 0. With the car's, the output point sat 0.5 m below the IMU
    and the lever state's convergence moved a simulated flight's height 0.45 m off its
    altimeter's."""
    v, d = cfg.vehicle, VehicleConfig()
    if v.kind != "drone" or (v.imu_lever_m, v.gnss_lever_m) != (d.imu_lever_m, d.gnss_lever_m):
        return cfg
    warnings.append(
        "the drone's IMU taken at its centre and the antenna's offset from it as unknown "
        "(lever arms 0 for the car's defaults); set [vehicle] imu_lever_m / gnss_lever_m"
    )
    # (the IMU's held there: the airframe's frame is the IMU's, no lever to estimate)
    cfg = replace(cfg, noise=replace(cfg.noise, imu_lever_sigma_m=1e-6))
    return cfg.with_vehicle(imu_lever_m=(0.0, 0.0, 0.0), gnss_lever_m=(0.0, 0.0, 0.0))


def kind_from_log(rec, cfg: FuseConfig, warnings: list[str]) -> FuseConfig:
    """``[vehicle] kind = "auto"`` and the log says what it is (an autopilot log's MAV_TYPE,
    an ArduPilot firmware: ``navtool.vehicle`` metadata; an aircraft's topics, odometry or
    specific force: ``aerial_evidence``): that kind, said so. A multirotor or a plane
    flying smoothly turns no faster about its horizontal axes than a car, and the
    no-sideslip constraint would hold its sideways and vertical velocity at zero through a
    GNSS outage (its odometry's too: a drone's forward speed with the constraint flew it
    only forward)."""
    if cfg.vehicle.kind != "auto":
        return cfg
    said = (rec.metadata or {}).get("navtool.vehicle") or {}
    kind = said.get("kind")
    if kind not in ("car", "robot", "drone", "handheld"):
        why = aerial_evidence(rec)
        if why is None:
            return cfg
        warnings.append(
            f'the log is an aircraft\'s: {why}; fused as [vehicle] kind = "drone" (no '
            "no-sideslip constraint; the IMU in the airframe's axes); set [vehicle] kind "
            '= "robot" or "car" if it is a ground vehicle'
        )
        return replace(cfg, vehicle=replace(cfg.vehicle, kind="drone"))
    what = {
        "drone": ": no no-sideslip constraint",
        "robot": ": a ground vehicle, held by the no-sideslip constraint",
    }.get(kind, "")
    what += "; the autopilot's body axes are the vehicle's (no mounting screen)"
    warnings.append(
        f'{said.get("source", "the log")}: fused as [vehicle] kind = "{kind}"{what}; '
        "set [vehicle] kind to say otherwise"
    )
    return replace(cfg, vehicle=replace(cfg.vehicle, kind=kind))


def vehicle_kind(inp: NavInputs, cfg: FuseConfig, warnings: list[str]) -> FuseConfig:
    """Resolve ``[vehicle] kind = "auto"``: a ground vehicle (the no-sideslip constraint
    applies) unless the IMU turns about its horizontal axes like a hand or an aircraft."""
    from navtool.nav.selfcheck import TUMBLING_RPS, tilt_rate_rps

    if cfg.vehicle.kind != "auto":
        return cfg
    r = tilt_rate_rps(inp.t_imu, inp.accel, inp.gyro)
    kind = "car" if r <= TUMBLING_RPS else "handheld"
    if kind == "handheld" and not inp.has_wheel:
        warnings.append(
            f"the IMU turns about its horizontal axes ({r:.2f} rad/s RMS, a ground vehicle's "
            "stays under 0.1): fused as a handheld/aerial device, without the no-sideslip "
            'constraint; set [vehicle] kind = "car" (or "robot", "drone") to say what it is'
        )
    return replace(cfg, vehicle=replace(cfg.vehicle, kind=kind))
