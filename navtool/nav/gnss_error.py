"""The receiver's error model from the log itself: white part and time-correlated part.

A receiver's reported σ (NavSatFix covariance, u-blox hAcc) is its *total* error, and most of
it is slow: multipath, atmosphere and orbit errors wander over tens of seconds, so
consecutive 5–10 Hz fixes agree to decimetres while their σ says metres. Taken as white, such
fixes make the filter overconfident (its NEES far above the χ² band) and every fix pulls the
track; taken with the full σ as white *and* a correlated state, the track's own shape (its
heading, its length) is thrown away.

Here the split is measured (covariance matching on the residuals of a first smoothed pass,
Mehra 1972): the residuals of consecutive fixes differ by the white part only (a Gauss–Markov
error with τ ≫ the fix interval cancels in the difference), so
σ_white² = var(r_k − r_{k−1}) / 2 (robust: from the MAD), and the rest of the reported σ is
given to the first-order Gauss–Markov states (Groves 2013, *Principles of GNSS, Inertial, and
Multisensor Integrated Navigation Systems*, §9.4.2.4 and §14.3.3).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from navtool.model import DEFAULT_GNSS_SIGMA_M, Trajectory
from navtool.nav.config import FuseConfig
from navtool.nav.ekf import GM
from navtool.nav.inputs import FLAT_SIGMA_V_M, RTK_SIGMA_FLOOR_M, RTK_UNKNOWN_SIGMA_M, NavInputs

MAD = 1.4826  # MAD → σ of a normal distribution
UNKNOWN_MIN_M = 0.05  # the least σ measured for fixes that came without one, m
UNKNOWN_MIN_RTK_M = 0.005  # … for RTK fixes


@dataclass(frozen=True)
class GnssErrorSplit:
    white_h_m: float  # measured white σ per horizontal axis
    white_v_m: float
    reported_h_m: float  # median reported σ per horizontal axis
    reported_v_m: float
    gm_h_m: float  # σ given to the Gauss–Markov states (0: the fixes are white as reported)
    gm_v_m: float
    pairs: int


def antenna_residuals(inp: NavInputs, xs: np.ndarray, omega_b: np.ndarray):
    """Fix epochs and z − h(x) without the correlated-error states (ENU m), for packed states
    ``xs`` (M+1, NS): antenna = p + R R_vbᵀ (l_ant − l_imu) + v_ant · (dt + τ)."""
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    x = xs[j]
    R = x[:, 6:15].reshape(-1, 3, 3)
    Rvb = x[:, 23:32].reshape(-1, 3, 3)
    Lb = np.einsum("nji,nj->ni", Rvb, x[:, 35:38] - x[:, 32:35])
    RL = np.einsum("nij,nj->ni", R, Lb)
    v_ant = x[:, 3:6] + np.einsum("nij,nj->ni", R, np.cross(omega_b[j], Lb))
    h = x[:, 0:3] + RL + v_ant * (inp.gnss_dt[j] + x[:, 38])[:, None]
    return j, inp.gnss_z[j] - h


def split_gnss_error(
    inp: NavInputs, xs: np.ndarray, omega_b: np.ndarray, floor_m: float
) -> GnssErrorSplit | None:
    """The white/correlated split of the fixes' error, or None with too few consecutive fixes
    (< 30 pairs). ``floor_m``: the least white σ believed (quantization of the position)."""
    j, r = antenna_residuals(inp, xs, omega_b)
    if len(j) < 31:
        return None
    t = inp.t_ep[j] + inp.gnss_dt[j]
    dt = np.diff(t)
    step = float(np.median(dt))
    ok = dt <= 2.5 * step  # consecutive fixes, no gap between them
    if ok.sum() < 30:
        return None
    d = np.diff(r, axis=0)[ok]
    dev = MAD * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / np.sqrt(2.0)
    white_h = max(float(np.sqrt(0.5 * (dev[0] ** 2 + dev[1] ** 2))), floor_m)
    white_v = max(float(dev[2]), floor_m)
    c = inp.gnss_cov[j]
    rep_h = float(np.median(np.sqrt(0.5 * (c[:, 0, 0] + c[:, 1, 1]))))
    rep_v = float(np.median(np.sqrt(c[:, 2, 2])))
    # the spread of the residuals themselves: a lower bound of the total error (the smoothed
    # path follows part of the slow error)
    tot = MAD * np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    tot_h = float(np.sqrt(0.5 * (tot[0] ** 2 + tot[1] ** 2)))
    gm_h = gm_v = 0.0
    if white_h < 0.7 * rep_h:
        gm_h = float(np.sqrt(max(rep_h, tot_h) ** 2 - white_h**2))
        gm_v = float(np.sqrt(max(rep_v**2 - min(white_v, rep_v) ** 2, (0.5 * gm_h) ** 2)))
    return GnssErrorSplit(white_h, white_v, rep_h, rep_v, gm_h, gm_v, int(ok.sum()))


def measured_unknown_sigma(
    inp: NavInputs, xs: np.ndarray, omega_b: np.ndarray, floor_m: float, vertical_m: float = 0.0
) -> tuple[NavInputs, float, float, float] | None:
    """Fixes that came without a covariance (``inp.gnss_cov_unknown``) get the σ their
    residuals about a first pass show (robust spread, horizontal within 0.05-20 m, an RTK
    fix's from 5 mm; the vertical only raised; covariance matching, Mehra 1972), or None
    when there are too few (< 30) or the stand-in σ is within 30 % of it. A stand-in σ far from
    the truth misweights every fix (a u-blox at 0.3 m taken as 2.5 m: NIS 99 % below its
    band, the causal filter slow to learn its biases). RTK fixes (``inp.gnss_rtk``) are
    measured apart, from their centimetre stand-in. Returns (inputs, σ_h, σ_v, the stand-in
    σ_h) of the larger group measured."""
    unk = inp.gnss_cov_unknown
    if unk is None or not unk.any():
        return None
    j, r = antenna_residuals(inp, xs, omega_b)
    rtk = inp.gnss_rtk if inp.gnss_rtk is not None else np.zeros(len(unk), bool)
    gc = inp.gnss_cov.copy()
    found = []
    # RTK fixes (their stand-in centimetres) apart from the others (2.5 m)
    for group, stand_in, least, floor in (
        (unk & ~rtk, DEFAULT_GNSS_SIGMA_M, UNKNOWN_MIN_M, floor_m),
        (unk & rtk, RTK_UNKNOWN_SIGMA_M, UNKNOWN_MIN_RTK_M, min(floor_m, RTK_SIGMA_FLOOR_M)),
    ):
        keep = group[j]
        if keep.sum() < 30:
            continue
        rg = r[keep]
        dev = MAD * np.median(np.abs(rg - np.median(rg, axis=0)), axis=0)
        sh = float(np.clip(np.sqrt(0.5 * (dev[0] ** 2 + dev[1] ** 2)), least, 20.0))
        if 0.7 < sh / stand_in < 1.3:  # the stand-in (``inputs.prepare``) is close
            continue
        # vertical: only ever raised from the stand-in's (a receiver's heights are its
        # worst channel, and a first pass follows their slow error: measured, a u-blox's
        # 0.24 m pulled a car's frame to a 13° roll through the vertical no-sideslip
        # constraint)
        sv = min(max(dev[2], 2.0 * sh, 2.0 * stand_in), 40.0)
        sv = max(sv, vertical_m)  # [noise] gnss_vertical_sigma_m still holds
        gc[group] = np.diag([sh**2, sh**2, sv**2]) + floor**2 * np.eye(3)
        found.append((int(keep.sum()), sh, sv, stand_in))
    if not found:
        return None
    # a 2-D fix (no height) keeps its 1 km vertical σ
    flat = inp.gnss_cov[:, 2, 2] >= (0.99 * FLAT_SIGMA_V_M) ** 2
    gc[flat, 2, :] = inp.gnss_cov[flat, 2, :]
    gc[flat, :, 2] = inp.gnss_cov[flat, :, 2]
    _, sh, sv, stand_in = max(found)  # the larger group's, for the warning
    return replace(inp, gnss_cov=gc), sh, sv, stand_in


def with_white_covariance(inp: NavInputs, s: GnssErrorSplit) -> NavInputs:
    """The fixes' covariance scaled to the measured white part (shape per fix kept)."""
    f = np.array(
        [
            min(s.white_h_m / s.reported_h_m, 1.0),
            min(s.white_h_m / s.reported_h_m, 1.0),
            min(s.white_v_m / s.reported_v_m, 1.0),
        ]
    )
    return replace(inp, gnss_cov=inp.gnss_cov * np.outer(f, f)[None])


def unmodelled_gnss_error(inp, cfg: FuseConfig, xs, run) -> tuple[float, float] | None:
    """σ (horizontal, vertical, m) of the receiver's slow error when it is not modelled as
    states (``gnss_error_sigma_*_m = 0``): fixes taken as white let the smoother average
    their error away, and its covariance then claims centimetres where the receiver's
    multipath and atmosphere leave metres. Measured as in ``navtool.nav.gnss_error``
    (consecutive fixes' white scatter against the reported σ)."""
    from navtool.nav.ekf import gm_sigmas
    from navtool.nav.gnss_error import split_gnss_error

    if not inp.has_gnss or any(gm_sigmas(cfg.noise)):
        return None
    sp = split_gnss_error(inp, xs, run.omega_b, cfg.noise.gnss_sigma_floor_m)
    if sp is None or sp.gm_h_m <= 0.0:
        return None
    return float(sp.gm_h_m), float(sp.gm_v_m)


def with_slow_error(traj: Trajectory, slow: tuple[float, float]) -> Trajectory:
    """Position covariance + the receiver's slow error (a "consider" term: it is in every
    fix the solution rests on, so it is in the solution; Groves 2013 §14.3.3)."""
    if traj.pos_cov_m2 is None:
        return traj
    add = np.diag([slow[0] ** 2, slow[0] ** 2, slow[1] ** 2])
    return replace(traj, pos_cov_m2=np.asarray(traj.pos_cov_m2) + add)


def gm_keys(c: FuseConfig) -> dict:
    n = c.noise
    return {k: getattr(n, k) for k in ("gnss_error_sigma_h_m", "gnss_error_sigma_v_m")}


def gnss_error_model(inp, cfg: FuseConfig, xs, run, P0, P0_held, warnings: list[str]):
    """Resolve ``gnss_error_sigma_*_m = "auto"`` from the first pass (see
    ``navtool.nav.gnss_error``): the fixes' covariance scaled to their measured white scatter
    and the rest of the reported σ given to the Gauss–Markov states, or the states off."""
    from navtool.nav.gnss_error import split_gnss_error, with_white_covariance

    sp = split_gnss_error(inp, xs, run.omega_b, cfg.noise.gnss_sigma_floor_m)
    gm_h = sp.gm_h_m if sp is not None else 0.0
    gm_v = sp.gm_v_m if sp is not None else 0.0
    cfg = replace(
        cfg, noise=replace(cfg.noise, gnss_error_sigma_h_m=gm_h, gnss_error_sigma_v_m=gm_v)
    )
    if sp is None or gm_h <= 0.0:
        return inp, cfg, P0, P0_held
    inp = with_white_covariance(inp, sp)
    P0, P0_held = P0.copy(), P0_held.copy()
    for P in (P0, P0_held):
        P[GM, :] = P[:, GM] = 0.0
        P[GM, GM] = np.diag(np.array([gm_h, gm_h, gm_v]) ** 2)
    warnings.append(
        f"GNSS: consecutive fixes scatter by {sp.white_h_m:.2f} m (horizontal) where they "
        f"report {sp.reported_h_m:.2f} m: their error is mostly slow (multipath, atmosphere); "
        f"modelled as a correlated error of {gm_h:.2f} m / {gm_v:.2f} m over "
        f"{cfg.noise.gnss_error_tau_s:g} s on top of {sp.white_h_m:.2f} m white noise (set "
        "[noise] gnss_error_sigma_h_m to override)"
    )
    return inp, cfg, P0, P0_held
