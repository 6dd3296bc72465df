"""Sensor models: truth motion → raw IMU, magnetometer, wheel and GNSS streams.

IMU (at the lever arm, through the mounting rotation): specific force
``f_b = R_bn (a_n − g_n(p) + 2 Ω_ie × v_n)`` and rate ``ω_ib_b = ω_nb_b + R_bn Ω_ie`` in the
Earth-fixed ENU frame (the same mechanization ``navtool.nav`` integrates), then
``raw = inv(M) @ true + offset + drift + noise``, saturation and quantization.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.geodesy import GravityField, altitude_pressure_pa, earth_rate_n, enu_to_geodetic
from navtool.model import (
    BaroSamples,
    GnssFixes,
    ImuSamples,
    MagSamples,
    Origin,
    Trajectory,
    WheelOdometry,
)
from navtool.sim.motion import Motion
from navtool.sim.profiles import SensorProfile, TrueParams, Vehicle


@dataclass(frozen=True)
class EarthField:
    """Geomagnetic field at the site: total intensity T, inclination and declination deg.
    Default: Turin (WMM-2025 ≈ 46.9 µT, I ≈ 60.9°, D ≈ 3.3°)."""

    total_T: float = 46.9e-6
    inclination_deg: float = 60.9
    declination_deg: float = 3.3

    def vector_n(self) -> np.ndarray:
        i, d = np.radians(self.inclination_deg), np.radians(self.declination_deg)
        h = self.total_T * np.cos(i)
        return np.array([h * np.sin(d), h * np.cos(d), -self.total_T * np.sin(i)])


def _diff(x: np.ndarray, dt: float) -> np.ndarray:
    return np.gradient(x, dt, axis=0)


def imu_truth(m: Motion, origin: Origin, veh: Vehicle, mounting: Rotation):
    """True specific force and angular rate in the IMU frame, and the IMU's rotation."""
    dt = float(m.t_s[1] - m.t_s[0])
    lever = np.asarray(veh.imu_lever_m)
    p = m.pos_n_m + m.rot_nv.apply(lever)
    rot_nb = m.rot_nv * mounting
    v = _diff(p, dt)
    a = _diff(v, dt)
    g = GravityField(origin)(p)
    om = earth_rate_n(origin)
    f_n = a - g + 2 * np.cross(om, v)
    f_b = rot_nb.inv().apply(f_n)
    # body rate from central differences of the attitude, + Earth rate seen in the body
    q = rot_nb
    w = np.zeros((len(m.t_s), 3))
    rel = (q[:-2].inv() * q[2:]).as_rotvec() / (2 * dt)
    w[1:-1] = rel
    w[0] = (q[0].inv() * q[1]).as_rotvec() / dt
    w[-1] = (q[-2].inv() * q[-1]).as_rotvec() / dt
    w_b = w + rot_nb.inv().apply(om)
    return f_b, w_b, rot_nb, p, v


def imu_samples(
    rng, m: Motion, origin: Origin, veh: Vehicle, prof: SensorProfile, par: TrueParams, t0_ns: int
) -> tuple[ImuSamples, dict]:
    mounting = Rotation.from_quat(par.mounting_xyzw)
    f_b, w_b, rot_nb, _, _ = imu_truth(m, origin, veh, mounting)
    n = len(m.t_s)
    dt = float(m.t_s[1] - m.t_s[0])
    rate = 1 / dt
    a_drift = np.cumsum(rng.normal(0, prof.accel_bias_rw_mps2_rts * np.sqrt(dt), (n, 3)), axis=0)
    g_drift = np.cumsum(rng.normal(0, prof.gyro_bias_rw_rps_rts * np.sqrt(dt), (n, 3)), axis=0)
    acc = (
        f_b @ np.linalg.inv(par.accel_matrix).T
        + par.accel_offset_mps2
        + a_drift
        + rng.normal(0, prof.accel_nd_mps2_rthz * np.sqrt(rate), (n, 3))
    )
    gyr = (
        w_b @ np.linalg.inv(par.gyro_matrix).T
        + par.gyro_bias_rps
        + g_drift
        + rng.normal(0, prof.gyro_nd_rps_rthz * np.sqrt(rate), (n, 3))
    )
    sat = {
        "accel": int(np.sum(np.abs(acc) > prof.accel_range_mps2)),
        "gyro": int(np.sum(np.abs(gyr) > prof.gyro_range_rps)),
    }
    acc = np.clip(acc, -prof.accel_range_mps2, prof.accel_range_mps2)
    gyr = np.clip(gyr, -prof.gyro_range_rps, prof.gyro_range_rps)
    acc = np.round(acc / prof.accel_lsb_mps2) * prof.accel_lsb_mps2
    gyr = np.round(gyr / prof.gyro_lsb_rps) * prof.gyro_lsb_rps
    t_ns = t0_ns + np.round(m.t_s * 1e9).astype(np.int64)
    extra = {
        "saturated": sat,
        "accel_bias_drift_end": a_drift[-1].tolist(),
        "gyro_bias_drift_end": g_drift[-1].tolist(),
        "gyro_bias_drift_rms": float(np.sqrt(np.mean(g_drift**2))),
    }
    return ImuSamples(t_ns, acc, gyr, frame_id="imu_link", topic="/imu"), extra


def mag_samples(
    rng,
    m: Motion,
    veh: Vehicle,
    prof: SensorProfile,
    par: TrueParams,
    t0_ns: int,
    field: EarthField,
) -> MagSamples:
    mounting = Rotation.from_quat(par.mounting_xyzw)
    step = max(int(round((1 / (m.t_s[1] - m.t_s[0])) / prof.mag_rate_hz)), 1)
    idx = np.arange(0, len(m.t_s), step)
    rot_nb = (m.rot_nv * mounting)[idx]
    b = rot_nb.inv().apply(field.vector_n())
    raw = b @ np.linalg.inv(par.mag_soft_iron).T + par.mag_hard_iron_T
    raw += rng.normal(0, prof.mag_noise_T, raw.shape)
    t_ns = t0_ns + np.round(m.t_s[idx] * 1e9).astype(np.int64)
    return MagSamples(t_ns, raw, frame_id="imu_link", topic="/mag")


def wheel_samples(
    rng, m: Motion, prof: SensorProfile, par: TrueParams, t0_ns: int
) -> WheelOdometry:
    step = max(int(round((1 / (m.t_s[1] - m.t_s[0])) / prof.wheel_rate_hz)), 1)
    idx = np.arange(0, len(m.t_s), step)
    v = m.speed_mps[idx] * par.odo_scale + rng.normal(0, prof.wheel_noise_mps, len(idx))
    v = np.where(np.abs(m.speed_mps[idx]) < 1e-6, 0.0, v)  # a stopped wheel reads exactly zero
    if not prof.wheel_speed_signed:
        v = np.abs(v)
    v = np.round(v / prof.wheel_quant_mps) * prof.wheel_quant_mps
    d = prof.steering_ratio * (
        m.steering_rad[idx]
        + par.steering_offset_rad
        + rng.normal(0, prof.steering_noise_rad, len(idx))
    )
    t_ns = t0_ns + np.round(m.t_s[idx] * 1e9).astype(np.int64)
    return WheelOdometry(t_ns, v, steering_rad=d, frame_id="base_link", topic="/wheel")


ALTIMETER_SIGMA_M = 0.05  # a drone's sonar altimeter (the AR.Drone's ultrasound)


def body_odometry_samples(rng, m: Motion, prof: SensorProfile, t0_ns: int) -> WheelOdometry:
    """A drone's (or visual) odometry: the velocity in the vehicle's own frame, all three
    components, and its yaw rate, at ``wheel_rate_hz`` with ``wheel_noise_mps`` white
    noise per axis (zero at rest), and its pose's height from the take-off (an altimeter:
    ``ALTIMETER_SIGMA_M`` white)."""
    dt = float(m.t_s[1] - m.t_s[0])
    step = max(int(round((1 / dt) / prof.wheel_rate_hz)), 1)
    idx = np.arange(0, len(m.t_s), step)
    v_b = m.rot_nv[idx].inv().apply(_diff(m.pos_n_m, dt)[idx])
    v_b += rng.normal(0, prof.wheel_noise_mps, v_b.shape)
    v_b[m.static[idx]] = 0.0  # landed: a flow sensor or VIO on the ground reads zero
    rel = m.rot_nv[np.maximum(idx - 1, 0)].inv() * m.rot_nv[np.minimum(idx + 1, len(m.t_s) - 1)]
    w_z = rel.as_rotvec()[:, 2] / (2 * dt)
    t_ns = t0_ns + np.round(m.t_s[idx] * 1e9).astype(np.int64)
    h = m.pos_n_m[idx, 2] + rng.normal(0, ALTIMETER_SIGMA_M, len(idx))
    return WheelOdometry(
        t_ns, v_b[:, 0], yaw_rate_rps=w_z, frame_id="base_link", topic="/odom",
        vel_left_mps=v_b[:, 1], vel_up_mps=v_b[:, 2], height_m=h - h[0],
    )  # fmt: skip


BARO_SIGMA_M = 0.15  # a MEMS barometer's white noise, as height (MS5611 at 50 Hz: ~0.1 m)
BARO_DRIFT_M_RTS = 0.02  # … and its slow drift (weather, temperature), m/√s


def baro_samples(rng, m: Motion, origin: Origin, t0_ns: int, rate_hz: float = 20.0):
    """A barometer's static pressure (Pa) at the vehicle's height above the origin's: the
    U.S. Standard Atmosphere's troposphere, its height noise ``BARO_SIGMA_M`` white and a
    random walk of ``BARO_DRIFT_M_RTS``."""
    dt = float(m.t_s[1] - m.t_s[0])
    step = max(int(round((1 / dt) / rate_hz)), 1)
    idx = np.arange(0, len(m.t_s), step)
    drift = np.cumsum(rng.normal(0, BARO_DRIFT_M_RTS * np.sqrt(step * dt), len(idx)))
    h = origin.alt_m + m.pos_n_m[idx, 2] + drift + rng.normal(0, BARO_SIGMA_M, len(idx))
    p = altitude_pressure_pa(h)
    t_ns = t0_ns + np.round(m.t_s[idx] * 1e9).astype(np.int64)
    return BaroSamples(t_ns, p, frame_id="baro", topic="/baro")


def gnss_samples(
    rng,
    m: Motion,
    origin: Origin,
    veh: Vehicle,
    prof: SensorProfile,
    outages: list[tuple[float, float]],
    t0_ns: int,
    vel_sigma_mps: float | None = None,
) -> tuple[GnssFixes, dict]:
    """Fixes at the antenna at ``gnss_rate_hz``; outage windows give no-fix or < 4-satellite
    fixes; a small fraction of the rest are multipath outliers (10–40 m) with an unchanged
    covariance. Profiles may add a first-order Gauss–Markov error (the receiver's wandering
    error: σ, τ), multipath steps and a latency (the fix at stamp t is where the antenna was
    at t − latency). With ``vel_sigma_mps``, also the antenna's ENU velocity (Doppler) with
    that white noise (none in outages)."""
    rate = 1 / (m.t_s[1] - m.t_s[0])
    step = max(int(round(rate / prof.gnss_rate_hz)), 1)
    lag = int(round(prof.gnss_latency_s * rate))
    idx = np.arange(lag, len(m.t_s), step)
    t = m.t_s[idx]
    src = idx - lag  # where the antenna was when the receiver measured
    p = m.pos_n_m[src] + m.rot_nv[src].apply(np.asarray(veh.gnss_lever_m))
    sh, sv = prof.gnss_sigma_h_m, prof.gnss_sigma_v_m
    err = rng.normal(0, 1, (len(idx), 3)) * [sh, sh, sv]
    if prof.gnss_gm_sigma_h_m > 0 or prof.gnss_gm_sigma_v_m > 0:
        phi = np.exp(-(step / rate) / prof.gnss_gm_tau_s)
        sig = np.array([prof.gnss_gm_sigma_h_m, prof.gnss_gm_sigma_h_m, prof.gnss_gm_sigma_v_m])
        w = rng.normal(0, 1, (len(idx), 3)) * sig * np.sqrt(1 - phi * phi)
        gm = np.empty_like(w)
        gm[0] = rng.normal(0, 1, 3) * sig
        for i in range(1, len(idx)):
            gm[i] = phi * gm[i - 1] + w[i]
        err += gm
    n_mp = rng.poisson(prof.gnss_multipath_per_h * t[-1] / 3600.0)
    for _ in range(n_mp):
        a = rng.uniform(t[0], t[-1])
        sel = (t >= a) & (t < a + rng.uniform(5, 20))
        ang = rng.uniform(0, 2 * np.pi)
        err[sel, :2] += rng.uniform(2, 6) * np.array([np.cos(ang), np.sin(ang)])
    sats = rng.integers(7, 13, len(idx)).astype(np.int16)
    status = np.full(len(idx), prof.gnss_status, np.int8)
    in_out = np.zeros(len(idx), bool)
    for a, d in outages:
        in_out |= (t >= a) & (t < a + d)
    degraded = in_out & (rng.random(len(idx)) < prof.gnss_outage_degraded)
    nofix = in_out & ~degraded
    sats[in_out] = rng.integers(0, 4, int(in_out.sum()))
    err[degraded] += rng.normal(0, 15, (int(degraded.sum()), 3))
    status[nofix] = -1
    outlier = ~in_out & (rng.random(len(idx)) < prof.gnss_outlier_prob)
    ang = rng.uniform(0, 2 * np.pi, int(outlier.sum()))
    mag = rng.uniform(10, 40, int(outlier.sum()))
    err[outlier, 0] += mag * np.cos(ang)
    err[outlier, 1] += mag * np.sin(ang)
    lat, lon, alt = enu_to_geodetic(p + err, origin)
    lat[nofix] = np.nan
    lon[nofix] = np.nan
    alt[nofix] = np.nan
    rh, rv = prof.gnss_reported_sigma_m or (sh, sv)
    cov = np.tile(np.diag([rh * rh, rh * rh, rv * rv]), (len(idx), 1, 1))
    t_ns = t0_ns + np.round(t * 1e9).astype(np.int64)
    vel = vcov = None
    if vel_sigma_mps:
        p_all = m.pos_n_m + m.rot_nv.apply(np.asarray(veh.gnss_lever_m))
        vel = np.gradient(p_all, m.t_s, axis=0)[src]
        vel += rng.normal(0, vel_sigma_mps, vel.shape) * [1, 1, 2]
        vel[in_out] = np.nan
        vcov = np.tile(np.diag(np.array([1.0, 1.0, 4.0]) * vel_sigma_mps**2), (len(idx), 1, 1))
    g = GnssFixes(
        t_ns,
        lat,
        lon,
        alt,
        cov,
        status,
        num_sats=sats,
        vel_n_mps=vel,
        vel_cov_m2ps2=vcov,
        frame_id="gnss",
        topic="/gnss/fix",
    )
    return g, {
        "outliers": int(outlier.sum()),
        "degraded": int(degraded.sum()),
        "nofix": int(nofix.sum()),
        "multipath_steps": int(n_mp),
        "latency_s": prof.gnss_latency_s,
    }


def truth_trajectory(m: Motion, origin: Origin, t0_ns: int, decimate: int = 10) -> Trajectory:
    """Vehicle-frame truth (base_link = rear-axle centre) as ``/ground_truth/odom``."""
    dt = float(m.t_s[1] - m.t_s[0])
    v = _diff(m.pos_n_m, dt)
    idx = np.arange(0, len(m.t_s), decimate)
    t_ns = t0_ns + np.round(m.t_s[idx] * 1e9).astype(np.int64)
    return Trajectory(
        t_ns, m.pos_n_m[idx], v[idx], m.rot_nv[idx].as_quat(), origin, name="/ground_truth/odom"
    )
