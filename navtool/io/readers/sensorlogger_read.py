"""Sensor Logger exports (the iOS/Android phone app, www.tszheichoi.com/sensorlogger): a
directory or ``.zip`` of one CSV per sensor, each with ``time`` (UTC epoch ns) and
``seconds_elapsed`` columns. Read: ``Gyroscope.csv`` (rad/s), the specific force from
``TotalAcceleration.csv`` (Android, with gravity) or ``Accelerometer.csv`` + ``Gravity.csv``
(the OS's user acceleration and gravity; their sum is the accelerometer's reading), both
m/s²; ``Magnetometer.csv`` (µT); ``Location.csv`` (WGS-84 latitude/longitude, ellipsoidal
``altitude``, ``horizontalAccuracy`` as a 68 % radius, ``verticalAccuracy``, ``speed`` and
``bearing``; negative = invalid). Units and axes as the app's own reference documents them
(awesome-sensor-logger: UNITS.md, COORDINATES.md, CROSSPLATFORM.md).

The sign: iOS reports acceleration and gravity with the opposite sign on all three axes
unless "Standardise Units & Frames" was on, and the export does not say whether it was.
Negating three axes is a reflection, not a rotation: no mounting estimate absorbs it, and
taken as it comes the accelerometer says "down" where gravity says up. Decided by physics
where it can be: the magnetic field dips below the horizon by the World Magnetic Model's
inclination (61° in Turin, −64° in Sydney); the accelerometer's up against the magnetometer
gives the dip's sign, which the wrong sign reverses. Without a magnetometer (or near the
magnetic equator) the platform in ``metadata.csv`` decides (iOS: negated, the app's default).
"""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import RawLog, RawStream, gnss_columns

NEEDED = ("Gyroscope.csv",)
ACCEL = ("TotalAcceleration.csv", "Accelerometer.csv")
HEADER = "time,seconds_elapsed"
MIN_DIP_DEG = 20.0  # the dip decides the sign only where it is clear of the horizon
RADIUS68_TO_SIGMA = 1.0 / 1.515  # a 2-D normal's 68 % radius is 1.515 σ per axis


def _members(path: Path) -> dict[str, str]:
    """File name (as the app writes it, case kept) → its path in the directory or zip."""
    if path.is_dir():
        return {f.name: str(f) for f in path.iterdir() if f.suffix.lower() == ".csv"}
    with zipfile.ZipFile(path) as z:
        return {Path(n).name: n for n in z.namelist() if n.lower().endswith(".csv")}


def _text(path: Path, member: str) -> str:
    if path.is_dir():
        return Path(member).read_text(encoding="utf-8", errors="replace")
    with zipfile.ZipFile(path) as z:
        return z.read(member).decode("utf-8", errors="replace")


def is_export(path: Path) -> bool:
    """A Sensor Logger export: a directory or zip with Gyroscope.csv and an acceleration
    CSV whose header starts with ``time,seconds_elapsed``."""
    try:
        if not (path.is_dir() or (path.is_file() and zipfile.is_zipfile(path))):
            return False
        m = _members(path)
    except (OSError, zipfile.BadZipFile):
        return False
    if not all(n in m for n in NEEDED) or not any(n in m for n in ACCEL):
        return False
    head = _text(path, m["Gyroscope.csv"])[:200].lstrip("\ufeff")
    return head.startswith(HEADER)


def _table(path: Path, member: str, name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time ns, {column: float values}) of one sensor CSV; empty or non-numeric cells NaN.
    numpy's parser first (an hour at 100 Hz: 0.3 s, the csv module's 3.5 s); a file with
    empty or text cells row by row."""
    text = _text(path, member).lstrip("\ufeff")
    head, _, body = text.partition("\n")
    cols = [c.strip() for c in head.split(",")]
    if cols and cols[0] == "time" and body.strip():
        try:
            t = np.loadtxt(io.StringIO(body), delimiter=",", usecols=0, dtype=np.int64, ndmin=1)
            vals = np.loadtxt(io.StringIO(body), delimiter=",", dtype=float, ndmin=2)
        except ValueError:
            pass
        else:
            if vals.shape[1] == len(cols) and len(t) == len(vals):
                o = np.argsort(t, kind="stable")
                t, vals = t[o], vals[o]
                keep = t > 0
                return t[keep], {c: vals[keep, k] for k, c in enumerate(cols) if k > 0}
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not rows[0] or rows[0][0].strip() != "time":
        raise InputError(f"{path}/{name}: not a Sensor Logger CSV (no 'time' column first)")
    cols = [c.strip() for c in rows[0]]
    body = [r for r in rows[1:] if len(r) == len(cols) and r[0].strip()]
    t = np.empty(len(body), np.int64)
    vals = np.full((len(body), len(cols)), np.nan)
    bad = 0
    for i, r in enumerate(body):
        try:
            t[i] = int(float(r[0])) if "." in r[0] or "e" in r[0].lower() else int(r[0])
        except ValueError:
            t[i] = -1
            bad += 1
        for k in range(1, len(cols)):
            try:
                vals[i, k] = float(r[k])
            except ValueError:
                pass
    keep = t > 0
    if bad > 0.5 * max(len(body), 1):
        raise InputError(f"{path}/{name}: its 'time' column is not UNIX epoch nanoseconds")
    o = np.argsort(t[keep], kind="stable")
    t, vals = t[keep][o], vals[keep][o]
    return t, {c: vals[:, k] for k, c in enumerate(cols) if k > 0}


def _xyz(cols: dict[str, np.ndarray], where: str) -> np.ndarray:
    if not all(a in cols for a in "xyz"):
        raise InputError(f"{where}: no x, y, z columns")
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=1)


def _on(t: np.ndarray, ts: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (sampled at ``ts``) interpolated to ``t``."""
    return np.stack([np.interp(t, ts, x[:, k]) for k in range(x.shape[1])], axis=1)


def _platform(path: Path, m: dict[str, str]) -> str:
    name = next((n for n in m if n.lower() == "metadata.csv"), None)
    if name is None:
        return ""
    rows = list(csv.reader(io.StringIO(_text(path, m[name]).lstrip("\ufeff"))))
    if len(rows) < 2:
        return ""
    head = [c.strip().lower() for c in rows[0]]
    return rows[1][head.index("platform")].strip().lower() if "platform" in head else ""


def read_sensorlogger(path: Path) -> RawLog:
    """The IMU, magnetometer and GNSS of one Sensor Logger export as raw streams."""
    m = _members(path)
    src = str(path)
    notes: list[str] = [f"{path.name}: Sensor Logger export"]
    tg, gc = _table(path, m["Gyroscope.csv"], "Gyroscope.csv")
    gyr = _xyz(gc, f"{path}/Gyroscope.csv")
    if "TotalAcceleration.csv" in m:
        ta, ac = _table(path, m["TotalAcceleration.csv"], "TotalAcceleration.csv")
        acc = _xyz(ac, f"{path}/TotalAcceleration.csv")
        what = "TotalAcceleration"
    else:
        ta, ac = _table(path, m["Accelerometer.csv"], "Accelerometer.csv")
        acc = _xyz(ac, f"{path}/Accelerometer.csv")
        if "Gravity.csv" not in m:
            raise InputError(
                f"{path}: Accelerometer.csv holds the acceleration without gravity and there "
                "is no Gravity.csv (or TotalAcceleration.csv) to add it back: log Gravity too"
            )
        tgr, grc = _table(path, m["Gravity.csv"], "Gravity.csv")
        acc = acc + _on(ta, tgr, _xyz(grc, f"{path}/Gravity.csv"))
        what = "Accelerometer + Gravity"
    if len(ta) < 2 or len(tg) < 2:
        raise InputError(f"{path}: fewer than two accelerometer or gyroscope samples")
    # one time base: the gyro interpolated to the accelerometer's stamps (Android's sensors
    # stamp apart), within their common span
    keep = (ta >= tg[0]) & (ta <= tg[-1])
    ta, acc = ta[keep], acc[keep]
    gyr = _on(ta, tg, gyr)
    ok = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyr), axis=1)
    ta, acc, gyr = ta[ok], acc[ok], gyr[ok]
    mag = None
    if "Magnetometer.csv" in m:
        tm, mc = _table(path, m["Magnetometer.csv"], "Magnetometer.csv")
        f = _xyz(mc, f"{path}/Magnetometer.csv") * 1e-6  # µT → T
        okm = np.all(np.isfinite(f), axis=1)
        if okm.sum() > 10:
            mag = (tm[okm], f[okm])
    gnss = _location(path, m) if "Location.csv" in m else None
    sign, why = _sign(acc, gyr, ta, mag, gnss, _platform(path, m))
    notes.append(f"specific force from {what} (m/s²){why}")
    log = RawLog(sources=[src])
    log.streams.append(
        RawStream(
            "imu", "Gyroscope+" + what.split()[0], "sensorlogger/imu", src, "phone", ta,
            {"accel": sign * acc, "gyro": gyr},
        )
    )  # fmt: skip
    if mag is not None:
        log.streams.append(
            RawStream("mag", "Magnetometer", "sensorlogger/mag", src, "phone", mag[0],
                      {"field": mag[1]})
        )  # fmt: skip
    if gnss is not None:
        log.streams.append(gnss)
    log.topics_seen.update({s.topic: s.msgtype for s in log.streams})
    log.metadata["navtool.notes"] = {"sensorlogger": "; ".join(notes)}
    return log


def _location(path: Path, m: dict[str, str]) -> RawStream | None:
    t, c = _table(path, m["Location.csv"], "Location.csv")
    if not len(t) or "latitude" not in c or "longitude" not in c:
        return None
    n = len(t)
    lat, lon = c["latitude"], c["longitude"]
    alt = c.get("altitude", np.full(n, np.nan))
    nofix = ~(np.isfinite(lat) & np.isfinite(lon)) | ((lat == 0.0) & (lon == 0.0))

    def valid(k: str) -> np.ndarray:
        v = c.get(k, np.full(n, np.nan))
        return np.where(np.isfinite(v) & (v > 0), v, np.nan)

    sh = valid("horizontalAccuracy") * RADIUS68_TO_SIGMA
    sv = valid("verticalAccuracy")
    cov = np.full((n, 3, 3), np.nan)
    good = np.isfinite(sh)
    cov[good] = 0.0
    cov[good, 0, 0] = cov[good, 1, 1] = sh[good] ** 2
    cov[good, 2, 2] = np.where(np.isfinite(sv[good]), sv[good], 2.0 * sh[good]) ** 2
    spd = c.get("speed", np.full(n, np.nan))
    brg = c.get("bearing", np.full(n, np.nan))
    sa = valid("speedAccuracy")
    vel = np.full((n, 3), np.nan)
    vcov = np.full((n, 3, 3), np.nan)
    mv = np.isfinite(spd) & (spd >= 0) & np.isfinite(brg) & (brg >= 0) & ~nofix
    b = np.radians(brg[mv])
    vel[mv] = np.c_[spd[mv] * np.sin(b), spd[mv] * np.cos(b), np.zeros(mv.sum())]
    s = np.fmax(np.where(np.isfinite(sa[mv]), sa[mv], 0.5), 0.2)
    vcov[mv] = 0.0
    vcov[mv, 0, 0] = vcov[mv, 1, 1] = s**2
    vcov[mv, 2, 2] = 100.0  # no vertical speed
    cols = gnss_columns(
        np.where(nofix, np.nan, lat), np.where(nofix, np.nan, lon), np.where(nofix, np.nan, alt),
        cov, np.where(nofix, -1.0, 0.0), np.full(n, -1.0),
        vel if mv.any() else None, vcov if mv.any() else None,
    )  # fmt: skip
    return RawStream("gnss", "Location", "sensorlogger/location", str(path), "gps", t, cols)


def _sign(acc, gyr, t_acc, mag, gnss: RawStream | None, platform: str) -> tuple[float, str]:
    """+1 or −1 for the export's acceleration (see the module doc) and why, for the note:
    the magnetic dip's sign, else the turns' (the gyro about the accelerometer's up against
    the GNSS course rate), else the platform."""
    dip = None
    if gnss is not None and mag is not None:
        from navtool.geodesy import magnetic_inclination_deg

        lat, lon, alt = (gnss.cols[k] for k in ("lat", "lon", "alt"))
        i = np.nonzero(np.isfinite(lat))[0]
        if len(i):
            k = int(i[0])
            a = float(alt[k]) if np.isfinite(alt[k]) else 0.0
            dip = magnetic_inclination_deg(float(lat[k]), float(lon[k]), a, int(gnss.t_ns[k]))
    if dip is not None and abs(dip) >= MIN_DIP_DEG:
        tm, f = mag
        up = _on(tm, t_acc, acc)
        up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-9)
        fn = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
        # sin(dip) = −up·field: positive where the field points below the horizon
        measured = float(np.median(-np.einsum("ij,ij->i", up, fn)))
        if abs(measured) > 0.5 * abs(np.sin(np.radians(dip))):
            if np.sign(measured) == np.sign(dip):
                return 1.0, ""
            return -1.0, (
                "; its sign reversed: the accelerometer's up made the magnetic field dip "
                f"{np.degrees(np.arcsin(np.clip(measured, -1, 1))):.0f}° where the World "
                f"Magnetic Model says {dip:.0f}° (an iPhone's export without 'Standardise "
                "Units & Frames')"
            )
    turns = _turn_sign(acc, gyr, t_acc, gnss)
    if turns is not None:
        if turns > 0:
            return 1.0, ""
        return -1.0, (
            "; its sign reversed: about the accelerometer's up the gyro turned against the GNSS "
            "course (an iPhone's export without 'Standardise Units & Frames')"
        )
    if platform == "ios":
        return -1.0, (
            "; its sign reversed: an iPhone's export ('Standardise Units & Frames' off, the "
            "app's default; with it on, the magnetometer or a mapping must say so)"
        )
    return 1.0, ""


def _turn_sign(acc, gyr, t_acc, gnss: RawStream | None) -> float | None:
    """The correlation's sign between the GNSS course change (fixes at ≥ 3 m/s, ≤ 2 s
    apart) and the gyro's integral about the accelerometer's up over the same intervals;
    None without enough turning (≥ 10 intervals turning ≥ 2°, correlation beyond ±0.5)."""
    if gnss is None or "vel" not in gnss.cols:
        return None
    t = np.asarray(gnss.t_ns, np.int64)
    v = np.asarray(gnss.cols["vel"], float)
    spd = np.hypot(v[:, 0], v[:, 1])
    yaw = np.arctan2(v[:, 1], v[:, 0])
    ok = np.isfinite(spd) & (spd >= 3.0)
    k = np.nonzero(ok[:-1] & ok[1:] & (np.diff(t) <= 2e9))[0]
    if len(k) < 10:
        return None
    d_gnss = np.angle(np.exp(1j * (yaw[k + 1] - yaw[k])))
    up = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-9)
    w = np.einsum("ij,ij->i", gyr, up)
    ts = (t_acc - t_acc[0]) * 1e-9
    cum = np.r_[0.0, np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(ts))]
    a = np.interp((t[k] - t_acc[0]) * 1e-9, ts, cum)
    b = np.interp((t[k + 1] - t_acc[0]) * 1e-9, ts, cum)
    d_gyro = b - a
    turning = np.abs(d_gnss) >= np.radians(2.0)
    if turning.sum() < 10:
        return None
    c = float(np.corrcoef(d_gnss[turning], d_gyro[turning])[0, 1])
    return np.sign(c) if abs(c) > 0.5 else None
