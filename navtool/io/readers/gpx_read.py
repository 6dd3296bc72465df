"""GPX 1.0/1.1 tracks (topografix.com/GPX/1/1): the track points (``trkpt``: WGS-84
latitude/longitude attributes, ``ele``, ``time``) of a phone app, a sports watch or a
tracker as one GNSS stream. ``ele`` is "the elevation of the point", which trackers write
above mean sea level as they display it: taken as the fixes' height as it is (the geoid's
tens of metres are a constant offset of the output's heights; said in a note); a point
without one is a 2-D fix. σ: HDOP/VDOP × a GPS range error when the points carry them
(``hdop``/``vdop``), else unknown (measured by the fusion from their scatter). ``fix`` none →
no fix, dgps → differential. Speed and course, when GPX 1.0 or an extension gives them
(``speed`` m/s, ``course`` deg), as the receiver's velocity. Routes and waypoints (``rte``,
``wpt``) are planned points, not measurements: left out."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import UERE_BY_QUALITY_M, RawLog, RawStream, gnss_columns

SPEED_SIGMA_MPS = 0.3


def looks_like_gpx(head: bytes) -> bool:
    text = head[:2048].lstrip(b"\xef\xbb\xbf").lstrip()
    return text.startswith(b"<") and b"<gpx" in head[:4096]


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _time_ns(text: str) -> int | None:
    """ISO 8601 (``2024-05-01T10:00:00Z``, fractions, offsets) → UTC epoch ns."""
    s = text.strip().replace("Z", "+00:00")
    try:
        t = dt.datetime.fromisoformat(s)
    except ValueError:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.timezone.utc)  # GPX times are UTC
    return int(round(t.timestamp() * 1e6)) * 1000


def read_gpx(path: Path) -> RawLog:
    """The track points of one GPX file as a raw GNSS stream."""
    rows = []
    planned = 0
    try:
        for _, el in ET.iterparse(path, events=("end",)):
            tag = _local(el.tag)
            if tag in ("rtept", "wpt"):
                planned += 1
                el.clear()
            elif tag == "trkpt":
                rows.append(_point(el))
                el.clear()
    except ET.ParseError as exc:
        raise InputError(f"{path}: a GPX file that does not parse as XML ({exc})") from exc
    if not rows:
        what = f" ({planned} route or waypoints: planned, not measured)" if planned else ""
        raise InputError(f"{path}: a GPX file without track points (trkpt){what}")
    timed = [r for r in rows if r["t"] is not None]
    if not timed:
        raise InputError(
            f"{path}: its {len(rows)} track points carry no <time>: a drawn or exported path, "
            "not a recording; navtool needs the points' times"
        )
    timed.sort(key=lambda r: r["t"])
    n = len(timed)
    t = np.array([r["t"] for r in timed], np.int64)
    lat = np.array([r["lat"] for r in timed])
    lon = np.array([r["lon"] for r in timed])
    alt = np.array([r["ele"] for r in timed])
    quality = np.array([r["q"] for r in timed])
    hdop = np.array([r["hdop"] for r in timed])
    vdop = np.array([r["vdop"] for r in timed])
    cov = np.full((n, 3, 3), np.nan)
    have = np.isfinite(hdop)
    if have.any():
        u = np.array([UERE_BY_QUALITY_M.get(int(q), 2.0) for q in quality[have]])
        sh = u * hdop[have]
        sv = np.where(np.isfinite(vdop[have]), u * vdop[have], 2.0 * sh)
        c = np.zeros((int(have.sum()), 3, 3))
        c[:, 0, 0] = c[:, 1, 1] = sh**2
        c[:, 2, 2] = sv**2
        cov[have] = c
    status = np.where(quality == 0, -1.0, np.where(quality == 2, 1.0, 0.0))
    spd = np.array([r["speed"] for r in timed])
    crs = np.array([r["course"] for r in timed])
    vel = vcov = None
    mv = np.isfinite(spd) & np.isfinite(crs)
    if mv.any():
        vel = np.full((n, 3), np.nan)
        c = np.radians(crs[mv])
        vel[mv] = np.c_[spd[mv] * np.sin(c), spd[mv] * np.cos(c), np.zeros(mv.sum())]
        vcov = np.full((n, 3, 3), np.nan)
        vcov[mv] = np.diag([SPEED_SIGMA_MPS**2, SPEED_SIGMA_MPS**2, 100.0])
    cols = gnss_columns(lat, lon, alt, cov, status, np.array([r["sat"] for r in timed]),
                        vel, vcov)  # fmt: skip
    log = RawLog(sources=[str(path)])
    log.topics_seen["gpx"] = "gpx/trkpt"
    log.streams.append(RawStream("gnss", "gpx", "gpx/trkpt", str(path), "gps", t, cols))
    notes = [f"{path.name}: GPX track, {n} points (ele taken as the fixes' height)"]
    if len(rows) > n:
        notes.append(f"{len(rows) - n} points without <time> left out")
    if not have.all():
        notes.append(f"{int((~have).sum())} points without HDOP: σ measured from their scatter")
    log.metadata["navtool.notes"] = {"gpx": "; ".join(notes)}
    return log


def _point(el) -> dict:
    """One trkpt's values (NaN / None where absent)."""

    def num(v) -> float:
        try:
            return float(v)
        except (TypeError, ValueError):
            return np.nan

    r = {
        "lat": num(el.get("lat")), "lon": num(el.get("lon")), "ele": np.nan, "t": None,
        "hdop": np.nan, "vdop": np.nan, "q": 1, "sat": -1.0, "speed": np.nan,
        "course": np.nan,
    }  # fmt: skip
    for child in el.iter():
        tag, text = _local(child.tag), (child.text or "").strip()
        if tag == "ele":
            r["ele"] = num(text)
        elif tag == "time":
            r["t"] = _time_ns(text)
        elif tag in ("hdop", "vdop"):
            r[tag] = num(text)
        elif tag == "sat":
            r["sat"] = num(text)
        elif tag == "fix":
            r["q"] = {"none": 0, "dgps": 2, "pps": 3}.get(text.lower(), 1)
        elif tag == "speed":
            r["speed"] = num(text)
        elif tag in ("course", "bearing"):
            r["course"] = num(text)
    if not (np.isfinite(r["lat"]) and np.isfinite(r["lon"])):
        r["q"] = 0
    return r
