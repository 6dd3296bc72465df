"""MAVLink telemetry logs (``.tlog``: QGroundControl's and Mission Planner's flight logs)
through pymavlink's ``mavutil`` (``pip install 'navtool[ardupilot]'``).

A tlog holds each MAVLink packet as the ground station received it, after its arrival time
(8 bytes, big-endian UNIX µs, the station's clock). Messages read (MAVLink common.xml,
https://mavlink.io/en/messages/common.html), of the vehicle's system only (the one sending
the IMU and GPS messages; the station's own HEARTBEATs say ``MAV_AUTOPILOT_INVALID``):

- IMU: ``HIGHRES_IMU`` (PX4: ``time_usec`` since boot, ``x/y/zacc`` m/s², ``x/y/zgyro``
  rad/s, ``x/y/zmag`` gauss), else ``SCALED_IMU`` (``time_boot_ms``; mG, mrad/s, mgauss),
  else ``RAW_IMU`` (ArduPilot sends it scaled as SCALED_IMU, stamped in µs since boot);
- GNSS: ``GPS_RAW_INT`` (``time_usec`` since boot, or UNIX when it is one; ``fix_type``
  GPS_FIX_TYPE, ``lat``/``lon`` 1e-7°, ``alt`` mm above MSL, ``eph`` HDOP × 100,
  ``vel`` cm/s, ``cog`` c°, ``satellites_visible``; MAVLink 2's ``h_acc``/``v_acc`` mm as σ
  when set, else HDOP × the fix type's range error);
- the barometer: ``SCALED_PRESSURE`` (``press_abs`` hPa, ``time_boot_ms``);
- ``HEARTBEAT``'s ``type`` (MAV_TYPE) as the vehicle kind; ``SYSTEM_TIME``
  (``time_unix_usec`` beside ``time_boot_ms``) puts the boot clock on UTC — without it (no
  GPS time yet) the station's arrival times do, the link's latency in them (said).

Conversions at this edge: body FRD → FLU, NED → ENU, mG → m/s², mgauss/gauss → tesla.
A ground station receives the IMU at the telemetry's stream rate — ArduPilot's SR_RAW_SENS
defaults to 2 Hz — too slow for a strapdown: said, with the vehicle's own log to use.
"""

from __future__ import annotations

import contextlib
import io
from collections import Counter
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import FRD_TO_FLU as FRD_FLU
from navtool.io.raw import (
    RawLog,
    RawStream,
    floor_float_fixes,
    gnss_columns,
    kind_from_mav_type,
    sigma_from_gga_quality,
    status_from_fix_type,
    vehicle_metadata,
)

G0 = 9.80665
GAUSS_T = 1e-4
IMUS = ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU")
TYPES = [*IMUS, "GPS_RAW_INT", "HEARTBEAT", "SYSTEM_TIME", "SCALED_PRESSURE"]
MAV_AUTOPILOT_INVALID = 8  # a ground station's own HEARTBEAT
SLOW_IMU_HZ = 50.0  # below it the strapdown misses the motion between samples
UNIX_US = 1e15  # a time_usec beyond it is UNIX time (2001 on), not the boot clock


def looks_like_tlog(head: bytes) -> bool:
    """Two packets framed as a tlog: an 8-byte UNIX µs time of 2000–2100, then a MAVLink 1
    (0xFE) or 2 (0xFD) packet of the length its header says, the next time right after."""
    pos = 0
    for _ in range(2):
        if len(head) < pos + 11:
            return False
        t_us = int.from_bytes(head[pos : pos + 8], "big")
        magic, n = head[pos + 8], head[pos + 9]
        if not 9.5e14 < t_us < 4.1e15 or magic not in (0xFE, 0xFD):
            return False
        # MAVLink 1: 6 header bytes, the payload, 2 of CRC; MAVLink 2: 10, the payload, 2,
        # and a 13-byte signature when its incompat flag says so
        size = 6 + n + 2 if magic == 0xFE else 10 + n + 2 + (13 if head[pos + 10] & 1 else 0)
        pos += 8 + size
    return True


def _messages(path: Path) -> dict[str, list]:
    try:
        from pymavlink import mavutil
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(
            f"{path}: a MAVLink telemetry log; reading it needs pymavlink: "
            "pip install 'navtool[ardupilot]'"
        ) from exc
    rows: dict[str, list] = {k: [] for k in TYPES}
    try:
        # (pymavlink prints a damaged packet's complaints on stdout: kept off ours)
        with contextlib.redirect_stdout(io.StringIO()):
            conn = mavutil.mavlink_connection(str(path), dialect="common", notimestamps=False)
            while True:
                m = conn.recv_match(type=TYPES)
                if m is None:
                    break
                d = m.to_dict()
                d["_sys"] = m.get_srcSystem()
                d["_rx_us"] = int(round(getattr(m, "_timestamp", 0.0) * 1e6))
                rows[m.get_type()].append(d)
    except Exception as exc:  # a packet cut short at the end, a damaged header
        if not any(rows.values()):
            raise InputError(f"{path}: cannot read as a MAVLink telemetry log ({exc})") from exc
    return rows


def read_tlog(path: Path) -> RawLog:
    rows = _messages(path)
    sensors = [d["_sys"] for k in (*IMUS, "GPS_RAW_INT") for d in rows[k]]
    if not sensors:
        raise InputError(
            f"{path}: a MAVLink telemetry log without IMU (HIGHRES_IMU, SCALED_IMU, RAW_IMU) "
            "or GPS_RAW_INT messages: stream them from the vehicle (the station's stream "
            "rates), or use the vehicle's own log (.ulg, .bin)"
        )
    sys_id = Counter(sensors).most_common(1)[0][0]
    for k in rows:
        rows[k] = [d for d in rows[k] if d["_sys"] == sys_id]
    log = RawLog(sources=[str(path)])
    for k, v in rows.items():
        if v and k in (*IMUS, "GPS_RAW_INT"):
            log.topics_seen[k] = "mavlink/" + k
    notes: list[str] = []
    boot_ns = _boot_offset(rows, notes, path.name)
    imu_kind = next((k for k in IMUS if rows[k]), None)
    if imu_kind is not None:
        log.streams.extend(_imu(rows[imu_kind], imu_kind, boot_ns, str(path), notes, path.name))
    if rows["GPS_RAW_INT"]:
        g = _gnss(rows["GPS_RAW_INT"], boot_ns, str(path))
        if g is not None:
            log.streams.append(g)
    sp = [d for d in rows["SCALED_PRESSURE"] if float(d.get("press_abs", 0.0)) > 0.0]
    if sp:  # the barometer: hPa, on the boot clock in ms
        t = boot_ns + np.array([int(d["time_boot_ms"]) * 1_000_000 for d in sp], np.int64)
        p = np.array([d["press_abs"] for d in sp], float) * 100.0
        o = np.argsort(t, kind="stable")
        log.streams.append(RawStream("baro", "SCALED_PRESSURE", "mavlink/SCALED_PRESSURE",
                                     str(path), "baro", t[o], {"pressure": p[o]}))  # fmt: skip
    beats = [d for d in rows["HEARTBEAT"] if d.get("autopilot") != MAV_AUTOPILOT_INVALID]
    if beats:
        t = Counter(int(d["type"]) for d in beats).most_common(1)[0][0]
        kind = kind_from_mav_type(t)
        if kind is not None:
            log.metadata |= vehicle_metadata(kind, f"{path.name}: MAVLink MAV_TYPE {t}")
    if notes:
        log.metadata.setdefault("navtool.notes", {})["tlog"] = "; ".join(notes)
    return log


def _boot_ns(d: dict, kind: str) -> int:
    if "time_boot_ms" in d and kind != "HIGHRES_IMU" and kind != "RAW_IMU":
        return int(d["time_boot_ms"]) * 1_000_000
    return int(d["time_usec"]) * 1000


def _boot_offset(rows: dict, notes: list[str], name: str) -> int:
    """UTC − boot clock, ns: SYSTEM_TIME's pairs, else the station's arrival times."""
    st = [d for d in rows["SYSTEM_TIME"] if int(d.get("time_unix_usec", 0)) > UNIX_US]
    if st:
        off = [int(d["time_unix_usec"]) * 1000 - int(d["time_boot_ms"]) * 1_000_000 for d in st]
        return int(np.median(off))
    imu_kind = next((k for k in IMUS if rows[k]), None)
    src = rows[imu_kind] if imu_kind else rows["GPS_RAW_INT"]
    kind = imu_kind or "GPS_RAW_INT"
    off = [d["_rx_us"] * 1000 - _boot_ns(d, kind) for d in src if d["_rx_us"] > 0]
    notes.append(
        f"{name}: no SYSTEM_TIME with a GPS time: the vehicle's boot clock put on UTC by the "
        "ground station's arrival times (the link's latency in them)"
    )
    return int(np.median(off)) if off else 0


def _imu(v: list[dict], kind: str, boot_ns: int, source: str, notes: list[str], name: str):
    v = [d for d in v if d.get("id", 0) in (0, None)]  # (the first IMU's)
    t = boot_ns + np.array([_boot_ns(d, kind) for d in v], np.int64)
    o = np.argsort(t, kind="stable")
    v = [v[i] for i in o]
    t = t[o]
    acc = np.array([[d["xacc"], d["yacc"], d["zacc"]] for d in v], float)
    gyr = np.array([[d["xgyro"], d["ygyro"], d["zgyro"]] for d in v], float)
    mag = np.array([[d["xmag"], d["ymag"], d["zmag"]] for d in v], float)
    if kind == "HIGHRES_IMU":
        mag *= GAUSS_T
    else:  # mG, mrad/s, mgauss
        acc *= G0 / 1000.0
        gyr /= 1000.0
        mag *= GAUSS_T / 1000.0
    out = [RawStream("imu", kind, "mavlink/" + kind, source, "imu_link", t,
                     {"accel": acc * FRD_FLU, "gyro": gyr * FRD_FLU})]  # fmt: skip
    if np.ptp(mag, axis=0).max() > 0:
        out.append(RawStream("mag", kind, "mavlink/" + kind, source, "imu_link", t,
                             {"field": mag * FRD_FLU}))  # fmt: skip
    if len(t) > 10:
        rate = (len(t) - 1) / max((t[-1] - t[0]) * 1e-9, 1e-9)
        if rate < SLOW_IMU_HZ:
            notes.append(
                f"{name}: its IMU ({kind}) came at {rate:.1f} Hz, the telemetry's stream "
                "rate: too slow for a strapdown (the motion between samples is lost) — fuse "
                "the vehicle's own log (.ulg, .bin), or raise the stream rate (ArduPilot: "
                "SR0_RAW_SENS; PX4: the link's HIGHRES_IMU rate)"
            )
    return out


def _gnss(gps: list[dict], boot_ns: int, source: str) -> RawStream | None:
    tu = np.array([int(d["time_usec"]) for d in gps], np.int64)
    t = np.where(tu > UNIX_US, tu * 1000, boot_ns + tu * 1000)
    keep = tu > 0
    gps = [d for d, k in zip(gps, keep) if k]
    t = t[keep]
    if not len(t):
        return None
    o = np.argsort(t, kind="stable")
    gps = [gps[i] for i in o]
    t = t[o]
    n = len(gps)
    fix_type = [int(d.get("fix_type", 0)) for d in gps]
    status = status_from_fix_type(fix_type)
    fix = status >= 0
    lat = np.where(fix, [d["lat"] * 1e-7 for d in gps], np.nan)
    lon = np.where(fix, [d["lon"] * 1e-7 for d in gps], np.nan)
    alt = np.where(fix, [d["alt"] * 1e-3 for d in gps], np.nan)
    hdop = np.array([d.get("eph", 65535) for d in gps], float)
    hdop = np.where(hdop >= 65535, np.nan, hdop / 100.0)
    q = [{4: 2, 5: 5, 6: 4}.get(f, 1) for f in fix_type]
    sh = sigma_from_gga_quality(q, np.where(np.isfinite(hdop), hdop, 1.0))
    sv = 2 * sh
    ha = np.array([d.get("h_acc", 0) or 0 for d in gps], float) * 1e-3 / np.sqrt(2)
    va = np.array([d.get("v_acc", 0) or 0 for d in gps], float) * 1e-3
    sh = np.where(ha > 0, ha, sh)
    sv = np.where(va > 0, va, sv)
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = sh**2
    cov[:, 2, 2] = sv**2
    cov = floor_float_fixes(cov, q, reported=ha > 0)
    vel_raw = np.array([d.get("vel", 65535) for d in gps], float)
    spd = np.where(vel_raw >= 65535, np.nan, vel_raw / 100.0)
    cog_raw = np.array([d.get("cog", 65535) for d in gps], float)
    crs = np.radians(np.where(cog_raw >= 65535, np.nan, cog_raw / 100.0))
    # (no vertical velocity in GPS_RAW_INT: 0 with a σ that says nothing)
    vel = np.c_[spd * np.sin(crs), spd * np.cos(crs), np.zeros(n)]
    vel[~fix | ~np.isfinite(vel).all(axis=1)] = np.nan
    vcov = np.tile(np.diag([0.2**2, 0.2**2, 1e4]), (n, 1, 1))
    sats = [d.get("satellites_visible", 255) for d in gps]
    sats = [-1 if s == 255 else s for s in sats]
    cols = gnss_columns(lat, lon, alt, cov, status, sats, vel, vcov)
    return RawStream("gnss", "GPS_RAW_INT", "mavlink/GPS_RAW_INT", source, "gps", t, cols)
