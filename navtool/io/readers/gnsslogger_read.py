"""Google's GnssLogger app logs (``gnss_log_*.txt``; also GPSTest's file output and the
Smartphone Decimeter Challenge's ``supplemental/gnss_log.txt``): one text file of CSV rows,
each prefixed with its record type, each type's columns in a ``# Type,col,…`` header line.

Read (GnssLogger's LOGGING.md, the Android APIs it cites): ``UncalAccel`` (m/s², without bias
compensation; ``Accel`` when the phone has no uncalibrated sensor), ``UncalGyro`` (rad/s,
without drift compensation; else ``Gyro``): the IMU in the Android sensor frame (x right,
y up the screen, z out of it; the mounting is estimated), the gyro interpolated to the
accelerometer's stamps; ``UncalMag`` less its estimated bias (µT; the OS's hard-iron estimate:
a phone's own field is hundreds of µT) or ``Mag``; ``Fix`` rows of the ``GPS`` provider
(``FLP``, the fused provider, only without them; ``NLP``, network positions, never):
WGS-84 latitude/longitude, ``AltitudeMeters`` above the ellipsoid, ``AccuracyMeters`` a 68 %
radius (σ = r / 1.515 per axis), ``VerticalAccuracyMeters`` and ``SpeedAccuracyMps`` 68 %
(1 σ), speed and bearing as velocity. ``MockLocation`` = 1 fixes are left out.

Time: every record's ``elapsedRealtimeNanos`` is the phone's one clock (since boot): fixes
and sensors are stamped on it, moved to UTC by the fixes' own ``UnixTimeMillis`` (the GNSS
time; the median offset), else by the sensors' ``utcTimeMillis`` (NTP). Raw GNSS
measurements (``Raw``, ``Status``, ``Nav``, ``Agc``) are not used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import RawLog, RawStream, gnss_columns

RADIUS68_TO_SIGMA = 1.0 / 1.515  # a 2-D normal's 68 % radius is 1.515 σ per axis
_MARKS = (b"# Fix,Provider,", b"# UncalAccel,utcTimeMillis", b"# Raw,utcTimeMillis",
          b"# Accel,utcTimeMillis", b"\nUncalAccel,", b"\nFix,GPS,")  # fmt: skip
# the columns of each record as GnssLogger v3 writes them (when a file lacks the header line)
_DEFAULT = {
    "UncalAccel": "utcTimeMillis,elapsedRealtimeNanos,UncalAccelXMps2,UncalAccelYMps2,"
    "UncalAccelZMps2,BiasXMps2,BiasYMps2,BiasZMps2",
    "Accel": "utcTimeMillis,elapsedRealtimeNanos,AccelXMps2,AccelYMps2,AccelZMps2",
    "UncalGyro": "utcTimeMillis,elapsedRealtimeNanos,UncalGyroXRadPerSec,UncalGyroYRadPerSec,"
    "UncalGyroZRadPerSec,DriftXRadPerSec,DriftYRadPerSec,DriftZRadPerSec",
    "Gyro": "utcTimeMillis,elapsedRealtimeNanos,GyroXRadPerSec,GyroYRadPerSec,GyroZRadPerSec",
    "UncalMag": "utcTimeMillis,elapsedRealtimeNanos,UncalMagXMicroT,UncalMagYMicroT,"
    "UncalMagZMicroT,BiasXMicroT,BiasYMicroT,BiasZMicroT",
    "Mag": "utcTimeMillis,elapsedRealtimeNanos,MagXMicroT,MagYMicroT,MagZMicroT",
    "Fix": "Provider,LatitudeDegrees,LongitudeDegrees,AltitudeMeters,SpeedMps,AccuracyMeters,"
    "BearingDegrees,UnixTimeMillis,SpeedAccuracyMps,BearingAccuracyDegrees,"
    "elapsedRealtimeNanos,VerticalAccuracyMeters,MockLocation",
}
_WANT = ("UncalAccel", "Accel", "UncalGyro", "Gyro", "UncalMag", "Mag", "Fix")


def looks_like_gnsslogger(head: bytes) -> bool:
    """The first bytes of a GnssLogger/GPSTest log: its header lines or its record rows."""
    return any(m in head for m in _MARKS)


def _records(path: Path) -> tuple[dict[str, list[str]], dict[str, list[list[str]]]]:
    """{type: column names}, {type: rows (the fields after the type)} for the types read."""
    heads = {k: v.split(",") for k, v in _DEFAULT.items()}
    rows: dict[str, list[list[str]]] = {k: [] for k in _WANT}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("#"):
                parts = [p.strip() for p in line[1:].strip().split(",")]
                if parts[0] in rows and len(parts) > 2:
                    heads[parts[0]] = parts[1:]
                continue
            k = line[: line.find(",")]
            if k in rows:
                rows[k].append(line.rstrip("\r\n").split(",")[1:])
    return heads, rows


def _table(heads, rows, kind: str, where: str) -> dict[str, np.ndarray]:
    """Columns of one record type by name (empty fields NaN; a short row padded)."""
    names = heads[kind]
    n = len(names)
    cols: dict[str, list] = {c: [] for c in names}
    for r in rows[kind]:
        r = (r + [""] * n)[:n]
        for c, v in zip(names, r):
            cols[c].append(v)
    out = {}
    for c, v in cols.items():
        if c == "Provider":
            out[c] = np.asarray([s.strip() for s in v])
            continue
        try:
            out[c] = np.array([float(s) if s.strip() else np.nan for s in v])
        except ValueError as exc:
            raise InputError(f"{where}: {kind} column {c} holds non-numeric text ({exc})") from exc
    return out


def _xyz(c: dict, prefix: str, unit: str, where: str) -> np.ndarray:
    keys = [f"{prefix}{a}{unit}" for a in "XYZ"]
    if not all(k in c for k in keys):
        raise InputError(f"{where}: no {', '.join(keys)} columns")
    return np.stack([c[k] for k in keys], axis=1)


def _elapsed(c: dict, kind: str, where: str) -> np.ndarray:
    if "elapsedRealtimeNanos" not in c:
        raise InputError(f"{where}: {kind} rows without elapsedRealtimeNanos (the phone's clock)")
    return c["elapsedRealtimeNanos"]


def read_gnsslogger(path: Path) -> RawLog:
    """The IMU, magnetometer and GNSS fixes of one GnssLogger log as raw streams."""
    where = str(path)
    heads, rows = _records(path)
    notes = [f"{path.name}: GnssLogger log (Android sensor frame: x right, y up, z out of the "
             "screen)"]  # fmt: skip
    acc_kind = "UncalAccel" if rows["UncalAccel"] else "Accel"
    gyr_kind = "UncalGyro" if rows["UncalGyro"] else "Gyro"
    if not rows[acc_kind] or not rows[gyr_kind]:
        if not rows["Fix"]:
            raise InputError(
                f"{where}: a GnssLogger log without accelerometer, gyroscope or Fix rows (raw "
                "GNSS measurements only?): enable Sensors and Location in the app's settings"
            )
        notes.append("no accelerometer/gyroscope rows: GNSS fixes only")
    log = RawLog(sources=[where])
    ac = _table(heads, rows, acc_kind, where) if rows[acc_kind] else None
    gc = _table(heads, rows, gyr_kind, where) if rows[gyr_kind] else None
    fixes = _fixes(heads, rows, where, notes)
    # the offset from the phone's elapsed-realtime clock to UTC: the fixes' GNSS time, else
    # the sensors' NTP-set wall clock
    off = None
    if fixes is not None and np.isfinite(fixes[1]).any():
        off = float(np.nanmedian(fixes[1]))
    else:
        for c in (ac, gc):
            if c is not None and "utcTimeMillis" in c:
                off = float(np.nanmedian(c["utcTimeMillis"] * 1e6 - _elapsed(c, "sensor", where)))
                notes.append("UTC from the sensors' wall clock (no GNSS fix time)")
                break
    off = round(off or 0.0)

    def stamp(e: np.ndarray) -> np.ndarray:
        return np.round(e).astype(np.int64) + off

    if ac is not None and gc is not None:
        ta, acc = _elapsed(ac, acc_kind, where), _xyz(ac, acc_kind, "Mps2", where)
        tg, gyr = _elapsed(gc, gyr_kind, where), _xyz(gc, gyr_kind, "RadPerSec", where)
        oa, og = np.argsort(ta, kind="stable"), np.argsort(tg, kind="stable")
        ta, acc, tg, gyr = ta[oa], acc[oa], tg[og], gyr[og]
        if len(ta) < 2 or len(tg) < 2:
            raise InputError(f"{where}: fewer than two accelerometer or gyroscope rows")
        keep = (ta >= tg[0]) & (ta <= tg[-1])  # one time base: the gyro at the accel's stamps
        ta, acc = ta[keep], acc[keep]
        gyr = np.stack([np.interp(ta, tg, gyr[:, k]) for k in range(3)], axis=1)
        ok = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyr), axis=1)
        log.streams.append(
            RawStream("imu", f"{gyr_kind}+{acc_kind}", "gnsslogger/imu", where, "phone",
                      stamp(ta[ok]), {"accel": acc[ok], "gyro": gyr[ok]})
        )  # fmt: skip
        notes.append(f"IMU from {acc_kind} and {gyr_kind} (without the OS's bias estimates)")
    mag_kind = "UncalMag" if rows["UncalMag"] else ("Mag" if rows["Mag"] else None)
    if mag_kind:
        mc = _table(heads, rows, mag_kind, where)
        f = _xyz(mc, mag_kind, "MicroT", where)
        if mag_kind == "UncalMag" and all(f"Bias{a}MicroT" in mc for a in "XYZ"):
            f = f - _xyz(mc, "Bias", "MicroT", where)  # the OS's hard-iron estimate
        tm = _elapsed(mc, mag_kind, where)
        ok = np.all(np.isfinite(f), axis=1)
        if ok.sum() > 10:
            o = np.argsort(tm[ok], kind="stable")
            log.streams.append(
                RawStream("mag", mag_kind, "gnsslogger/mag", where, "phone",
                          stamp(tm[ok][o]), {"field": f[ok][o] * 1e-6})
            )  # fmt: skip
    if fixes is not None:
        e, _, cols = fixes
        log.streams.append(RawStream("gnss", "Fix", "gnsslogger/fix", where, "gps", stamp(e), cols))
    if not log.streams:
        raise InputError(f"{where}: a GnssLogger log with nothing navtool reads")
    log.topics_seen.update({s.topic: s.msgtype for s in log.streams})
    log.metadata["navtool.notes"] = {"gnsslogger": "; ".join(notes)}
    return log


def _fixes(heads, rows, where: str, notes: list[str]):
    """(elapsed ns, UTC − elapsed ns, GNSS columns) of the fixes to use, sorted, or None."""
    if not rows["Fix"]:
        return None
    c = _table(heads, rows, "Fix", where)
    prov = c.get("Provider", np.array([]))
    use = "GPS" if (prov == "GPS").any() else ("FLP" if (prov == "FLP").any() else None)
    if use is None:
        notes.append(f"Fix rows only from {', '.join(sorted(set(prov)))}: no GNSS fix used")
        return None
    if use == "FLP":
        notes.append("no GPS-provider fixes: the fused provider's (FLP: GNSS with Wi-Fi, cell "
                     "and the phone's sensors) used")  # fmt: skip
    m = prov == use
    mock = np.nan_to_num(c.get("MockLocation", np.zeros(len(prov)))) == 1
    if (m & mock).any():
        notes.append(f"{int((m & mock).sum())} mock-location fixes left out")
    m &= ~mock
    get = {k: v[m] for k, v in c.items()}
    n = int(m.sum())

    def col(*names: str) -> np.ndarray:
        for k in names:
            if k in get:
                return get[k]
        return np.full(n, np.nan)

    lat, lon = col("LatitudeDegrees", "Latitude"), col("LongitudeDegrees", "Longitude")
    alt = col("AltitudeMeters", "Altitude")
    utc_ns = col("UnixTimeMillis", "(UTC)TimeInMs") * 1e6
    e = col("elapsedRealtimeNanos")
    if not np.isfinite(e).any():
        raise InputError(
            f"{where}: Fix rows without elapsedRealtimeNanos (an old GnssLogger version): "
            "their time cannot be put on the sensors' clock; log with GnssLogger 3 or later"
        )
    nofix = ~(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(e))
    sh = col("AccuracyMeters", "Accuracy")
    sh = np.where(sh > 0, sh, np.nan) * RADIUS68_TO_SIGMA
    sv = col("VerticalAccuracyMeters")
    sv = np.where(sv > 0, sv, 2.0 * sh)
    cov = np.full((n, 3, 3), np.nan)
    good = np.isfinite(sh)
    cov[good] = 0.0
    cov[good, 0, 0] = cov[good, 1, 1] = sh[good] ** 2
    cov[good, 2, 2] = sv[good] ** 2
    spd, brg = col("SpeedMps", "Speed"), col("BearingDegrees")
    sa = col("SpeedAccuracyMps")
    vel = np.full((n, 3), np.nan)
    vcov = np.full((n, 3, 3), np.nan)
    mv = np.isfinite(spd) & (spd >= 0) & np.isfinite(brg) & ~nofix
    b = np.radians(brg[mv])
    vel[mv] = np.c_[spd[mv] * np.sin(b), spd[mv] * np.cos(b), np.zeros(mv.sum())]
    s = np.fmax(np.where(np.isfinite(sa[mv]) & (sa[mv] > 0), sa[mv], 0.5), 0.2)
    vcov[mv] = 0.0
    vcov[mv, 0, 0] = vcov[mv, 1, 1] = s**2
    vcov[mv, 2, 2] = 100.0  # no vertical speed
    lat, lon, alt = (np.where(nofix, np.nan, x) for x in (lat, lon, alt))
    cols = gnss_columns(
        lat, lon, alt, cov, np.where(nofix, -1.0, 0.0), np.full(n, -1.0),
        vel if mv.any() else None, vcov if mv.any() else None,
    )  # fmt: skip
    keep = np.isfinite(e)
    o = np.argsort(e[keep], kind="stable")
    cols = {k: np.asarray(v)[keep][o] for k, v in cols.items()}
    return e[keep][o], (utc_ns - e)[keep][o], cols
