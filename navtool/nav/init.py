"""Filter initialization.

Roll and pitch come from the mean specific force at standstill (the thesis's gravity
compensation, §10.1: the accelerometer measures −g at rest); heading from the tilt-compensated
magnetometer, else from the GNSS course once the car drives straight (offline: the gyro
carries it back to the start), else 0 (the map frame is then the start frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.geodesy import earth_rate_n
from navtool.nav import ekf
from navtool.nav.config import FuseConfig
from navtool.nav.course import (
    COURSE_S,
    MOVING_COURSE_S,
    gnss_course,
    gnss_velocity_at_start,
    vehicle_accel,
)
from navtool.nav.course import rz as _rz
from navtool.nav.ekf import BA, BG, GM, K_, LA, LI, M_, NX, P_, S_, TAU, TH, V_, State, gm_sigmas
from navtool.nav.inputs import NavInputs
from navtool.nav.preint import Preintegrated
from navtool.nav.so3 import level_rotation, wrap

MAG_HEADING_SIGMA_DEG = 10.0  # initial heading from the magnetometer


@dataclass
class InitInfo:
    static_s: float
    heading_source: str
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    moving_start: bool
    # the start's heading (ENU, rad) by the magnetometer and by the device's own orientation,
    # where each exists: two references that disagree by tens of degrees are worth a word
    mag_yaw: float | None = None
    device_yaw: float | None = None


UNKNOWN_AIRCRAFT_HEADING_SIGMA_DEG = 30.0


def initialize(
    inp: NavInputs,
    pre: Preintegrated,
    static: np.ndarray,
    cfg: FuseConfig,
    calib_state: dict | None = None,
) -> tuple[State, np.ndarray, InitInfo]:
    """The initial state, its covariance and how they were found. Roll and pitch from the
    mean specific force of the leading standstill (after a moving start: of the first second,
    less the vehicle's own acceleration that the wheel speed and steering show); heading from
    the magnetometer, the device's orientation or the GNSS course (of the first seconds after
    a moving start: what a real-time filter could know too); position from the first fix."""
    n = cfg.noise
    v = cfg.vehicle
    Rvb = Rotation.from_euler("xyz", v.imu_mounting_rpy_deg, degrees=True).as_matrix()
    if calib_state and calib_state.get("mounting") is not None:
        Rvb = calib_state["mounting"]
    k0 = calib_state.get("odo_scale", 1.0) if calib_state else 1.0
    s0 = calib_state.get("steering_offset", 0.0) if calib_state else 0.0
    # leading standstill
    n_static = int(np.argmin(static)) if not static.all() else len(static)
    moving_start = n_static == 0
    last = (
        inp.bounds[max(n_static, 1)]
        if not moving_start
        else inp.bounds[min(len(inp.bounds) - 1, int(np.searchsorted(inp.t_ep, 1.0)) + 1)]
    )
    f = inp.accel[:last].mean(axis=0)
    w = inp.gyro[:last].mean(axis=0)
    if moving_start:
        # (the gyro's turn rate about the vehicle's vertical, bias and all: the fallback)
        f = f - Rvb.T @ vehicle_accel(inp, cfg, last, k0, float((Rvb @ w)[2]))
    R0 = level_rotation(f).as_matrix()  # yaw 0
    source = "none (map frame = start frame)"
    yaw, yaw_sig = 0.0, np.radians(0.01)  # the map frame is defined by the start
    mag_ok = np.isfinite(inp.mag[:, 0])
    mag_yaw = dev_yaw = None
    if inp.has_mag and mag_ok.any():
        j = np.nonzero(mag_ok)[0][:5]
        mb = np.nanmedian(inp.mag[j], axis=0)
        mn = R0 @ mb
        alpha0 = np.arctan2(mn[0], mn[1])
        yaw = mag_yaw = float(wrap(alpha0 - np.radians(cfg.filter.magnetic_declination_deg)))
        yaw_sig, source = np.radians(MAG_HEADING_SIGMA_DEG), "magnetometer"
    iy = np.isfinite(inp.imu_yaw)
    if iy.any():
        j = int(np.nonzero(iy)[0][0])
        # the device's yaw at its first reading, carried back to the start by the gyro
        dyaw = float(np.sum((pre.gyro_mean[:j] @ R0.T)[:, 2] * pre.T[:j]))
        dev_yaw = float(wrap(inp.imu_yaw[j] - dyaw))
    if source == "none (map frame = start frame)" and dev_yaw is not None:
        yaw = dev_yaw
        sig_deg = 30.0 if inp.has_gnss else cfg.filter.imu_orientation_sigma_deg
        yaw_sig, source = np.radians(sig_deg), "IMU orientation"
    bg_vert = None
    bias_known = bool(calib_state and calib_state.get("gyro_bias") is not None)
    # (the course is a ground vehicle's heading: an aircraft or a hand moves any way it faces)
    if inp.has_gnss and cfg.vehicle.ground:
        c = gnss_course(
            inp,
            pre,
            R0,
            static,
            w if not moving_start else np.zeros(3),
            n.gyro_bias_sigma_rps if moving_start else 2e-4,
            MOVING_COURSE_S if moving_start else COURSE_S,
            fit_bias=moving_start and not bias_known,
            # (the longer chords of a slow, noisy track only where nothing else gives a
            # heading: beside a magnetometer's, a lot's curved 2-fix chords turned its causal
            # filter's outage drift 3.3 → 5.7 %)
            lags=(1, 2, 3, 5) if source.startswith("none") else (1,),
        )
        # the magnetometer's heading is good to ~10° (local disturbance, residual iron); a
        # GNSS track known to better than that wins (the whole log is known: offline)
        if c is not None and (source != "magnetometer" or c[1] < np.radians(MAG_HEADING_SIGMA_DEG)):
            # the track is the vehicle's heading; the IMU's differs by its mounting
            M = R0 @ Rvb.T
            yaw = float(wrap(c[0] - np.arctan2(M[1, 0], M[0, 0])))
            yaw_sig, source = c[1], "GNSS course"
            if c[2] is not None:  # the vertical gyro bias the course's drift shows
                bg_vert = c[2]
    if source.startswith("none") and inp.has_gnss and not cfg.vehicle.ground:
        # an aircraft's heading with fixes and nothing to say it: open, for its accelerations
        # against the fixes to correct (held at the start's 0.01°, a guess was kept)
        yaw_sig = np.radians(UNKNOWN_AIRCRAFT_HEADING_SIGMA_DEG)
    fc = cfg.filter
    if fc.initial_heading_deg != "auto":  # the user knows it (a vehicle parked facing north)
        M = R0 @ Rvb.T
        y_c = float(wrap(np.radians(float(fc.initial_heading_deg)) - np.arctan2(M[1, 0], M[0, 0])))
        s_c = np.radians(fc.initial_heading_sigma_deg)
        if source == "GNSS course" and yaw_sig < s_c:
            # both known: weighted by their σ (a heading configured with σ 180° says it is
            # not known; the track's course, to a degree, then sets it: an extended Kalman
            # filter started 180° off converges only by luck)
            k = yaw_sig**2 / (yaw_sig**2 + s_c**2)
            yaw = float(wrap(yaw + k * wrap(y_c - yaw)))
            yaw_sig = float(1.0 / np.sqrt(1.0 / yaw_sig**2 + 1.0 / s_c**2))
            source = "configured and GNSS course"
        else:
            yaw, yaw_sig, source = y_c, s_c, "configured"
    R = _rz(yaw) @ R0
    Om = earth_rate_n(inp.origin)
    bg0 = w - R.T @ Om if not moving_start else np.zeros(3)
    if moving_start and bg_vert is not None:
        bg0 = R0.T @ np.array([0.0, 0.0, bg_vert])  # about the vertical; the rest unknown
    if bias_known and moving_start:
        bg0 = calib_state["gyro_bias"]
    bias_given = fc.initial_gyro_bias_rps != "auto"
    if bias_given:
        bg0 = np.asarray(fc.initial_gyro_bias_rps, float)
    # position: first GNSS fix (minus the lever arm), else the origin of the map frame
    p0 = np.zeros(3)
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    p_sig = 0.01
    if len(j):
        # at standstill: the median of the fixes (one multipath fix must not set the start)
        js = j[inp.t_ep[j] <= max(inp.t_ep[n_static] if not moving_start else 0.0, 0.0)]
        z0 = np.median(inp.gnss_z[js], axis=0) if len(js) >= 3 else inp.gnss_z[j[0]]
        p0 = z0 - R @ (Rvb.T @ (np.asarray(v.gnss_lever_m) - v.imu_lever_m))
        # σ of one fix, ×3: a loose prior. Not σ/√N of the static fixes: the filter applies
        # those same fixes again as updates, and a prior that already holds them counts them
        # twice — the start is then too sure of their mean error, and each smoother iteration
        # (re-centring the prior) only moved it by half toward the data (0.5, 0.25, 0.12 m on
        # the sample drive: four passes instead of two)
        p_sig = float(np.sqrt(np.trace(inp.gnss_cov[j[0]]) / 3)) * 3.0
    vel = np.zeros(3)
    jw = np.nonzero(np.isfinite(inp.speed) & (inp.t_ep <= 1.0))[0]
    if moving_start and len(jw):  # the first wheel speed (its first sample may be late)
        side = np.zeros(2) if inp.body_v is None else np.nan_to_num(inp.body_v[jw[0]])
        vel = R @ (Rvb.T @ np.array([inp.speed[jw[0]] / k0, side[0], side[1]]))
    elif moving_start:  # no wheel speed at the start: the receiver's velocity (a car at
        # 10 m/s started at rest with σ 1 m/s refused its RTK fixes for seconds)
        v_g = gnss_velocity_at_start(inp)
        if v_g is not None:
            vel = v_g
    x = State(
        p0,
        vel,
        R,
        np.zeros(3),
        bg0,
        k0,
        s0,
        Rvb,
        np.asarray(v.imu_lever_m, float),
        np.asarray(v.gnss_lever_m, float),
    )
    P = np.zeros((NX, NX))
    sd = np.zeros(NX)
    sd[P_] = p_sig
    sd[V_] = 0.02 if not moving_start else 1.0
    tilt_sig = np.radians(0.5 if not moving_start else 3.0)
    sd[TH] = [tilt_sig, tilt_sig, yaw_sig]
    sd[BA] = n.accel_bias_sigma_mps2
    cnt = max(last, 1)
    rate = 1 / max(float(np.median(np.diff(inp.t_imu))), 1e-4)
    sd[BG] = (
        n.gyro_nd_rps_rthz * np.sqrt(rate / cnt) + 2e-4
        if not moving_start
        else n.gyro_bias_sigma_rps
    )
    sd[K_] = n.odo_scale_sigma if not (calib_state and "odo_scale" in calib_state) else 0.003
    sd[S_] = n.steering_offset_sigma_rad
    sd[M_] = n.mounting_sigma_rad
    sd[LI] = n.imu_lever_sigma_m
    sd[LA] = n.gnss_lever_sigma_m
    sd[TAU] = n.gnss_time_offset_sigma_s if inp.has_gnss else 1e-3
    sd[ekf.SG] = n.gyro_scale_prior(bool(calib_state and calib_state.get("gyro_scaled")))
    jg = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    extent = float(np.ptp(inp.gnss_z[jg, :2], axis=0).max()) if len(jg) else 0.0
    if not inp.has_gnss or extent < 5.0:
        # (fixes only while standing — a receiver frozen for the rest — are no track either)
        # held: without a heading reference the scale would be read from the centripetal
        # acceleration against the gyro, i.e. from the odometry models' errors in turns (a
        # skid-steer robot "found" 21 %)
        sd[ekf.SG] = 1e-6
    sh, sv = gm_sigmas(n)
    sd[GM] = np.maximum([sh, sh, sv] if inp.has_gnss and n.gnss_error_tau_s > 0 else 0, 1e-6)
    P[np.diag_indices(NX)] = sd**2
    if "GNSS course" in source:
        # the course is the vehicle's heading; the IMU's is that less the mounting, so the
        # IMU yaw's error is the course's plus the mounting's (vehicle attitude error
        # δθ − R_nv δm): a mounting measured 15° off with an independent yaw prior left the
        # filter sure of an IMU heading 15° wrong (the RTK car cut while moving)
        r = (R @ Rvb.T)[2]  # (R_nv δm)_z = r · δm
        pm = P[M_, M_]
        P[TH.start + 2, M_] = P[M_, TH.start + 2] = r @ pm
        P[TH.start + 2, TH.start + 2] += r @ pm @ r
    rp = _euler(R)
    info = InitInfo(
        float(inp.t_ep[n_static]) if not moving_start else 0.0,
        source,
        np.degrees(rp[0]),
        np.degrees(rp[1]),
        np.degrees(rp[2]),
        moving_start,
        mag_yaw,
        dev_yaw,
    )
    return x, P, info


def _euler(R: np.ndarray) -> np.ndarray:
    roll = np.arctan2(R[2, 1], R[2, 2])
    pitch = -np.arcsin(np.clip(R[2, 0], -1, 1))
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])
