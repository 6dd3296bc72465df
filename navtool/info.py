"""Per-stream summary of a recording and unit/axis sanity checks (``navtool info``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navtool.model import Recording

G = 9.80665


@dataclass
class StreamInfo:
    stream: str
    topic: str
    msgtype: str
    count: int
    rate_hz: float
    start_s: float
    end_s: float
    gaps: list[tuple[float, float]]


def _static_mask(gyro: np.ndarray, accel: np.ndarray, win: int = 50) -> np.ndarray:
    """Samples in windows whose accelerometer norm barely varies (the device at rest)."""
    n = np.linalg.norm(accel, axis=1)
    if len(n) < win * 2:
        return np.ones(len(n), bool)
    k = len(n) // win
    s = n[: k * win].reshape(k, win).std(axis=1)
    thr = max(np.percentile(s, 20) * 2, 1e-9)
    m = np.repeat(s <= thr, win)
    return np.r_[m, np.zeros(len(n) - len(m), bool)]


def _dead_axes(x: np.ndarray) -> list[str]:
    """The axes of a 3-axis sensor that read exactly 0 in every sample while another varies."""
    x = np.asarray(x, float)
    if len(x) < 100:
        return []
    zero = np.all(x == 0.0, axis=0)
    varies = np.ptp(x, axis=0) > 0
    return [a for a, z in zip("xyz", zero) if z] if zero.any() and varies.any() else []


def sanity_warnings(rec: Recording) -> list[str]:
    """Heuristics that catch the common unit and axis mistakes of a mapping."""
    w: list[str] = []
    if rec.imu is not None and len(rec.imu) > 10:
        a, g = np.asarray(rec.imu.accel_b_mps2), np.asarray(rec.imu.gyro_b_rps)
        rest = _static_mask(g, a)
        a_rest = a[rest] if rest.any() else a
        norm = float(np.median(np.linalg.norm(a_rest, axis=1)))
        topic = rec.imu.topic or "imu"
        dead_a, dead_g = _dead_axes(a), _dead_axes(g)
        for what, dead in (("accelerometer", dead_a), ("gyro", dead_g)):
            if dead:
                w.append(
                    f"{topic}: {what} axis {', '.join(dead)} reads exactly 0 in every sample "
                    "while the others vary: a dead axis, or a field the driver or the mapping "
                    "does not fill (map the right column/field); "
                    + (
                        "the motion along it is missing from the solution"
                        if what == "accelerometer"
                        else "the rotation about it is missing from the attitude (a "
                        "simulator's planar robot may report it so)"
                    )
                )
        if dead_a and not 8.0 < norm < 11.5:
            pass  # (gravity is on the dead axis: said above, not as a unit)
        elif 0.7 < norm < 1.3:
            w.append(
                f"{topic}: accelerometer magnitude at rest is {norm:.3f} m/s² ≈ 1: data look "
                "like g; map the unit as 'g' (or [units] accel = \"g\")"
            )
        elif 500 < norm < 1500:
            w.append(
                f"{topic}: accelerometer magnitude at rest is {norm:.0f} ≈ 1000: data look "
                "like mg; map the unit as 'mg'"
            )
        elif (
            norm < 0.3
            and 8.0 < float(np.median(np.linalg.norm(g[rest] if rest.any() else g, axis=1))) < 11.5
        ):
            # the gyro reads gravity at rest: the two sensors' columns or topics swapped
            w.append(
                f"{topic}: accelerometer magnitude at rest is {norm:.2f} m/s² while the gyro "
                "reads ≈ 9.8 there: the accelerometer and gyro are swapped (columns, fields or "
                "topics): map accel and gyro the other way round"
            )
        elif norm < 0.3 and float(np.percentile(np.linalg.norm(a, axis=1), 99)) < 8.0:
            # (a g-unit accelerometer's rest would read ≈ 1: that is the case above)
            w.append(
                f"{topic}: accelerometer magnitude at rest is {norm:.2f} m/s², no gravity in "
                "it: a linear acceleration with gravity removed (phone apps' 'Linear "
                "Acceleration', 'Acceleration without g', Android's TYPE_LINEAR_ACCELERATION); "
                "log or map the raw accelerometer (with gravity)"
            )
        elif not 8.0 < norm < 11.5:
            w.append(
                f"{topic}: accelerometer magnitude at rest is {norm:.2f} m/s², not ≈ 9.81: "
                "check the unit and scale (raw counts? declare them: [units] accel = "
                '"counts:LSB_PER_G", e.g. counts:2048)'
            )
        else:
            mz = float(np.median(a_rest[:, 2]))
            if mz < -0.7 * norm:
                w.append(
                    f"{topic}: gravity reads on -z ({mz:.2f} m/s²) at rest: FRD/NED-like "
                    'axes; navtool expects FLU (REP-103): map them with [axes] imu = "frd" '
                    '(a bag), axes = "frd" under [csv.imu] / [can.imu]'
                )
        p99 = float(np.percentile(np.abs(g), 99))
        if p99 > 10.0:
            w.append(
                f"{topic}: gyro values reach {p99:.1f} (99th percentile) ≫ 10 rad/s: data "
                "look like deg/s; map the unit as 'deg/s'"
            )
    if rec.mag is not None and len(rec.mag):
        n = float(np.median(np.linalg.norm(np.asarray(rec.mag.field_b_T), axis=1)))
        topic = rec.mag.topic or "mag"
        if 10 < n < 100:
            w.append(
                f"{topic}: magnetic field magnitude {n:.1f} ≈ 20–70: data look like µT, not "
                "tesla; map the unit as 'uT'"
            )
        elif 0.1 < n < 1.0:
            w.append(
                f"{topic}: magnetic field magnitude {n:.2f}: data look like gauss; map the "
                "unit as 'gauss'"
            )
        elif n == 0.0:
            w.append(
                f"{topic}: the magnetometer reads 0 in every sample: no compass connected, or "
                "disabled; the fusion leaves it out"
            )
        elif not 1e-5 < n < 1.2e-4:
            w.append(
                f"{topic}: magnetic field magnitude {n:.3g} T is far from the Earth's "
                "25–65 µT: check the unit"
            )
    if rec.gnss is not None and len(rec.gnss):
        ok = np.isfinite(rec.gnss.lat_deg) & np.isfinite(rec.gnss.lon_deg)
        lat, lon = np.asarray(rec.gnss.lat_deg)[ok], np.asarray(rec.gnss.lon_deg)[ok]
        real = np.abs(lat) + np.abs(lon) > 1e-6  # ("null island": a receiver's no-fix 0, 0)
        lat, lon = lat[real], lon[real]
        # (not a simulator's world about 0°N 0°E — Gazebo's default spherical coordinates:
        # fixes within a few km of it; in radians every place within 2.9° of it is sea)
        sim = len(lat) and np.median(np.abs(lat)) < 0.05 and np.median(np.abs(lon)) < 0.05
        if len(lat) and not sim and np.all(np.abs(lat) < np.pi / 2) and np.all(np.abs(lon) < np.pi):
            # within ±1.57° / ±3.14° of 0°N 0°E is the open sea of the Gulf of Guinea: no
            # road, no field, no lab — but every place on Earth in radians is there
            la, lo = float(np.median(lat)), float(np.median(lon))
            w.append(
                f"{rec.gnss.topic or 'gnss'}: latitude/longitude in radians read as degrees? "
                f"the fixes lie at {la:.4f}°, {lo:.4f}°, in the open sea south of Ghana; in "
                f"radians they are {np.degrees(la):.4f}°, {np.degrees(lo):.4f}°: map the unit "
                "as 'rad' (a CSV "
                'column: lat = { column = ..., unit = "rad" }; a bag: [units] latlon = "rad")'
            )
        h = np.asarray(rec.gnss.alt_m, float)
        h = h[np.isfinite(h)]
        if len(h) and float(np.median(np.abs(h))) > 50_000.0:
            # nothing that records a drive or a flight is 50 km up: u-blox's hMSL/height
            # (mm) or a CSV's cm read as metres (fused, the heights were refused as "worse
            # than the receiver says" and the output's height followed them)
            hm = float(np.median(h))
            w.append(
                f"{rec.gnss.topic or 'gnss'}: GNSS heights of {hm:.0f} m (median) — "
                f"{hm / 1000:.1f} m in mm, {hm / 100:.1f} m in cm: the altitude's unit is not "
                'metres: map it (a CSV column: alt = { column = ..., unit = "mm" })'
            )
    if rec.wheel is not None and len(rec.wheel):
        st = rec.wheel.steering_rad
        if st is not None and len(st) and float(np.max(np.abs(st))) > 1.6:
            w.append(
                f"{rec.wheel.topic or 'wheel'}: steering angle values reach "
                f"{float(np.max(np.abs(st))):.1f} > π/2 rad: data look like degrees (or a "
                "steering-wheel angle); map the unit as 'deg' or set [vehicle] steering_ratio"
            )
        vmax = float(np.max(np.abs(rec.wheel.speed_mps)))
        if vmax > 70:
            w.append(
                f"{rec.wheel.topic or 'wheel'}: speed reaches {vmax:.0f} m/s: data look "
                "like km/h; map the unit as 'km/h'"
            )
    return w


def stream_infos(rec: Recording) -> list[StreamInfo]:
    t0 = rec.t0_ns
    types = rec.provenance.get("types", {})
    cleanup = {c["topic"]: c for c in rec.provenance.get("cleanup", [])}
    out = []
    for name, s in rec.streams().items():
        gaps = []
        for c in cleanup.values():
            if c["topic"].split("+")[0] == s.topic or c["topic"] == s.topic:
                gaps = [tuple(g) for g in c["gaps"]]
        out.append(
            StreamInfo(
                name,
                s.topic,
                "+".join(dict.fromkeys(types.get(name, []))),  # (split files: one type)
                len(s),
                s.rate_hz,
                float(s.t_ns[0] - t0) * 1e-9,
                float(s.t_ns[-1] - t0) * 1e-9,
                gaps,
            )
        )
    for name, r in rec.references.items():
        out.append(
            StreamInfo(
                "reference",
                name,
                "nav_msgs/msg/Odometry",
                len(r),
                r.rate_hz,
                float(r.t_ns[0] - t0) * 1e-9,
                float(r.t_ns[-1] - t0) * 1e-9,
                [],
            )
        )
    return out


def report_lines(rec) -> list[str]:
    """What ``navtool info`` prints: a line per stream (topic, type, count, rate, span,
    gaps over 3 periods), the origin, the receiver velocity and the clean-up."""
    import numpy as np

    out = [
        f"{'stream':<10} {'topic':<34} {'type':<38} {'count':>7} {'rate Hz':>8} "
        f"{'span s':>15} gaps>3T"
    ]
    for s in stream_infos(rec):
        gaps = ", ".join(f"{a:.1f}+{d:.2f}s" for a, d in s.gaps[:4])
        more = f" (+{len(s.gaps) - 4})" if len(s.gaps) > 4 else ""
        out.append(
            f"{s.stream:<10} {s.topic[:34]:<34} {s.msgtype[:38]:<38} {s.count:>7} "
            f"{s.rate_hz:>8.2f} {s.start_s:>7.2f}-{s.end_s:<7.2f} {gaps or '-'}{more}"
        )
    if rec.origin:
        o = rec.origin
        out.append(f"origin: {o.lat_deg:.7f} N, {o.lon_deg:.7f} E, {o.alt_m:.2f} m")
    g = rec.gnss
    if g is not None and g.vel_n_mps is not None:
        n_v = int(np.all(np.isfinite(g.vel_n_mps), axis=1).sum())
        out.append(f"gnss velocity (receiver, ENU): on {n_v} of {len(g)} fixes")
    said = (rec.metadata or {}).get("navtool.vehicle") or {}
    if said.get("kind"):
        out.append(f"vehicle: {said['kind']} ({said.get('source', 'the log')})")
    else:
        from navtool.nav.kind import aerial_evidence

        why = aerial_evidence(rec)
        if why:  # (what fuse will take it for with [vehicle] kind = "auto")
            out.append(f"vehicle: drone ({why})")
    for c in rec.provenance.get("cleanup", []):
        keys = ("out_of_order", "duplicates_exact", "duplicate_stamps", "dropped_invalid")
        if any(c[k] for k in keys):
            out.append(
                "clean-up " + c["topic"] + ": " + ", ".join(f"{k} {c[k]}" for k in keys if c[k])
            )
    return out
