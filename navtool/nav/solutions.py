"""Turning filter states into vehicle trajectories, and the component solutions the thesis
compares (its figure 6.13): vehicle-only dead reckoning and IMU-only strapdown."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.model import Trajectory
from navtool.nav import packed
from navtool.nav.ekf import Ekf, State
from navtool.nav.inputs import NavInputs


def to_ns(inp: NavInputs, t_s: np.ndarray) -> np.ndarray:
    return inp.t0_ns + np.round(np.asarray(t_s) * 1e9).astype(np.int64)


def vehicle_trajectory(
    inp: NavInputs,
    xs: np.ndarray,
    Ps: np.ndarray | None,
    omega_b: np.ndarray,
    l_imu: np.ndarray,
    name: str,
    idx: np.ndarray | None = None,
) -> Trajectory:
    """base_link (rear-axle centre) pose from packed IMU states (M+1, 32) at epochs ``idx``
    (all epochs by default); ``Ps``: their covariances as packed lower triangles
    (``navtool.nav.packed``)."""
    t_ep = inp.t_ep if idx is None else inp.t_ep[idx]
    p = xs[:, 0:3]
    v = xs[:, 3:6]
    R = xs[:, 6:15].reshape(-1, 3, 3)
    Rvb = xs[:, 23:32].reshape(-1, 3, 3)
    lb = np.einsum("nji,nj->ni", Rvb, -xs[:, 32:35])  # R_vbᵀ (−l_imu), estimated lever arm
    p_v = p + np.einsum("nij,nj->ni", R, lb)
    v_v = v + np.einsum("nij,nj->ni", R, np.cross(omega_b, lb))
    R_nv = R @ np.swapaxes(Rvb, 1, 2)
    q = Rotation.from_matrix(R_nv).as_quat()
    # the vehicle's rate in its own axes: the bias-corrected gyro (Earth rate removed) turned
    # by the mounting
    kw = {"rate_b_rps": np.einsum("nij,nj->ni", Rvb, omega_b)}
    if Ps is not None:
        pos_cov, att_cov = _vehicle_covariances(Ps, R, R_nv, lb, -xs[:, 32:35])
        kw |= {
            "pos_cov_m2": pos_cov,
            "vel_cov_m2ps2": packed.block(Ps, slice(3, 6)),
            "att_cov_rad2": att_cov,
        }
    return Trajectory(to_ns(inp, t_ep), p_v, v_v, q, inp.origin, name=name, **kw)


def _vehicle_covariances(Ps, R, R_nv, lb, u):
    """Covariances of the rear axle's position and of the vehicle's attitude (nav frame, m²
    and rad²) from the IMU states' (packed ``Ps``). The vehicle's attitude R_nv = R_nb R_vbᵀ
    carries the mounting's error as well as the IMU's: with R_nb = Exp(δθ) R̂_nb and R_vb =
    Exp(δm) R̂_vb, δθ_v = δθ − R̂_nv δm (a phone mount whose yaw is known to 2° while the
    vehicle's heading is pinned by GNSS to 1°: the IMU's 2.1° said of the vehicle was wrong).
    The rear axle p + R_nb lb (lb = R_vbᵀ u, u = −l_imu) adds δp − [R̂ lb]× δθ + R̂ R̂_vbᵀ
    ([u]× δm − δl_imu). A causal pass keeps only nine per epoch (memory): already these
    (``kernels.vehicle_pack``)."""
    if packed.size(Ps) < 23:
        return packed.block(Ps, slice(0, 3)), packed.block(Ps, slice(6, 9))
    n = len(Ps)
    pos, att = np.empty((n, 3, 3)), np.empty((n, 3, 3))
    for a in range(0, n, CHUNK):  # in chunks: an 8 h log's 12 × 12 blocks are 0.3 GB
        b = slice(a, min(a + CHUNK, n))
        pos[b], att[b] = _vehicle_cov_chunk(Ps[b], R[b], R_nv[b], lb[b], u[b])
    return pos, att


CHUNK = 20_000  # epochs per block of _vehicle_covariances


def _vehicle_cov_chunk(Ps, R, R_nv, lb, u):
    idx = np.r_[0:3, 6:9, 17:20, 20:23]  # δp, δθ, δm, δl_imu
    B = packed.block(Ps, idx)
    n = len(B)
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    J = np.zeros((n, 6, 12))
    J[:, 0:3, 0:3] = eye
    J[:, 0:3, 3:6] = -_skew(np.einsum("nij,nj->ni", R, lb))
    J[:, 0:3, 6:9] = R_nv @ _skew(u)
    J[:, 0:3, 9:12] = -R_nv
    J[:, 3:6, 3:6] = eye
    J[:, 3:6, 6:9] = -R_nv
    C = np.einsum("nij,njk,nlk->nil", J, B, J, optimize=True)  # J B Jᵀ
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    return C[:, 0:3, 0:3], C[:, 3:6, 3:6]


def _skew(v: np.ndarray) -> np.ndarray:
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2], s[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    s[..., 1, 0], s[..., 2, 0], s[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return s


INS_LIMIT = 1e6  # m (and m/s): where the unaided solution stops


def ins_only(ekf: Ekf, x0: State, every: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Free strapdown from the initial state (no aiding), kept at every ``every``-th epoch:
    (epoch indices, packed states). Cut where it has left the Earth (1000 km from the start,
    or overflowed): an unaided INS's error grows with t³ and its vertical channel
    exponentially, so after hours it is no longer a number (an 8 h log)."""
    idx = np.r_[np.arange(0, len(ekf.inp.bounds) - 1, every), len(ekf.inp.bounds) - 1]
    with np.errstate(all="ignore"):
        xi = ekf.free_run(x0)[idx]
        ok = np.isfinite(xi).all(axis=1) & (np.linalg.norm(xi[:, 0:6], axis=1) < INS_LIMIT)
    n = len(ok) if ok.all() else max(int(np.argmin(ok)), 1)
    return idx[:n], xi[:n]


def wheel_at_epochs(inp: NavInputs, wheel, steering_ratio: float = 1.0, max_gap_s: float = 2.0):
    """Wheel speed (m/s) and road-wheel steering (rad) at every epoch, linearly interpolated
    between the wheel samples: ``NavInputs.speed`` holds a sample only at the epochs that one
    falls on (the filter's updates), so a 2 Hz OBD speed leaves four of five 10 Hz epochs
    empty — integrated as zero, the dead-reckoning path was 7.9 km of a 43 km drive. Across
    a gap longer than ``max_gap_s`` (the logger lost the bus) the speed is NaN: unknown, not
    zero. (None, None) without wheel speed."""
    from navtool.model import seconds

    if wheel is None or len(wheel) < 2:
        return None, None
    tw = seconds(wheel.t_ns, inp.t0_ns)
    t = inp.t_ep
    i = np.clip(np.searchsorted(tw, t), 1, len(tw) - 1)
    gap = (tw[i] - tw[i - 1] > max_gap_s) | (t < tw[0] - max_gap_s) | (t > tw[-1] + max_gap_s)

    def interp(x):
        out = np.interp(t, tw, np.asarray(x, float))
        out[gap] = np.nan
        return out

    # with what the screens found of the stream (a lost sign, a rescaled steering)
    speed = interp(wheel.speed_mps) * inp.speed_sign
    steer = None
    if wheel.steering_rad is not None:
        steer = inp.steer_sign * interp(wheel.steering_rad) / steering_ratio
        steer = np.arctan(np.tan(steer) * inp.steer_tan_gain)
    return speed, steer


def dead_reckoning(
    inp: NavInputs,
    x0: State,
    l_imu: np.ndarray,
    wheelbase: float,
    gyro_yaw_rate: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    steer: np.ndarray | None = None,
) -> Trajectory | None:
    """Odometry without GNSS, 2-D, from the initial pose, with the odometer scale and steering
    offset of ``x0``: the bicycle model (thesis ch. 4, eq. 4.1–4.3) from wheel speed and
    steering; without steering, wheel speed and the bias-corrected gyro's yaw rate
    ``gyro_yaw_rate`` (rad/s per epoch, ENU up) — what robot_localization's ``odom`` frame
    fuses — or else the source's own yaw rate. None without wheel speed. ``speed`` /
    ``steer``: the wheel's readings at every epoch (``wheel_at_epochs``); by default the
    epochs' own samples (``inp.speed``), held across the epochs without one."""
    if not inp.has_wheel:
        return None
    t = inp.t_ep
    raw = inp.speed if speed is None else speed
    # the path ends with the wheel stream (a signal lost for good: held at its last speed,
    # it drove on for minutes)
    fin = np.nonzero(np.isfinite(raw))[0]
    if len(fin) < 2:
        return None
    n_end = int(fin[-1]) + 1
    speed = _held(raw)
    v = speed / x0.k
    if inp.has_steering:
        st = _held(inp.steer if steer is None else steer)
        rate = v / wheelbase * np.tan(st - x0.s)
    elif gyro_yaw_rate is not None:
        rate = np.asarray(gyro_yaw_rate, float)
    elif np.isfinite(inp.yaw_rate).any():
        rate = np.nan_to_num(inp.yaw_rate)
    else:
        return None
    dt = np.diff(t)
    R_nv0 = x0.R @ x0.Rvb.T
    yaw0 = np.arctan2(R_nv0[1, 0], R_nv0[0, 0])
    yaw = yaw0 + np.r_[0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)]
    # an omnidirectional base's or a drone's sideways velocity, where its odometry has one
    side = 0.0 if inp.body_v is None else _held(inp.body_v[:, 0])
    vx = v * np.cos(yaw) - side * np.sin(yaw)
    vy = v * np.sin(yaw) + side * np.cos(yaw)
    p0 = x0.p + x0.R @ (x0.Rvb.T @ (-x0.l_imu))
    e = p0[0] + np.r_[0, np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)]
    n = p0[1] + np.r_[0, np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)]
    pos = np.c_[e, n, np.full_like(e, p0[2])]
    q = Rotation.from_euler("z", yaw[:, None]).as_quat()
    k = slice(0, n_end)
    return Trajectory(
        to_ns(inp, t)[k], pos[k], np.c_[vx, vy, np.zeros_like(vx)][k], q[k], inp.origin,
        name="dead_reckoning",
    )  # fmt: skip


def _held(x: np.ndarray) -> np.ndarray:
    """NaN entries take the last finite value before them (0 before the first)."""
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    if ok.all():
        return x
    idx = np.where(ok, np.arange(len(x)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    out[~np.isfinite(out)] = 0.0
    return out


def outage_windows(
    inp: NavInputs,
    t_gnss_ns: np.ndarray,
    good: np.ndarray,
    rejected_t: list[float],
    masks: tuple[tuple[float, float], ...],
) -> list[dict]:
    """GNSS outage windows: gaps over 3 periods between usable, accepted fixes."""
    if len(t_gnss_ns) < 2:
        return []
    t = (t_gnss_ns - inp.t0_ns) * 1e-9
    ok = good.copy()
    for m0, d in masks:
        ok &= ~((t >= m0) & (t < m0 + d))
    if rejected_t:
        rej = np.asarray(rejected_t)
        hit = np.abs(t[:, None] - rej[None, :]).min(axis=1) < 1e-6
        ok &= ~hit
    tg = t[ok]
    tg = tg[(tg >= inp.t_ep[0]) & (tg <= inp.t_ep[-1])]
    if len(tg) < 2:
        return [
            {
                "start_s": float(inp.t_ep[0]),
                "end_s": float(inp.t_ep[-1]),
                "reason": "no usable GNSS fix",
            }
        ]
    period = float(np.median(np.diff(t)))
    out = []
    for i in np.nonzero(np.diff(tg) > 3 * period)[0]:
        a, b = float(tg[i]), float(tg[i + 1])
        reason = "no fix / < 4 satellites"
        if any(m0 < b and m0 + d > a for m0, d in masks):
            reason = "masked (--gnss-outage)"
        elif rejected_t and any(a < r < b for r in rejected_t):
            reason = "rejected fixes"
        out.append({"start_s": a, "end_s": b, "reason": reason})
    return out


def at_point(traj: Trajectory, offset_v_m: np.ndarray) -> Trajectory:
    """The pose of another point of the vehicle: p + R_nv o, v + R_nv (ω × o) (o in the
    vehicle frame, m); the attitude unchanged (a rigid body), its error added to the
    position's as [R_nv o]× C_θ [R_nv o]×ᵀ (the correlation of the two left out)."""
    o = np.asarray(offset_v_m, float)
    if not o.any():
        return traj
    from dataclasses import replace

    R = Rotation.from_quat(traj.quat_nb_xyzw)
    p = np.asarray(traj.pos_n_m) + R.apply(o)
    v = np.asarray(traj.vel_n_mps)
    if traj.rate_b_rps is not None:
        v = v + R.apply(np.cross(np.asarray(traj.rate_b_rps), o))
    kw = {}
    if traj.pos_cov_m2 is not None and traj.att_cov_rad2 is not None:
        S = _skew(R.apply(o))
        kw["pos_cov_m2"] = np.asarray(traj.pos_cov_m2) + S @ np.asarray(traj.att_cov_rad2) @ (
            np.swapaxes(S, 1, 2)
        )
    return replace(traj, pos_n_m=p, vel_n_mps=v, **kw)


def output_point_m(v, x_end: np.ndarray) -> np.ndarray:
    """The output point in the vehicle frame, m: a name resolves to the estimated lever arm."""
    from navtool.nav.config import parse_output_point

    v = parse_output_point(v, "[vehicle] output_point_m")
    if v == "rear_axle":
        return np.zeros(3)
    if v == "imu":
        return np.asarray(x_end[32:35], float)
    if v == "antenna":
        return np.asarray(x_end[35:38], float)
    return np.asarray(v, float)
