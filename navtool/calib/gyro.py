"""Gyroscope calibration: ``calibrated = matrix @ (raw − bias)``.

* Bias: mean rate over the static segments (the thesis's step 1 of the Analog Devices recipe,
  M. Looney, "A simple calibration for MEMS gyroscopes", EDN 2010), minus nothing else: Earth
  rate (≤ 7.3e-5 rad/s) is below the MEMS bias resolution and would need the heading.
* Turns of a known angle (AN recipe steps 2–4, generalized): each motion between two rests is
  integrated after bias removal; the axis that turned most gets ``angle / measured`` and the
  per-axis factors are averaged over every turn of that axis.
* Tumble (imu_tk, Tedaldi et al. ICRA 2014 §IV-C): between consecutive static poses the
  gravity direction measured by the (calibrated) accelerometer rotates; the gyro integrated
  with the candidate matrix must reproduce that rotation. Fit the full 3×3 matrix by
  nonlinear least squares.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from navtool.errors import CalibrationError
from navtool.nav.so3 import exp3


def bias_from_static(
    gyro: np.ndarray, segs: list[tuple[int, int]]
) -> tuple[np.ndarray, np.ndarray]:
    if not segs:
        raise CalibrationError(
            "gyro bias: no static segment found; keep the sensor still for "
            "a few seconds (at the start at least)"
        )
    sel = np.concatenate([np.arange(a, b) for a, b in segs])
    g = gyro[sel]
    return g.mean(axis=0), g.std(axis=0) / np.sqrt(len(g)) * np.sqrt(10)  # ~10-sample corr.


def _integrate(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    R = np.eye(3)
    dt = np.diff(t)
    for k in range(len(dt)):
        R = R @ exp3(w[k] * dt[k])
    return R


def turns(
    t: np.ndarray, gyro: np.ndarray, bias: np.ndarray, segs: list[tuple[int, int]], angle_rad: float
) -> dict:
    """Scale factors from turns of a known angle between consecutive static segments."""
    per_axis: dict[int, list[float]] = {0: [], 1: [], 2: []}
    detail = []
    for (_, b0), (a1, _) in zip(segs[:-1], segs[1:]):
        w = gyro[b0:a1] - bias
        ang = np.sum(w[:-1] * np.diff(t[b0:a1])[:, None], axis=0)
        ax = int(np.argmax(np.abs(ang)))
        if not 0.9 * angle_rad < abs(ang[ax]) < 1.1 * angle_rad:
            continue  # a re-positioning, not a turn of the known angle
        per_axis[ax].append(angle_rad / abs(ang[ax]))
        detail.append({"axis": "xyz"[ax], "measured_deg": float(np.degrees(ang[ax]))})
    if not any(per_axis.values()):
        raise CalibrationError(
            f"gyro --turn-angle {np.degrees(angle_rad):.0f}: no turn of "
            "about that angle found between static segments"
        )
    scale = np.array([np.mean(v) if v else 1.0 for v in per_axis.values()])
    sd = np.array(
        [np.std(v) / np.sqrt(len(v)) if len(v) > 1 else np.nan for v in per_axis.values()]
    )
    return {
        "matrix": np.diag(scale).tolist(),
        "scale": scale.tolist(),
        "sigma_scale": sd.tolist(),
        "turns": detail,
        "axes_calibrated": [a for a in "xyz" if per_axis["xyz".index(a)]],
    }


def tumble(
    t: np.ndarray,
    gyro: np.ndarray,
    accel_cal: np.ndarray,
    bias: np.ndarray,
    segs: list[tuple[int, int]],
) -> dict:
    """Full matrix from the rotations between static poses (gravity directions)."""
    if len(segs) < 4:
        raise CalibrationError(f"gyro tumble: {len(segs)} static poses, need at least 4")
    g = [accel_cal[a:b].mean(axis=0) for a, b in segs]
    g = [v / np.linalg.norm(v) for v in g]
    moves = [(segs[i][1] - 1, segs[i + 1][0] + 1) for i in range(len(segs) - 1)]
    data = [(t[a:b], gyro[a:b] - bias) for a, b in moves]

    def resid(x):
        M = x.reshape(3, 3)
        out = []
        for (tt, w), g0, g1 in zip(data, g[:-1], g[1:]):
            R = _integrate(tt, w @ M.T)  # body(start) → body(end) rotation
            out.append(R.T @ g0 - g1)  # gravity seen at the end, predicted from the start
        return np.concatenate(out)

    sol = least_squares(resid, np.eye(3).ravel(), x_scale=0.01)
    M = sol.x.reshape(3, 3)
    r = sol.fun.reshape(-1, 3)
    dof = max(len(sol.fun) - 9, 1)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * float(np.sum(sol.fun**2)) / dof
        sd = np.sqrt(np.diag(cov)).reshape(3, 3)
    except np.linalg.LinAlgError:
        sd = np.full((3, 3), np.nan)
    return {
        "matrix": M.tolist(),
        "sigma_matrix": sd.tolist(),
        "residual_rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(r**2, axis=1))))),
        "moves": len(data),
    }
