"""Magnetometer hard/soft-iron calibration: ``calibrated = soft_iron @ (raw − hard_iron)``.

3-D: algebraic ellipsoid fit (Li & Griffiths, "Least squares ellipsoid specific fitting",
GMAP 2004: the general quadric by its smallest generalized eigenvector, here the SVD of the
design matrix), then nonlinear refinement of the field-norm residual with a robust loss
(scipy ``least_squares``). The soft-iron matrix is symmetric, scaled so that the mean
calibrated norm equals the fitted field strength.

2-D (planar motion, e.g. a car turning circles: thesis §10.3): the rotation axis is found from
the data (the direction of least spread), and a 2×2 block plus a 2-D offset are fitted in the
plane. In yaw-only motion the vertical field leaks through the soft-iron xz/yz terms into the
apparent x/y offset; that *effective* offset is what is observable and what heading needs.
The vertical offset is not observable and is not returned (``null``).

Outliers (manholes, passing trucks) are samples whose norm residual exceeds 5 robust σ
(MAD) after the first fit; they are excluded and counted.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import sqrtm
from scipy.optimize import least_squares

from navtool.errors import CalibrationError


def _sym(p: np.ndarray) -> np.ndarray:
    return np.array([[p[0], p[1], p[2]], [p[1], p[3], p[4]], [p[2], p[4], p[5]]])


def fit_quadric(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Algebraic fit of the conic/quadric xᵀAx + 2bᵀx + c = 0 to (N, d) points, d = 2 or 3
    (smallest right singular vector of the design matrix): (centre, M) with
    (x − centre)ᵀ M (x − centre) ≈ 1, and the design matrix's condition number. M is positive
    definite only for an ellipse/ellipsoid."""
    d = x.shape[1]
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    D = np.c_[x * x, np.stack([2 * x[:, i] * x[:, j] for i, j in pairs], 1), 2 * x, np.ones(len(x))]
    _, sv, vt = np.linalg.svd(D, full_matrices=False)
    v = vt[-1]
    A = np.diag(v[:d])
    for k, (i, j) in enumerate(pairs):
        A[i, j] = A[j, i] = v[d + k]
    b = v[d + len(pairs) : 2 * d + len(pairs)]
    c = v[-1]
    if np.trace(A) < 0:
        A, b, c = -A, -b, -c
    centre = -np.linalg.solve(A, b)
    return centre, A / (centre @ A @ centre - c), float(sv[0] / sv[-1])


def ellipsoid_algebraic(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """General quadric → (centre, S) with ‖S(x − centre)‖ ≈ 1."""
    centre, M, _ = fit_quadric(x)
    if np.any(np.linalg.eigvalsh(M) <= 0):
        raise CalibrationError(
            "magnetometer: the data do not form an ellipsoid (not enough "
            "rotation coverage, or planar motion)"
        )
    return centre, np.real(sqrtm(M))


def planarity(x: np.ndarray) -> tuple[float, np.ndarray]:
    """(ratio of least to largest spread, unit normal of the least-spread direction)."""
    c = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    return float(s[-1] / s[0]), vt[-1]


def _norm_spread(v: np.ndarray) -> float:
    n = np.linalg.norm(v, axis=1)
    return float(np.std(n) / np.mean(n) * 100)


def _spread_of(sec: dict, raw: np.ndarray) -> tuple[float, float]:
    """Norm spread (%) of ``raw`` before and after the fit ``sec`` (in the plane for 2-D)."""
    soft = np.asarray(sec["soft_iron"], float)
    hard = np.array([0.0 if v is None else v for v in sec["hard_iron_T"]], float)
    if sec["mode"] == "2d":
        xy = raw[:, :2]
        return _norm_spread(xy), _norm_spread((xy - hard[:2]) @ soft[:2, :2].T)
    return _norm_spread(raw), _norm_spread((raw - hard) @ soft.T)


def check_improves(raw: np.ndarray, fit, gyro=None, blocks: int = 10) -> dict:
    """Cross-validation: fit on half of the session (alternate blocks in time), test on the
    other half; and the full fit on all of it. A fit that does not lower the norm spread on
    both is refused (a disturbed session, a normalized or already calibrated sensor)."""
    full = fit(raw, gyro)
    if full.get("fit") == "rejected":
        return full
    before, after = _spread_of(full, raw)
    idx = np.array_split(np.arange(len(raw)), blocks)
    train = np.concatenate(idx[0::2])
    test = np.concatenate(idx[1::2])
    cv = {}
    try:
        half = fit(raw[train], gyro)
        if half.get("fit") != "rejected" and half["mode"] == full["mode"]:
            b, a = _spread_of(half, raw[test])
            cv = {"heldout_spread_before_pct": b, "heldout_spread_after_pct": a}
    except CalibrationError:
        pass  # half the data is not enough for this fit: judged on the full fit only
    full.update(cv)
    worse = after >= before or (
        cv and cv["heldout_spread_after_pct"] >= cv["heldout_spread_before_pct"]
    )
    if worse:
        held = (
            f", held-out half {cv['heldout_spread_before_pct']:.2f} % → "
            f"{cv['heldout_spread_after_pct']:.2f} %"
            if cv
            else ""
        )
        raise CalibrationError(
            f"magnetometer {full['mode']} fit does not improve the data (norm spread "
            f"{before:.2f} % → {after:.2f} % on the session{held}): disturbed field, too "
            "little rotation, or a sensor already calibrated; record circles (2-D) or turn "
            "the sensor through all orientations away from iron"
        )
    return full


def fit_mag(raw: np.ndarray, gyro: np.ndarray | None = None, planar_ratio: float = 0.2) -> dict:
    """Fit hard/soft iron from (N, 3) raw samples in tesla. ``gyro`` (M, 3) rad/s, when
    given, tells yaw-only motion (≥ 90 % of the rotation energy about one axis)."""
    if len(raw) < 30:
        raise CalibrationError(f"magnetometer calibration: {len(raw)} samples, need ≥ 30")
    norm = np.linalg.norm(raw, axis=1)
    u = raw / np.maximum(norm[:, None], 1e-30)
    if np.std(norm) < 1e-4 * np.mean(norm) and 1 - np.linalg.norm(u.mean(axis=0)) > 0.05:
        raise CalibrationError(
            f"magnetometer: the field norm is constant ({np.mean(norm) * 1e6:.3f} µT ± "
            f"{100 * np.std(norm) / np.mean(norm):.4f} %) while the sensor turns: the driver "
            "publishes a normalized direction, not the raw field, and hard/soft iron cannot "
            "be estimated from it; calibrate the raw magnetometer topic"
        )
    ratio, normal = planarity(raw)
    yaw_only = False
    if gyro is not None and len(gyro) > 10:
        e = np.mean(gyro**2, axis=0)
        yaw_only = bool(e.max() / e.sum() > 0.9)
        if yaw_only:
            normal = np.eye(3)[int(np.argmax(e))]
    if ratio < planar_ratio or yaw_only:
        return _fit_2d(raw, normal, ratio)
    scale = float(np.median(np.linalg.norm(raw - raw.mean(axis=0), axis=1)))
    out = _fit_3d(raw / scale)  # unit-scale data: a meaningful condition number
    out["hard_iron_T"] = (np.asarray(out["hard_iron_T"]) * scale).tolist()
    out["field_T"] *= scale
    out["planarity"] = ratio
    u = raw / np.linalg.norm(raw, axis=1, keepdims=True)
    out["coverage"] = float(1 - np.linalg.norm(u.mean(axis=0)))  # 0: one direction, 1: sphere
    plausible = (
        10e-6 < out["field_T"] < 100e-6 and np.linalg.cond(np.asarray(out["soft_iron"])) < 2.0
    )
    if not plausible:
        # a cap of the sphere cannot pin an ellipsoid down: keep the data as they are
        out.update(
            {
                "hard_iron_T": [0.0, 0.0, 0.0],
                "soft_iron": np.eye(3).tolist(),
                "field_T": float(np.mean(np.linalg.norm(raw, axis=1))),
                "norm_spread_after_pct": _norm_spread(raw),
                "fit": "rejected",
                "note": f"orientation coverage {out['coverage']:.2f} is too small for an "
                "ellipsoid fit (the fit was implausible): identity kept; rotate "
                "the sensor through all orientations",
            }
        )
    return out


def _fit_3d(raw: np.ndarray) -> dict:
    try:
        centre, S = ellipsoid_algebraic(raw)
    except CalibrationError:
        # the general quadric is not an ellipsoid (poor coverage, disturbances): start the
        # refinement from the linear sphere fit |x|² = 2c·x + (r² − |c|²) instead
        A = np.c_[2 * raw, np.ones(len(raw))]
        sol0, *_ = np.linalg.lstsq(A, np.sum(raw**2, axis=1), rcond=None)
        centre = sol0[:3]
        S = np.eye(3) / np.sqrt(sol0[3] + centre @ centre)
    keep = np.ones(len(raw), bool)
    for _ in range(2):
        r = np.linalg.norm((raw - centre) @ S.T, axis=1) - 1
        mad = np.median(np.abs(r - np.median(r))) * 1.4826 + 1e-9
        keep = np.abs(r - np.median(r)) < 5 * mad

        def resid(p, sel=raw[keep]):
            return np.linalg.norm((sel - p[:3]) @ _sym(p[3:]).T, axis=1) - 1.0

        p0 = np.r_[centre, S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]]
        sol = least_squares(resid, p0, loss="soft_l1", f_scale=0.01)
        centre, S = sol.x[:3], _sym(sol.x[3:])
    cal = (raw - centre) @ S.T
    field = float(np.mean(np.linalg.norm(cal[keep], axis=1)))
    # express the soft iron in tesla: calibrated norm = field strength (scale is free otherwise)
    soft = S * (1.0 / np.cbrt(np.linalg.det(S)))
    field_T = field / np.cbrt(np.linalg.det(S))
    calT = (raw - centre) @ soft.T
    J = sol.jac
    return {
        "mode": "3d",
        "hard_iron_T": centre.tolist(),
        "soft_iron": soft.tolist(),
        "field_T": field_T,
        "outliers": int((~keep).sum()),
        "samples": len(raw),
        "norm_spread_centred_pct": _norm_spread(raw - raw.mean(axis=0)),
        "norm_spread_raw_pct": _norm_spread(raw),
        "norm_spread_after_pct": _norm_spread(calT[keep]),
        "condition": float(np.linalg.cond(J)),
    }


def _fit_2d(raw: np.ndarray, normal: np.ndarray, ratio: float) -> dict:
    """Ellipse in the plane of motion (assumed ⊥ to the body z axis when the normal is close
    to it, as for a level car; else the data's own plane)."""
    z = np.array([0.0, 0, 1.0])
    if abs(normal @ z) < np.cos(np.radians(30)):
        raise CalibrationError(
            "magnetometer: the motion is planar but not about the sensor's z axis (tilt "
            f"{np.degrees(np.arccos(abs(normal @ z))):.0f}°); mount it level or rotate in 3-D"
        )
    xy = raw[:, :2]
    # unit-scale data (tesla are ~5e-5): a meaningful condition number (it was 1e11)
    sc = float(np.median(np.linalg.norm(xy - xy.mean(axis=0), axis=1))) or 1.0
    keep = np.ones(len(xy), bool)
    for _ in range(2):
        centre, M, _ = fit_quadric(xy[keep])
        # (the fit itself on the data as they are: an algebraic fit is not scale-invariant,
        # and on the NEU car the tesla-scaled one is the one that holds up)
        cond = fit_quadric((xy[keep] - xy[keep].mean(axis=0)) / sc)[2]
        if np.any(np.linalg.eigvalsh(M) <= 0):
            raise CalibrationError(
                "magnetometer 2-D fit: the horizontal data do not form an "
                "ellipse; drive full circles"
            )
        S = np.real(sqrtm(M))
        r = np.linalg.norm((xy - centre) @ S.T, axis=1) - 1
        mad = np.median(np.abs(r - np.median(r))) * 1.4826 + 1e-12
        keep = np.abs(r - np.median(r)) < 5 * mad
    soft2 = S / np.sqrt(np.linalg.det(S))
    h = float(np.mean(np.linalg.norm((xy[keep] - centre) @ soft2.T, axis=1)))
    soft = np.eye(3)
    soft[:2, :2] = soft2
    cal = (xy - centre) @ soft2.T
    return {
        "mode": "2d",
        "hard_iron_T": [float(centre[0]), float(centre[1]), None],
        "soft_iron": soft.tolist(),
        "field_T": None,
        "horizontal_field_T": h,
        "outliers": int((~keep).sum()),
        "samples": len(raw),
        "planarity": ratio,
        "norm_spread_centred_pct": _norm_spread(xy - xy.mean(axis=0)),
        "norm_spread_raw_pct": _norm_spread(xy),
        "norm_spread_after_pct": _norm_spread(cal[keep]),
        "note": "planar (yaw-only) motion: x/y offset and 2×2 soft iron fitted in the plane; "
        "the offset is the effective one (vertical field leaks in through xz/yz soft "
        "iron); the z offset is not observable and is not returned",
        "condition": cond,
    }
