"""The noise model moved by the data where they clearly disagree with it: the wheel-speed and
no-sideslip σ from the innovations, the gyro bias random walk from the bias's own wander
(covariance matching, Mehra 1972, "Approaches to adaptive filtering", IEEE TAC 17), and the
looser model of an uncalibrated IMU. Plain functions of a finished pass; the iterations of
``navtool.nav.pipeline`` call them between passes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.nav.config import FuseConfig


def gnss_nis_median(run) -> float:
    """Median NIS/3 of the GNSS fixes (accepted or not); 0 with fewer than 20 fixes."""
    n = run.nis.get("gnss")
    return float(np.median(n[:, 1])) if n is not None and len(n) >= 20 else 0.0


# median of χ²_m / m, the NIS normalization the filter stores
NIS_MEDIAN = {1: 0.455, 2: 0.693}


def with_odometry_sigma(cfg: FuseConfig, wheel: float, nhc: float) -> FuseConfig:
    return replace(cfg, noise=replace(cfg.noise, wheel_speed_sigma_mps=wheel, nhc_sigma_mps=nhc))


BIAS_WANDER_T_S = 30.0  # the lag the gyro bias's wander is measured at
BIAS_WANDER_START = 4.0  # its σ-ratio that raises the random walk (measured: RTK car 9.6)
BIAS_WANDER_MORE = 2.5  # ... and raises it once more after a first step
BIAS_WANDER_STEPS = 2


def bias_wander(inp, xs: np.ndarray, q: float, smoothed: bool = True) -> float:
    """How far the estimated gyro bias wanders about the vehicle's roll and pitch axes over
    ``BIAS_WANDER_T_S``, in units of what the random walk ``q`` allows (rms of the lagged
    increments over q √T; the first T s, a converging start, left out). A consistent model
    stays below 1 (a smoothed bias wanders less than its model); measured on the smoothed
    states: simulated 1 h drive 0.45, CANedge car 1.3, simulated consumer car 0.9, the RTK
    car's roof IMU 9.6 (its pitch-rate bias moved 0.1 °/s in 100 s). The roll/pitch axes
    because they are what an outage turns into drift (a 0.06 °/s pitch-rate bias error tilts
    the INS 1° in 15 s: 0.2 m/s² along track); the yaw axis trades its bias against the
    gyro scale in turns. Filtered states (``smoothed`` False) leave out the first minute
    more: a causal filter's bias converging from a moving start is not wander."""
    t = inp.t_ep
    T = min(BIAS_WANDER_T_S, (t[-1] - t[0]) / 4.0)
    if T < 10.0:
        return 0.0
    k = int(round(T / float(np.median(np.diff(t)))))
    keep = t[:-k] - t[0] >= T + (0.0 if smoothed else 60.0)
    if keep.sum() < k:
        return 0.0
    Rvb = xs[:, 23:32].reshape(-1, 3, 3)
    b_v = np.einsum("nij,nj->ni", Rvb, xs[:, 18:21])[:, :2]  # vehicle roll/pitch rate bias
    d = (b_v[k:] - b_v[:-k])[keep]
    return float(np.max(np.sqrt(np.mean(d**2, axis=0))) / (q * np.sqrt(T)))


def bias_rw_step(cfg: FuseConfig, inp, xs, steps: list, smoothed: bool) -> float | None:
    """The raised gyro bias random walk the last pass's states ask for (covariance matching,
    Mehra 1972: q times the σ-ratio of ``_bias_wander``), or None. At most
    ``BIAS_WANDER_STEPS`` steps, 30× per step; appends to ``steps``."""
    if not inp.has_gnss or len(steps) >= BIAS_WANDER_STEPS:
        return None
    q = cfg.noise.gyro_bias_rw_rps_rts
    r = bias_wander(inp, xs, q, smoothed)
    if r <= (BIAS_WANDER_MORE if steps else BIAS_WANDER_START):
        return None
    q_new = q * min(r, 30.0)
    steps.append((r, q_new))
    return q_new


def odometry_sigmas(base: FuseConfig, cur: FuseConfig, run) -> tuple[float, float] | None:
    """Wheel speed and no-sideslip σ the last pass's innovations support: σ scaled by
    √(median NIS / χ²'s median) (covariance matching, Mehra 1972), never below the
    configured σ (the floor a user or the quantization set), at most 10× it. None when both
    are within 25 % of the current ones."""
    out, moved = [], False
    for kind, key, m in (("wheel", "wheel_speed_sigma_mps", 1), ("nhc", "nhc_sigma_mps", 2)):
        old = getattr(cur.noise, key)
        floor = getattr(base.noise, key)
        n = run.nis.get(kind)
        if n is None or len(n) < 20:
            out.append(floor)  # no such measurement: nothing to adapt
            moved |= old != floor
            continue
        f = float(np.sqrt(np.median(n[:, 1]) / NIS_MEDIAN[m]))
        new = float(np.clip(old * f, floor, 10.0 * floor))
        moved |= abs(new / old - 1.0) > 0.25
        out.append(new)
    return (out[0], out[1]) if moved else None


def odometry_warnings(base: FuseConfig, cfg: FuseConfig, run, warnings: list[str]) -> None:
    """Say when the data needed a looser odometry model than configured."""
    for kind, key, what in (
        ("wheel", "wheel_speed_sigma_mps", "wheel speed"),
        ("nhc", "nhc_sigma_mps", "the no-sideslip constraint"),
    ):
        old, new = getattr(base.noise, key), getattr(cfg.noise, key)
        if new > 1.5 * old:
            c = run.counts.get(kind, {})
            warnings.append(
                f"{what} disagrees with the fused motion more than σ {old:.3g} m/s allows "
                f"(quantized or delayed speed, slip, skid steer, a lever arm off?): σ "
                f"{new:.3g} m/s from the innovations ({c.get('rejected', 0)} refused, "
                f"{c.get('downweighted', 0)} down-weighted of {c.get('used', 0)}); set "
                f"[noise] {key} to fix it"
            )


def loosened(n):
    """The noise model for a device worse than its profile (an uncalibrated MEMS IMU)."""
    return replace(
        n,
        gyro_nd_rps_rthz=max(n.gyro_nd_rps_rthz * 6, 5e-4),
        gyro_bias_rw_rps_rts=max(n.gyro_bias_rw_rps_rts * 20, 2e-4),
        accel_nd_mps2_rthz=max(n.accel_nd_mps2_rthz * 5, 0.02),
        accel_bias_rw_mps2_rts=max(n.accel_bias_rw_mps2_rts * 10, 1e-3),
    )


def vibration_noise(inp, static: np.ndarray) -> tuple[float, float] | None:
    """White-noise densities (accel m/s²/√Hz, gyro rad/s/√Hz) of the IMU while it moves, or
    None with under 10 s of motion: first differences over one-second windows (σ_white =
    std(diff)/√2: a multirotor's motion is smooth at the sampling rate, its rotors' vibration
    is not), the median over the windows and axes. An aircraft's IMU shakes in flight (a
    simulated multirotor's 0.8 m/s² RMS against the profile's 4 mg: with the profile's noise
    its fixes were refused as "the IMU is worse than it says" and the path 1.5–4.6 m off
    its 2 m fixes; with the measured one 1.1–1.4 m)."""
    t = inp.t_imu
    if len(t) < 200:
        return None
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-4)
    moving = np.zeros(len(t), bool)
    for j in np.nonzero(~np.asarray(static, bool))[0]:
        moving[inp.bounds[j] : inp.bounds[j + 1]] = True
    w = max(int(round(rate)), 4)
    idx = np.nonzero(moving)[0]
    n = len(idx) // w
    if n < 10:
        return None
    da = np.diff(inp.accel[idx[: n * w]].reshape(n, w, 3), axis=1)
    dg = np.diff(inp.gyro[idx[: n * w]].reshape(n, w, 3), axis=1)
    sa = float(np.median(np.std(da, axis=1))) / np.sqrt(2.0)
    sg = float(np.median(np.std(dg, axis=1))) / np.sqrt(2.0)
    return sa / np.sqrt(rate), sg / np.sqrt(rate)
