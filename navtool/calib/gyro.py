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


def _turn_runs(
    gyro: np.ndarray, bias: np.ndarray, still: np.ndarray, rate_hz: float
) -> list[tuple[int, int]]:
    """[start, stop) of each turn: a run of motion about one dominant axis, split where the
    dominant axis changes for more than 0.2 s (a recording whose rests between the turns
    were cut out runs its turns back to back), and widened over the slow start and end of
    the turn up to the rests (or to the quietest sample between two back-to-back turns):
    those degrees count too."""
    w = gyro - bias
    n = len(w)
    mag = np.linalg.norm(w, axis=1)
    moving = ~still & (mag > np.radians(5.0))
    ax = np.argmax(np.abs(w), axis=1)
    hold = max(int(0.2 * rate_hz), 3)
    cores = []
    i = 0
    while i < n:
        if not moving[i]:
            i += 1
            continue
        axis, j, last = ax[i], i, i
        while j < n and not still[j]:
            if moving[j] and ax[j] != axis:
                k = j
                while k < n and moving[k] and ax[k] != axis:
                    k += 1
                if k - j > hold:
                    break
            if moving[j] and ax[j] == axis:
                last = j
            j += 1
        cores.append([i, last + 1])
        i = max(j, last + 1)
    # widen: to the rest before/after, or to the quietest sample between two turns
    for c, nxt in zip(cores[:-1], cores[1:]):
        gap = slice(c[1], nxt[0])
        if still[gap].any():
            continue
        # where the next turn's axis takes over (its slow start belongs to it)
        nax = ax[nxt[0]]
        takes = np.nonzero(moving[gap] & (ax[gap] == nax))[0]
        if nxt[0] <= c[1]:
            cut = c[1]
        elif len(takes):
            cut = c[1] + int(takes[0])
        else:
            cut = c[1]
        c[1], nxt[0] = cut, cut
    for c in cores:
        while c[0] > 0 and not still[c[0] - 1] and not any(c[0] == o[1] for o in cores):
            c[0] -= 1
        while c[1] < n and not still[c[1]] and not any(c[1] == o[0] for o in cores):
            c[1] += 1
    return [(int(a), int(b)) for a, b in cores]


def turns(
    t: np.ndarray,
    gyro: np.ndarray,
    bias: np.ndarray,
    segs: list[tuple[int, int]],
    angle_rad: float,
) -> dict:
    """Scale (and, with a turn about each axis, the full matrix) from turns of a known angle.

    Each run of motion about one dominant axis (between rests, or back to back) is
    integrated after bias removal; a run within 10 % of the angle is a turn about that axis.
    With turns about all three axes the matrix is the Ferraris one (Ferraris et al., Sensors
    and Materials 7(5), 1995; as imucal): M = A · W⁻¹, W's columns the integrated rate vector
    of each axis's turns, A the angles — scale and cross-axis terms; else a diagonal scale.
    A negative ``angle_rad`` declares the turns' direction (right-hand rule about the axis):
    the matrix then carries the gyro's sign; a positive one only the magnitude."""
    still = np.zeros(len(t), bool)
    for a0, b0 in segs:
        still[a0:b0] = True
    dt = np.r_[np.diff(t), 0.0]
    signed = angle_rad < 0
    target = abs(angle_rad)
    per_axis: dict[int, list[np.ndarray]] = {0: [], 1: [], 2: []}
    detail = []
    rate = (len(t) - 1) / max(float(t[-1] - t[0]), 1e-9)
    for a0, b0 in _turn_runs(gyro, bias, still, rate):
        v = np.sum((gyro[a0:b0] - bias) * dt[a0:b0, None], axis=0)
        ax = int(np.argmax(np.abs(v)))
        if not 0.9 * target < abs(v[ax]) < 1.1 * target:
            continue  # a re-positioning, not a turn of the known angle
        # unsigned: a turn and its way back are the same evidence of the scale
        per_axis[ax].append(v if signed else v * np.sign(v[ax]))
        detail.append(
            {
                "axis": "xyz"[ax],
                "measured_deg": float(np.degrees(v[ax])),
                "start_s": float(t[a0] - t[0]),
            }
        )
    if not any(per_axis.values()):
        raise CalibrationError(
            f"gyro --turn-angle {np.degrees(angle_rad):.0f}: no turn of about that angle "
            "found (a run of rotation about one axis, between rests or back to back)"
        )
    sign = {
        i: (np.sign(angle_rad) if signed else np.sign(np.mean([v[i] for v in vs])))
        for i, vs in per_axis.items()
        if vs
    }
    scale = np.array(
        [
            np.mean([target / abs(v[i]) for v in vs]) * sign[i] if vs else 1.0
            for i, vs in per_axis.items()
        ]
    )
    if not signed:
        scale = np.abs(scale)
    sd = np.array(
        [
            np.std([target / abs(v[i]) for v in vs]) / np.sqrt(len(vs)) if len(vs) > 1 else np.nan
            for i, vs in per_axis.items()
        ]
    )
    out = {
        "scale": scale.tolist(),
        "sigma_scale": sd.tolist(),
        "turns": detail,
        "axes_calibrated": [a for a in "xyz" if per_axis["xyz".index(a)]],
    }
    if all(per_axis.values()):
        W = np.column_stack([np.mean(per_axis[i], axis=0) for i in range(3)])
        A = np.diag([(angle_rad if signed else target * np.sign(W[i, i])) for i in range(3)])
        M = A @ np.linalg.inv(W)
        if not signed:  # the magnitude only: the gyro's own axis signs are kept
            M = M * np.sign(np.diag(M))[:, None]
        out["matrix"] = M.tolist()
        out["condition"] = float(np.linalg.cond(W))
        out["model"] = "full matrix from a turn about each axis (Ferraris)"
    else:
        out["matrix"] = np.diag(scale).tolist()
        out["model"] = "diagonal scale (turns about " + ", ".join(out["axes_calibrated"]) + ")"
    return out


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
    r0 = resid(np.eye(3).ravel()).reshape(-1, 3)
    return {
        "matrix": M.tolist(),
        "sigma_matrix": sd.tolist(),
        "residual_rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(r**2, axis=1))))),
        "residual_identity_deg": float(np.degrees(np.sqrt(np.mean(np.sum(r0**2, axis=1))))),
        "moves": len(data),
    }
