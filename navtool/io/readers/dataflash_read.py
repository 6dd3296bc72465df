"""ArduPilot DataFlash logs (``.bin``) through pymavlink's DFReader: IMU, MAG, GPS (+ GPA).

Every FMT layout ArduPilot has used, driven by the log's own FMT records: TimeUS (µs since
boot) or the older TimeMS (ms), and the old GPS record with TimeMS as the GPS time of week
and ``Week`` (its boot time from ``T``, else from the records around it).

Messages (https://ardupilot.org/copter/docs/logmessages.html): ``IMU`` (TimeUS, I, GyrX–Z
rad/s, AccX–Z m/s²), ``MAG`` (TimeUS, I, MagX–Z milligauss), ``GPS`` (TimeUS, I, Status
0–6, GMS ms of GPS week, GWk, NSats, HDop, Lat/Lng deg, Alt m MSL, Spd m/s, GCrs deg, VZ m/s
down), ``GPA`` (HAcc, VAcc, SAcc m, m/s), ``BARO`` (Press Pa). Only instance 0 of each
sensor is read (the primary; ``I`` absent in old logs).

Conversions at this edge: ArduPilot's body frame is FRD and its navigation frame NED →
FLU / ENU (REP-103); milligauss → tesla (1e-7); GPS week + ms → UTC (GPS epoch
1980-01-06, 18 leap seconds since 2017), which also fixes the boot clock (median offset of
TimeUS to it). Status ≥ 3 is a 3-D fix (4 DGPS/SBAS, 5/6 RTK). σ from GPA's HAcc/VAcc, else
HDop × 2 m.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import io
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import FRD_TO_FLU as FRD_FLU
from navtool.io.raw import (
    RawLog,
    RawStream,
    floor_float_fixes,
    gnss_columns,
    sigma_from_gga_quality,
    status_from_fix_type,
    vehicle_metadata,
)

MGAUSS_T = 1e-7
GPS_EPOCH_S = int(dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc).timestamp())
LEAP_S = 18


def _open(path: Path):
    try:
        from pymavlink.DFReader import DFReader_binary
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(
            f"{path}: an ArduPilot DataFlash log; reading it needs pymavlink: "
            "pip install 'navtool[ardupilot]'"
        ) from exc
    try:
        return DFReader_binary(str(path), zero_time_base=False)
    except Exception as exc:  # DFReader raises bare errors on damaged data
        raise InputError(f"{path}: cannot read as a DataFlash log ({exc}); truncated?") from exc


def read_dataflash(path: Path) -> RawLog:
    r = _open(path)
    rows: dict[str, list] = {"IMU": [], "MAG": [], "GPS": [], "GPA": [], "BARO": []}
    last_us = None  # the boot clock of the latest record that has one (old layouts)
    about: list[dict] = []  # MSG / VER records: the firmware says what vehicle it flies
    try:
        # pymavlink prints a damaged record's "unknown msg type" on stdout: kept off ours
        with contextlib.redirect_stdout(io.StringIO()):
            while True:
                m = r.recv_match(type=[*rows, "MSG", "VER"])
                if m is None:
                    break
                d = m.to_dict()
                if m.get_type() in ("MSG", "VER"):
                    about.append(d)
                    continue
                if int(d.get("I", 0) or 0) != 0:
                    continue
                prev = last_us
                last_us = _boot_time(d, m.get_type(), last_us)
                if last_us is not None and prev is None:
                    # old GPS records written before any boot stamp: the first one after
                    for e in rows["GPS"]:
                        if e.get("TimeUS") is None:
                            e["TimeUS"] = last_us
                rows[m.get_type()].append(d)
    except Exception as exc:  # a record cut short at the end
        if not any(rows.values()):
            raise InputError(f"{path}: cannot read as a DataFlash log ({exc})") from exc
    # a record whose TimeUS is no time (a damaged byte: beyond 100 years of µs) is dropped
    bad = 0
    for k, v in rows.items():
        ok = [d for d in v if isinstance(d.get("TimeUS"), int) and 0 <= d["TimeUS"] < 3.2e15]
        bad += len(v) - len(ok)
        rows[k] = ok
    try:
        log = _streams(path, rows)
    except (OverflowError, ValueError, TypeError, KeyError) as exc:
        raise InputError(f"{path}: damaged DataFlash records ({exc}); the file is corrupt") from exc
    vk = _vehicle_kind(about)
    if vk is not None:
        log.metadata |= vehicle_metadata(vk[0], f"{path.name}: {vk[1]}")
    if bad:
        note = f"{path.name}: {bad} records with a damaged TimeUS: left out"
        notes = log.metadata.setdefault("navtool.notes", {})
        notes["dataflash"] = "; ".join(filter(None, [notes.get("dataflash", ""), note]))
    return log


# ArduPilot's firmware names (its MSG "ArduCopter V4.5.1 (…)"; "APM:Copter" before 3.4) and
# VER.BU build types (AP_Vehicle/AP_Vehicle_Type.h: 1 Rover, 2 Copter, 3 Plane, 7 Sub,
# 12 Blimp, 13 Heli) → navtool's [vehicle] kind
_FIRMWARE_KIND = {"copter": "drone", "plane": "drone", "sub": "drone", "blimp": "drone",
                  "heli": "drone", "rover": "robot"}  # fmt: skip
_BUILD_KIND = {1: ("robot", "Rover"), 2: ("drone", "Copter"), 3: ("drone", "Plane"),
               7: ("drone", "Sub"), 12: ("drone", "Blimp"), 13: ("drone", "Heli")}  # fmt: skip


def _vehicle_kind(about: list[dict]) -> tuple[str, str] | None:
    """(kind, what said so) from a DataFlash log's VER and MSG records, or None."""
    for d in about:
        if "BU" in d and int(d.get("BU") or 0) in _BUILD_KIND:
            kind, name = _BUILD_KIND[int(d["BU"])]
            return kind, f"ArduPilot build {int(d['BU'])} ({name}, VER)"
    for d in about:
        text = str(d.get("Message", ""))
        low = text.lower()
        for key, kind in _FIRMWARE_KIND.items():
            if low.startswith((f"ardu{key}", f"apm:{key}", key)) or (
                key == "rover" and low.startswith("apmrover")
            ):
                return kind, f"firmware '{text.split('(')[0].strip()}' (MSG)"
    return None


def _boot_time(d: dict, kind: str, last_us):
    """Give record ``d`` a ``TimeUS`` (µs since boot) in every FMT layout ArduPilot has used,
    driven by the record's own fields: TimeUS (since 2015), TimeMS (ms since boot, older
    firmware), and the old GPS record whose TimeMS is the GPS time of week with ``Week``
    (its boot time from ``T`` when logged, else the latest boot stamp before it: records
    are written in time order). Returns the boot µs seen latest."""
    if kind == "GPS" and "TimeUS" not in d and "Week" in d:
        d.setdefault("GWk", d["Week"])
        d.setdefault("GMS", d.get("TimeMS", 0))
        t = d.get("T")
        d["TimeUS"] = int(t) * 1000 if isinstance(t, int) and t > 0 else last_us
        return last_us
    if "TimeUS" not in d and isinstance(d.get("TimeMS"), int):
        d["TimeUS"] = d["TimeMS"] * 1000
    if "Alt" not in d and "RelAlt" in d:
        d["Alt"] = d["RelAlt"]
    t = d.get("TimeUS")
    return t if isinstance(t, int) else last_us


def _streams(path: Path, rows: dict[str, list]) -> RawLog:
    log = RawLog(sources=[str(path)])
    for k, v in rows.items():
        if v:
            log.topics_seen[k] = "ardupilot/" + k
    if not rows["IMU"] and not rows["GPS"]:
        raise InputError(f"{path}: a DataFlash log without IMU or GPS messages")
    boot_ns = 0
    gps = rows["GPS"]
    if gps:
        g_t = np.array([d["TimeUS"] for d in gps], np.int64) * 1000
        wk = np.array([d.get("GWk", 0) for d in gps], np.int64)
        ms = np.array([d.get("GMS", 0) for d in gps], np.int64)
        ok = wk > 0
        utc = (GPS_EPOCH_S - LEAP_S + wk * 604800) * 1_000_000_000 + ms * 1_000_000
        if ok.any():
            boot_ns = int(np.median(utc[ok] - g_t[ok]))
    if boot_ns == 0:
        log.metadata["navtool.notes"] = {
            "dataflash": f"{path.name}: no GPS time: stamps are relative to the autopilot's boot"
        }
    if rows["IMU"]:
        v = rows["IMU"]
        t = boot_ns + np.array([d["TimeUS"] for d in v], np.int64) * 1000
        acc = np.array([[d["AccX"], d["AccY"], d["AccZ"]] for d in v], float) * FRD_FLU
        gyr = np.array([[d["GyrX"], d["GyrY"], d["GyrZ"]] for d in v], float) * FRD_FLU
        log.streams.append(
            RawStream(
                "imu", "IMU", "ardupilot/IMU", str(path), "imu_link", t, {"accel": acc, "gyro": gyr}
            )
        )
    if rows["MAG"]:
        v = rows["MAG"]
        t = boot_ns + np.array([d["TimeUS"] for d in v], np.int64) * 1000
        f = np.array([[d["MagX"], d["MagY"], d["MagZ"]] for d in v], float) * MGAUSS_T * FRD_FLU
        log.streams.append(
            RawStream("mag", "MAG", "ardupilot/MAG", str(path), "imu_link", t, {"field": f})
        )
    if gps:
        log.streams.append(_gnss(gps, rows["GPA"], boot_ns, str(path)))
    baro = [d for d in rows["BARO"] if d.get("Press") is not None]
    if baro:
        t = boot_ns + np.array([d["TimeUS"] for d in baro], np.int64) * 1000
        p = np.array([d["Press"] for d in baro], float)
        log.streams.append(
            RawStream("baro", "BARO", "ardupilot/BARO", str(path), "baro", t, {"pressure": p})
        )
    return log


def _gnss(gps: list[dict], gpa: list[dict], boot_ns: int, source: str) -> RawStream:
    n = len(gps)
    t = boot_ns + np.array([d["TimeUS"] for d in gps], np.int64) * 1000
    status = status_from_fix_type([d.get("Status", 3) for d in gps])
    fix = status >= 0
    lat = np.where(fix, [d["Lat"] for d in gps], np.nan)
    lon = np.where(fix, [d["Lng"] for d in gps], np.nan)
    alt = np.where(fix, [d["Alt"] for d in gps], np.nan)
    hdop = np.array([d.get("HDop", np.nan) for d in gps], float)
    # without GPA: HDOP × a range error by fix type (an RTK fixed fix is centimetres, an
    # autonomous one metres), the fix types as GGA qualities (3-D, DGPS, RTK float/fixed)
    q = [{4: 2, 5: 5, 6: 4}.get(int(d.get("Status", 3)), 1) for d in gps]
    sh = sigma_from_gga_quality(q, hdop)
    sv = 2 * sh
    if gpa:  # accuracy of the same fix: the GPA record with the nearest TimeUS
        ta = np.array([d["TimeUS"] for d in gpa], np.int64) * 1000 + boot_ns
        i = np.clip(np.searchsorted(ta, t), 0, len(ta) - 1)
        near = np.abs(ta[i] - t) < 50_000_000
        ha = np.array([gpa[k].get("HAcc", np.nan) for k in i], float) / np.sqrt(2)
        va = np.array([gpa[k].get("VAcc", np.nan) for k in i], float)
        sh = np.where(near & (ha > 0), ha, sh)
        sv = np.where(near & (va > 0), va, sv)
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = sh**2
    cov[:, 2, 2] = sv**2
    if gpa:
        cov = floor_float_fixes(cov, q, reported=near & (ha > 0))
    spd = np.array([d.get("Spd", np.nan) for d in gps], float)
    crs = np.radians(np.array([d.get("GCrs", np.nan) for d in gps], float))
    vz = np.array([d.get("VZ", np.nan) for d in gps], float)
    vel = np.c_[spd * np.sin(crs), spd * np.cos(crs), -vz]
    vel[~fix] = np.nan
    vcov = np.tile(np.diag([0.2**2, 0.2**2, 0.4**2]), (n, 1, 1))
    sats = [d.get("NSats", -1) for d in gps]
    cols = gnss_columns(lat, lon, alt, cov, status, sats, vel, vcov)
    return RawStream("gnss", "GPS", "ardupilot/GPS", source, "gps", t, cols)
