"""SensorLog CSV exports (the iOS app by Bernd Thomas, sensorlog.berndthomas.net): one row per
logging tick, columns named ``quantity(unit)`` — ``loggingTime(txt)`` (the row's local time
with its UTC offset), ``accelerometerAccelerationX(G)`` with ``accelerometerTimestamp_
sinceReboot(s)``, ``gyroRotationX(rad/s)``, ``magnetometerX(µT)`` (raw), ``locationLatitude
(WGS84)``, ``locationAltitude(m)`` (above sea level, as iOS's Core Location gives it),
``locationHorizontalAccuracy(m)`` (a 68 % radius; negative: invalid), ``locationSpeed(m/s)``
and ``locationCourse(°)`` with ``locationTimestamp_since1970(s)``.

Clocks: each sensor's ``Timestamp_sinceReboot`` is the device's boot clock; the boot clock's
UTC is the median of ``loggingTime`` − the accelerometer's stamp over the rows (the logging
tick reads the sensors' latest samples: their jitter averages out). Fixes carry their own
Unix time. A value repeated on later rows (a sensor slower than the ticks, the 1 Hz fixes)
is one sample, at its own stamp.

Axes: Core Motion's device frame (x right, y to the top of the screen, z out of it), a body
frame the fusion's mounting screen turns to the vehicle's. Core Motion's acceleration is
minus the specific force (at rest face up z reads −1 G): decided as for Sensor Logger's
exports, by the magnetic dip, else the turns, else iOS's convention (``sensorlogger_read``).
"""

from __future__ import annotations

import csv
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import RawLog, RawStream, gnss_columns
from navtool.io.readers.sensorlogger_read import RADIUS68_TO_SIGMA, _sign

G = 9.80665
ACC = [f"accelerometerAcceleration{a}(G)" for a in "XYZ"]
GYR = [f"gyroRotation{a}(rad/s)" for a in "XYZ"]
MAG = [f"magnetometer{a}(µT)" for a in "XYZ"]


def looks_like_sensorlog(head: bytes) -> bool:
    first = head.split(b"\n", 1)[0]
    return b"loggingTime(txt)" in first and (b"accelerometerAccelerationX(G)" in first)


def _logging_time(s: str) -> float:
    """``2023-11-14 22:13:20.123 +0100`` (or without the offset: UTC) → Unix s."""
    s = s.strip()
    for fmt in ("%Y-%m-%d %H:%M:%S.%f %z", "%Y-%m-%d %H:%M:%S %z", "%Y-%m-%dT%H:%M:%S.%f%z"):
        try:
            return datetime.strptime(s, fmt).timestamp()
        except ValueError:
            continue
    try:
        return datetime.strptime(s, "%Y-%m-%d %H:%M:%S.%f").replace(tzinfo=timezone.utc).timestamp()
    except ValueError:
        return np.nan


def _samples(t: np.ndarray, *vals: np.ndarray):
    """The rows where the sensor's own stamp is new (a slower sensor's repeats left out),
    in time order: (t, values…)."""
    ok = np.isfinite(t)
    for v in vals:
        ok &= np.all(np.isfinite(v), axis=1) if v.ndim == 2 else np.isfinite(v)
    t = t[ok]
    vals = tuple(v[ok] for v in vals)
    _, first = np.unique(t, return_index=True)
    return (t[first], *(v[first] for v in vals))


def read_sensorlog(path: Path) -> RawLog:
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
        rows = list(csv.reader(f))
    if len(rows) < 3:
        raise InputError(f"{path}: a SensorLog export with no rows")
    head = [c.strip() for c in rows[0]]
    idx = {c: i for i, c in enumerate(head)}
    body = [r for r in rows[1:] if len(r) == len(head)]

    def col(name: str) -> np.ndarray:
        if name not in idx:
            return np.full(len(body), np.nan)
        k = idx[name]
        out = np.full(len(body), np.nan)
        for i, r in enumerate(body):
            try:
                out[i] = float(r[k])
            except ValueError:
                pass
        return out

    missing = [c for c in ACC + GYR + ["accelerometerTimestamp_sinceReboot(s)"] if c not in idx]
    if missing:
        raise InputError(f"{path}: a SensorLog export without {', '.join(missing)}")
    t_log = np.array([_logging_time(r[idx["loggingTime(txt)"]]) for r in body])
    t_acc = col("accelerometerTimestamp_sinceReboot(s)")
    d = t_log - t_acc
    if not np.isfinite(d).any():
        raise InputError(f"{path}: loggingTime(txt) does not read as a date with its offset")
    boot = float(np.nanmedian(d))  # the boot clock's UTC, s
    notes = [f"{path.name}: SensorLog export, the boot clock put on UTC by loggingTime"]
    acc = np.stack([col(c) for c in ACC], 1) * G
    gyr = np.stack([col(c) for c in GYR], 1)
    t_g = col("gyroTimestamp_sinceReboot(s)")
    ta, acc = _samples(t_acc, acc)
    if np.isfinite(t_g).any():
        tg, gyr = _samples(t_g, gyr)
        gyr = np.stack([np.interp(ta, tg, gyr[:, k]) for k in range(3)], 1)
    else:
        _, gyr = _samples(t_acc, gyr)
    log = RawLog(sources=[str(path)])
    t_imu = np.round((ta + boot) * 1e9).astype(np.int64)
    mag = None
    if all(c in idx for c in MAG):
        tm, fm = _samples(col("magnetometerTimestamp_sinceReboot(s)"),
                          np.stack([col(c) for c in MAG], 1))  # fmt: skip
        if len(tm):
            mag = (np.round((tm + boot) * 1e9).astype(np.int64), fm * 1e-6)
            log.streams.append(RawStream("mag", "/sensorlog/mag", "sensorlog", str(path),
                                         "device", mag[0], {"field": mag[1]}))  # fmt: skip
    gnss = None
    if "locationLatitude(WGS84)" in idx:
        tf, lat, lon, alt, hacc, vacc = _samples(
            col("locationTimestamp_since1970(s)"), col("locationLatitude(WGS84)"),
            col("locationLongitude(WGS84)"), col("locationAltitude(m)"),
            col("locationHorizontalAccuracy(m)"), col("locationVerticalAccuracy(m)"),
        )  # fmt: skip
        if len(tf):
            n = len(tf)
            ok = hacc >= 0
            sh = np.where(ok, hacc * RADIUS68_TO_SIGMA, np.nan)
            sv = np.where(vacc >= 0, vacc, 2 * sh)
            cov = np.zeros((n, 3, 3))
            cov[:, 0, 0] = cov[:, 1, 1] = sh**2
            cov[:, 2, 2] = sv**2
            cov[~np.isfinite(sh)] = np.nan
            cols = gnss_columns(np.where(ok, lat, np.nan), np.where(ok, lon, np.nan), alt, cov,
                                np.where(ok, 0.0, -1.0), np.full(n, -1.0))  # fmt: skip
            gnss = RawStream("gnss", "/sensorlog/location", "sensorlog", str(path), "gps",
                             np.round(tf * 1e9).astype(np.int64), cols)  # fmt: skip
            log.streams.append(gnss)
    sign, why = _sign(acc, gyr, t_imu, mag, gnss, "ios")
    notes[0] += why
    log.streams.insert(0, RawStream("imu", "/sensorlog/imu", "sensorlog", str(path), "device",
                                    t_imu, {"accel": sign * acc, "gyro": gyr}))  # fmt: skip
    log.topics_seen.update({s.topic: s.msgtype for s in log.streams})
    log.metadata["navtool.notes"] = {"sensorlog": "; ".join(notes)}
    return log
