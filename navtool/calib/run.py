"""High-level calibration runs on a Recording: one function per ``navtool calibrate`` command,
each returning (section name, section dict, warnings)."""

from __future__ import annotations

import numpy as np

from navtool.calib import accel as acc_fit
from navtool.calib import gyro as gyro_fit
from navtool.calib.mag import check_improves, fit_mag
from navtool.calib.noise import noise_model
from navtool.calib.plausible import check_matrix
from navtool.calib.static import find_static, require_static, saturated_mask
from navtool.errors import CalibrationError, TopicError
from navtool.model import Recording, seconds
from navtool.nav.standstill import not_a_wheel_speed, samples_still


class NoRest(CalibrationError):
    """No static stretch in the log (a gyro's bias is then the fusion's, from a drive)."""


def _imu(rec: Recording):
    if rec.imu is None:
        raise TopicError("no IMU stream in the log; name it with --topic imu=TOPIC")
    t = seconds(rec.imu.t_ns, rec.imu.t_ns[0])
    return t, np.array(rec.imu.accel_b_mps2), np.array(rec.imu.gyro_b_rps)


def _wheels_still(rec: Recording, t: np.ndarray, segments, min_len_s: float):
    """The parts of the IMU's quiet segments where the wheels also stand still (a smooth
    cruise is as quiet as a standstill to the IMU alone); the segments unchanged without
    wheel odometry."""
    if rec.wheel is None or len(rec.wheel) < 2:
        return list(segments)
    tw = (rec.wheel.t_ns - rec.imu.t_ns[0]) * 1e-9
    j = np.clip(np.searchsorted(tw, t), 0, len(tw) - 1)
    still = np.abs(np.asarray(rec.wheel.speed_mps))[j] < 0.01
    if still.mean() < 0.2 and samples_still(t, rec.imu.accel_b_mps2, rec.imu.gyro_b_rps):
        # every rest would be refused as a cruise
        raise not_a_wheel_speed(rec.wheel.topic, rec.wheel.speed_mps)
    min_len = int(min_len_s * (len(t) - 1) / max(t[-1] - t[0], 1e-9))
    out = []
    for s0, e0 in segments:
        edges = np.diff(np.r_[0, still[s0:e0].astype(int), 0])
        for a0, b0 in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
            if b0 - a0 >= min_len:
                out.append((s0 + int(a0), s0 + int(b0)))
    return out


def _windows(t, segs):
    return [[round(float(t[a]), 3), round(float(t[b - 1]), 3)] for a, b in segs]


def calibrate_accel(rec: Recording, gravity: float, noise_sigma: float = 0.04):
    t, a, g = _imu(rec)
    st = find_static(t, a, g)
    require_static(st, "accelerometer calibration", 1)
    means = np.array([a[s:e].mean(axis=0) for s, e in st.segments])
    counts = np.array([e - s for s, e in st.segments], float)
    sec = acc_fit.fit_accel(means, counts, gravity, noise_sigma)
    check_matrix(
        "accelerometer calibration",
        sec["matrix"],
        "the holds are not static, or the data are raw counts: declare them ([units] accel = "
        '"counts:LSB_PER_G", e.g. counts:2048)',
    )
    sec["static_detector"] = st.describe()
    sec["saturated_excluded"] = st.saturated
    sec["windows_s"] = _windows(t, st.segments)
    sec["poses"] = _poses(t, a, st.segments)
    warns = [f"accel: {st.saturated} saturated samples excluded"] if st.saturated else []
    return "accel", sec, warns


def _poses(t: np.ndarray, a: np.ndarray, segs) -> list[dict]:
    """Each hold found: start, length, which axis is up (gravity's direction in the sensor
    frame, the axis nearest to it) and the accelerometer noise during it."""
    out = []
    for s, e in segs:
        m = a[s:e].mean(axis=0)
        k = int(np.argmax(np.abs(m)))
        u = m / np.linalg.norm(m)
        out.append(
            {
                "start_s": float(t[s] - t[0]),
                "length_s": float(t[e - 1] - t[s]),
                "up": ("+" if m[k] > 0 else "-") + "xyz"[k],
                "gravity_dir": [round(float(v), 4) for v in u],
                "accel_std_mps2": float(np.linalg.norm(a[s:e].std(axis=0))),
            }
        )
    return out


def calibrate_gyro(rec: Recording, turn_angle_deg: float | None, accel_section: dict | None):
    t, a, g = _imu(rec)
    st = find_static(t, a, g)
    st.segments = _wheels_still(rec, t, st.segments, 1.0)
    try:
        require_static(st, "gyro calibration", 1)
    except CalibrationError as exc:
        raise NoRest(str(exc)) from None
    bias, sd = gyro_fit.bias_from_static(g, st.segments)
    # a tumble needs poses that turn gravity through large angles about different axes; the
    # standstills of a drive all see gravity the same way and would fit noise
    ups = np.array([a[s0:e0].mean(axis=0) for s0, e0 in st.segments])
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    spread = float(np.degrees(np.arccos(np.clip(np.min(ups @ ups.T), -1, 1))))
    sec = {
        "bias_rps": bias.tolist(),
        "sigma_bias_rps": sd.tolist(),
        "matrix": np.eye(3).tolist(),
        "static_detector": st.describe(),
        "windows_s": _windows(t, st.segments),
    }
    warns = []
    if turn_angle_deg:
        r = gyro_fit.turns(t, g, bias, st.segments, np.radians(turn_angle_deg))
        check_matrix(
            f"gyro --turn-angle {turn_angle_deg:g}",
            r["matrix"],
            "check the angle of the turns and the gyro's units (raw counts: [units] gyro = "
            '"counts:LSB_PER_DPS", e.g. counts:16.4)',
        )
        sec.update(r)
        sec["method"] = f"bias from static; scale from turns of {turn_angle_deg:g}° (AN recipe)"
    elif len(st.segments) >= 4 and spread >= 60.0:
        if accel_section is not None:
            from navtool.calib.calfile import Calibration

            ac = Calibration({"accel": accel_section})
            a_cal, _, _ = ac.apply_imu(a, g, None)
        else:
            a_cal = a
            warns.append(
                "gyro tumble: no accelerometer calibration given (--calib); using raw "
                "gravity directions"
            )
        tum = gyro_fit.tumble(t, g, a_cal, bias, st.segments)
        if tum["residual_rms_deg"] >= tum["residual_identity_deg"]:
            raise CalibrationError(
                f"gyro tumble: the fitted matrix explains the pose rotations no better than "
                f"none ({tum['residual_rms_deg']:.1f}° vs {tum['residual_identity_deg']:.1f}°): "
                "the moves between the poses are missing from the log or too fast for its "
                "rate; give --turn-angle for turns of a known angle"
            )
        check_matrix(
            "gyro tumble",
            tum["matrix"],
            "the moves between the poses are not all in the log (a recording cut to its "
            "holds), or the units are wrong; give --turn-angle for turns of a known angle",
        )
        sec.update(tum)
        sec["method"] = "bias from static; full matrix from the tumble's pose rotations"
        if tum["residual_rms_deg"] > 3.0:
            # a tumble's poses agree with the integrated turns to a few tenths of a degree
            # (the simulated one: 0.3°): degrees more is a fit of something else
            warns.append(
                f"gyro tumble: the fitted matrix leaves {tum['residual_rms_deg']:.1f}° RMS "
                "between the integrated rotations and the poses' gravity (a good tumble: "
                "< 1°): moves missing from the log, too fast for its rate, or motion during "
                "the holds; the matrix is uncertain — check sigma_matrix, or use --turn-angle"
            )
    else:
        sec["method"] = "bias only (no turns or tumble poses in the log)"
        warns.append(
            "gyro: only the bias could be estimated: give --turn-angle for turns of "
            "a known angle, or record a tumble with ≥ 4 static poses "
            f"(the static poses here differ by {spread:.0f}° in gravity direction, need ≥ 60°)"
        )
    return "gyro", sec, warns


def calibrate_mag(rec: Recording):
    if rec.mag is None:
        # a driver's field as a plain vector (an Xsens MTi-G's /magnetic_vector,
        # geometry_msgs/Vector3Stamped in gauss): named, with the mapping that reads it
        seen = rec.provenance.get("seen", {})
        vec = [t for t, ty in seen.items() if "mag" in t.lower() and ty.endswith("Vector3Stamped")]
        hint = (
            f"; {vec[0]} ({seen[vec[0]]}) may be it: a mapping with [topics] mag = "
            f'"{vec[0]}", [fields.mag] field = "vector" and [units] mag = its unit '
            '("gauss", "uT")'
            if vec
            else ""
        )
        raise TopicError(
            "no magnetometer stream in the log (sensor_msgs/MagneticField); name "
            f"it with --topic mag=TOPIC{hint}"
        )
    raw = np.array(rec.mag.field_b_T)
    sat = saturated_mask(raw)
    gyro = np.array(rec.imu.gyro_b_rps) if rec.imu is not None else None
    sec = check_improves(raw[~sat], fit_mag, gyro)
    sec["saturated_excluded"] = int(sat.sum())
    warns = []
    if sec["mode"] == "2d":
        warns.append(
            "mag: planar motion detected: 2-D fit (x/y offset and 2×2 soft iron); the "
            "z offset is not observable and is not returned"
        )
    if sec.get("fit") == "rejected":
        warns.append("mag: " + sec["note"])
    if sec["outliers"]:
        warns.append(f"mag: {sec['outliers']} disturbed samples rejected as outliers")
    after, centred = sec.get("norm_spread_after_pct"), sec.get("norm_spread_centred_pct")
    if sec.get("fit") != "rejected" and after is not None and centred is not None:
        if after >= centred:
            raise CalibrationError(
                f"magnetometer {sec['mode']} fit leaves {after:.1f} % norm spread where "
                f"removing the mean alone leaves {centred:.1f} %: the ellipse model does not "
                "hold (a disturbed field, iron or currents that change during the session); "
                "record again away from iron, with the engine's loads steady"
            )
        if after > 5.0:
            raw_pct = sec["norm_spread_raw_pct"]
            warns.append(
                f"mag: the fit leaves {after:.1f} % norm spread (raw {raw_pct:.1f} %, "
                f"centred {centred:.1f} %): the field is disturbed beyond hard/soft iron; a "
                f"heading from it is good to ~{np.degrees(after / 100):.0f}° at best — fuse "
                "with it only where GNSS is missing"
            )
        if sec.get("condition", 0) > 1e3:
            warns.append(
                f"mag: the fit is ill-conditioned (condition {sec['condition']:.3g}): the "
                "session does not cover enough directions; drive full circles / turn the "
                "sensor through all orientations"
            )
    return "mag", sec, warns


def calibrate_noise(rec: Recording):
    t, a, g = _imu(rec)
    st = find_static(t, a, g, min_len_s=5.0)
    if not st.segments:
        raise CalibrationError(
            f"noise: no static stretch of ≥ 5 s found; record the IMU at rest ({st.describe()})"
        )
    segs = _wheels_still(rec, t, st.segments, 5.0)
    if rec.wheel is not None and len(rec.wheel) > 1:
        if not segs:
            raise CalibrationError(
                "noise: no stretch of ≥ 5 s where the IMU is quiet and the wheels stand "
                "still; record the vehicle parked with the engine running"
            )
    # every rest of the log, pooled (Allan's clusters from each uninterrupted stretch): a
    # static log split by a bump or two into several rests was judged on its longest alone
    s, e = max(segs, key=lambda x: x[1] - x[0])
    sec, warns = noise_model(
        [t[s0:e0] for s0, e0 in segs], [a[s0:e0] for s0, e0 in segs], [g[s0:e0] for s0, e0 in segs]
    )
    white = [*sec["gyro_arw_rps_rthz"], *sec["accel_vrw_mps2_rthz"]]
    if len(segs) > 1 and not np.all(np.isfinite(white)):
        # rests that do not pool (a hand-held device's brief holds, each with its own small
        # motion): the longest alone, said so
        sec, warns = noise_model(t[s:e], a[s:e], g[s:e])
        warns.append(
            f"noise: the {len(segs)} rests do not pool into one Allan curve with a white-noise "
            "slope (motion within them?): the longest alone is used"
        )
        pooled = False
    else:
        pooled = True
    sec["window_s"] = _windows(t, [(s, e)])[0]
    sec["windows_s"] = _windows(t, segs if pooled else [(s, e)])
    stretches = []
    for s0, e0 in st.segments:
        w = _windows(t, [(s0, e0)])[0]
        if (s0, e0) not in segs:
            why = "not used: the wheels turn"
        elif pooled or (s0, e0) == (s, e):
            why = "used"
        else:
            why = "not used: does not pool with the others (motion within it?)"
        stretches.append({"window_s": w, "length_s": float(w[1] - w[0]), "use": why})
    sec["stretches"] = stretches
    total = float(t[-1] - t[0])
    used_segs = segs if pooled else [(s, e)]
    used = float(sum(t[e0 - 1] - t[s0] for s0, e0 in used_segs))
    if used < 0.8 * total:
        warns.append(
            f"noise: used {used:.0f} of {total:.0f} s ({len(used_segs)} rest(s) of ≥ 5 s); the "
            f"rest was moving, shorter than 5 s, or with the wheels turning (see 'stretches' in "
            f"the JSON; the static detector: {st.describe()})"
        )
    return "noise", sec, warns
