"""GNSS-to-IMU clock offset, estimated from the data.

Logs often stamp the GNSS fixes with another clock than the IMU (receiver UTC against the
host's, a driver's latency): a few seconds of offset at 10 m/s is tens of metres. The yaw rate
the gyro measures and the rate of the GNSS course over ground describe the same motion; their
cross-correlation over candidate lags gives the offset (the approach of time-offset
calibration in Kelly & Sukhatme, "A general framework for temporal calibration of multiple
proprioceptive and exteroceptive sensors", ISER 2010, reduced to scalar signals). Two
signals are used:

- the accelerometer's horizontal specific force against the rate of change of the GNSS speed
  (the along-track acceleration). The antenna's speed is the vehicle's to first order wherever
  it sits, so this signal does not depend on a lever arm nobody measured; the IMU's forward
  axis is fitted per lag (least squares on the two horizontal axes), so the mounting need not be
  known either. First choice whenever the log has speed changes.
- the gyro yaw rate against the rate of the GNSS course: the fallback for logs at constant
  speed (circles). An antenna ahead of the no-sideslip point makes the course lead the yaw
  rate by about lever/speed, which this signal cannot tell from a clock offset; it is modelled
  with the configured lever.

Measured on the CANedge car (47 min, true lag 0.21-0.26 s from other means): acceleration
-0.25 s; yaw rate -0.29 s with no lever, -0.54 s with the default 1 m lever. Only a clear,
strong peak is trusted.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from navtool.geodesy import G0_STANDARD as G0
from navtool.geodesy import geodetic_to_enu
from navtool.model import Origin, Recording, seconds
from navtool.nav.so3 import horizontal_axes


@dataclass
class Offset:
    offset_s: float  # add to GNSS stamps to put them on the IMU clock
    correlation: float
    samples: int
    signal: str
    chord_s: float = 0.0  # the fixes' speed from chords this long (``_chord_s``; 0: n/a)


def _smooth(t: np.ndarray, x: np.ndarray, win_s: float) -> np.ndarray:
    """Centred moving average over ``win_s`` (np.convolve(x, ones(n)/n, "same"), by a
    cumulative sum: O(N) whatever the window)."""
    rate = (len(t) - 1) / max(t[-1] - t[0], 1e-9)
    n = max(int(round(win_s * rate)), 1)
    x = np.asarray(x, float)
    if n == 1 or len(x) < n:
        return np.convolve(x, np.ones(n) / n, "same")
    c = np.concatenate([[0.0], np.cumsum(x)])
    # np.convolve's "same" window of sample i is [i - n//2, i - n//2 + n), zeros outside
    lo = np.arange(len(x)) - n // 2
    hi = lo + n
    return (c[np.clip(hi, 0, len(x))] - c[np.clip(lo, 0, len(x))]) / n


def _best_lag(tm, sig, t_ref, ref, lags):
    c = np.full(len(lags), -1.0)
    for i, lag in enumerate(lags):
        w = np.interp(tm + lag, t_ref, ref, left=np.nan, right=np.nan)
        ok = np.isfinite(w)
        if ok.sum() > 10 and np.std(w[ok]) > 0 and np.std(sig[ok]) > 0:
            c[i] = np.corrcoef(w[ok], sig[ok])[0, 1]
    return c


def _track(tg: np.ndarray, p: np.ndarray, step_s: float = 1.0, grade: bool = False):
    """Speed, course and along-track acceleration of the GNSS track from fixes about
    ``step_s`` apart: differencing fixes at 5-10 Hz would give mostly their noise. Every
    phase of the decimation is kept (stacked), so no fix is wasted.

    ``grade``: the acceleration is the specific force along the road an IMU measures, the
    speed's change plus g·sin(grade) (the grade from the fixes' height change over the
    distance): on a hill the accelerometer's horizontal-plane force carries the slope, and
    a driver's speed changes with it. Without it the RTK car's lag came out 0.19-0.24 s
    (correlation 0.89) for the 0.144 s its fusion finds; with it 0.12-0.18 s (0.99). Only
    for fixes whose height is centimetres (RTK): a metre's height noise is g/2 of "grade"."""
    dt_fix = float(np.median(np.diff(tg))) if len(tg) > 1 else 1.0
    n = max(1, int(round(step_s / max(dt_fix, 1e-3))))
    out = {k: [] for k in ("tm", "sp", "cr", "acc", "moving", "inner")}
    for ph in range(n):
        t, q = tg[ph::n], p[ph::n, :2]
        if len(t) < 4:
            continue
        d, dt = np.diff(q, axis=0), np.diff(t)
        good = (dt > 0) & (dt < 3.0 * n * dt_fix)
        tm = 0.5 * (t[1:] + t[:-1])
        sp = np.where(good, np.linalg.norm(d, axis=1) / np.where(dt > 0, dt, 1), 0.0)
        out["tm"].append(tm)
        out["sp"].append(sp)
        out["cr"].append(np.gradient(np.unwrap(np.arctan2(d[:, 1], d[:, 0])), tm))
        acc = np.gradient(sp, tm)
        if grade:
            vz = np.diff(p[ph::n, 2]) / np.where(dt > 0, dt, 1)
            acc = acc + G0 * np.clip(vz / np.maximum(sp, 1.0), -0.3, 0.3)
        out["acc"].append(acc)
        out["moving"].append(good & (sp > 2.0))
        out["inner"].append(good & np.r_[good[1:], False] & np.r_[False, good[:-1]] & (sp > 1.0))
    # no phase with 4 fixes (a short or damaged track): empty, and the callers find no offset
    empty = {k: np.zeros(0, bool if k in ("moving", "inner") else float) for k in out}
    return {k: np.concatenate(v) if v else empty[k] for k, v in out.items()}, n * dt_fix


def estimate_gnss_offset(
    rec: Recording, max_lag_s: float = 10.0, antenna_ahead_m: float = 0.0
) -> Offset | None:
    """Offset of the GNSS stamps relative to the IMU clock, or None when the data cannot
    tell (too little motion, no clear correlation peak).

    ``antenna_ahead_m``: the antenna's distance ahead of the rear axle, used by the yaw-rate
    fallback only. Its track is not the car's heading: it points atan(l·ω/v) further into
    every turn, so its course rate leads the yaw rate (by 0.19 s for 1 m on our simulated
    drives, which a correlation would take for a clock offset)."""
    imu = rec.imu
    got = _gnss_track(rec)
    if got is None:
        return None
    tr, step = got
    t0 = int(imu.t_ns[0])
    moving = tr["moving"]
    if moving.sum() < 15:
        return None
    # a lag beyond a tenth of the time in motion is one a few speed changes fit by chance (a
    # minute that moves for 25 s: -8.2 s, and the fusion diverged); receivers' latencies are
    # under a second, a clock set apart by seconds shows in a log of some minutes
    dt_fix = float(np.median(np.diff(rec.gnss.t_ns[rec.gnss.has_fix]))) * 1e-9
    t_moving = float(moving.sum()) * dt_fix  # (phases stacked)
    search_s = float(np.clip(t_moving / 10.0, 1.0, max_lag_s))
    ti = seconds(imu.t_ns, t0)
    acc = _accel_offset(
        tr, ti, np.asarray(imu.accel_b_mps2), step, max_lag_s, gyro=np.asarray(imu.gyro_b_rps),
        search_s=search_s,
    )  # fmt: skip
    wsp = _speed_offset(tr, rec, step, max_lag_s, search_s) if rec.wheel is not None else None
    if acc is not None and wsp is not None and abs(acc.offset_s - wsp.offset_s) > WHEEL_CLOCK_S:
        # the wheel's clock is the IMU's to a tenth or two (CAN stamped on arrival): an
        # accelerometer lag beyond that is one a road grade's changes or the pitch of
        # braking fit (a real car minute: -1.02 s where the fixes are 0.20 s late; simulated
        # consumer minutes 0.15 s late: -0.67, -0.41, +0.33 s, the wheel speed -0.08 to
        # -0.27 s); the speeds themselves tell (the CANedge car: -0.29 and -0.12 s)
        return wsp
    if acc is not None:
        return replace(acc, chord_s=step)
    if wsp is not None:
        return wsp
    tm, sp, cr = tr["tm"], tr["sp"], tr["cr"]
    # the car's yaw is about the vertical; a tilted IMU still sees most of it on its z axis
    up = np.median(np.asarray(imu.accel_b_mps2), axis=0)
    up = up / np.linalg.norm(up)
    yaw_rate = _smooth(ti, np.asarray(imu.gyro_b_rps) @ up, step)
    if antenna_ahead_m:
        o_ = np.argsort(tm[moving])
        v = np.interp(ti, tm[moving][o_], sp[moving][o_])
        beta = np.arctan(antenna_ahead_m * yaw_rate / np.maximum(v, 1.0))
        yaw_rate = yaw_rate + np.gradient(beta, ti)
    lag, r = _peak(
        lambda lags: _best_lag(tm[moving], cr[moving], ti, yaw_rate, lags), max_lag_s, 0.02,
        search_s=search_s,
    )  # fmt: skip
    if np.isnan(lag):
        return None
    return Offset(lag, r, int(moving.sum()), "gyro yaw rate ~ course rate")


def _gnss_track(rec: Recording):
    """(``_track`` of the fixes on the IMU's time axis, its chord s), or None without an IMU
    of 100 samples and 15 fixes."""
    g, imu = rec.gnss, rec.imu
    if g is None or imu is None or len(imu) < 100:
        return None
    ok = g.has_fix
    if ok.sum() < 15:
        return None
    tg = seconds(g.t_ns[ok], int(imu.t_ns[0]))
    o = rec.origin or Origin(float(g.lat_deg[ok][0]), float(g.lon_deg[ok][0]), 0.0)
    p = geodetic_to_enu(g.lat_deg[ok], g.lon_deg[ok], g.alt_m[ok], o)
    step = _chord_s(g.pos_cov_m2[ok])
    # the grade term where the heights are good enough: its noise, g·√2·σ_v / (step · 5 m/s),
    # under 0.1 m/s² (σ_v ≲ 2 cm at 1 s; unknown σ: none)
    cz = np.asarray(g.pos_cov_m2)[ok, 2, 2]
    sv = float(np.sqrt(np.median(cz[np.isfinite(cz)]))) if np.isfinite(cz).any() else np.inf
    return _track(tg, p, step, grade=bool(G0 * np.sqrt(2) * sv / (5.0 * step) < 0.1))


def lag_scores(rec: Recording, lags: np.ndarray) -> tuple[np.ndarray, str] | None:
    """How well the fixes' motion matches the vehicle's own at each of ``lags`` (s added to
    the GNSS stamps): the wheel speed against the fixes' speed over every chord, standstills
    included (a start or stop pins a clock seconds off), else the accelerometer against the
    speed's change (``_accel_fit``). (correlations, signal) or None where neither tells.
    For offsets of seconds (``logcheck``'s leap-second check), not latencies."""
    got = _gnss_track(rec)
    if got is None:
        return None
    tr, step = got
    t0 = int(rec.imu.t_ns[0])
    w = rec.wheel
    if w is not None and len(w) >= 60:
        tw = seconds(w.t_ns, t0)
        v = np.asarray(w.speed_mps, float)
        good = np.isfinite(v)
        if good.sum() >= 60 and np.all(np.diff(tw) > 0):
            vs = _smooth(tw[good], np.abs(v[good]), step)
            tm, sp = tr["tm"], tr["sp"]
            if len(tm) >= 30 and np.std(sp) >= 0.5:
                r = np.full(len(lags), -1.0)
                for i, lag in enumerate(lags):
                    x = np.interp(tm + lag, tw[good], vs, left=np.nan, right=np.nan)
                    k = np.isfinite(x)
                    if k.sum() >= 30 and np.std(x[k]) > 0:
                        r[i] = np.corrcoef(x[k], sp[k])[0, 1]
                return r, "wheel speed ~ GNSS speed"
    ti = seconds(rec.imu.t_ns, t0)
    imu = rec.imu
    fit = _accel_fit(tr, ti, np.asarray(imu.accel_b_mps2), step, np.asarray(imu.gyro_b_rps))
    if fit is None:
        return None
    return fit(np.asarray(lags, float)), "accelerometer ~ GNSS speed change"


def _chord_s(cov: np.ndarray) -> float:
    """The fix-to-fix step of the track's speed, s: long enough that differencing the fixes'
    error (σ) twice leaves ~0.1 m/s² of acceleration noise (2σ/step²), within 0.5-2 s. A
    metre-level receiver gets 2 s; RTK centimetres 0.5 s (at 2 s the RTK car's lag came out
    0.36-0.63 s over four cuts of the log, at 0.5 s 0.19-0.22 s: the filter finds 0.27 s)."""
    c = np.asarray(cov, float)
    h = 0.5 * (c[:, 0, 0] + c[:, 1, 1]) if len(c) else np.zeros(0)
    if not np.isfinite(h).any():  # no covariance: a metre-level receiver's
        return 2.0
    sig = float(np.sqrt(np.nanmedian(h)))
    return float(np.clip(np.sqrt(2.0 * sig / 0.1), 0.5, 2.0))


WHEEL_CLOCK_S = 0.2  # how far a wheel-speed clock may be off the IMU's, s


def _speed_offset(tr, rec: Recording, step_s, max_lag_s, search_s) -> Offset | None:
    """Lag of the GNSS track's speed behind the wheel speed (both speeds: no gravity from a
    pitch or a road grade in the signal, unlike the accelerometer's), fitted with a scale per
    lag (the odometer's); None without a clear peak (constant speed)."""
    w = rec.wheel
    tw = seconds(w.t_ns, int(rec.imu.t_ns[0]))
    v = np.asarray(w.speed_mps, float)
    good = np.isfinite(v)
    if good.sum() < 60 or not np.all(np.diff(tw) > 0):
        return None
    tw = tw[good]
    vs = _smooth(tw, v[good], step_s)  # averaged over a chord, as the GNSS speed
    m = tr["moving"]
    tm, sp = tr["tm"][m], tr["sp"][m]
    if len(tm) < 30 or np.std(sp) < 0.5:
        return None

    def score(lags):
        r = np.full(len(lags), -1.0)
        for i, lag in enumerate(lags):
            x = np.interp(tm + lag, tw, vs, left=np.nan, right=np.nan)
            k = np.isfinite(x)
            if k.sum() < 30:
                continue
            xc, yc = x[k] - x[k].mean(), sp[k] - sp[k].mean()
            a = (xc @ yc) / max(xc @ xc, 1e-12)
            r[i] = np.sqrt(max(0.0, 1.0 - np.var(yc - a * xc) / np.var(yc)))
        return r

    lag, r = _peak(score, max_lag_s, 0.01, MIN_R, search_s)
    if np.isnan(lag):
        return None
    return Offset(lag, r, int(len(tm)), "wheel speed ~ GNSS speed")


PROMINENCE = 2.0  # the peak's unexplained variance must be this many times below the typical lag's


def _peak(score, max_lag_s: float, fine_step: float, min_score: float = -np.inf, search_s=None):
    """(lag, score) at the maximum of ``score(lags)``: 0.25 s steps over ±``max_lag_s``, then
    ``fine_step`` over ±0.3 s about the best; (nan, score) when the coarse peak is below
    ``min_score`` or does not stand out of the curve: (1 − median r) / (1 − peak r) below
    ``PROMINENCE`` (a 60 s drive with one start and one stop fits any lag about as well:
    r 0.72-0.81 over ±10 s, its "peak" at 4.9 s; measured on real logs: RTK car 3.9,
    CANedge 4.2). The curve spans ±``max_lag_s``; the peak is sought within ±``search_s``
    (default: all of it)."""
    coarse = np.arange(-max_lag_s, max_lag_s + 1e-9, 0.25)
    c = score(coarse)
    inside = np.abs(coarse) <= (max_lag_s if search_s is None else search_s) + 1e-9
    k = int(np.argmax(np.where(inside, c, -np.inf)))
    flat = (1.0 - float(np.median(c))) < PROMINENCE * (1.0 - float(c[k]))
    if c[k] < min_score or flat:
        return float("nan"), float(c[k])
    fine = np.arange(coarse[k] - 0.3, coarse[k] + 0.3 + 1e-9, fine_step)
    cf = score(fine)
    kf = int(np.argmax(cf))
    return float(fine[kf]), float(cf[kf])


GRID_S = 0.04  # the regressors' grid step (25 Hz), s
MIN_R = 0.6  # the accelerometer fit's correlation below which its lag is not trusted


def _accel_offset(
    tr, ti, accel, step_s, max_lag_s, what: str = "GNSS", gyro=None, search_s=None
) -> Offset | None:
    """Lag of a speed signal's rate of change (``tr``: times ``tm``, acceleration ``acc``,
    usable samples ``inner``) behind the accelerometer's horizontal specific force, or None
    when the log has too little speed change to tell."""
    fit = _accel_fit(tr, ti, accel, step_s, gyro)
    if fit is None:
        return None
    lag, r = _peak(fit, max_lag_s, 0.01, MIN_R, search_s)
    if np.isnan(lag):
        return None
    return Offset(lag, r, int(tr["inner"].sum()), f"accelerometer ~ {what} speed change")


def _accel_fit(tr, ti, accel, step_s, gyro=None):
    """``_accel_offset``'s score: lags (s) → the correlation of the fit at each; None when
    the log has too little speed change to tell."""
    inner = tr["inner"]
    if inner.sum() < 60:
        return None
    along = tr["acc"][inner]
    if np.std(along) < 0.1:  # m/s²: constant speed, no signal
        return None
    up = np.median(accel, axis=0)
    up = up / np.linalg.norm(up)
    e1, e2 = horizontal_axes(up)
    # the centred difference of fix-to-fix speeds averages the acceleration over about two
    # steps: the IMU side is smoothed alike (a symmetric window moves no peak)
    win = 2.0 * step_s
    h = [_smooth(ti, accel @ e1, win), _smooth(ti, accel @ e2, win)]
    if gyro is not None:
        # an IMU away from the point whose speed is measured also feels the turn: ω²·r
        # (centripetal) and ω̇×r (tangential), which correlate with braking for a corner and
        # would bias the lag; two regressors take them out whatever the lever arm
        wz = _smooth(ti, gyro @ up, win)
        h += [wz**2, np.gradient(wz, ti)]
    h = np.stack(h, axis=1)
    # the smoothed signals on a 25 Hz grid: every lag then interpolates into 25 Hz, not the
    # IMU rate (a 1 h log at 100 Hz: 2 s → 0.2 s), with no loss (2-4 s windows)
    td = np.arange(ti[0], ti[-1], GRID_S)
    grid = len(td) < len(ti)
    if grid:
        h = np.stack([np.interp(td, ti, c) for c in h.T], axis=1)
        ti = td
    tq = tr["tm"][inner]
    if len(tq) > 6000:  # an hour of 10 Hz wheel speed: a regular sixth of it is as good
        k = int(np.ceil(len(tq) / 6000))
        tq, along = tq[::k], along[::k]

    def fit(lags):
        if grid:  # the usual case: compiled (sync_kernels.lag_moments)
            return _grid_fit(tq, along, ti[0], h, lags)
        # an IMU slower than 25 Hz: the regressors interpolated at the IMU's own stamps
        r = np.full(len(lags), -1.0)
        for i, lag in enumerate(lags):
            x = np.stack(
                [np.interp(tq + lag, ti, c, left=np.nan, right=np.nan) for c in h.T], axis=1
            )
            ok = np.isfinite(x).all(axis=1)
            if ok.sum() < 30:
                continue
            # least squares by the normal equations of the centred regressors (5 × 5: a
            # tenth of lstsq's SVD of the whole design matrix; the regressors are scaled
            # alike, m/s² and rad/s, so the conditioning is fine)
            xo, y = x[ok], along[ok]
            xc, yc = xo - xo.mean(axis=0), y - y.mean()
            try:
                w = np.linalg.solve(xc.T @ xc, xc.T @ yc)
            except np.linalg.LinAlgError:  # a regressor without variation (no turns)
                w, *_ = np.linalg.lstsq(xc, yc, rcond=None)
            r[i] = np.sqrt(max(0.0, 1.0 - np.var(yc - xc @ w) / np.var(yc)))
        return r

    return fit


def _grid_fit(tq, y, t0: float, h: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """``fit`` of ``_accel_offset`` on the 25 Hz grid: the correlation of the least-squares
    fit of ``y`` (at ``tq``) to the regressors ``h`` (grid from ``t0``) at each lag, -1 where
    under 30 samples overlap. The moments come from ``sync_kernels.lag_moments``; the normal
    equations are solved here, as the numpy loop did (lstsq where they are singular: the
    residual of the minimum-norm solution is the same as of lstsq on the samples)."""
    from navtool.nav.sync_kernels import lag_moments

    cnt, cxx, cxy, cyy = lag_moments(
        np.ascontiguousarray(tq, float),
        np.ascontiguousarray(y, float),
        float(t0),
        GRID_S,
        np.ascontiguousarray(h, float),
        np.ascontiguousarray(lags, float),
    )
    r = np.full(len(lags), -1.0)
    for i in np.flatnonzero(cnt >= 30).tolist():
        try:
            w = np.linalg.solve(cxx[i], cxy[i])
        except np.linalg.LinAlgError:  # a regressor without variation (no turns)
            w, *_ = np.linalg.lstsq(cxx[i], cxy[i], rcond=None)
        res = cyy[i] - 2.0 * (w @ cxy[i]) + w @ cxx[i] @ w  # Σ (ỹ - x̃ w)²
        r[i] = np.sqrt(max(0.0, 1.0 - res / cyy[i])) if cyy[i] > 0 else 0.0
    return r


def estimate_wheel_offset(rec: Recording, max_lag_s: float = 2.0) -> Offset | None:
    """Offset of the wheel-speed stamps relative to the IMU clock (add it to the wheel
    stamps), from the wheel speed's rate of change against the accelerometer; None when the
    log cannot tell. CAN speed is often filtered or stamped on arrival at the logger: the
    CANedge car's is 0.06-0.10 s off its IMU (0.09 s by the scoring protocol's own analysis)."""
    w, imu = rec.wheel, rec.imu
    if w is None or imu is None or len(imu) < 100 or len(w) < 60:
        return None
    t0 = int(imu.t_ns[0])
    tw = seconds(w.t_ns, t0)
    v = np.asarray(w.speed_mps, float)
    dt = float(np.median(np.diff(tw)))
    if not dt > 0:
        return None
    step = max(dt, 1.0)
    n = max(1, int(round(step / dt)))
    tm, acc, inner = [], [], []
    for ph in range(n):  # every phase of the decimation, stacked (as for the GNSS track)
        t, s = tw[ph::n], v[ph::n]
        if len(t) < 4:
            continue
        good = np.diff(t) > 0
        if not good.all():
            continue
        tm.append(t)
        acc.append(np.gradient(s, t))
        inner.append(s > 1.0)
    if not tm:
        return None
    tr = {"tm": np.concatenate(tm), "acc": np.concatenate(acc), "inner": np.concatenate(inner)}
    return _accel_offset(
        tr,
        seconds(imu.t_ns, t0),
        np.asarray(imu.accel_b_mps2),
        step,
        max_lag_s,
        "wheel",
        np.asarray(imu.gyro_b_rps),
    )


def apply_offset(rec: Recording, offset_s: float, stream: str = "gnss") -> Recording:
    """``rec`` with ``offset_s`` added to the stamps of one stream ("gnss" or "wheel")."""
    from navtool.model import replace

    st = getattr(rec, stream)
    return replace(rec, **{stream: replace(st, t_ns=st.t_ns + np.int64(round(offset_s * 1e9)))})
