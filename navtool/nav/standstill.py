"""Standstill detection: which epoch intervals the vehicle is at rest in (the no-motion
updates' mask), whether a log never moves, and the IMU's white noise measured at rest.

A variance detector whose thresholds scale with the log's own noise floor (as imu_tk's), with
the wheels, the GNSS fixes and, inside GNSS gaps without wheels, the accelerometer's
integrated forward speed as evidence (to an IMU a steady cruise is rest: Galilean).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import DataError
from navtool.nav.config import FuseConfig
from navtool.nav.inputs import NavInputs, odometry_speed
from navtool.nav.preint import Preintegrated


def _bridged_speed(
    t_ep: np.ndarray, sp: np.ndarray, reach_s: float = 1.0, ends_only: bool = False
) -> np.ndarray:
    """(M+1,) the odometry's speed at every epoch for the rest test: where an epoch has no
    wheel sample of its own (an epoch at a fix's stamp, 40 ms from the nearest wheel one;
    the IMU starting 30 ms before the wheels), the larger of its neighbours' within
    ``reach_s`` (one side at the log's ends); 1 m/s (moving) beyond. With "no sample"
    counted as moving, every fix broke a standstill, and a drive starting at rest read as a
    moving start, losing its level and heading (simulated: 0.35 → 1.67 m; fixes jittered
    by 0-50 ms). ``ends_only``: bridged before the first and after the last sample only."""
    sp = np.abs(np.asarray(sp, float))
    fin = np.nonzero(np.isfinite(sp))[0]
    if not len(fin):
        return np.ones(len(sp))
    i = np.arange(len(sp))
    k = np.searchsorted(fin, i)  # the next finite epoch's place
    nxt, prv = fin[np.minimum(k, len(fin) - 1)], fin[np.maximum(k - 1, 0)]
    # (before the first sample only ``after`` is used, past the last only ``before``)
    after = np.where(t_ep[nxt] - t_ep <= reach_s, sp[nxt], np.inf)
    before = np.where(t_ep - t_ep[prv] <= reach_s, sp[prv], np.inf)
    lead, trail = i < fin[0], i > fin[-1]
    inner = np.full(len(sp), np.inf) if ends_only else np.maximum(after, before)
    both = np.where(lead, after, np.where(trail, before, inner))
    out = np.where(np.isfinite(sp), sp, both)
    return np.where(np.isfinite(out), out, 1.0)


def static_intervals(inp: NavInputs, pre: Preintegrated, cfg: FuseConfig) -> np.ndarray:
    """(M,) bool: the vehicle is at rest during the interval.

    A variance detector (as imu_tk's) whose thresholds scale with the log's own noise floor
    (the 10th percentile of the per-interval spread), so a noisy IMU is not always "moving";
    with wheel odometry, the wheels must also read (almost) zero.
    """
    rate = 1.0 / max(float(np.median(np.diff(inp.t_imu))), 1e-4)
    sa = cfg.noise.accel_nd_mps2_rthz * np.sqrt(rate)
    sg = cfg.noise.gyro_nd_rps_rthz * np.sqrt(rate)
    fa = max(float(np.percentile(pre.accel_std, 10)), sa)
    fg = max(float(np.percentile(pre.gyro_std, 10)), sg)
    quiet = (pre.accel_std < 3 * fa + 0.02) & (pre.gyro_std < 3 * fg + 0.002)
    if inp.has_wheel:
        raw = odometry_speed(inp)
        fin = np.nonzero(np.isfinite(raw))[0]
        slow = len(fin) > 2 and float(np.median(np.diff(inp.t_ep[fin]))) > 1.5 * float(
            np.median(np.diff(inp.t_ep))
        )
        # a wheel speed slower than the epochs (the CANedge car's 2 Hz OBD speed) is bridged
        # only before its first / after its last sample: its stops bridged in between gave
        # ZUPTs through them, measured worse (its masked windows' median drift 0.48 → 0.54-
        # 0.57 %, with the stops trimmed by the speed's period or not)
        sp = _bridged_speed(inp.t_ep, raw, ends_only=slow)
        return (sp[:-1] < 0.02) & (sp[1:] < 0.02) & quiet
    # without wheels a smooth cruise or a steady turn is "quiet" too: also ask for the rate to
    # sit at its rest value — a bias, so within 0.1 rad/s of zero (a car circling for most of
    # the log made its turn rate the median "rest" value: ZUPTs all round the roundabout) —
    # and for the specific force to be gravity's (a steady turn adds the centripetal part)
    if quiet.any():
        cand = quiet & (np.linalg.norm(pre.gyro_mean, axis=1) < 0.1)
        if cand.any():
            rest = np.median(pre.gyro_mean[cand], axis=0)
            f_rest = float(np.median(np.linalg.norm(pre.accel_mean[cand], axis=1)))
            quiet &= np.linalg.norm(pre.gyro_mean - rest, axis=1) < 0.01
            quiet &= np.abs(np.linalg.norm(pre.accel_mean, axis=1) - f_rest) < 0.1
        else:
            quiet[:] = False
    # gyro and specific force over about a second (each used by several tests below)
    w1, f1 = _rate_1s(pre), _rate_1s(pre, pre.accel_mean)
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    j = j[~_spikes(inp.gnss_z[j, :2], inp.gnss_cov[j])]
    if len(j) >= 2:
        dt = np.diff(inp.t_ep[j])
        v = np.linalg.norm(np.diff(inp.gnss_z[j, :2], axis=0), axis=1) / dt
        # speed between consecutive fixes, over the intervals between them; only fixes a few
        # seconds apart say anything (beyond the last fix, or across a gap where a frozen
        # receiver's fixes were left out, the vehicle may have gone anywhere and back)
        seg = np.searchsorted(inp.t_ep[j], inp.t_ep[:-1], side="right") - 1
        inside = (seg >= 0) & (seg < len(v))
        seg = np.clip(seg, 0, len(v) - 1)
        near = inside & (dt[seg] <= 3.0)
        cov = inp.gnss_cov[j[seg]]
        sig_h = np.sqrt(0.5 * (cov[:, 0, 0] + cov[:, 1, 1]))
        # a receiver at rest moves far less than 0.3 m/s between fixes — over a baseline that
        # grows with its σ: a white 2 m receiver's consecutive 1 Hz fixes are 2.8 m apart at
        # rest, and a 1 s veto lost its every standstill (a 15 s stop taken for a moving
        # start: no ZUPT, no bias). Over W s the noise adds 3√2 σ / W to the threshold.
        vb, wb = _baseline_speed(inp, j, seg, sig_h)
        quiet &= ~near | (vb < 0.3 + 3.0 * np.sqrt(2.0) * sig_h / wb)
        # a precise receiver (RTK: σ of centimetres) that stands still says so better than an
        # IMU shaken by an idling engine (a roof IMU: 0.13 m/s², above its quiet floor): no
        # motion between fixes (< 0.1 m/s) and no turning is a standstill
        # (the rate over a second: the vibration's noise in one 0.1 s interval is ~0.01 rad/s)
        calm = np.linalg.norm(w1, axis=1) < 0.1
        if calm.any():
            rest_w = np.median(w1[calm], axis=0)
            turning = np.linalg.norm(w1 - rest_w, axis=1) >= 0.01
            quiet |= near & (sig_h < 0.1) & (v[seg] < 0.1) & ~turning
        quiet &= ~_still_moving(inp, pre, cfg, near, v, seg, quiet, sig_h, w1, f1)
    quiet &= _force_steady(pre, f1, quiet, inp.t_ep)
    # a vehicle at rest stays a while; a fraction of a second of smooth cruise looks as quiet
    # to an IMU (the NEU car at 1.7 m/s for 0.6 s, taken for a stop without its GNSS)
    static = _drop_short_runs(quiet, inp.t_ep, 1.0)
    # a standstill found from the first second on was one from the start: its first
    # intervals only lack the evidence (the RTK car's IMU, shaken by the idling engine, began
    # 0.3 s before the first fix that says "at rest": the log "started moving", its 35 s
    # at rest were not used for the noise and the gyro bias)
    if len(static) and not static[0] and static.any():
        i0 = int(np.argmax(static))
        run = np.argmin(static[i0:]) if not static[i0:].all() else len(static) - i0
        if inp.t_ep[i0] - inp.t_ep[0] <= 1.0 and inp.t_ep[i0 + run] - inp.t_ep[i0] >= 2.0:
            static[:i0] = True
    return static


def _still_moving(
    inp: NavInputs, pre: Preintegrated, cfg: FuseConfig, near, v, seg, quiet, sig_h, w1, f1
):
    """(M,) bool: intervals of a GNSS gap (no fixes a few seconds apart) where the vehicle
    cannot be at rest, by its forward acceleration integrated through the gap from the speed
    v0 it entered with (``_moving_through_gap``). Without wheels an IMU cannot tell a steady
    straight cruise from a standstill (Galilean); taken for one, the no-motion update stopped
    the solution in every outage (a phone in a car without CAN speed: drift 100 % of the
    distance).

    The forward acceleration is the accelerometer's along the vehicle's x plus ω²·l_x: an IMU
    ahead of the rear axle feels the turn's centripetal pull backwards (0.3 m/s² at 27 °/s
    and 1.3 m), which over a parking lot's turns braked the integrated speed of a car
    cruising at 3.6 m/s below 2 m/s: a stop invented in the cruise. ``w1``, ``f1``: the
    gyro's rate and the specific force over about a second (``_rate_1s``)."""
    out = np.zeros(len(near), bool)
    if not near.any():
        return out
    R_vb = Rotation.from_euler("xyz", cfg.vehicle.imu_mounting_rpy_deg, degrees=True)
    fwd_b, left_b, up_b = R_vb.inv().apply(np.eye(3))
    a_fwd = pre.accel_mean @ fwd_b + (pre.gyro_mean @ up_b) ** 2 * cfg.vehicle.imu_lever_m[0]
    # in a turn the speed is the lateral (centripetal) acceleration over the yaw rate, each
    # over a second — whatever the lever arm (an IMU 2.5 m ahead of the rear axle against
    # the configured 1.2: ω²·Δl braked the integral to invented stops after a lot's turns)
    # (a steady turn only: within a turn's ramps the second's averages mix; a lower bound)
    wz = w1 @ up_b
    steady = (np.abs(wz) > 0.25) & (np.abs(pre.gyro_mean @ up_b - wz) < 0.03)
    v_turn = np.where(steady, (f1 @ left_b) / np.where(steady, wz, 1.0), np.nan)
    dt = np.diff(inp.t_ep)
    edges = np.diff(np.r_[0, (~near).astype(np.int8), 0])
    for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
        if a == 0:
            continue  # before the first fix: no speed to start from
        # the median fix-to-fix speed of the gap's last W s: metre-level fixes 0.2 s apart
        # scatter by metres per second one by one (W 3 s); a centimetre receiver's say the
        # speed at the edge (W 0.5 s: a car pulling away from a stop as the gap began
        # entered it at 3 m/s, the 3 s median said 0.1)
        w = float(np.clip(12.0 * sig_h[a - 1], 0.5, 3.0))
        k = np.searchsorted(inp.t_ep, inp.t_ep[a] - w)
        v0 = float(np.median(v[seg[k:a]])) if a > k else float(v[seg[a - 1]])
        # the median is the speed at the window's middle: the accelerometer adds what the
        # car gained since (the same car entered the gap at 2.8 m/s, the median said 1.5)
        c = (k + a) // 2
        v0 += float(np.sum(a_fwd[c:a] * dt[c:a]))
        out[a:b] = _moving_through_gap(a_fwd[a:b], dt[a:b], quiet[a:b], v0, v_turn[a:b])
    return out


def _moving_through_gap(a_fwd, dt, quiet, v0: float, v_turn) -> np.ndarray:
    """One gap's intervals: moving while the integrated speed is above a margin that grows
    with the time integrated, 0.5 m/s + 0.15 m/s² · t, up to max(2 m/s, 0.3 v0) (a road
    grade or a tilt error of 2°: 0.3 m/s², 6 m/s over 20 s). A second of quiet intervals
    within it holding one forward force (within 0.2 m/s²: a smooth braking is quiet too) is
    a stop: the speed is held at zero there, the forward specific force
    measured at it (grade, tilt, bias) is taken off from then on and the margin restarts
    (0.5 m/s + 0.1 m/s² · t, up to 2 m/s); the pull-away past it is moving back to where the
    stop's hold ended. A steady turn (over 0.25 rad/s) bounds the speed from below, the
    lateral acceleration over the yaw rate (``v_turn``), and restarts the margin's time. (A car
    stopped in a parking lot's outage, pulled away and cruised on:
    with the raw integral against a fixed 2 m/s its smooth cruise passed for a stop and the
    solution stood while the car drove 40 m.)"""
    n = len(a_fwd)
    moving = np.ones(n, bool)
    vel, a_ref, cap, slope, t = v0, 0.0, max(2.0, 0.3 * v0), 0.15, 0.0
    # start of the current quiet slow run, of the run a_ref is from; last interval held
    run0, ref0, held = -1, -1, -1
    k0, t_win = 0, 0.0  # the current run's last second (or all of it, if shorter): from k0
    for i in range(n):
        vel += (a_fwd[i] - a_ref) * dt[i]
        t += dt[i]
        if np.isfinite(v_turn[i]) and abs(v_turn[i]) > abs(vel):
            # turning proves the speed (a skid-steer turning on the spot has none: no bound)
            vel, t = float(v_turn[i]), 0.0
        thr = min(cap, 0.5 + slope * t)
        # before the first stop the integral carries the road's grade (the RTK car braking to
        # a stop on a hill: −0.74 m/s² at rest, the integral at −11 m/s): braked below the
        # margin, past zero, is "may have stopped"; after a stop its force is taken off and a
        # reverse is a speed like any other
        if quiet[i] and (vel if ref0 < 0 else abs(vel)) < thr:
            if run0 < 0:
                run0, k0, t_win = i, i, 0.0
            t_win += dt[i]
            while k0 < i and t_win - dt[k0] >= 1.0:  # the run's last second: k0 … i
                t_win -= dt[k0]
                k0 += 1
        else:
            run0 = -1
        if run0 >= 0 and t_win >= 1.0 and ref0 != run0:
            # a stop once the run's last second holds one forward force (a smooth braking is
            # quiet too: its force taken for the stop's, 0.3 m/s², braked the cruise after
            # the pull-away to a "stop"); that force, its median, is the stop's from then on
            last = a_fwd[k0 : i + 1]
            if np.ptp(last) < 0.2:
                ref0, a_ref = run0, float(np.median(last))
        if run0 >= 0 and ref0 == run0:
            if abs(a_fwd[i] - a_ref) < 0.1:  # as at the stop: held (a pull-away is not)
                vel, held, cap, slope, t = 0.0, i, 2.0, 0.1, 0.0
                thr = 0.5
        if (vel if ref0 < 0 else abs(vel)) > thr:
            moving[held + 1 : i + 1] = True  # the pull-away from its start
        else:
            moving[i] = False
    return moving


def _force_steady(
    pre: Preintegrated, f1: np.ndarray, quiet: np.ndarray, t_ep: np.ndarray, max_mps2: float = 0.15
) -> np.ndarray:
    """(M,) bool: within each run of ``quiet`` intervals, the specific force averaged over
    about a second (``f1``, ``_rate_1s``) stays within ``max_mps2`` of the run's median
    vector. A car pulling away gently changes |f| by a²/2g only (0.03 m/s² at 0.8 m/s²)
    but turns f by a/g (4.6°): the RTK car creeping off a stop at 0.6 m/s² passed the
    magnitude test for a second, the no-motion update held it at rest at 0.8 m/s, and the
    bias it learnt from that lost 10 m in the next outage's first 6 s. (A 0.15 m/s² margin:
    a 0.9° tilt of the body on its suspension as someone gets in.)"""
    out = np.ones(len(quiet), bool)
    runs = true_runs(quiet)
    # runs a moment apart are one stop (the jolt of pulling away breaks a stop's run for
    # 0.2 s, and the creep after it is a run of its own: its own median would be the creep)
    groups: list[list[tuple[int, int]]] = []
    for a, b in runs:
        if groups and t_ep[a] - t_ep[groups[-1][-1][1]] < 1.0:
            groups[-1].append((a, b))
        else:
            groups.append([(a, b)])
    for grp in groups:
        idx = np.concatenate([np.arange(a, b) for a, b in grp])
        ref = np.median(pre.accel_mean[idx], axis=0)
        out[idx] = np.linalg.norm(f1[idx] - ref, axis=1) < max_mps2
    return out


def neighbour_median(x: np.ndarray) -> np.ndarray:
    """The median of the five samples about each of ``x`` ((N,) or (N, k), per column; the
    ends held): a track or a speed through any steady change passes through it (monotone over
    five samples, the median is the middle one), an outlier does not."""
    # numpy, not scipy.ndimage's median_filter: its import is 0.06–0.3 s of every fuse
    x = np.asarray(x, float)
    if len(x) == 0:
        return x.copy()
    pad = np.concatenate([x[:1], x[:1], x, x[-1:], x[-1:]])
    win = np.lib.stride_tricks.sliding_window_view(pad, 5, axis=0)  # (N, [k,] 5)
    return np.partition(win, 2, axis=-1)[..., 2]


def _spikes(z: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(N,) bool: fixes away from both their neighbours — beyond 5 σ_h and 3 m from the
    median of the five fixes about them (ENU ``z``, m). A single outlier in a standstill
    (RTK car: 25 m for one fix) read as 1 s of motion split the stop, and its noise measured
    from what was left misled the whole fusion (three good fixes refused 20 s later)."""
    if len(z) < 5:
        return np.zeros(len(z), bool)
    sig_h = np.sqrt(np.maximum(0.5 * (cov[:, 0, 0] + cov[:, 1, 1]), 0.0))
    lim = np.maximum(5.0 * np.nan_to_num(sig_h, nan=1.0), 3.0)
    return np.hypot(*(z - neighbour_median(z)).T) > lim


def _baseline_speed(inp: NavInputs, j: np.ndarray, seg: np.ndarray, sig_h: np.ndarray):
    """Speed over ground (m/s) of each interval from the fixes ``j`` about it, over a window
    of W = 12 σ_h s (1–10 s, σ_h the fix's horizontal σ: a centimetre receiver's 1 s chord, a
    2 m receiver's 10 s one), and the baseline actually spanned, s."""
    tj = inp.t_ep[j]
    mid = 0.5 * (tj[seg] + tj[np.minimum(seg + 1, len(tj) - 1)])
    w = np.clip(12.0 * sig_h, 1.0, 10.0)
    a = np.clip(np.searchsorted(tj, mid - 0.5 * w, side="left"), 0, len(tj) - 1)
    b = np.clip(np.searchsorted(tj, mid + 0.5 * w, side="right") - 1, 0, len(tj) - 1)
    a = np.minimum(a, seg)
    b = np.maximum(b, np.minimum(seg + 1, len(tj) - 1))
    span = np.maximum(tj[b] - tj[a], 1e-3)
    d = np.hypot(*(inp.gnss_z[j[b], :2] - inp.gnss_z[j[a], :2]).T)
    return d / span, np.maximum(span, 1.0)


def _rate_1s(pre: Preintegrated, x: np.ndarray | None = None) -> np.ndarray:
    """(M, 3) per-interval means (default: the gyro's) averaged over about one second."""
    x = pre.gyro_mean if x is None else x
    k = max(int(round(1.0 / max(float(np.median(pre.T)), 1e-3))), 1)
    c = np.cumsum(np.vstack([np.zeros((1, 3)), x * pre.T[:, None]]), axis=0)
    ct = np.r_[0.0, np.cumsum(pre.T)]
    i = np.arange(len(pre.T))
    lo, hi = np.clip(i - k // 2, 0, len(i)), np.clip(i + k // 2 + 1, 0, len(i))
    return (c[hi] - c[lo]) / np.maximum(ct[hi] - ct[lo], 1e-9)[:, None]


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a boolean ``mask``: (start, end) index pairs, end exclusive."""
    d = np.diff(np.r_[0, np.asarray(mask).astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _drop_short_runs(mask: np.ndarray, t_ep: np.ndarray, min_s: float) -> np.ndarray:
    """``mask`` (M,) over the epoch intervals without its runs shorter than ``min_s``."""
    out = mask.copy()
    for a, b in true_runs(mask):
        if t_ep[b] - t_ep[a] < min_s:
            out[a:b] = False
    return out


def imu_still(inp: NavInputs) -> bool:
    """The IMU never moves over the whole log (``samples_still`` of the raw samples: an epoch
    may hold a single sample)."""
    return samples_still(inp.t_imu, inp.accel, inp.gyro)


def samples_still(t_s: np.ndarray, accel: np.ndarray, gyro: np.ndarray) -> bool:
    """The IMU never moves over the whole log (t s, accel m/s², gyro rad/s: raw samples):
    one-second windows within absolute bounds, 99 % of them: a bench-still MEMS part stays
    within a few mg and 1 °/s of its mean, while a moving ground vehicle's vibration alone is
    ~0.1 m/s² and a turn moves the mean rate."""
    rate = 1.0 / max(float(np.median(np.diff(t_s))), 1e-4)
    w = max(int(round(rate)), 1)
    n = len(t_s) // w
    if n < 5:
        return False
    acc = np.asarray(accel)[: n * w].reshape(n, w, 3)
    gyr = np.asarray(gyro)[: n * w].reshape(n, w, 3)
    fm, gm = acc.mean(axis=1), gyr.mean(axis=1)
    quiet = (acc.std(axis=1).max(axis=1) < 0.08) & (gyr.std(axis=1).max(axis=1) < 0.02)
    quiet &= np.linalg.norm(gm - np.median(gm, axis=0), axis=1) < 0.01
    quiet &= np.linalg.norm(fm - np.median(fm, axis=0), axis=1) < 0.1
    return bool(quiet.mean() >= 0.99)


def without_false_wheels(rec, warnings: list[str]):
    """``rec`` without a "wheel speed" that moves (median above 0.2 m/s) while the IMU never
    does (``samples_still``): a filter's velocity (a static Xsens MTi-G's TwistStamped
    /velocity, 0.4 m/s), not odometry — left out and said, so the log is fused as the still
    log it is. Chosen by the user (``--topic wheel=…``, a mapping's ``[topics]``): refused,
    naming it (``not_a_wheel_speed``)."""
    from dataclasses import replace

    w, imu = rec.wheel, rec.imu
    if w is None or imu is None or len(w) < 10 or len(imu) < 100:
        return rec
    v = np.abs(np.asarray(w.speed_mps, float))
    if w.vel_left_mps is not None:  # (a sideways or vertical part: the speed's magnitude)
        v = np.hypot(v, np.nan_to_num(np.asarray(w.vel_left_mps, float)))
    if not np.isfinite(v).any() or float(np.nanmedian(v)) <= 0.2:
        return rec
    t = (np.asarray(imu.t_ns, np.int64) - int(imu.t_ns[0])) * 1e-9
    if not samples_still(t, imu.accel_b_mps2, imu.gyro_b_rps):
        return rec
    if "wheel" in rec.provenance.get("mapped_topics", {}):
        raise not_a_wheel_speed(w.topic, v)
    warnings.append(
        f"{w.topic or 'wheel'}: read as wheel speed, it says {float(np.nanmedian(v)):.2f} m/s "
        "(median) while the IMU shows no motion over the whole log: not a wheel speed (a "
        "filter's velocity?): left out; name the wheels with --topic wheel=TOPIC if they "
        "are elsewhere"
    )
    return replace(rec, wheel=None)


def not_a_wheel_speed(topic: str, speed_mps: np.ndarray) -> DataError:
    """The error for a "wheel speed" that moves while the IMU never does (a static Xsens
    MTi-G's own filter velocity, TwistStamped /velocity: 0.4 m/s): no wheel speed."""
    v = np.abs(np.asarray(speed_mps, float))
    return DataError(
        f"{topic}: read as wheel speed, it says {float(np.nanmedian(v)):.2f} m/s (median) "
        "while the IMU shows no motion over the whole log: it is not a wheel speed (a "
        "filter's velocity?); leave it out with --topic wheel=none"
    )


def still_fixes(inp: NavInputs) -> NavInputs:
    """``inp`` of a still log (``still_log``) with every fix replaced by the fixes' median,
    each with the scatter's covariance, their Doppler velocities left out: the sensor did not
    move, so the fixes' wander is the receiver's error, not a track to follow. (Identical
    fixes show no white scatter: ``unmodelled_gnss_error`` puts their whole σ back into the
    solution's covariance as the receiver's slow error, so the position's σ is the scatter —
    the static Xsens bag: 4.8 m — not the scatter over √n.) Followed fix by fix, the
    wander (the static Xsens bag: 18.7 m at 1.7 m/s in 18 s) pulled the unobservable states
    at rest: the heading turned 20° while the gyro said nothing, the level went 2.1° off
    gravity's as the accelerometer bias took the pull."""
    from dataclasses import replace

    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < 3:
        return inp
    z = inp.gnss_z[j]
    med = np.median(z, axis=0)
    spread = 1.4826 * np.median(np.abs(z - med), axis=0)  # robust σ per axis
    reported = np.sqrt(np.median(np.diagonal(inp.gnss_cov[j], axis1=1, axis2=2), axis=0))
    sd = np.maximum(spread, np.nan_to_num(reported, nan=0.0))
    sd = np.maximum(sd, 0.01)
    gz, gc = inp.gnss_z.copy(), inp.gnss_cov.copy()
    gz[j] = med
    gc[j] = np.diag(sd**2)
    unk = None if inp.gnss_cov_unknown is None else np.zeros_like(inp.gnss_cov_unknown)
    return replace(
        inp,
        gnss_z=gz,
        gnss_cov=gc,
        gnss_v=np.full_like(inp.gnss_v, np.nan),
        gnss_cov_unknown=unk,
    )


def hold_still(inp: NavInputs, cfg: FuseConfig) -> tuple[NavInputs, FuseConfig]:
    """A still log's inputs and model: the fixes replaced by their median (``still_fixes``);
    the mounting and the lever arms held (free, they took up the fixes' wander: a lever arm
    of 3.7 m, a mounting roll of 17°), the lever arms at 0 — at rest the antenna's offset
    turns with the heading, which nothing observes, so the fixes pulled the heading round;
    the position is then the antenna's."""
    from dataclasses import replace

    noise = replace(
        cfg.noise, mounting_sigma_rad=1e-6, imu_lever_sigma_m=1e-6, gnss_lever_sigma_m=1e-6
    )
    cfg = replace(cfg, noise=noise).with_vehicle(
        imu_lever_m=(0.0, 0.0, 0.0), gnss_lever_m=(0.0, 0.0, 0.0)
    )
    return still_fixes(inp), cfg


def still_log(inp: NavInputs, pre: Preintegrated, cfg: FuseConfig) -> str | None:
    """Why the whole log is a standstill, or None. Without wheels the standstill test asks
    the GNSS whether the vehicle moves (a smooth cruise is as quiet as rest to an IMU); but a
    receiver still converging, or wandering under a roof, moves its fixes by metres while
    the sensor sits on a bench (a static Xsens MTi-G: 24 m in 17 s, fused as a drive with
    roll/pitch 30° off). When the IMU is quiet over the whole log it never accelerated: the
    vehicle stood or cruised at one constant velocity from the first sample to the last. The
    fixes then decide only if they show such a cruise: faster than 0.5 m/s, along a straight
    line (the fit's scatter within 3 σ of the fixes), on a slope a vehicle can drive (under
    15°); otherwise they wander and the log is still."""
    if inp.has_wheel or not imu_still(inp):
        return None
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    span = float(inp.t_ep[-1] - inp.t_ep[0])
    if len(j) < 3:
        return f"the IMU is at rest for the whole log ({span:.0f} s) and no fixes say otherwise"
    t = inp.t_ep[j] - inp.t_ep[j[0]]
    A = np.c_[np.ones_like(t), t]
    coef, *_ = np.linalg.lstsq(A, inp.gnss_z[j], rcond=None)
    v = coef[1]
    v_h = float(np.hypot(v[0], v[1]))
    slope = float(np.degrees(np.arctan2(abs(v[2]), v_h)))
    resid = inp.gnss_z[j] - A @ coef
    sig = np.sqrt(np.median(np.trace(inp.gnss_cov[j], axis1=1, axis2=2)) / 3)
    scatter = float(np.sqrt(np.mean(np.sum(resid**2, axis=1)) / 3))
    if v_h > 0.5 and slope < 15.0 and scatter < 3 * sig:
        return None  # a straight, steady cruise the whole log: the fixes' word
    moved = float(np.ptp(inp.gnss_z[j, :2], axis=0).max())
    if moved < 1.0:  # (a receiver that holds still: nothing to call wander)
        return (
            f"the IMU is at rest for the whole log ({span:.0f} s: no acceleration, no "
            f"rotation beyond its noise) and the GNSS fixes agree (within {moved:.1f} m): "
            "fused as a standstill (level from gravity, position from the median of the fixes)"
        )
    return (
        f"the IMU is at rest for the whole log ({span:.0f} s: no acceleration, no rotation "
        f"beyond its noise) while the GNSS fixes move {moved:.1f} m "
        f"at {np.linalg.norm(v):.2f} m/s, {slope:.0f}° off level: receiver wander, not motion; "
        "fused as a standstill (level from gravity, position from the median of the fixes)"
    )


def measured_noise(inp: NavInputs, static: np.ndarray):
    """White-noise densities at standstill, or None without one: (accel m/s²/√Hz, gyro
    rad/s/√Hz) over the leading standstill or, in a log without wheel odometry that starts
    moving, over every standstill of the log (each of ≥ 5 intervals). Without wheels the
    stops are the only aid between fixes, and a car's engine shakes a roof IMU at every one:
    with the profile's noise the no-motion updates were 19× too sure (NIS mean 367) and each
    stop of a parking lot's moving-start log threw the gyro bias by 0.3 °/s. (With wheels the
    profile stays: the Husky's stops measured 4× its gyro noise, which lengthened its
    GNSS-free path from 379 to 399 m against the wheels' 359.)"""
    n_static = int(np.argmin(static)) if not static.all() else len(static)
    if n_static >= 5:
        runs = [(0, n_static)]
    elif not inp.has_wheel:
        runs = [r for r in true_runs(static) if r[1] - r[0] >= 5]
    else:
        return None
    if not runs:
        return None
    rate = 1.0 / max(float(np.median(np.diff(inp.t_imu))), 1e-4)
    # first differences remove slow motion and bias: σ_white = std(diff)/√2
    da = np.concatenate(
        [np.diff(inp.accel[inp.bounds[a] : inp.bounds[b]], axis=0) for a, b in runs]
    )
    dg = np.concatenate([np.diff(inp.gyro[inp.bounds[a] : inp.bounds[b]], axis=0) for a, b in runs])
    if len(da) < 10:
        return None
    sa = float(np.median(np.std(da, axis=0))) / np.sqrt(2)
    sg = float(np.median(np.std(dg, axis=0))) / np.sqrt(2)
    return sa / np.sqrt(rate), sg / np.sqrt(rate)
