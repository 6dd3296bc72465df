"""NovAtel OEM receiver ASCII logs (``#BESTPOSA``, ``#BESTGNSSPOSA``, ``#BESTVELA``: a SPAN
or OEM7 receiver's log file, NovAtel Connect's ``.ASC``/``.GPS`` export).

Per the OEM7 Commands and Logs Reference Manual: a header (message name, port, sequence,
idle time, time status, GPS week, seconds of week, receiver status, …) then ``;`` and the
fields, then ``*`` and the CRC-32 of the bytes between ``#`` and ``*`` (NovAtel's
``CalculateBlockCRC32``: polynomial 0xEDB88320, no inversion). A line whose CRC does not match
is counted and left out. BESTPOS: solution status, position type, latitude, longitude, height
above mean sea level, undulation (ellipsoidal height = height + undulation), datum, the σ of
latitude, longitude and height (m), …, satellites used. BESTGNSSPOS (the GNSS-only solution of
a SPAN receiver, whose BESTPOS may be its INS's) is preferred when the log has it. Position
types: SINGLE an autonomous fix, PSRDIFF/SBAS/WAAS differential, *_INT RTK fixed, *_FLOAT RTK
float (floored as every reader's floats), PPP; INS_* types are the receiver's INS blend, no
GNSS measurement, left out. BESTVEL: horizontal speed, track over ground (° from true north),
vertical speed, at the header time less its latency field. Stamps: GPS week + seconds → UTC.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.gpstime import gps_week_tow_to_utc_ns
from navtool.io.raw import RawLog, RawStream, floor_float_fixes, gnss_columns

_LINE = re.compile(rb"#([A-Z0-9]+A),([^;]*);([^*]*)\*([0-9a-fA-F]{8})")
_HEAD = re.compile(rb"#(BEST(GNSS)?POSA|BESTVELA|INSPVAXA|INSPVAA|RAWIMUSXA|RANGEA),[A-Z0-9_]+,")
# position type → (NMEA-like quality: 1 autonomous, 2 differential, 4 RTK fixed, 5 float)
_QUALITY = {
    "SINGLE": 1, "PSRDIFF": 2, "SBAS": 2, "WAAS": 2, "PPP_CONVERGING": 1, "PPP": 2,
    "PPP_BASIC_CONVERGING": 1, "PPP_BASIC": 2, "L1_FLOAT": 5, "IONOFREE_FLOAT": 5,
    "NARROW_FLOAT": 5, "L1_INT": 4, "WIDE_INT": 4, "NARROW_INT": 4, "RTK_DIRECT_INS": 4,
}  # fmt: skip
_STATUS = {1: 0, 2: 1, 4: 2, 5: 2}


def looks_like_novatel(head: bytes) -> bool:
    return bool(_HEAD.search(head))


def _crc_table() -> list[int]:
    out = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        out.append(c)
    return out


_TABLE = _crc_table()


def crc32(data: bytes) -> int:
    """NovAtel's CRC-32 (OEM7 manual, "32-bit CRC": init 0, no final inversion)."""
    c = 0
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c


def read_novatel(path: Path) -> RawLog:
    """The GNSS fixes (and receiver velocity) of one NovAtel ASCII log as a raw stream."""
    logs: dict[str, list[tuple[int, list[str]]]] = {}
    bad = 0
    seen: set[str] = set()
    with open(path, "rb") as f:
        for line in f:
            m = _LINE.search(line)
            if m is None:
                continue
            name = m.group(1).decode()
            seen.add(name)
            body = line[m.start() + 1 : m.start(4) - 1]
            if crc32(body) != int(m.group(4), 16):
                bad += 1
                continue
            head = m.group(2).decode(errors="replace").split(",")
            try:
                week, tow = int(head[4]), float(head[5])
            except (IndexError, ValueError):
                bad += 1
                continue
            t = int(gps_week_tow_to_utc_ns(np.array([week]), np.array([tow]))[0])
            logs.setdefault(name, []).append((t, m.group(3).decode(errors="replace").split(",")))
    use = "BESTGNSSPOSA" if logs.get("BESTGNSSPOSA") else "BESTPOSA"
    rows = logs.get(use, [])
    if not rows:
        raise InputError(
            f"{path}: no BESTPOSA or BESTGNSSPOSA log with a valid CRC ({bad} damaged lines; "
            f"logs seen: {', '.join(sorted(seen)) or 'none'}): log BESTPOSA (or "
            "BESTGNSSPOSA) from the receiver"
        )
    n = len(rows)
    t_ns = np.array([t for t, _ in rows], np.int64)
    lat, lon, alt = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    cov = np.full((n, 3, 3), np.nan)
    status, sats = np.full(n, -1.0), np.full(n, -1.0)
    quality = np.zeros(n, int)
    ins = 0
    for i, (_, f) in enumerate(rows):
        try:
            if f[0] != "SOL_COMPUTED":
                continue
            q = _QUALITY.get(f[1])
            if q is None:
                ins += f[1].startswith("INS")
                continue
            lat[i], lon[i] = float(f[2]), float(f[3])
            alt[i] = float(f[4]) + float(f[5])  # MSL + undulation: ellipsoidal
            s_lat, s_lon, s_h = float(f[7]), float(f[8]), float(f[9])
            cov[i] = np.diag([s_lon**2, s_lat**2, s_h**2])
            sats[i] = float(f[14])
            quality[i], status[i] = q, _STATUS[q]
        except (IndexError, ValueError):
            bad += 1
            lat[i] = lon[i] = np.nan
    cov = floor_float_fixes(cov, quality, reported=np.ones(n, bool))
    vel, vcov = _velocity(logs.get("BESTVELA", []), t_ns)
    cols = gnss_columns(lat, lon, alt, cov, status, sats, vel, vcov)
    notes = [f"{path.name}: NovAtel {use[:-1]} fixes"]
    if bad:
        notes.append(f"{bad} damaged lines (CRC or fields): left out")
    if ins:
        notes.append(f"{ins} fixes of the receiver's INS blend (INS_* types): left out")
    log = RawLog(sources=[str(path)])
    log.streams.append(RawStream("gnss", use[:-1], f"novatel/{use}", str(path), "gps", t_ns, cols))
    log.topics_seen[use[:-1]] = f"novatel/{use}"
    log.metadata["navtool.notes"] = {"novatel": "; ".join(notes)}
    return log


def _velocity(rows, t_fix: np.ndarray):
    """ENU velocity at the fixes' stamps from BESTVEL (its own stamp less its latency), or
    (None, None)."""
    if not rows:
        return None, None
    t, v = [], []
    for tt, f in rows:
        try:
            if f[0] != "SOL_COMPUTED":
                continue
            lat_s, spd, trk, up = float(f[2]), float(f[4]), np.radians(float(f[5])), float(f[6])
        except (IndexError, ValueError):
            continue
        t.append(tt - int(round(lat_s * 1e9)))
        v.append((spd * np.sin(trk), spd * np.cos(trk), up))
    if len(t) < 2:
        return None, None
    t, v = np.asarray(t, np.int64), np.asarray(v)
    j = np.clip(np.searchsorted(t, t_fix), 1, len(t) - 1)
    near = np.minimum(np.abs(t[j] - t_fix), np.abs(t[j - 1] - t_fix)) <= 60_000_000
    vel = np.full((len(t_fix), 3), np.nan)
    for k in range(3):
        vel[near, k] = np.interp(t_fix[near], t, v[:, k])
    vcov = np.full((len(t_fix), 3, 3), np.nan)
    vcov[near] = np.diag([0.05**2, 0.05**2, 0.1**2])  # (BESTVEL gives no σ: a receiver's cm/s)
    return vel, vcov
