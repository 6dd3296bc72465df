"""Mirrored IMU axes: an accelerometer or gyro axis whose sign the mapping (or the driver)
got wrong makes the IMU frame left-handed: no mounting rotation absorbs it, and fused as it
comes the solution is off by tens to hundreds of metres with a dozen warnings that do not
name the cause (measured on a simulated 2-minute drive: 16-330 m RMS for a negated gyro z, a
negated accelerometer, one negated accelerometer axis). Physical signs tell:

- the gyro's rate about the accelerometer's up turns with the GNSS course (a left turn is a
  positive yaw rate in ENU / FLU axes): against it, the gyro or the accelerometer's up axis is
  mirrored;
- in a turn the specific force across the vehicle is the centripetal acceleration, speed ×
  yaw rate (Groves 2013, §5.3 / the no-sideslip kinematics): against it, a horizontal
  accelerometer axis is mirrored (the mounting screen then took the vehicle's forward axis
  backwards);
- where the forward axis was only assumed (no wheels, no receiver velocity), the forward
  specific force against the GNSS speed's change: reversed where the sideways one is not, a
  mirrored axis (a rotation turns both).

Any, clearly (the regression slope below −0.5 where +1 is expected, and 3 standard errors
from 0), stops the fusion with the topic and what to check."""

from __future__ import annotations

import numpy as np

from navtool.errors import DataError
from navtool.nav.inputs import NavInputs
from navtool.nav.so3 import horizontal_axes

MIN_SPEED_MPS = 3.0
MIN_INTERVALS = 10
SLOPE = -0.5
SLOPE_CENTRIPETAL = -0.2
MIN_YAW_FIX_RAD = np.radians(20.0)
FORWARD_CHORD_S = 5.0
SIGNIFICANT = 3.0  # the slope's distance from 0 in its standard errors, to be believed
CHORD_MAX_S = 10.0  # course changes over at most this, s


def _course_changes(inp: NavInputs, positions: bool = False):
    """(epoch index a, epoch index b, course change rad, speeds at a and b m/s) between consecutive
    GNSS epochs at speed: the receiver's velocity where it has one (unless ``positions``),
    else the fixes' chords (those long against the fixes' σ: a metre receiver's 1 s chords at
    3 m/s are noise)."""
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < MIN_INTERVALS + 2:
        return None
    t = inp.t_ep[j]
    v = inp.gnss_v[j, :2]
    min_speed = np.full(len(j), MIN_SPEED_MPS)
    if not positions and np.isfinite(v[:, 0]).mean() >= 0.5:
        good = np.ones(len(j), bool)
        # a velocity of centimetres per second (an RTK receiver's) has its course to a few
        # degrees at a walking pace: down to 10 σ of it, at least 0.5 m/s (a walk's turns,
        # 1 m/s with RTK, gave no course change at 3 m/s, and a gyro in the wrong unit went
        # on to be called a track in radians)
        sv = np.sqrt(0.5 * (inp.gnss_vcov[j, 0, 0] + inp.gnss_vcov[j, 1, 1]))
        slow = np.clip(10.0 * np.nan_to_num(sv, nan=np.inf), 0.5, MIN_SPEED_MPS)
        min_speed = np.where(np.isfinite(sv), slow, MIN_SPEED_MPS)
    else:
        # chords chained end to end, each ≥ 20 σ of the fixes long (1 s chords of a 2 m
        # receiver at 20 m/s scatter 8° in course: more than a car turns in a second)
        p = inp.gnss_z[j, :2]
        sig = np.sqrt(np.nan_to_num(inp.gnss_cov[j, 0, 0], nan=4.0))
        ends, q = [0], 0
        for r in range(1, len(j)):
            if t[r] - t[q] > CHORD_MAX_S:
                ends.append(-1)  # a break: the next chord starts anew
                q = r
                ends.append(q)
            elif np.hypot(*(p[r] - p[q])) >= max(20.0 * sig[q], 10.0):
                ends.append(r)
                q = r
        e = np.array(ends)
        pairs = [(a, b) for a, b in zip(e[:-1], e[1:]) if a >= 0 and b >= 0]
        if len(pairs) < MIN_INTERVALS + 1:
            return None
        a_, b_ = np.array(pairs).T
        d = p[b_] - p[a_]
        v = d / np.maximum(t[b_] - t[a_], 1e-3)[:, None]
        good = np.r_[a_[1:] == b_[:-1], False]  # chord k and k+1 share an end
        j = (j[a_] + j[b_]) // 2  # a chord's course is its middle's
        t = inp.t_ep[j]
        min_speed = np.full(len(j), MIN_SPEED_MPS)
    spd = np.hypot(v[:, 0], v[:, 1])
    psi = np.arctan2(v[:, 1], v[:, 0])
    ok = good & np.isfinite(spd) & (spd >= min_speed)
    k = np.nonzero(ok[:-1] & ok[1:] & (np.diff(t) <= CHORD_MAX_S))[0]
    if len(k) < MIN_INTERVALS:
        return None
    dpsi = np.angle(np.exp(1j * (psi[k + 1] - psi[k])))
    return j[k], j[k + 1], dpsi, spd[k], spd[k + 1]


def chord_speeds(inp: NavInputs, fix: np.ndarray, half_s: float, min_span_s: float) -> np.ndarray:
    """The fixes' horizontal speed (m/s) at the epochs ``fix`` over central chords of
    ±``half_s``; NaN where the fixes within reach span ``min_span_s`` or less."""
    t, p = inp.t_ep[fix], inp.gnss_z[fix, :2]
    a = np.searchsorted(t, t - half_s)
    b = np.clip(np.searchsorted(t, t + half_s, side="right") - 1, 0, len(t) - 1)
    span = t[b] - t[a]
    out = np.full(len(fix), np.nan)
    ok = span > min_span_s
    out[ok] = np.hypot(*(p[b] - p[a])[ok].T) / span[ok]
    return out


def check_track(inp: NavInputs, topic: str) -> None:
    """The fixes' track against the receiver's own velocity: the course of their positions
    turning against the course of their velocity is a mirror image of the track — latitude
    and longitude swapped in a mapping, or a hemisphere's sign lost (west longitudes or south
    latitudes written without their minus, the E/W column dropped). Fused as they came (a
    simulated drive with lat/lon swapped): 90 of 120 fixes refused, the lever arms 5 m and
    the mounting 12° off, a dozen warnings none naming the cause. One line, exit 2."""
    fixes = np.isfinite(inp.gnss_z[:, 0])
    if not fixes.any() or np.isfinite(inp.gnss_v[fixes, 0]).mean() < 0.5:
        return
    ch = _course_changes(inp, positions=True)
    if ch is None:
        return
    a, b, dpsi, _, _ = ch
    # the receiver's course at the same epochs (its velocity at the nearest fix)
    j = np.nonzero(np.isfinite(inp.gnss_v[:, 0]))[0]
    k = np.clip(np.searchsorted(j, np.r_[a, b]), 0, len(j) - 1)
    v = inp.gnss_v[j[k], :2]
    moving = np.hypot(v[:, 0], v[:, 1]) >= 0.5  # (a course at rest is noise)
    keep = moving[: len(a)] & moving[len(a) :]
    psi = np.arctan2(v[:, 1], v[:, 0])
    dv = np.angle(np.exp(1j * (psi[len(a) :] - psi[: len(a)])))[keep]
    c = _slope(dpsi[keep], dv, np.ones(int(keep.sum())))
    if c is not None and c < SLOPE:
        raise DataError(
            f"{topic}: the fixes' track turns against the receiver's own velocity (its "
            f"course changes {c:+.2f}× the velocity's over {int(keep.sum())} intervals): a "
            "mirror image — latitude and longitude swapped, or a hemisphere's sign lost (west "
            "longitudes / south latitudes without their minus), or the velocity's columns in "
            "another order or frame (NED for ENU): check the mapping's columns"
        )


# a velocity's unit mistakes by the ratio they leave against the fixes' own speed
_VEL_UNITS = ((3.6, "km/h read as m/s"), (1 / 3.6, "m/s declared km/h"),
              (1.944, "knots read as m/s"), (0.514, "m/s declared knots"),
              (100.0, "cm/s read as m/s"), (1000.0, "mm/s read as m/s"))  # fmt: skip


def check_gnss_velocity(inp: NavInputs, topic: str) -> None:
    """The receiver's velocity against the fixes' own track where the vehicle moves ≥ 2 m/s:
    the chords' velocity (central, ±2 s) regressed on the receiver's, k = Σ v·c / Σ v·v
    (the chords' noise averages out; fixes jumping off the fit left out once). A velocity
    3.6× the track (k ≈ 0.28: km/h read as m/s), 1.94× (knots, as NMEA's RMC/VTG give a
    speed), or pointing against it (k ≈ −1: its sign lost) was fused and failed every
    self-check without naming the cause (a simulated drive with its velocity in km/h: 93 of
    130 fixes refused, 260 m off). One line, exit 2."""
    has_v = np.isfinite(inp.gnss_v[:, 0]) & np.isfinite(inp.gnss_z[:, 0])
    fix = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if has_v.sum() < 20 or len(fix) < 20:
        return
    t, p = inp.t_ep[fix], inp.gnss_z[fix, :2]
    a = np.searchsorted(t, t - 2.0)
    b = np.clip(np.searchsorted(t, t + 2.0, side="right") - 1, 0, len(t) - 1)
    span = t[b] - t[a]
    c = (p[b] - p[a]) / np.maximum(span, 1e-3)[:, None]
    v = inp.gnss_v[fix, :2]
    ok = has_v[fix] & (span > 1.5) & (span < 6.0) & (np.hypot(*c.T) >= 2.0)
    if ok.sum() < 20:
        return
    c, v = c[ok], v[ok]
    keep = np.ones(len(c), bool)
    for _ in range(2):
        k = float(np.sum(v[keep] * c[keep]) / max(float(np.sum(v[keep] ** 2)), 1e-9))
        res = np.hypot(*(c - k * v).T)
        keep = res <= 3.0 * 1.4826 * float(np.median(res)) + 1e-6
    n = int(keep.sum())
    se = float(
        np.sqrt(np.sum(res[keep] ** 2) / max(2 * n - 1, 1) / max(np.sum(v[keep] ** 2), 1e-9))
    )
    # the fit must explain the chords (a scale or a sign): a mirror image (one axis
    # negated, lat/lon swapped) is no scale — ``check_track`` names it
    fit = 1.0 - float(np.sum(res[keep] ** 2) / max(float(np.sum(c[keep] ** 2)), 1e-9))
    if n < 20 or abs(k) < 5.0 * se or fit < 0.8:
        return
    if k < 0:
        why = "points against the fixes' track (its sign lost, or its frame's axes negated)"
    elif abs(np.log(k)) > np.log(1.33) and se < 0.1 * k:
        r = 1.0 / k
        unit = min(_VEL_UNITS, key=lambda u: abs(np.log(r / u[0])))
        named = f": {unit[1]}?" if abs(np.log(r / unit[0])) < 0.1 else ""
        why = f"is {r:.2f}× the fixes' own speed{named}"
    else:
        return
    raise DataError(
        f"{topic}: the receiver's velocity {why} (over {n} fixes moving ≥ 2 m/s): check its "
        "unit and frame (a CSV's vel unit / vel_frame), or fuse without it: --topic "
        "gnss_vel=none"
    )


def check_mag_sense(inp: NavInputs, w_vert: np.ndarray, topic: str) -> None:
    """The magnetometer's heading against the gyro's turn: as the vehicle turns by Δψ about
    the vertical, the Earth's field turns by −Δψ in the body (hard and soft iron bend that,
    never reverse it while the Earth's field dominates; where a hard iron dominates the
    angle barely winds and nothing is said). A magnetometer whose axes are mirrored against
    the IMU's — FRD beside a FLU IMU, x and y swapped, one axis's sign lost — turns the other
    way: fused without GNSS it steered a simulated drive 1263 m off with the fused verdict
    passing. Intervals of ~5 s with a turn ≥ 10°, ≥ 90° of turning in all; the slope below
    −0.5: one line, exit 2. ``w_vert`` (M+1,) rad/s about the accelerometer's up."""
    if not inp.has_mag:
        return
    j = np.nonzero(np.isfinite(inp.mag[:, 0]))[0]
    if len(j) < 20:
        return
    up = inp.accel.mean(axis=0)
    up = up / max(float(np.linalg.norm(up)), 1e-9)
    e1, e2 = horizontal_axes(up)
    m = inp.mag[j]
    h = m - (m @ up)[:, None] * up  # the field's horizontal part, body axes
    phi = np.unwrap(np.arctan2(h @ e2, h @ e1))
    cum = np.cumsum(np.nan_to_num(w_vert) * np.r_[0.0, np.diff(inp.t_ep)])
    step = max(1, int(round(5.0 / max(float(np.median(np.diff(inp.t_ep[j]))), 1e-3))))
    if len(j) <= step:
        return
    dg = cum[j[step:]] - cum[j[:-step]]
    dm = -(phi[step:] - phi[:-step])
    big = np.abs(dg) >= np.radians(10.0)
    if big.sum() < 5 or np.abs(dg[big]).sum() < np.radians(90.0):
        return
    slope = float(np.sum(dm[big] * dg[big]) / np.sum(dg[big] ** 2))
    if slope < SLOPE:
        raise DataError(
            f"{topic}: the magnetometer's heading turns against the gyro ({slope:+.2f}× its "
            f"turn over {int(big.sum())} intervals): its axes are not the IMU's (FRD beside a "
            "FLU IMU, x and y swapped, an axis's sign lost) — or, if the magnetometer is "
            "right, the gyro's vertical axis is mirrored; map its axes "
            '([axes] mag = "frd", or a [fields] / [csv] scale of -1 on the wrong axis), or '
            "fuse without it (--topic mag=none)"
        )


def check_gyro_scale(inp: NavInputs, w_vert: np.ndarray, topic: str) -> None:
    """The gyro's turn against the GNSS course change over the same intervals (turns of 20°
    or more: a chord's course on a straight road scatters by degrees): a ground vehicle's
    heading follows its course, so the two agree within tens of percent whatever the gyro's
    bias. A gyro in deg/s read as rad/s turns 57.3× the course; in rad/s declared deg/s,
    1/57.3 (fused, its self-check failed without naming the cause). One line, exit 2.
    ``w_vert`` (M+1,) rad/s about the vertical, per epoch (the interval ending there)."""
    ch = _course_changes(inp)
    if ch is None:
        return
    a, b, dpsi, _, _ = ch
    w = np.nan_to_num(w_vert)
    turn = np.cumsum(w * np.r_[0.0, np.diff(inp.t_ep)])
    big = np.abs(dpsi) >= MIN_YAW_FIX_RAD
    if big.sum() < 2 or np.abs(dpsi[big]).sum() < np.radians(60.0):
        return
    g, d = turn[b][big] - turn[a][big], dpsi[big]
    r = float(abs(np.sum(g * d) / np.sum(d * d)))  # the slope through the origin
    for lo, hi, said, unit in (
        (25.0, 130.0, "57.3×", "deg/s"),
        (1 / 130, 1 / 25, "1/57.3 of", "rad/s"),
    ):
        if lo < r < hi:
            raise DataError(
                f"{topic}: the gyro turns {r:.3g}× the GNSS course over {int(big.sum())} "
                f"turns ({said} it: the unit is {unit}, read as the other); map the gyro's "
                f'unit as \'{unit}\' ([units] gyro = "{unit}", or unit = "{unit}" in its '
                "[csv] / [fields] entry)"
            )


def check_track_scale(inp: NavInputs, w_vert: np.ndarray, accel_v: np.ndarray, topic: str):
    """The fixes' speed against the speed the IMU's turns show: in a turn the lateral specific
    force is speed × yaw rate (Groves 2013, §5.3), so lateral acceleration over the yaw rate
    is the speed, whatever the GNSS says. A track scaled 1/57.3 (latitude/longitude in
    radians read as degrees) gave a car's turns at walking pace: 101 of 120 fixes refused,
    "the IMU is worse than it says". One line, exit 2, when the two differ 5× or more.
    ``w_vert`` (M+1,) rad/s, ``accel_v`` (M, 3) m/s² per epoch interval (levelled)."""
    fix = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(fix) < MIN_INTERVALS:
        return
    t_f = inp.t_ep[fix]
    v = inp.gnss_v[fix, :2]
    if np.isfinite(v[:, 0]).mean() >= 0.5:
        ok = np.isfinite(v[:, 0])
        t_s, spd = t_f[ok], np.hypot(v[ok, 0], v[ok, 1])
    else:  # central chords over ±1.5 s
        spd = chord_speeds(inp, fix, 1.5, 1.0)
        good = np.isfinite(spd)
        t_s, spd = t_f[good], spd[good]
    if len(t_s) < MIN_INTERVALS:
        return
    # per epoch interval: mid time, yaw rate, lateral specific force
    tm = 0.5 * (inp.t_ep[1:] + inp.t_ep[:-1])
    w = 0.5 * (np.nan_to_num(w_vert[1:]) + np.nan_to_num(w_vert[:-1]))
    # the horizontal specific force's size: the forward axis need not be known (a steady
    # turn's is nearly all centripetal; braking in it only raises the IMU's speed a little)
    lat = np.hypot(accel_v[:, 0], accel_v[:, 1])
    j = np.clip(np.searchsorted(t_s, tm), 1, len(t_s) - 1)
    near = np.minimum(np.abs(t_s[j] - tm), np.abs(t_s[j - 1] - tm)) <= 1.0
    g = np.interp(tm, t_s, spd)
    # (a highway curve: 0.03 rad/s at 20 m/s is 0.6 m/s²)
    turn = near & (np.abs(w) > 0.03) & (lat > 0.5) & np.isfinite(lat)
    v_all = np.abs(lat / np.where(turn, w, 1.0))
    turn &= (v_all > 3.0) & (v_all < 80.0)  # a vehicle's speed, by the IMU
    if turn.sum() < 20:
        return
    v_turn, g_t = v_all[turn], g[turn]
    # one ratio throughout (a scale), not the fixes standing still: a frozen receiver, or a
    # robot skidding round on the spot, its vibration passing for centripetal force (the
    # Husky: "28 m/s"), give ratios of 0 or all over the place: no verdict
    if np.mean(g_t > 0.02) < 0.9:
        return
    lr = np.log(np.maximum(g_t, 1e-6) / v_turn)
    if np.median(np.abs(lr - np.median(lr))) > 0.4:
        return
    r = float(np.exp(np.median(lr)))
    if 0.2 < r < 5.0:  # (an uncalibrated gyro's bias in the rate: a factor 2 at worst)
        return
    if inp.has_wheel:
        # the wheels agree with the fixes: two sensors against the IMU's "turn speed", which
        # is then not centripetal force (a skid-steer robot's vibration: the Husky's first
        # 330 s read 8 m/s against its 0.9 m/s fixes and wheels, steadily enough to pass)
        ws = np.abs(0.5 * (inp.speed[1:] + inp.speed[:-1]))[turn]
        ok = np.isfinite(ws) & (ws > 0.05)
        if ok.sum() >= 20 and 0.5 < float(np.median(g_t[ok] / ws[ok])) < 2.0:
            return
    hint = (
        " (1/57.3: latitude/longitude in radians read as degrees? map them in degrees)"
        if 1 / 100 < r < 1 / 35
        else " (the position columns' unit or scale?)"
    )
    raise DataError(
        f"{topic}: the fixes' track moves at {r:.3g}× the speed the IMU's turns show (lateral "
        f"acceleration over yaw rate, {int(turn.sum())} turning epochs: median "
        f"{np.median(v_turn):.1f} m/s against the fixes' {np.median(g_t):.2f} m/s){hint}"
    )


def check_axes(
    inp: NavInputs,
    w_vert: np.ndarray,
    accel_v: np.ndarray | None,
    topic: str,
    forward_known: bool = True,
) -> float | None:
    """Raise a DataError when the IMU's axes are mirrored (see the module doc). When the
    mounting's forward axis was only assumed (no wheel speed, fixes too coarse for the
    forward acceleration: the mounting screen took the IMU's x), the yaw (rad) that turns
    the vehicle frame so the turns' centripetal acceleration points to its left, when it is
    over 20°, else None: an IMU facing backwards or sideways is a rotation about the
    vertical the no-sideslip constraint cannot tell (it holds either way: measured, a
    backward IMU fused without wheels came out 0.7 m RMS with its heading 180° off, one
    turned 90° with its heading 180° off).
    ``w_vert``: (M+1,) gyro rate about the accelerometer's vertical per epoch
    (``screen.vertical_rate``); ``accel_v``: (M, 3) mean specific force per epoch interval in
    the vehicle frame (the screened mounting applied), or None."""
    ch = _course_changes(inp)
    if ch is None:
        return None
    a, b, dpsi, spd_a, spd_b = ch
    dt = np.r_[0.0, np.diff(inp.t_ep)]
    cum = np.cumsum(np.nan_to_num(w_vert) * dt)
    dgyro = cum[b] - cum[a]
    dur = np.maximum(inp.t_ep[b] - inp.t_ep[a], 1e-3)
    # the course change's regression on the gyro's, +1 when they agree (the course's noise is
    # independent of the gyro's: unbiased), with the interval's length for a gyro bias not
    # yet removed (a moving start)
    c = _slope(dpsi, dgyro, dur)
    if c is not None and c < SLOPE:
        raise DataError(
            f"{topic}: the gyro turns against the GNSS course about the accelerometer's up "
            f"(the course turns {c:+.2f}× the gyro over {len(a)} intervals): the IMU's axes are "
            "mirrored — a gyro axis, or the accelerometer's vertical, with the wrong sign "
            "(or all three accelerometer axes negated, as an iPhone app's export): check the "
            "mapping's axes"
            + (
                "; or, if they are right, the GNSS track is a mirror image (latitude and "
                "longitude swapped, a west/south sign lost)"
                if not np.isfinite(inp.gnss_v[:, 0]).any()  # (with velocity: check_track)
                else ""
            )
        )
    if accel_v is None:
        return None

    # sideways: the centripetal acceleration, speed × yaw rate (the gyro's, now that it
    # agrees with the course: the course's noise would attenuate the slope), with a constant
    # for the accelerometer's bias and the road's camber; its slope comes out below 1 (0.4 on
    # a simulated drive: the intervals' mean speed and rate are not the mean of their
    # product) but its sign is what tells
    def mean(axis: int) -> np.ndarray:
        cf = np.cumsum(np.nan_to_num(np.r_[np.nan, accel_v[:, axis]]) * dt)
        return (cf[b] - cf[a]) / dur

    expect = 0.5 * (spd_a + spd_b) * dgyro / dur
    one = np.ones(len(a))
    if not forward_known:
        # the centripetal acceleration's direction in the horizontal plane is the vehicle's
        # left: the yaw that puts it on +y
        ax, ay = _fit(mean(0), expect, one), _fit(mean(1), expect, one)
        if ax is None or ay is None:
            return None
        (sx, ex), (sy, ey) = ax, ay
        # the direction's own standard error (first order: ∂atan2 = (sx·dsy − sy·dsx)/r²):
        # the axis that is in fact forward carries the speed changes, whose scatter widens
        # its slope's error, not the other's (a phone upright in a cradle, its x right:
        # −1.08 ± 0.01 and −0.18 ± 0.40: 100° ± 21°; a flat IMU on 5 Hz fixes without
        # velocity: 0.60 ± 1.7 and 1.04 ± 0.08, −30° ± 70°, no evidence to turn it)
        r2 = sx * sx + sy * sy
        if r2 <= 0:
            return None
        # the slope's magnitude and its standard error (first order, as the direction's): a
        # direction read off a slope within its noise is noise — a straight drive's 0.003
        # m/s² of "centripetal" acceleration gave 37.9 ± 80 and −1.0 ± 2.2, a direction of
        # −92° ± 5° by the first-order error, and turned a forward IMU 92°: 96 m RMS
        se_r = float(np.sqrt((sx * ex) ** 2 + (sy * ey) ** 2) / np.sqrt(r2))
        if np.sqrt(r2) < SIGNIFICANT * se_r:
            return None
        sd = float(np.sqrt((sy * ex) ** 2 + (sx * ey) ** 2) / r2)
        d = float(np.arctan2(sy, sx) - np.pi / 2)
        d = float(np.angle(np.exp(1j * d)))
        if abs(d) < SIGNIFICANT * sd:
            d = 0.0  # seen, and no evidence of a turn from the axes assumed
        # forward, with that yaw: the speed's change against the forward specific force; a
        # rotation turns both, so forward reversed where sideways is not is a mirrored axis
        c_lon = _forward_slope(inp, dt, accel_v, d)
        if c_lon is not None and c_lon < SLOPE_CENTRIPETAL:
            raise DataError(
                f"{topic}: the accelerometer's forward reading is reversed against the GNSS "
                f"speed's change ({c_lon:+.2f}×) while its sideways one is not: a horizontal "
                "accelerometer axis is mirrored: check the mapping's axes"
            )
        return d if abs(d) > MIN_YAW_FIX_RAD else None
    c_lat = _slope(mean(1), expect, one)
    if c_lat is None or c_lat >= SLOPE_CENTRIPETAL:
        return None
    raise DataError(
        f"{topic}: in turns the accelerometer's sideways reading points out of the turn "
        f"({c_lat:+.2f}× speed × yaw rate over {len(a)} intervals) while its forward axis is "
        "known (the forward acceleration): a horizontal accelerometer axis is mirrored: "
        "check the mapping's axes"
    )


def _slope(y: np.ndarray, x: np.ndarray, z: np.ndarray) -> float | None:
    """The least-squares coefficient of ``x`` in y ≈ s·x + c·z, or None when it is not
    significant (within SIGNIFICANT standard errors of 0, or too few intervals)."""
    f = _fit(y, x, z)
    if f is None:
        return None
    s, se = f
    return s if abs(s) > SIGNIFICANT * se else None


def _fit(y: np.ndarray, x: np.ndarray, z: np.ndarray) -> tuple[float, float] | None:
    """(coefficient of ``x``, its standard error) in y ≈ s·x + c·z, or None."""
    if len(y) < MIN_INTERVALS:
        return None
    X = np.c_[x, z]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    try:
        cov = np.linalg.inv(X.T @ X) * float(r @ r) / max(len(y) - 2, 1)
    except np.linalg.LinAlgError:
        return None
    return float(coef[0]), float(np.sqrt(max(cov[0, 0], 0.0)))


def _forward_slope(inp: NavInputs, dt: np.ndarray, accel_v: np.ndarray, yaw: float):
    """The significant slope of the mean forward specific force (the vehicle frame turned by
    ``yaw``) on the GNSS speed's change between consecutive chords of ≥ 5 s (at a 2 m
    receiver's noise a 5 s chord's speed is good to 0.6 m/s; a car speeds up and brakes by
    metres per second over such spans), with a constant for the bias and the grade; None
    without enough of them."""
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < MIN_INTERVALS + 2:
        return None
    t = inp.t_ep[j]
    ends, q = [0], 0
    for r in range(1, len(j)):
        if t[r] - t[q] >= FORWARD_CHORD_S:
            ends.append(r)
            q = r
    e = np.array(ends)
    if len(e) < MIN_INTERVALS + 2:
        return None
    p = inp.gnss_z[j[e], :2]
    dur = np.diff(t[e])
    spd = np.hypot(*np.diff(p, axis=0).T) / dur
    mid = (j[e[:-1]] + j[e[1:]]) // 2  # epoch of each chord's middle
    ok = dur <= 2 * FORWARD_CHORD_S  # chords across a gap in the fixes are not a speed
    k = np.nonzero(ok[:-1] & ok[1:])[0]
    if len(k) < MIN_INTERVALS:
        return None
    a, b = mid[k], mid[k + 1]
    span = np.maximum(inp.t_ep[b] - inp.t_ep[a], 1e-3)
    f = np.cos(yaw) * accel_v[:, 0] + np.sin(yaw) * accel_v[:, 1]
    cf = np.cumsum(np.nan_to_num(np.r_[np.nan, f]) * dt)
    lon = (cf[b] - cf[a]) / span
    return _slope(lon, (spd[k + 1] - spd[k]) / span, np.ones(len(k)))
