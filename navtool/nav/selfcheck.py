"""Self-checks of every solution against simple evidence of the inputs, independent of the
estimator that made it.

A filter can be confidently wrong: its covariance only says how well it believes its own
model. These checks ask the raw sensors instead, with tolerances that a right solution of a
real log meets (measured on the real logs in ``tests/data``) and a broken one does not:

- **heading**: the solution's heading change against the gyro integrated about the vertical
  (the accelerometer's low-passed gravity direction, the standstill bias removed): over the
  whole log and over 60 s windows, after one constant rate offset (an unknown gyro bias)
  that must itself be plausible. The classic dead-reckoning identity ψ(t) = ψ₀ + ∫ω·û dt
  (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation*, 2nd ed.,
  §5.6 / §6.1); a 10 % scale tolerance covers an uncalibrated MEMS gyro.
- **tilt at rest**: at the inputs' standstill intervals the body's up axis against the mean
  specific force (the accelerometer measures −g at rest: thesis §10.1), within 3.5° (2° and
  what an accelerometer offset of 0.3 m/s² tilts it by).
- **ground tilt**: a ground vehicle whose IMU's gravity direction stays put keeps its
  roll/pitch within 20° of that direction's own spread.
- **speed / path length**: against the wheel speed and distance, and against the GNSS track
  (chords of ≥ 1 s between fixes, away from standstills: a standing receiver's scatter is
  not a distance). When wheels and GNSS disagree with each other the wheel evidence is not
  used, and that disagreement is reported (wheel units, scale).
- **smoothed vs filter**: the causal filter against the smoothed solution, in units of the
  filter's own σ (a filter that has not converged sits metres off while claiming decimetres).
- **vertical**: the height against the GNSS heights (3 σ of the fixes' vertical error), and
  for a ground vehicle the climb rate against the horizontal speed (no road is steeper than
  ~15° for long).

Each check gives a value, its limit and, when it fails, the likely cause. ``verdict`` is
"pass", "fail" or "n/a" (no evidence to check with).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.model import Trajectory, seconds
from navtool.nav.gnss_error import MAD
from navtool.nav.standstill import neighbour_median, true_runs

__all__ = ["Evidence", "check_solution", "check_all", "evidence"]

HEADING_SCALE_TOL = 0.10  # relative, of the gyro's own heading change
HEADING_ABS_TOL_DEG = 10.0  # total, over the log
WINDOW_ABS_TOL_DEG = 5.0  # per 60 s window
WINDOW_S = 60.0
# 2° of attitude plus what an accelerometer bias can tilt the measured gravity by (3σ of the
# default prior, 0.1 m/s²: 1.75°): a right solution of a drive whose IMU has a 0.3 m/s² offset
# is ~2° off the raw accelerometer at rest
REST_TILT_TOL_DEG = 3.5
GROUND_TILT_TOL_DEG = 20.0
SPEED_RATIO = (0.9, 1.1)
MAX_GRADE = np.tan(np.radians(15.0))
# what a bias left after a standstill measurement can be, and what a MEMS gyro's can be
BIAS_MEASURED_RPS = np.radians(0.3)
BIAS_UNKNOWN_RPS = np.radians(5.0)

# likely causes, per check and solution kind
_CAUSE = {
    "ins": "an unaided strapdown solution drifts by design: for comparison only",
    "dead_reckoning": "odometry alone: wheel scale, steering offset or slip",
}


@dataclass
class Evidence:
    """What the inputs say, on the IMU clock (s from the fusion's t0)."""

    t_imu: np.ndarray
    yaw_gyro: np.ndarray  # rad, cumulative ∫ (ω − b₀)·û dt at the IMU samples
    bias_known: bool
    up_steady: bool  # the IMU's gravity direction stays within 20° (a vehicle mount)
    up_spread_deg: float
    rest_t: np.ndarray  # (K, 2) standstill intervals, s
    rest_up_b: np.ndarray  # (K, 3) mean specific force direction per interval, IMU axes
    wheel_t: np.ndarray | None = None
    wheel_speed: np.ndarray | None = None
    gnss_t: np.ndarray | None = None  # fixes used for the checks, ≥ 1 s apart
    gnss_p: np.ndarray | None = None
    gnss_sig_v: float = np.nan
    gnss_sig_h: np.ndarray | None = None  # white σ per axis of the kept fixes, m
    moving_chord: np.ndarray | None = None  # (len(gnss_t)-1,) chord away from standstill
    wheel_ok: bool = True  # wheel distance agrees with the GNSS track
    notes: list[str] = field(default_factory=list)
    ground: bool = True


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    n = max(int(n), 1)
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    i = np.arange(len(x))
    lo = np.clip(i - n // 2, 0, len(x))
    hi = np.clip(i + n // 2 + 1, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


TUMBLING_RPS = 0.1


def tilt_rate_rps(
    t: np.ndarray, accel: np.ndarray, gyro: np.ndarray, up: np.ndarray | None = None
) -> float:
    """RMS of the rate across the vertical (1 s averages), rad/s: a vehicle mount turns about
    the vertical, a hand or a drone about every axis (≤ 0.05 rad/s on the real car and robot
    logs in ``tests/data``, 0.29 on the hand-moved x-io IMU). ``up``: the vertical per sample
    in IMU axes (default: the specific force averaged over a minute)."""
    if len(t) < 2:
        return 0.0
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-4)
    if up is None:
        up = _moving_average(np.asarray(accel, float), 60.0 * rate)
        up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-9)
    w_perp = gyro - np.einsum("ij,ij->i", gyro, up)[:, None] * up
    return float(np.sqrt(np.mean(np.sum(_moving_average(w_perp, rate) ** 2, axis=1))))


def evidence(inp, static: np.ndarray, wheel=None, ground: bool = True) -> Evidence:
    """Gather the checks' evidence from the fusion's inputs (``NavInputs``), its standstill
    intervals (inputs only: IMU variance, wheels, fixes) and the wheel stream."""
    t = np.asarray(inp.t_imu, float)
    acc = np.asarray(inp.accel, float)
    gyr = np.asarray(inp.gyro, float)
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-4) if len(t) > 1 else 1.0
    # the vertical in IMU axes: gravity, the specific force averaged over a minute (a car's
    # turns and braking average out; a steady roundabout's 3 m/s² does not over 5 s)
    up = _moving_average(acc, 60.0 * rate)
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-9)
    med = np.median(up, axis=0)
    med /= max(np.linalg.norm(med), 1e-9)
    dev = np.degrees(np.arccos(np.clip(up @ med, -1, 1)))
    spread = float(np.percentile(dev, 99)) if len(dev) else 0.0
    tumbling = tilt_rate_rps(t, acc, gyr, up) > TUMBLING_RPS
    # standstill intervals (epoch intervals) → runs, their mean force and rate
    st = np.asarray(static, bool)
    runs = []
    if st.any():
        for a, b in true_runs(st):
            i0, i1 = inp.bounds[a], inp.bounds[b]
            if i1 - i0 >= max(3, int(0.5 * rate)):
                runs.append((i0, i1))
    bias = np.zeros(3)
    if runs:
        n = sum(i1 - i0 for i0, i1 in runs)
        bias = sum(gyr[i0:i1].sum(axis=0) for i0, i1 in runs) / n
    bias_known = bool(runs) and sum(t[i1 - 1] - t[i0] for i0, i1 in runs) >= 2.0
    if not bias_known:
        bias = np.zeros(3)
    w_up = np.einsum("ij,ij->i", gyr - bias, up)
    yaw_g = np.r_[0.0, np.cumsum(0.5 * (w_up[1:] + w_up[:-1]) * np.diff(t))]
    rest_t = np.array([[t[i0], t[i1 - 1]] for i0, i1 in runs]).reshape(-1, 2)
    rest_up = np.array([acc[i0:i1].mean(axis=0) for i0, i1 in runs]).reshape(-1, 3)
    rest_up /= np.maximum(np.linalg.norm(rest_up, axis=1, keepdims=True), 1e-9)
    ev = Evidence(
        t, yaw_g, bias_known, spread < 20.0 and not tumbling, spread, rest_t, rest_up, ground=ground
    )
    if wheel is not None and len(wheel) > 1:
        ev.wheel_t = seconds(wheel.t_ns, inp.t0_ns)
        # (horizontal: with an omnidirectional base's or a drone's sideways velocity)
        left = 0.0 if wheel.vel_left_mps is None else np.asarray(wheel.vel_left_mps, float)
        ev.wheel_speed = np.hypot(np.asarray(wheel.speed_mps, float), left)
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) >= 5:
        # fixes far off their neighbours' running median are outliers, not track (a degraded
        # receiver under an overpass reporting 2 m while 15 m off: their zigzag read a
        # parking lot's GNSS track 25 % longer than the path, a correct solution "failed").
        # Five fixes: on a monotonic stretch the median is the middle fix itself; at a tight
        # turn's extremum it is off by the curvature over ±2 fixes (5 m at 1 Hz and 4 m/s²),
        # within 5 σ + 1 m
        med = neighbour_median(inp.gnss_z[j, :2])
        j = j[np.hypot(*(inp.gnss_z[j, :2] - med).T) <= 5.0 * _sigma_h(inp, j) + 1.0]
    if len(j) >= 3:
        # chords of ≥ 1 s and long against the fixes' noise (3√2 σ, else ≥ 10 s): a slow robot's
        # 1 s chords between white-noise fixes of a metre would be mostly noise, a GNSS
        # "track" longer than the path driven. σ: the fixes' white scatter where it can be
        # measured (a receiver's reported σ is mostly its slow error, which does not lengthen a
        # chord). Chosen on positions averaged over nine fixes: chosen on the fixes themselves,
        # the kept chords are the ones their noise lengthened (a 1 Hz, 2 m receiver's track
        # read 5-15 % long)
        sig_h = _sigma_h(inp, j)
        sig_w = white_sigma_m(inp.t_ep[j], inp.gnss_z[j, :2])
        if sig_w is not None:
            sig_h = np.minimum(sig_h, sig_w)
        sel = _moving_average(inp.gnss_z[j, :2], 9)
        tj = inp.t_ep[j]
        kept = [0]  # indices into j
        for q in range(1, len(j)):
            dt_k = tj[q] - tj[kept[-1]]
            far = np.hypot(*(sel[q] - sel[kept[-1]])) >= 3 * np.sqrt(2) * sig_h[q]
            if dt_k >= 1.0 and (far or dt_k >= 10.0):
                kept.append(q)
        ev.gnss_sig_h = sig_h[kept]
        keep = j[kept]
        ev.gnss_t = inp.t_ep[keep]
        ev.gnss_p = inp.gnss_z[keep]
        ev.gnss_sig_v = float(np.sqrt(np.median(inp.gnss_cov[keep, 2, 2])))
        # a chord touching a standstill interval is receiver scatter, not distance
        s_ep = np.r_[0, np.cumsum(st.astype(int))]
        ek = np.searchsorted(inp.t_ep, ev.gnss_t)
        ev.moving_chord = (s_ep[ek[1:]] == s_ep[ek[:-1]]) & (np.diff(ev.gnss_t) <= 15.0)
        if ev.wheel_t is not None:
            # only chords the wheel stream covers: past its end or across a gap of it (a
            # signal lost for the last 200 s) its distance is nothing, not a scale
            mc = ev.moving_chord & _wheel_covered(ev, ev.gnss_t)
            g = _chord_len(ev.gnss_p, mc, ev.gnss_sig_h)
            wd = _wheel_chords(ev, ev.gnss_t)[mc].sum()
            if g > 20.0 and wd > 0 and not (0.8 <= wd / g <= 1.25):
                ev.wheel_ok = False
                ev.notes.append(
                    f"the wheel distance ({wd:.0f} m) disagrees with the GNSS track ({g:.0f} "
                    f"m) by ×{wd / g:.2f}: wrong wheel speed units (km/h read as m/s: ×3.6, "
                    "mph: ×2.24) or scale; map the unit ([units] speed) — the wheel checks "
                    "are left out"
                )
    return ev


def _sigma_h(inp, j: np.ndarray) -> np.ndarray:
    """The fixes ``j``'s horizontal σ per axis from their covariance, m."""
    return np.sqrt(0.5 * (inp.gnss_cov[j, 0, 0] + inp.gnss_cov[j, 1, 1]))


def _chord_len(p: np.ndarray, mask: np.ndarray, sig: np.ndarray | None = None) -> float:
    """Length of the chords ``mask`` of the track ``p``, m. With the points' white σ per axis
    ``sig``: each chord less the noise's share. The noise across a chord d lengthens it by
    v / 2d on average (v = σ_a² + σ_b², the mean of a Rice distribution for d² ≫ v; along
    it, none), so √(d² − v)."""
    d = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    if sig is not None:
        d = np.sqrt(np.maximum(d**2 - (sig[1:] ** 2 + sig[:-1] ** 2), 0.0))
    return float(d[mask].sum())


def white_sigma_m(t: np.ndarray, p: np.ndarray) -> float | None:
    """The white part of GNSS fixes' horizontal scatter, σ per axis (m), from the residual of
    each fix against the quadratic through it and its four neighbours (Savitzky–Golay: the
    residual (3, −12, 18, −12, 3)/35 · p is blind to the track's acceleration and jerk and to
    the receiver's slow error, and has 0.514 σ² of a white noise's variance); evenly spaced
    runs of fixes ≤ 2 s apart only. None below 20 such fixes."""
    if len(t) < 5:
        return None
    dt = np.diff(t)
    w = np.lib.stride_tricks.sliding_window_view(dt, 4)
    med = np.median(w, axis=1)
    even = (np.abs(w - med[:, None]) <= 0.1 * med[:, None]).all(axis=1) & (med <= 2.0)
    c = np.array([3.0, -12.0, 18.0, -12.0, 3.0]) / 35.0
    r = np.stack([np.convolve(p[:, i], c[::-1], "valid") for i in range(2)], 1)[even]
    if len(r) < 20:
        return None
    return float(MAD * np.median(np.abs(r - np.median(r, axis=0))) / np.sqrt(0.514))


def _wheel_covered(ev: Evidence, tk: np.ndarray, max_gap_s: float = 2.0) -> np.ndarray:
    """(len(tk) − 1,) bool: the wheel stream has samples through the chord between
    consecutive times ``tk`` (inside its span, no gap of it over ``max_gap_s``)."""
    tw = ev.wheel_t
    inside = (tk[:-1] >= tw[0]) & (tk[1:] <= tw[-1])
    gaps = np.nonzero(np.diff(tw) > max_gap_s)[0]
    ok = inside.copy()
    for i in gaps:  # a chord overlapping the gap (tw[i], tw[i+1])
        ok &= ~((tk[:-1] < tw[i + 1]) & (tk[1:] > tw[i]))
    return ok


def _wheel_chords(ev: Evidence, tk: np.ndarray) -> np.ndarray:
    """Wheel distance between consecutive times ``tk``, m."""
    tw, v = ev.wheel_t, ev.wheel_speed
    c = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tw))]
    return np.diff(np.interp(tk, tw, c))


def _result(name, value, limit, unit, ok, cause="") -> dict:
    return {
        "check": name,
        "value": None if value is None or not np.isfinite(value) else float(value),
        "limit": limit,
        "unit": unit,
        "passed": bool(ok),
        "cause": "" if ok else cause,
    }


def _lag_s(t: np.ndarray, p: np.ndarray, tr: np.ndarray, pr: np.ndarray) -> float | None:
    """The time shift (s, −2…2, positive: ``p`` behind) that best lays path ``p`` at times
    ``t`` onto path ``pr`` at ``tr`` (least horizontal RMS), or None when it does not help."""
    shifts = np.arange(-2.0, 2.01, 0.05)
    rms = []
    for d in shifts:
        q = np.c_[[np.interp(t - d, tr, pr[:, i]) for i in range(2)]].T
        rms.append(np.sqrt(np.mean(np.sum((p[:, :2] - q) ** 2, axis=1))))
    k = int(np.argmin(rms))
    return float(shifts[k]) if rms[k] < 0.8 * rms[len(shifts) // 2] else None


def _ratio(check: str, r: float, cause: str, bounds: tuple[float, float] = SPEED_RATIO) -> dict:
    """A ratio check: passed within ``bounds`` (``SPEED_RATIO`` unless the reference's own
    noise is wider)."""
    ok = bounds[0] <= r <= bounds[1]
    return _result(check, r, [round(b, 3) for b in bounds], "ratio", ok, cause)


def _yaw(q: np.ndarray) -> np.ndarray:
    R = Rotation.from_quat(q).as_matrix()
    return np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def check_solution(
    ev: Evidence,
    sol: Trajectory,
    t0_ns: int,
    mounting_rpy: np.ndarray | None = None,
    reference: Trajectory | None = None,
) -> dict:
    """The checks of one solution: {"verdict", "checks": [...]}. ``mounting_rpy``: the
    IMU→vehicle rotation (xyz Euler, rad; (3,) or per epoch of ``sol``, (N, 3): the
    solution's own — a causal filter's moves from its prior as it converges, and the
    smoother's final one made the NEU car's filter look 6° tilted at its first standstill)
    to compare the body with the accelerometer;
    ``reference``: the smoothed solution, for the causal filter."""
    name = sol.name
    t = seconds(sol.t_ns, t0_ns)
    out: list[dict] = []
    if len(t) < 3:
        return {"verdict": "n/a", "checks": []}
    q = np.asarray(sol.quat_nb_xyzw, float)
    p = np.asarray(sol.pos_n_m, float)
    v = np.asarray(sol.vel_n_mps, float)
    planar = name == "dead_reckoning"
    mr = np.zeros(3) if mounting_rpy is None else np.asarray(mounting_rpy, float)
    if mr.ndim == 2 and len(mr) != len(sol.t_ns):
        mr = mr[-1]  # not this solution's epochs: its final value
    Rvb = Rotation.from_euler("xyz", mr)
    # heading
    if ev.up_steady or planar:
        yaw_s = _yaw(q)
        yg = np.interp(t, ev.t_imu, ev.yaw_gyro)
        d = (yaw_s - yaw_s[0]) - (yg - yg[0])
        tt = t - t[0]
        b = float(np.sum(d * tt) / max(np.sum(tt * tt), 1e-9))
        blim = BIAS_MEASURED_RPS if ev.bias_known else BIAS_UNKNOWN_RPS
        out.append(
            _result(
                "heading_rate_offset",
                np.degrees(abs(b)),
                round(float(np.degrees(blim)), 3),
                "deg/s",
                abs(b) <= blim,
                "the heading turns at a rate the gyro does not show (a heading fixed to a "
                "wrong magnetometer or GNSS course, or a diverged filter)",
            )
        )
        dg = yg[-1] - yg[0]
        err = abs(d[-1] - b * tt[-1])
        lim = HEADING_SCALE_TOL * abs(dg) + np.radians(HEADING_ABS_TOL_DEG)
        out.append(
            _result(
                "heading_change_vs_gyro",
                np.degrees(err),
                round(float(np.degrees(lim)), 1),
                "deg",
                err <= lim,
                f"total heading change {np.degrees(yaw_s[-1] - yaw_s[0]):.0f}° where the gyro "
                f"integrates {np.degrees(dg):.0f}°",
            )
        )
        worst, wlim, when, margin = 0.0, 0.0, 0.0, -np.inf
        if tt[-1] > WINDOW_S:
            for a in np.arange(0.0, tt[-1] - WINDOW_S / 2, WINDOW_S / 2):
                i0, i1 = np.searchsorted(tt, [a, a + WINDOW_S])
                i1 = min(i1, len(tt) - 1)
                if i1 <= i0:
                    continue
                e = abs((d[i1] - d[i0]) - b * (tt[i1] - tt[i0]))
                lim_w = HEADING_SCALE_TOL * abs(yg[i1] - yg[i0]) + np.radians(WINDOW_ABS_TOL_DEG)
                if e - lim_w > margin:
                    worst, wlim, when, margin = e, lim_w, a, e - lim_w
            out.append(
                _result(
                    "heading_window_vs_gyro",
                    np.degrees(worst),
                    round(float(np.degrees(wlim)), 1),
                    "deg",
                    worst <= wlim,
                    f"in the 60 s from {when + t[0]:.0f} s the heading turns "
                    f"{np.degrees(worst):.0f}° unlike the gyro (a correction jump, a wrong "
                    "aiding heading)",
                )
            )
    if not planar:
        R_nb = Rotation.from_quat(q) * Rvb  # body (IMU) axes: vehicle ∘ mounting
        if len(ev.rest_t):
            worst = 0.0
            for (a, b_), f in zip(ev.rest_t, ev.rest_up_b):
                m = (t >= a) & (t <= b_)
                if not m.any():
                    continue
                up_b = R_nb[np.nonzero(m)[0]].inv().apply([0.0, 0.0, 1.0])
                ang = np.degrees(np.arccos(np.clip(up_b @ f, -1, 1)))
                worst = max(worst, float(ang.max()))
            out.append(
                _result(
                    "tilt_at_rest_vs_gravity",
                    worst,
                    REST_TILT_TOL_DEG,
                    "deg",
                    worst <= REST_TILT_TOL_DEG,
                    "at a standstill roll/pitch disagree with the accelerometer's gravity "
                    "direction (an accelerometer bias taken up as tilt, or motion invented "
                    "from GNSS wander)",
                )
            )
        if ev.ground and ev.up_steady:
            Rv = Rotation.from_quat(q).as_matrix()
            tilt = np.degrees(np.arccos(np.clip(Rv[:, 2, 2], -1, 1)))
            val = float(np.percentile(tilt, 99))
            lim = GROUND_TILT_TOL_DEG + ev.up_spread_deg
            out.append(
                _result(
                    "ground_vehicle_tilt",
                    val,
                    round(lim, 1),
                    "deg",
                    val <= lim,
                    "a ground vehicle whose IMU keeps its gravity direction is not tilted this "
                    "far: the attitude has diverged",
                )
            )
    vh = np.linalg.norm(v[:, :2], axis=1)
    if ev.wheel_t is not None and ev.wheel_ok:
        ws = np.interp(t, ev.wheel_t, ev.wheel_speed)
        inside = (t >= ev.wheel_t[0]) & (t <= ev.wheel_t[-1])
        fast = inside & (ws > 1.0)
        if fast.sum() > 10:
            r = float(np.sum(vh[fast]) / np.sum(ws[fast]))
            cause = _CAUSE.get(name, "the speed disagrees with the wheels")
            out.append(_ratio("speed_vs_wheel", r, cause))
        wd = float(_wheel_chords(ev, t[inside][[0, -1]])[0]) if inside.sum() > 1 else 0.0
        if wd > 20.0:
            pin = p[inside, :2]
            dd = float(np.sum(np.linalg.norm(np.diff(pin, axis=0), axis=1)))
            cause = _CAUSE.get(name, "the path disagrees with the wheel distance")
            out.append(
                _ratio(
                    "path_vs_wheel_distance",
                    dd / wd,
                    f"path {dd:.0f} m, wheels {wd:.0f} m: {cause}",
                )
            )
    if ev.gnss_t is not None and name != "thesis":
        inside = (ev.gnss_t >= t[0]) & (ev.gnss_t <= t[-1])
        gk = ev.gnss_t[inside]
        if len(gk) >= 3:
            ps = np.c_[[np.interp(gk, t, p[:, i]) for i in range(3)]].T
            mc = ev.moving_chord[inside[1:] & inside[:-1]]
            gl = _chord_len(ev.gnss_p[inside], mc, ev.gnss_sig_h[inside])
            if gl > 20.0:
                sl = _chord_len(ps, mc)
                cause = _CAUSE.get(name, "speed scale (wheel units?) or a diverged solution")
                # the track's own uncertainty: each chord's ends' noise along it (a slow
                # drone's eleven 2–13 m chords between 1.7 m fixes: ±12 % — its right path
                # read 0.88 of them and "failed"); the ±10 % widened to 3 σ of it
                sg = ev.gnss_sig_h[inside]
                sd = float(np.sqrt(np.sum((sg[1:] ** 2 + sg[:-1] ** 2)[mc])))
                tol = max(SPEED_RATIO[1] - 1.0, 3.0 * sd / gl)
                out.append(
                    _ratio(
                        "path_vs_gnss_track",
                        sl / gl,
                        f"path {sl:.0f} m where the GNSS track is {gl:.0f} m: {cause}",
                        (1.0 - tol, 1.0 + tol),
                    )
                )
            if name not in ("dead_reckoning",) and np.isfinite(ev.gnss_sig_v):
                dz = ps[:, 2] - ev.gnss_p[inside, 2]
                val = float(np.sqrt(np.mean((dz - np.median(dz)) ** 2)))
                lim = 3.0 * ev.gnss_sig_v + 1.0
                out.append(
                    _result(
                        "height_vs_gnss",
                        val,
                        round(lim, 2),
                        "m",
                        val <= lim,
                        _CAUSE.get(name, "the height leaves the GNSS heights"),
                    )
                )
    if ev.ground and ev.up_steady and not planar:
        m = vh > 2.0
        if m.sum() > 20:
            g = float(np.percentile(np.abs(v[m, 2]) / vh[m], 95))
            out.append(
                _result(
                    "climb_vs_speed",
                    g,
                    round(float(MAX_GRADE), 3),
                    "grade",
                    g <= MAX_GRADE,
                    _CAUSE.get(
                        name,
                        "the vertical velocity is steeper than any road for a ground vehicle: "
                        "the height follows noisy GNSS heights (set [noise] vertical σ or "
                        "--gnss-2d) or the vertical channel diverged",
                    ),
                )
            )
    if reference is not None and reference is not sol:
        tr = seconds(reference.t_ns, t0_ns)
        pr = np.c_[[np.interp(t, tr, np.asarray(reference.pos_n_m)[:, i]) for i in range(2)]].T
        dh = np.linalg.norm(p[:, :2] - pr, axis=1)
        val = float(np.percentile(dh, 95))
        sig = 0.0
        if sol.pos_cov_m2 is not None:
            c = np.asarray(sol.pos_cov_m2)
            sig = float(np.percentile(np.sqrt(c[:, 0, 0] + c[:, 1, 1]), 95))
        lim = max(3.0, 3.0 * sig)
        cause = (
            "the causal filter sits far from the smoothed solution, beyond 3× its own σ: it "
            "has not converged (moving start, uncalibrated gyro, late GNSS); use the "
            "smoothed solution"
        )
        # (the lag search, 81 shifts of the whole path, only for a failed check)
        lag = _lag_s(t, p, tr, np.asarray(reference.pos_n_m)) if val > lim else None
        if lag is not None and abs(lag) >= 0.1:
            cause += (
                f"; it runs {abs(lag):.1f} s {'behind' if lag > 0 else 'ahead of'} the smoothed "
                "path (a GNSS latency or a speed lag the filter has not estimated yet)"
            )
        out.append(_result("filter_vs_smoothed", val, round(lim, 2), "m", val <= lim, cause))
    verdict = "n/a" if not out else ("pass" if all(c["passed"] for c in out) else "fail")
    return {"verdict": verdict, "checks": out}


def _mount(m, name: str):
    """The mounting for solution ``name``: from a {solution: rpy} dict (else "smoothed"'s),
    or the one given for all."""
    return m.get(name, m.get("smoothed")) if isinstance(m, dict) else m


def check_all(
    ev: Evidence,
    sols: dict[str, Trajectory],
    t0_ns: int,
    mounting_rpy: np.ndarray | dict | None = None,
) -> tuple[dict, list[str]]:
    """Every solution's checks, and one warning per failed solution (not for ``ins``, whose
    drift is expected) plus the evidence's own notes."""
    ref = sols.get("smoothed")
    res = {}
    for k, s in sols.items():
        if k == "fused" and ref is not None:
            continue  # the same as smoothed
        res[k] = check_solution(
            ev, s, t0_ns, _mount(mounting_rpy, k), ref if k == "filter" else None
        )
    if "fused" in sols:
        res["fused"] = res.get("smoothed") or res.get("fused")
        if res["fused"] is None:
            res["fused"] = check_solution(ev, sols["fused"], t0_ns, _mount(mounting_rpy, "fused"))
    warns = list(ev.notes)
    for k, r in res.items():
        if k in ("ins", "fused") or r["verdict"] != "fail":
            continue
        bad = [c for c in r["checks"] if not c["passed"]]
        txt = "; ".join(
            f"{c['check']} {c['value']:.3g} {c['unit']} (limit {c['limit']}): {c['cause']}"
            if c["value"] is not None
            else f"{c['check']}: {c['cause']}"
            for c in bad
        )
        warns.append(f"self-check of the {k} solution failed: {txt}")
    return res, warns
