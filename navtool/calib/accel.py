"""Accelerometer calibration from static poses: ``calibrated = matrix @ (raw − offset)``.

* Multi-position fit (Tedaldi et al., ICRA 2014; Skog & Händel 2006): the calibrated specific
  force at rest has norm g in every pose. Nonlinear least squares (scipy ``least_squares``,
  soft-L1 robust loss) over a lower-triangular matrix (6) and the offset (3): the full 3×3
  matrix is defined only up to a rotation, which a norm cannot see, so the triangular form
  fixes the frame to the sensor's x axis and xy plane.
* Six-face linear model (thesis eq. 10.1–10.2, ST AN4508): when the poses include the six
  faces (±x, ±y, ±z up within 15°), the 12 parameters are solved by linear least squares
  against the known gravity directions.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from navtool.errors import CalibrationError

AXES = {"+x": (0, 1), "-x": (0, -1), "+y": (1, 1), "-y": (1, -1), "+z": (2, 1), "-z": (2, -1)}


def _tri(p: np.ndarray) -> np.ndarray:
    return np.array([[p[0], 0.0, 0.0], [p[1], p[2], 0.0], [p[3], p[4], p[5]]])


def coverage(means: np.ndarray) -> list[str]:
    """Axis directions (±x, ±y, ±z pointing up) that no pose covers by more than 0.5 g."""
    u = means / np.linalg.norm(means, axis=1, keepdims=True)
    return [name for name, (i, s) in AXES.items() if not np.any(s * u[:, i] > 0.5)]


def fit_accel(means: np.ndarray, counts: np.ndarray, gravity: float, noise_sigma: float) -> dict:
    """Fit from per-pose mean specific force (P, 3) m/s² and sample counts (P,)."""
    p = len(means)
    missing = coverage(means)
    if p < 6 or missing:
        raise CalibrationError(
            f"accelerometer calibration needs at least 6 well-spread static poses: found {p}"
            + (f", no pose with {', '.join(missing)} up" if missing else "")
            + "; add poses with those axes pointing up and hold each still for 3–5 s"
        )
    w = np.sqrt(counts / counts.mean())

    def resid(x):
        cal = (means - x[6:9]) @ _tri(x[:6]).T
        return w * (np.linalg.norm(cal, axis=1) - gravity)

    x0 = np.r_[1, 0, 1, 0, 0, 1, means.mean(axis=0) * 0]
    sol = least_squares(resid, x0, loss="soft_l1", f_scale=0.05, x_scale="jac")
    M = _tri(sol.x[:6])
    if M[0, 0] < 0:  # the triangular form is defined up to signs of its columns' frame
        M = -M
    off = sol.x[6:9]
    res = np.linalg.norm((means - off) @ M.T, axis=1) - gravity
    J = sol.jac
    dof = max(p - 9, 1)
    s2 = max(float(np.sum(sol.fun**2)) / dof, (noise_sigma**2) / counts.mean())
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        with np.errstate(invalid="ignore"):  # an underdetermined fit: NaN, said by the choice
            sd = np.sqrt(np.diag(cov))
    except np.linalg.LinAlgError:
        sd = np.full(9, np.nan)
    out = {
        "matrix": M.tolist(),
        "offset_mps2": off.tolist(),
        "gravity_mps2": gravity,
        "residual_rms_mps2": float(np.sqrt(np.mean(res**2))),
        "residual_per_pose_mps2": res.tolist(),
        "residual_before_mps2": (np.linalg.norm(means, axis=1) - gravity).tolist(),
        "sigma_matrix_tri": sd[:6].tolist(),
        "sigma_offset_mps2": sd[6:9].tolist(),
        "poses": p,
        "model": "lower-triangular matrix + offset (norm fit)",
        "condition": float(np.linalg.cond(J)),
    }
    faces = six_face(means, gravity)
    if faces is not None:
        out["six_face"] = faces
    return _choose(out, means, gravity)


# the norm fit has 9 unknowns: with fewer than 10 poses it fits them exactly (a residual of
# 1e-9 that proves nothing); its condition number grows without bound as poses repeat
MIN_POSES_NORM_FIT = 10
MAX_CONDITION = 1e3


def _norm_residual(M: np.ndarray, off: np.ndarray, means: np.ndarray, gravity: float) -> float:
    return float(np.sqrt(np.mean((np.linalg.norm((means - off) @ M.T, axis=1) - gravity) ** 2)))


def _choose(out: dict, means: np.ndarray, gravity: float) -> dict:
    """The main result is the method that fits best where both are determined: the six-face
    model (frame fixed by the faces, as a Ferraris calibration's) when the norm fit is
    underdetermined (< 10 poses) or ill-conditioned, or fits the poses' norms no better
    than it (within 1.5× + 0.01 m/s²); else the norm fit. ``method_choice`` says why. No
    determined, well-conditioned fit: a CalibrationError."""
    p = len(means)
    before = float(np.sqrt(np.mean((np.linalg.norm(means, axis=1) - gravity) ** 2)))
    out["residual_rms_before_mps2"] = before
    norm_ok = p >= MIN_POSES_NORM_FIT and out["condition"] <= MAX_CONDITION
    faces = out.get("six_face")
    if faces is not None:
        Mf, of = np.asarray(faces["matrix"]), np.asarray(faces["offset_mps2"])
        faces["norm_residual_rms_mps2"] = _norm_residual(Mf, of, means, gravity)
    why = ""
    if faces is not None and faces["condition"] <= MAX_CONDITION:
        rn, rf = out["residual_rms_mps2"], faces["norm_residual_rms_mps2"]
        if not norm_ok or rf <= 1.5 * rn + 0.01:
            if p < MIN_POSES_NORM_FIT:
                reason = f"the norm fit is underdetermined with {p} poses"
            elif not norm_ok:
                reason = f"the norm fit is ill-conditioned ({out['condition']:.3g})"
            else:
                reason = f"it fits the norms as well ({rf:.4f} vs {rn:.4f} m/s²)"
            why = f"six-face model: {reason}; its frame is the faces' (as a Ferraris calibration's)"
            norm = {k: out[k] for k in ("matrix", "offset_mps2", "residual_rms_mps2", "condition")}
            out["norm_fit"] = norm
            out["matrix"], out["offset_mps2"] = faces["matrix"], faces["offset_mps2"]
            out["residual_rms_mps2"] = rf
            out["condition"] = faces["condition"]
            out["model"] = "full matrix + offset (six-face linear fit)"
            out["residual_per_pose_mps2"] = (
                np.linalg.norm((means - of) @ Mf.T, axis=1) - gravity
            ).tolist()
    if not why:
        if not norm_ok:
            raise CalibrationError(
                f"accelerometer calibration: no determined fit — {p} poses (the norm fit "
                f"needs ≥ {MIN_POSES_NORM_FIT} distinct ones, condition {out['condition']:.3g}) "
                "and no usable six faces; hold the sensor still in more orientations (each "
                "axis up and down, and some in between)"
            )
        why = f"norm fit over {p} poses (condition {out['condition']:.3g})"
    out["method_choice"] = why
    if out["residual_rms_mps2"] > before:
        raise CalibrationError(
            f"accelerometer calibration: the fit leaves the poses worse than the raw data "
            f"(norm residual {out['residual_rms_mps2']:.4f} vs {before:.4f} m/s² raw): the "
            "holds are not static or the units are wrong"
        )
    return out


def six_face(means: np.ndarray, gravity: float, tol_deg: float = 15.0) -> dict | None:
    """Thesis eq. 10.2 / AN4508: [a 1] @ W = g·e over the six faces (12 parameters)."""
    u = means / np.linalg.norm(means, axis=1, keepdims=True)
    rows, targets = [], []
    for i, s in AXES.values():
        cos = s * u[:, i]
        k = int(np.argmax(cos))
        if cos[k] < np.cos(np.radians(tol_deg)):
            return None
        rows.append(np.r_[means[k], 1.0])
        e = np.zeros(3)
        e[i] = s * gravity
        targets.append(e)
    A, Y = np.array(rows), np.array(targets)
    W, *_ = np.linalg.lstsq(A, Y, rcond=None)  # (4, 3): ACC11..ACC33 and ACC10..ACC30
    M = W[:3].T
    off = -np.linalg.solve(M, W[3])
    res = np.linalg.norm(A @ W - Y, axis=1)
    # the design's condition with each column scaled to unit norm (units differ: m/s², 1)
    An = A / np.linalg.norm(A, axis=0, keepdims=True)
    return {
        "matrix": M.tolist(),
        "offset_mps2": off.tolist(),
        "residual_rms_mps2": float(np.sqrt(np.mean(res**2))),
        "condition": float(np.linalg.cond(An)),
    }
