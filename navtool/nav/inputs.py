"""Prepare a Recording for the filter: apply the calibration, choose the epochs, and attach
every measurement to the epoch nearest its stamp (within one IMU period)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import DataError, TopicError
from navtool.geodesy import geodetic_to_enu
from navtool.model import DEFAULT_GNSS_SIGMA_M, Origin, Recording, seconds
from navtool.nav.config import FuseConfig
from navtool.nav.samplecheck import MAX_IMU_BRIDGE_S


@dataclass
class NavInputs:
    """Arrays the filter consumes. Times are float s from ``t0_ns``; ``bounds`` (M+1,) are IMU
    sample indices of the epochs; per-epoch measurement arrays have M+1 rows (NaN = none)."""

    t0_ns: int
    origin: Origin
    t_imu: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    bounds: np.ndarray
    t_ep: np.ndarray
    speed: np.ndarray  # (M+1,) measured wheel speed m/s
    steer: np.ndarray  # (M+1,) road-wheel steering rad (ratio applied)
    yaw_rate: np.ndarray  # (M+1,) source-reported yaw rate rad/s
    gnss_z: np.ndarray  # (M+1, 3) ENU of the antenna
    gnss_cov: np.ndarray  # (M+1, 3, 3)
    gnss_dt: np.ndarray  # (M+1,) measurement time − epoch time, s
    gnss_t_ns: np.ndarray  # (M+1,) int stamp (0 = none)
    gnss_v: np.ndarray  # (M+1, 3) ENU antenna velocity m/s (receiver Doppler; NaN = none)
    gnss_vcov: np.ndarray  # (M+1, 3, 3)
    mag: np.ndarray  # (M+1, 3) calibrated field T
    imu_yaw: np.ndarray  # (M+1,) yaw of the device's own orientation output (ENU), rad
    imu_R: np.ndarray  # (M+1, 9) that orientation as R_nb, row-major (NaN = none)
    has_wheel: bool
    has_steering: bool
    has_gnss: bool
    has_mag: bool
    gnss_masked: int  # fixes removed by --gnss-outage
    gnss_nofix: int  # fixes without a usable fix (status, < 4 satellites)
    # (M+1,) the fix came without a covariance: DEFAULT_GNSS_SIGMA_M (an RTK fix:
    # RTK_UNKNOWN_SIGMA_M) stands in until the fusion measures the fixes' scatter
    # (``gnss_error.measured_unknown_sigma``)
    gnss_cov_unknown: np.ndarray | None = None
    gnss_rtk: np.ndarray | None = None  # (M+1,) the fix is RTK/GBAS (NavSatStatus 2)
    # (M+1, 9) process noise added to position, velocity, attitude per epoch (an IMU gap
    # bridged by interpolation, ``gap_noise``); None: none
    q_gap: np.ndarray | None = None
    # (M+1, 2) the odometry's measured left and up velocity in its (the vehicle's) frame,
    # m/s (an omnidirectional base, a drone's or visual odometry; NaN: none measured — the
    # no-sideslip constraint's zero for a ground vehicle); None: no such odometry
    body_v: np.ndarray | None = None
    # (M+1,) an aircraft's altimeter, m, from its own origin: its odometry pose's height, else
    # its barometer's (``alt_baro``); NaN: no sample; None: neither
    alt_h: np.ndarray | None = None
    alt_baro: bool = False
    # what the screens found of the wheel stream (``screen``): its speed's sign (-1: lost),
    # the steering's sign and the factor on tan(steering) that the gyro's turns ask for; the
    # dead reckoning, which resamples the stream itself, applies them too
    speed_sign: float = 1.0
    steer_sign: float = 1.0
    steer_tan_gain: float = 1.0


def pressure_height_m(pressure_pa: np.ndarray) -> np.ndarray:
    """Height (m) from static pressure (Pa) relative to the first second's (its median): the
    standard atmosphere (``navtool.geodesy.pressure_altitude_m``)."""
    from navtool.geodesy import pressure_altitude_m

    p = np.asarray(pressure_pa, float)
    return pressure_altitude_m(p, float(np.median(p[: max(min(len(p), 20), 1)])))


def odometry_speed(inp: NavInputs, horizontal: bool = False) -> np.ndarray:
    """(M+1,) the odometry's speed magnitude, m/s (NaN: no sample): the forward speed and,
    where measured, the sideways (and unless ``horizontal`` the vertical) velocity (an
    omnidirectional base or a drone moving sideways is not at rest at forward speed 0)."""
    if inp.body_v is None:
        return np.abs(inp.speed)
    side = np.nan_to_num(inp.body_v[:, :1] if horizontal else inp.body_v)
    return np.sqrt(inp.speed**2 + np.sum(side**2, axis=1))


def _nearest(t_grid: np.ndarray, t: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(t_grid, t), 1, len(t_grid) - 1)
    left = t_grid[i - 1]
    return np.where(np.abs(t - left) <= np.abs(t_grid[i] - t), i - 1, i)


RTK_SIGMA_FLOOR_M = 0.02
RTK_UNKNOWN_SIGMA_M = 0.05  # stand-in σ of an RTK fix without a covariance, until measured
FLAT_SIGMA_V_M = 1e3  # vertical σ of a fix without a height (as gnss_vertical_sigma_m = 1e3)


def _height(alt_m: float) -> float:
    """A fix's height for the origin: 0 m when it has none (a 2-D fix)."""
    return float(alt_m) if np.isfinite(alt_m) else 0.0


def prepare(rec: Recording, cfg: FuseConfig, calib=None) -> NavInputs:
    if rec.imu is None or len(rec.imu) < 100:
        raise TopicError(
            "fusion needs an IMU stream (sensor_msgs/Imu) with at least 100 "
            "samples; name it with --topic imu=TOPIC"
        )
    imu = rec.imu
    t0 = int(imu.t_ns[0])
    t_imu = seconds(imu.t_ns, t0)
    dt = np.diff(t_imu)
    med = float(np.median(dt))
    if np.any(dt > MAX_IMU_BRIDGE_S):  # (the fusion bridges shorter ones first)
        i = int(np.argmax(dt))
        raise DataError(
            f"{imu.topic or 'imu'}: IMU gap of {dt[i]:.2f} s at {t_imu[i]:.1f} s "
            f"from the start; the strapdown cannot bridge IMU gaps over "
            f"{MAX_IMU_BRIDGE_S:g} s: split the log there or cut it with a shorter time window"
        )
    accel = np.array(imu.accel_b_mps2)
    gyro = np.array(imu.gyro_b_rps)
    mag = np.array(rec.mag.field_b_T) if rec.mag is not None else None
    if calib is not None:
        accel, gyro, mag = calib.apply_imu(accel, gyro, mag)

    # epochs: wheel stamps (decimated to epoch_hz), GNSS stamps, and a grid filling gaps
    ep_hz = cfg.filter.epoch_hz
    cand = [np.arange(0.0, t_imu[-1], 1.0 / ep_hz)]
    w = rec.wheel
    if w is not None and len(w) > 1:
        tw = seconds(w.t_ns, t0)
        step = max(int(round(w.rate_hz / ep_hz)), 1)
        cand = [tw[::step]]  # wheel stamps replace the grid where they exist
        gaps = np.nonzero(np.diff(tw) > 2.0 / ep_hz)[0]
        for g in gaps:
            cand.append(np.arange(tw[g], tw[g + 1], 1.0 / ep_hz))
        cand.append(np.arange(0.0, max(tw[0], 0.0), 1.0 / ep_hz))
        cand.append(np.arange(tw[-1], t_imu[-1], 1.0 / ep_hz))
    g = rec.gnss
    origin = rec.origin
    gmask = np.zeros(0, bool)
    masked = nofix = 0
    if g is not None and len(g):
        tg = seconds(g.t_ns, t0)
        ok = g.has_fix.copy()
        nofix = int((~ok).sum())
        m = cfg.in_outage(tg)
        masked = int((m & ok).sum())
        ok &= ~m
        gmask = ok & (tg >= 0) & (tg <= t_imu[-1])
        cand.append(tg[gmask])
        if origin is None and gmask.any():
            i = np.nonzero(gmask)[0][0]
            origin = Origin(float(g.lat_deg[i]), float(g.lon_deg[i]), _height(g.alt_m[i]))
    if origin is None:
        origin = Origin(0.0, 0.0, 0.0)
    tc = np.concatenate(cand + [[0.0, t_imu[-1]]])
    tc = tc[(tc >= 0) & (tc <= t_imu[-1])]
    b = np.unique(_nearest(t_imu, tc))
    # cap interval length (long IMU runs without epochs would hurt the preintegration's
    # first-order bias model); 2× the epoch period
    cap = max(int(round(2.0 / ep_hz / med)), 2)
    fill = [b]
    for i in np.nonzero(np.diff(b) > cap)[0]:
        fill.append(np.arange(b[i], b[i + 1], cap))
    b = np.unique(np.concatenate(fill))
    if b[0] != 0:
        b = np.r_[0, b]
    t_ep = t_imu[b]
    n = len(b)

    speed = np.full(n, np.nan)
    steer = np.full(n, np.nan)
    yaw_rate = np.full(n, np.nan)
    body_v = alt_h = None
    if w is not None and len(w) > 1:
        tw = seconds(w.t_ns, t0)
        j = _nearest(tw, t_ep)
        close = np.abs(tw[j] - t_ep) <= max(med, 1e-3) * 0.75
        speed[close] = w.speed_mps[j[close]]
        if w.steering_rad is not None:
            steer[close] = w.steering_rad[j[close]] / cfg.vehicle.steering_ratio
        if w.yaw_rate_rps is not None:
            yaw_rate[close] = w.yaw_rate_rps[j[close]]
        if w.height_m is not None:
            alt_h = np.full(n, np.nan)
            alt_h[close] = w.height_m[j[close]]
        if w.vel_left_mps is not None or w.vel_up_mps is not None:
            body_v = np.full((n, 2), np.nan)
            for k, col in enumerate((w.vel_left_mps, w.vel_up_mps)):
                if col is not None:
                    body_v[close, k] = col[j[close]]

    baro_h = None
    if rec.baro is not None and len(rec.baro) >= 10:
        tb = seconds(rec.baro.t_ns, t0)
        hb = pressure_height_m(np.asarray(rec.baro.pressure_pa, float))
        jb = _nearest(tb, t_ep)
        near = np.abs(tb[jb] - t_ep) <= max(0.5 * float(np.median(np.diff(tb))), 0.05)
        baro_h = np.full(n, np.nan)
        baro_h[near] = hb[jb[near]]

    gz = np.full((n, 3), np.nan)
    gc = np.full((n, 3, 3), np.nan)
    gdt = np.zeros(n)
    gt = np.zeros(n, np.int64)
    g_unknown = np.zeros(n, bool)
    g_rtk = np.zeros(n, bool)
    if gmask.any():
        idx = np.nonzero(gmask)[0]
        tg = seconds(g.t_ns[idx], t0)
        # a 2-D fix (no height: NMEA RMC alone) at the origin's height, its vertical σ 1 km
        enu = geodetic_to_enu(g.lat_deg[idx], g.lon_deg[idx], g.alt_m[idx], origin)
        flat = ~np.isfinite(enu[:, 2])
        enu[flat, 2] = 0.0
        j = _nearest(t_ep, tg)
        gz[j] = enu
        # the floor is meant for metre-level receivers whose σ is optimistic; an RTK/GBAS fix
        # (NavSatStatus 2) reports centimetres and means them: its floor is 2 cm
        floor = np.full(len(idx), cfg.noise.gnss_sigma_floor_m**2)
        rtk = np.asarray(g.status)[idx] >= 2
        floor[rtk] = np.minimum(floor[rtk], RTK_SIGMA_FLOOR_M**2)
        cov = np.array(g.pos_cov_m2[idx])
        # a Recording made in code may say "unknown" (NaN) as a file may: the readers' σ
        unknown = ~np.all(np.isfinite(cov.reshape(len(idx), 9)), axis=1)
        # the stand-in by the fix's status: an RTK/GBAS fix is centimetres, not 2.5 m (taken
        # as 2.5 m, the scatter about a first pass came out 0.4-0.7 m for the RTK car's 1 cm)
        for m, s in ((unknown & ~rtk, DEFAULT_GNSS_SIGMA_M), (unknown & rtk, RTK_UNKNOWN_SIGMA_M)):
            cov[m] = np.diag([s * s, s * s, 4 * s * s])
        gc[j] = cov + floor[:, None, None] * np.eye(3)
        g_unknown[j] = unknown
        g_rtk[j] = rtk
        sv = cfg.noise.gnss_vertical_sigma_m
        if sv > 0:
            gc[j, 2, 2] = np.maximum(gc[j, 2, 2], sv**2)
        gc[j[flat], 2, 2] = FLAT_SIGMA_V_M**2
        gc[j[flat], 2, :2] = gc[j[flat], :2, 2] = 0.0
        gdt[j] = tg - t_ep[j]
        gt[j] = g.t_ns[idx]
    gv = np.full((n, 3), np.nan)
    gvc = np.full((n, 3, 3), np.nan)
    if gmask.any() and g.vel_n_mps is not None and cfg.filter.use_gnss_velocity:
        v = np.asarray(g.vel_n_mps)[idx]
        c = (
            np.asarray(g.vel_cov_m2ps2)[idx].copy()
            if g.vel_cov_m2ps2 is not None
            else np.full((len(idx), 3, 3), np.nan)
        )
        unknown = ~np.all(np.isfinite(c.reshape(len(idx), 9)), axis=1)
        c[unknown] = np.diag([0.2**2, 0.2**2, 0.4**2])  # a typical receiver's Doppler σ
        c += cfg.noise.gnss_vel_sigma_floor_mps**2 * np.eye(3)
        ok = np.all(np.isfinite(v), axis=1)
        gv[j[ok]] = v[ok]
        gvc[j[ok]] = c[ok]

    mg = np.full((n, 3), np.nan)
    if mag is not None and cfg.filter.use_mag:
        tm = seconds(rec.mag.t_ns, t0)
        # one magnetometer measurement per second (heading is slow; samples are correlated)
        pick = np.unique(_nearest(t_ep, tm[(tm >= 0) & (tm <= t_imu[-1])]))
        pick = pick[np.r_[True, np.diff(np.floor(t_ep[pick])) > 0]]
        j = _nearest(tm, t_ep[pick])
        mg[pick] = mag[j]
    iy = np.full(n, np.nan)
    iR = np.full((n, 9), np.nan)
    if imu.quat_nb_xyzw is not None and cfg.filter.imu_orientation != "off":
        q = np.asarray(imu.quat_nb_xyzw)
        ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        if ok.any():
            # one reading per second: the device's filter output is strongly time-correlated
            pick = np.nonzero(np.r_[True, np.diff(np.floor(t_ep)) > 0])[0]
            pick = pick[ok[b[pick]]]
            Rm = Rotation.from_quat(q[b[pick]]).as_matrix()
            iy[pick] = np.arctan2(Rm[:, 1, 0], Rm[:, 0, 0])
            iR[pick] = Rm.reshape(-1, 9)
    return NavInputs(
        t0,
        origin,
        t_imu,
        accel,
        gyro,
        b,
        t_ep,
        speed,
        steer,
        yaw_rate,
        gz,
        gc,
        gdt,
        gt,
        gv,
        gvc,
        mg,
        iy,
        iR,
        bool(np.isfinite(speed).any()),
        bool(np.isfinite(steer).any()) and cfg.filter.use_steering,
        bool(gmask.any()),
        bool(np.isfinite(mg).any()),
        masked,
        nofix,
        g_unknown,
        g_rtk,
        body_v=body_v,
        alt_h=alt_h if alt_h is not None else baro_h,
        alt_baro=alt_h is None and baro_h is not None,
    )


GAP_ACCEL_MPS2 = 1.0  # what an interpolated IMU may miss of the acceleration in a gap
GAP_RATE_RPS = 0.1  # … of the turn rate
GAP_TILT_RATE_RPS = 0.02  # … of the roll and pitch rates


def gap_noise(t_ep: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray | None:
    """(M+1, 9) process noise for epochs inside IMU gaps bridged by interpolation
    (``samplecheck.bridge_imu_gaps``): over a gap of T s the interpolated samples may miss an
    acceleration of ``GAP_ACCEL_MPS2``, a turn rate of ``GAP_RATE_RPS`` and a roll/pitch
    rate of ``GAP_TILT_RATE_RPS``, so velocity opens by a·T, attitude by ω·T and position
    by a·T²/2 over the gap, spread over its intervals in proportion to their length (a
    random walk reaching that σ at the gap's end)."""
    if not spans:
        return None
    q = np.zeros((len(t_ep), 9))
    dt = np.r_[0.0, np.diff(t_ep)]  # epoch j closes the interval (t_{j-1}, t_j]
    for a, b in spans:
        T = max(b - a, 1e-3)
        inside = (t_ep > a) & (t_ep - dt < b)
        share = np.clip(np.minimum(t_ep, b) - np.maximum(t_ep - dt, a), 0.0, None)[inside] / T
        q[inside, 0:3] += ((0.5 * GAP_ACCEL_MPS2 * T * T) ** 2 * share)[:, None]
        q[inside, 3:6] += ((GAP_ACCEL_MPS2 * T) ** 2 * share)[:, None]
        q[inside, 6:8] += ((GAP_TILT_RATE_RPS * T) ** 2 * share)[:, None]
        q[inside, 8] += (GAP_RATE_RPS * T) ** 2 * share
    return q
