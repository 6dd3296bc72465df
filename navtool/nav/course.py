"""The vehicle's motion at the start from GNSS and the wheels: the heading from the GNSS
track's chords carried back by the gyro (and, after a moving start, the vertical gyro bias a
line through them shows), the start velocity, and the acceleration the accelerometer sees
besides gravity in the first second. Used by ``navtool.nav.init``.
"""

from __future__ import annotations

import numpy as np

from navtool.nav.config import FuseConfig
from navtool.nav.inputs import NavInputs
from navtool.nav.preint import Preintegrated
from navtool.nav.so3 import wrap

COURSE_S = 60.0  # s of motion whose GNSS course, carried back by the gyro, sets the heading
# after a moving start the gyro bias is unknown: the first seconds only (a 4 °/s bias carried
# back over a minute's chords turned a real car's start 72° off)
MOVING_COURSE_S = 5.0


def gnss_velocity_at_start(inp: NavInputs, within_s: float = 2.0) -> np.ndarray | None:
    """ENU velocity at the start (m/s) from the receiver: its first Doppler velocity within
    ``within_s``, else the chord of the first fixes that far apart; None without either."""
    v = np.nonzero(np.isfinite(inp.gnss_v[:, 0]) & (inp.t_ep <= within_s))[0]
    if len(v):
        out = np.array(inp.gnss_v[v[0]], float)
        out[~np.isfinite(out)] = 0.0
        return out
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]) & (inp.t_ep <= within_s))[0]
    if len(j) < 2 or inp.t_ep[j[-1]] - inp.t_ep[j[0]] < 0.2:
        return None
    # the shortest chord of at least 0.5 s (a car accelerating: a longer one is later's speed)
    k = j[np.searchsorted(inp.t_ep[j], inp.t_ep[j[0]] + 0.5).clip(max=len(j) - 1)]
    d = inp.gnss_z[k] - inp.gnss_z[j[0]]
    out = d / (inp.t_ep[k] - inp.t_ep[j[0]])
    out[2] = 0.0
    return out


def vehicle_accel(
    inp: NavInputs, cfg: FuseConfig, last: int, k0: float, yaw_rate_rps: float = 0.0
) -> np.ndarray:
    """The vehicle's mean acceleration over the first ``last`` IMU samples, vehicle frame
    (m/s²): along track from the wheel speed's change (without wheels: the receiver's
    velocity, when it has one); across, the centripetal speed × turn rate — the turn from the
    bicycle model when there is steering, else from the receiver's course (its velocity's
    direction, free of the gyro's bias), else ``yaw_rate_rps`` (the gyro about the vehicle's
    vertical). At a moving start this is what the accelerometer sees besides gravity: a car
    pulling away at 1.3 m/s² reads as 8° of pitch, one starting in a 26 °/s turn at 5 m/s
    (the RTK car cut at 50 s) as 13° of roll."""
    t_end = inp.t_imu[min(last, len(inp.t_imu) - 1)]
    m = (inp.t_ep <= t_end) & np.isfinite(inp.speed)
    v = inp.speed / k0
    if m.sum() < 3:  # no wheels: the receiver's (Doppler) speed, when it gives one
        m = (inp.t_ep <= t_end) & np.isfinite(inp.gnss_v[:, 0])
        v = np.hypot(inp.gnss_v[:, 0], inp.gnss_v[:, 1])
    if m.sum() < 3 or np.ptp(inp.t_ep[m]) < 0.3:
        return np.zeros(3)
    t, v = inp.t_ep[m], v[m]
    along = float(np.polyfit(t, v, 1)[0])
    st = inp.steer[m]
    if inp.has_steering and np.isfinite(st).all():
        across = float(np.mean(v**2 * np.tan(st) / cfg.vehicle.wheelbase_m))
        return np.array([along, across, 0.0])
    turn = yaw_rate_rps
    g = (inp.t_ep <= t_end) & np.isfinite(inp.gnss_v[:, 0])
    if g.sum() >= 3:
        gv = inp.gnss_v[g]
        sp = np.hypot(gv[:, 0], gv[:, 1])
        if (sp > 1.0).all() and np.ptp(inp.t_ep[g]) >= 0.3:  # a course to speak of
            course = np.unwrap(np.arctan2(gv[:, 1], gv[:, 0]))
            turn = float(np.polyfit(inp.t_ep[g], course, 1)[0])
    return np.array([along, float(np.mean(v)) * turn, 0.0])


def gnss_course(
    inp: NavInputs,
    pre: Preintegrated,
    R0: np.ndarray,
    static: np.ndarray,
    bias: np.ndarray,
    bias_sigma: float = 0.0,
    horizon_s: float = 60.0,
    fit_bias: bool = False,
    lags: tuple[int, ...] = (1, 2, 3, 5),
) -> tuple[float, float, float | None] | None:
    """Heading at the start and its σ (rad) from the GNSS track, carried back by the gyro's
    yaw increments (offline: the whole log is known).

    Every chord between consecutive fixes while moving gives the heading at its mid-time
    (exact on a constant-rate turn). The chords of the first ``horizon_s`` of motion are combined
    as a circular mean weighted by length², and the σ comes from their own scatter, not from
    the receiver's covariance: GNSS errors are correlated over seconds, so consecutive fixes
    agree far better than their σ says (the NEU car's 2.5 m fixes give 1 m chords within
    ±5°), while white scatter shows as spread. Chords at standstill are skipped, so a
    standing car's scatter never passes for a course. The gyro bias (σ ``bias_sigma``: the
    prior when the log starts moving) turns the carried-back heading by bias × time: that
    enters the σ. Returned when the σ is below 10° (or the carry-back alone exceeds it).
    With ``fit_bias`` (a moving start: the bias is unknown) a line through the chords' start
    headings over time gives the vertical gyro bias too (the third item, None when the
    chords do not show one beyond three times its σ). Where the chords turn, a term in their
    turn rate is fitted beside (``_fit``): a course lags the heading by rate × (latency +
    antenna lead / speed).

    Slow motion with metre-level fixes (a parking lot at 3 m/s, 2 m fixes at 1 Hz: each
    chord 15° off, no course; the car started 160° off, 140 m RMS) takes chords between
    fixes 2, 3 or 5 apart (``lags``), the first lag that gives one (their overlap counted:
    σ × √lag)."""
    for lag in lags:
        c = _course(inp, pre, R0, static, bias, bias_sigma, horizon_s, fit_bias, lag)
        if c is not None:
            return c
    return None


def _course(inp, pre, R0, static, bias, bias_sigma, horizon_s, fit_bias, lag):
    """``gnss_course`` from the chords between fixes ``lag`` apart."""
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < 3 + lag:
        return None
    # yaw increments about the vertical, the standstill gyro bias removed (a consumer gyro's
    # 0.3°/s would turn the carried-back heading by 10° in half a minute)
    dyaw = np.r_[0.0, np.cumsum(((pre.gyro_mean - bias) @ R0.T)[:, 2] * pre.T)]
    # intervals at standstill up to each epoch: a chord spanning one is skipped
    st = np.r_[0, np.cumsum(static.astype(int))]
    a, b = j[:-lag], j[lag:]
    dt = inp.t_ep[b] - inp.t_ep[a]
    d = inp.gnss_z[b] - inp.gnss_z[a]
    dist = np.hypot(d[:, 0], d[:, 1])
    ok = (
        (dist >= 0.5)
        & (dist / np.maximum(dt, 1e-9) >= 0.5)
        & (dt <= 5.0 * lag)
        & (np.abs(dyaw[b] - dyaw[a]) <= np.radians(45))
        & (st[b] == st[a])
        & ~_jumps(dist, dt)
    )
    if ok.sum() < 3:
        return None
    # the chords of the first ``horizon_s`` of motion (and at least the first five)
    first = inp.t_ep[a[ok]]
    ok &= inp.t_ep[a] <= max(first[0] + horizon_s, first[min(4, len(first) - 1)])
    psi0 = np.arctan2(d[ok, 1], d[ok, 0]) - 0.5 * (dyaw[a[ok]] + dyaw[b[ok]])
    side = inp.body_v[:, 0] if inp.body_v is not None else None
    if inp.has_wheel and side is not None and np.isfinite(side).any():
        # an odometry that measures its sideways velocity (a mecanum base, a drone's or a
        # visual odometry): the track runs at its velocity's angle to the heading (an omni
        # base driving sideways took that for its heading without a magnetometer: 44 m)
        c = np.r_[0.0, np.cumsum(np.nan_to_num(inp.speed))]
        cl = np.r_[0.0, np.cumsum(np.nan_to_num(side))]
        psi0 = psi0 - np.arctan2(cl[b[ok] + 1] - cl[a[ok]], c[b[ok] + 1] - c[a[ok]])
    elif inp.has_wheel:  # a car backing out of a parking space moves against its heading
        c = np.r_[0.0, np.cumsum(np.nan_to_num(inp.speed))]
        psi0 = psi0 + np.pi * ((c[b[ok] + 1] - c[a[ok]]) < 0)
    w = dist[ok] ** 2
    tc = 0.5 * (inp.t_ep[a[ok]] + inp.t_ep[b[ok]])
    # the gyro's turn rate over each chord: a chord's course trails (or leads) the vehicle's
    # heading by rate × (the fixes' latency on the IMU clock + the antenna's distance ahead
    # of the rear axle / speed) — both unknown at the start, neither a heading. Fitted as a
    # term of its own where the chords turn: the RTK car cut in a 26 °/s turn (its fixes
    # 0.14 s late, found by the filter only later) started 4.9° off with σ 1.2°, and its
    # causal filter drifted 17 % in the first outage
    om = ((dyaw[b] - dyaw[a]) / np.maximum(dt, 1e-9))[ok]
    mean = np.angle(np.sum(w * np.exp(1j * psi0)))
    for _ in range(2):  # multipath jumps make wild chords: drop them against the median spread
        resid = np.angle(np.exp(1j * (psi0 - mean)))
        if len(tc) >= 4:  # about the fit (below), not a constant
            resid = _fit(tc, om, resid, w, fit_bias)[1]
        mad = 1.4826 * np.median(np.abs(resid))
        keep = np.abs(resid) <= max(3.0 * mad, np.radians(5.0))
        psi0, w, tc, om = psi0[keep], w[keep], tc[keep], om[keep]
        mean = np.angle(np.sum(w * np.exp(1j * psi0)))
    # (chords ``lag`` fixes long overlap: 1 in ``lag`` of them is independent)
    n_eff = w.sum() ** 2 / np.sum(w**2) / lag
    if n_eff < 3:
        return None
    r = np.angle(np.exp(1j * (psi0 - mean)))
    turning = _turning(om, w)
    if turning:  # the heading where the rate term vanishes (the intercept of the fit)
        (c0, *_), resid = _fit(tc, om, r, w, False)
        mean, r = float(wrap(mean + c0)), resid
    if fit_bias and n_eff >= 8 and np.ptp(tc) >= 2.0:
        # carried back by a gyro with an unknown bias b, each chord's start heading is
        # ψ0 − b·t: a line through them gives both (the bias about the vertical is what
        # turns a car's heading; it is seen within seconds of driving)
        (c0, c1, *_), resid = _fit(tc, om, r, w, True)
        spread = np.sqrt(np.sum(w * resid**2) / w.sum())
        s_slope = spread / np.sqrt(np.sum(w * (tc - np.average(tc, weights=w)) ** 2) / w.mean())
        if abs(c1) > 3.0 * s_slope:
            sigma = spread / np.sqrt(n_eff - 2 - turning) + np.radians(1.0)
            if sigma <= np.radians(10.0):
                return float(wrap(mean + c0)), float(sigma), -c1
    spread = np.sqrt(np.sum(w * r**2) / w.sum())
    sigma = spread / np.sqrt(max(n_eff - 1 - turning, 1.0)) + np.radians(1.0)
    if sigma > np.radians(10.0):
        return None
    carry = bias_sigma * float(np.median(tc))
    return float(wrap(mean)), float(np.hypot(sigma, carry)), None


def _jumps(dist: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Chords into or out of an outlying fix: far longer (> 1.5× + 3 m) than the median of
    their nine neighbours' speed says (a jump of a few fixes is within them). Weighted by
    length² (a long chord's direction is the better known), the three 40–53 m chords about
    one outlier outweighed forty 10 m ones and turned a straight drive's course into a 63°
    spread: no heading at all."""
    n, h = len(dist), 4
    if n < 2 * h + 1:
        return np.zeros(n, bool)
    v = dist / np.maximum(dt, 1e-9)
    pad = np.r_[np.full(h, v[0]), v, np.full(h, v[-1])]
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * h + 1), axis=1)
    return dist > 1.5 * med * dt + 3.0


def _turning(om: np.ndarray, w: np.ndarray) -> bool:
    """The chords turn enough (weighted spread of their rate ≥ 3 °/s) for a rate term."""
    mu = np.average(om, weights=w)
    return len(om) >= 6 and float(np.sqrt(np.average((om - mu) ** 2, weights=w))) >= 0.05


def _fit(t: np.ndarray, om: np.ndarray, y: np.ndarray, w: np.ndarray, slope: bool):
    """Weighted least squares y ≈ c0 [+ c1·t] [+ c2·ω] (the rate term where the chords turn,
    ``_turning``): (coefficients, residuals)."""
    cols = [np.ones_like(t)] + ([t] if slope else []) + ([om] if _turning(om, w) else [])
    X = np.stack(cols, axis=1)
    sw = np.sqrt(w)[:, None]
    c, *_ = np.linalg.lstsq(X * sw, y * sw[:, 0], rcond=None)
    return tuple(float(x) for x in c), y - X @ c


def rz(yaw: float) -> np.ndarray:
    """The rotation about the navigation frame's up by ``yaw`` (rad)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


HEADING_SEARCH_SIGMA_DEG = 30.0  # the σ each start of the search is given: half its spacing


def searched_heading(ekf, x0, P0, static, info, warnings: list[str]):
    """The start heading of a ground vehicle nothing else gave it (no magnetometer or device
    orientation, no course from its track): eight causal passes from headings 45° apart,
    each open by ``HEADING_SEARCH_SIGMA_DEG``, and the one whose fixes fit best — the
    smallest median normalized innovation over every fix, refused ones included (a start
    far off refuses them) — is kept. A multiple-hypothesis start, as a filter bank's
    (Magill, IEEE T-AC 10(4), 1965), run offline one hypothesis at a time. Said."""
    from dataclasses import replace as dreplace

    scores = []
    for k in range(8):
        Rz = rz(k * np.pi / 4)
        s = x0.copy()
        s.R, s.v = Rz @ x0.R, Rz @ x0.v
        g = ekf.run(s, P0, static, reanchor=True, robust=True).nis["gnss"]
        scores.append(float(np.median(g[:, 1])) if len(g) else np.inf)
    k = int(np.argmin(scores))
    Rz = rz(k * np.pi / 4)
    best = x0.copy()
    best.R, best.v = Rz @ x0.R, Rz @ x0.v
    yaw = float(np.degrees(np.arctan2(best.R[1, 0], best.R[0, 0])))
    second = sorted(scores)[1]
    warnings.append(
        "the heading at the start is unknown to the log (no magnetometer or device "
        "orientation, and the GNSS track's chords scatter too much to give the course): "
        f"searched from eight starts against the fixes, {yaw:.0f}° (ENU) fits best (median "
        f"NIS {scores[k]:.2g}, the next {second:.2g})"
        + (
            " — barely better than another: check the path, or give a magnetometer or "
            "[filter] initial_heading_deg"
            if second < 2.0 * scores[k]
            else ""
        )
    )
    return best, dreplace(info, heading_source="GNSS fit (searched)", yaw_deg=yaw)
