"""The thesis's method (D'Andrea 2018, ch. 2–7), kept reproducible for comparison.

* Per-sensor Kalman filters with the constant-velocity model of ch. 7 on a 0.05 s ZOH grid:
  state [a, ȧ] per axis, A = [[1, δt], [0, 1]] (eq. 7.4/7.10), Q = diag(0, σ²_MAX) with
  Var = 1.1975e-3 (accelerometer, eq. 7.3) and 7.633e-3 °/s (gyro, eq. 7.9), P₀ = 0,
  x̂₀ = [0.001, 0.01] (eq. 7.1/7.7). R is not given in the thesis: we take the datasheet
  white-noise variance per sample at the 20 Hz grid (400 µg/√Hz, 0.005 °/s/√Hz).
* Gravity compensation at standstill (§10.1): the mean of the first standstill is subtracted.
* IMU path: 2-D roto-translation (eq. 2.14–2.18) with the yaw gyro, heading initialised by the
  magnetometer (ch. 6), accelerations integrated twice.
* Vehicle path: bicycle model from odometer speed and steering angle (eq. 4.1–4.3).
* Fusion of the two paths by inverse variance (eq. 2.7–2.13).
* GPS passthrough (ch. 5): with ≥ 4 satellites the GPS fix is the output and both paths restart
  there; otherwise the fused estimate is output.
* Geodesy as the thesis: metres ↔ degrees by Earth-circumference ratios at 45° N.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.geodesy import geodetic_to_enu
from navtool.model import Recording, Trajectory, seconds
from navtool.nav.config import FuseConfig
from navtool.nav.ekf import State
from navtool.nav.inputs import NavInputs

DT = 0.05
VAR_ACC = 1.1975e-3
VAR_GYRO = np.radians(7.633e-3)
M_PER_DEG_LAT = 40_007_863.0 / 360.0
M_PER_DEG_LON = 40_075_017.0 * np.cos(np.radians(45.0)) / 360.0


def cv_kalman(z: np.ndarray, q: float, r: float) -> np.ndarray:
    """Constant-velocity KF of eq. 7.1–7.10 over one signal sampled at DT (returns a)."""
    A = np.array([[1.0, DT], [0.0, 1.0]])
    Q = np.diag([0.0, q])
    x = np.array([0.001, 0.01])
    P = np.zeros((2, 2))
    out = np.empty(len(z))
    for k, zk in enumerate(z):
        x = A @ x
        P = A @ P @ A.T + Q
        s = P[0, 0] + r
        K = P[:, 0] / s
        x = x + K * (zk - x[0])
        P = P - np.outer(K, P[0])
        out[k] = x[0]
    return out


def thesis_solution(rec: Recording, inp: NavInputs, x0: State, cfg: FuseConfig) -> Trajectory:
    t_end = inp.t_imu[-1]
    grid = np.arange(0.0, t_end, DT)
    # ZOH: mean of the IMU samples in each 0.05 s cell
    cell = np.minimum((inp.t_imu / DT).astype(int), len(grid) - 1)
    cnt = np.maximum(np.bincount(cell, minlength=len(grid)), 1)
    # the thesis's IMU is aligned with the car; ours may not be: rotate into the vehicle
    # frame with the mounting the filter starts from (configured or measured)
    acc_v = inp.accel @ x0.Rvb.T
    acc = np.stack([np.bincount(cell, acc_v[:, i], len(grid)) / cnt for i in range(3)], 1)
    gz = np.bincount(cell, inp.gyro @ x0.Rvb[2], len(grid)) / cnt
    rate = 1 / max(float(np.median(np.diff(inp.t_imu))), 1e-4)
    r_acc = (cfg.noise.accel_nd_mps2_rthz**2) * rate * (cnt.mean() ** -1)
    r_gyr = (cfg.noise.gyro_nd_rps_rthz**2) * rate * (cnt.mean() ** -1)
    # standstill mean (gravity compensation §10.1, and the gyro's zero-rate offset)
    speed = np.interp(grid, inp.t_ep, np.nan_to_num(inp.speed)) if inp.has_wheel else None
    still = (np.abs(speed) < 1e-3) if speed is not None else np.zeros(len(grid), bool)
    n0 = int(np.argmin(still)) if still.any() and not still.all() else 0
    n0 = max(n0, 1)
    ax = cv_kalman(acc[:, 0] - acc[:n0, 0].mean(), VAR_ACC, r_acc)
    ay = cv_kalman(acc[:, 1] - acc[:n0, 1].mean(), VAR_ACC, r_acc)
    wz = cv_kalman(gz - gz[:n0].mean(), VAR_GYRO**2, r_gyr)
    R_nv0 = x0.R @ x0.Rvb.T
    psi0 = np.arctan2(R_nv0[1, 0], R_nv0[0, 0])  # magnetometer initial heading (ch. 6)
    L = cfg.vehicle.wheelbase_m
    steer = (
        np.interp(grid, inp.t_ep, np.nan_to_num(inp.steer))
        if inp.has_steering
        else np.zeros(len(grid))
    )

    # GPS in the thesis's degree-ratio frame, passed through with ≥ 4 satellites
    gps = np.full((len(grid), 2), np.nan)
    o = inp.origin
    g = rec.gnss
    if g is not None and len(g):
        tg = seconds(g.t_ns, inp.t0_ns)
        ok = g.has_fix & ~cfg.in_outage(tg)
        k = np.clip(np.round(tg[ok] / DT).astype(int), 0, len(grid) - 1)
        gps[k, 0] = (g.lon_deg[ok] - o.lon_deg) * M_PER_DEG_LON
        gps[k, 1] = (g.lat_deg[ok] - o.lat_deg) * M_PER_DEG_LAT

    p0 = x0.p[:2]
    pos = np.zeros((len(grid), 2))
    yaw = np.zeros(len(grid))
    pi = pv = np.array(p0, float)
    vi = np.zeros(2)
    psi_i = psi_v = psi0
    var_i = var_v = 0.0
    dist = tau = 0.0
    for k in range(len(grid)):
        v = speed[k] if speed is not None else 0.0
        # vehicle path: bicycle model (eq. 4.3)
        psi_v += v / L * np.tan(steer[k]) * DT
        pv = pv + v * DT * np.array([np.cos(psi_v), np.sin(psi_v)])
        dist += abs(v) * DT
        # IMU path: roto-translation of the filtered body accelerations
        psi_i += wz[k] * DT
        c, s = np.cos(psi_i), np.sin(psi_i)
        an = np.array([c * ax[k] - s * ay[k], s * ax[k] + c * ay[k]])
        pi = pi + vi * DT + 0.5 * an * DT * DT
        vi = vi + an * DT
        tau += DT
        var_i = VAR_ACC * tau**3 / 3  # double-integrated white acceleration (eq. 7.3)
        var_v = (0.01 * dist) ** 2 + 1e-4
        w_i, w_v = 1 / max(var_i, 1e-9), 1 / var_v
        fused = (w_i * pi + w_v * pv) / (w_i + w_v)  # eq. 2.13
        yaw[k] = (w_i * psi_i + w_v * psi_v) / (w_i + w_v)
        if np.isfinite(gps[k, 0]):
            pos[k] = gps[k]
            pi = pv = gps[k].copy()
            vi = v * np.array([np.cos(psi_v), np.sin(psi_v)])
            tau = dist = 0.0
        else:
            pos[k] = fused
    # back to WGS-84 with the thesis's ratios, then to the common ENU frame
    lat = o.lat_deg + pos[:, 1] / M_PER_DEG_LAT
    lon = o.lon_deg + pos[:, 0] / M_PER_DEG_LON
    enu = geodetic_to_enu(lat, lon, np.full(len(grid), o.alt_m), o)
    vel = np.c_[np.gradient(enu[:, 0], DT), np.gradient(enu[:, 1], DT), np.zeros(len(grid))]
    q = Rotation.from_euler("z", yaw[:, None]).as_quat()
    t_ns = inp.t0_ns + np.round(grid * 1e9).astype(np.int64)
    return Trajectory(t_ns, enu, vel, q, o, name="thesis")
