"""NMEA 0183 GNSS logs through pynmeagps: GGA (position, fix quality, satellites, HDOP), RMC
(date, speed, course), GST (position σ), VTG (speed, course) into one GNSS stream.

NMEA 0183 v4.11 sentence definitions (as pynmeagps implements them). Per epoch (the UTC time
of day the sentences share): position from GGA with ellipsoidal height = MSL altitude +
geoid separation (WGS-84, as sensor_msgs/NavSatFix); σ from GST's latitude/longitude/
altitude errors when the receiver sends it, else HDOP × a range error by fix quality
(``navtool.io.raw.UERE_BY_QUALITY_M``: an RTK fixed fix is centimetres, an autonomous one
metres; a note says so); fix quality 0 = none → no fix, 2 DGPS/SBAS, 4/5 RTK fixed/float,
6–8 (dead reckoning, manual, simulator) no GNSS fix; horizontal velocity from RMC
(knots, true course) or VTG (km/h), vertical unknown (large σ). The date comes from RMC; a
log without any RMC has no date, and the fixes are stamped on 1970-01-01 with a note. A log
of RMC without GGA (a dashcam's, a simple tracker's) gives 2-D fixes: no height (NaN), σ
measured from their scatter by the fusion, the quality from RMC's mode indicator. Unicore's
high-precision GGAH/RMCH/GSTH/VTGH are read as GGA/RMC/GST/VTG.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import (
    UERE_BY_QUALITY_M,
    RawLog,
    RawStream,
    floor_float_fixes,
    gnss_columns,
    sigma_from_gga_quality,
    status_from_gga_quality,
)

KNOT_MPS = 1852.0 / 3600.0
QUALITY_NAME = {1: "GPS", 2: "DGPS", 3: "PPS", 4: "RTK fixed", 5: "RTK float"}
SPEED_SIGMA_MPS = 0.2


def _reader(f, errors: list | None = None):
    try:
        from pynmeagps import VALCKSUM, NMEAReader
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("reading NMEA needs pynmeagps: pip install 'navtool[nmea]'") from exc
    # a sentence whose checksum does not match is a line garbled on the wire or on disk (a
    # changed digit would move the fix silently): counted as unreadable, not used
    if errors is None:
        return NMEAReader(f, quitonerror=0, validate=VALCKSUM)
    # quitonerror=1 with a handler: each refused line reported to it, the reading goes on
    return NMEAReader(f, quitonerror=1, validate=VALCKSUM, errorhandler=errors.append)


def read_nmea(path: Path) -> RawLog:
    """Fixes of one NMEA log as a raw GNSS stream (epoch ns, ENU velocity, SI)."""
    refused: list = []  # lines the reader refused (a checksum that does not match, ...)
    with open(path, "rb") as f:
        items = ((None, m) for _raw, m in _reader(f, refused))
        stream, notes = _stream(items, refused, str(path), path.name, str(path), "nmea")
    log = RawLog(sources=[str(path)])
    log.topics_seen["nmea"] = stream.msgtype
    log.streams.append(stream)
    if notes:
        log.metadata["navtool.notes"] = {"nmea": "; ".join(notes)}
    return log


def sentence_stream(
    sentences: list[str], stamps_ns: np.ndarray, topic: str, source: str
) -> tuple[RawStream, list[str]]:
    """Fixes from NMEA sentences recorded one per message (a ROS bag's nmea_msgs/Sentence
    topic, as nmea_navsat_driver and most receiver drivers publish them), each epoch stamped
    with the recorder's stamp of its first sentence (the same clock as the log's other
    topics; the sentences' UTC time only groups them). Returns the stream and its notes."""
    try:
        from pynmeagps import VALCKSUM, NMEAReader
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("reading NMEA needs pynmeagps: pip install 'navtool[nmea]'") from exc

    refused: list = []

    def items():
        for t, text in zip(stamps_ns.tolist(), sentences):
            for line in str(text).splitlines():
                line = line.strip()
                if not line:
                    continue
                try:
                    yield int(t), NMEAReader.parse(line, validate=VALCKSUM)
                except Exception as exc:  # noqa: BLE001 - pynmeagps raises several kinds
                    refused.append(exc)

    return _stream(items(), refused, f"{source}: topic {topic}", topic, source, topic)


def _stream(items, refused: list, where: str, name: str, source: str, topic: str):
    """The GNSS stream of NMEA messages ``items`` ((recorder stamp ns or None, message));
    stamped on the recorder's clock when it gives one, else on the sentences' UTC. ``where``
    starts the errors, ``name`` the notes."""
    epochs: dict[dt.time, dict] = {}
    order: list[dt.time] = []
    day: dt.date | None = None
    bad = 0
    seen_ids: set[str] = set()
    untimed = 0  # GGA/RMC without a time: a receiver before its first fix
    stamped = False
    for stamp, m in items:
        if m is None or not hasattr(m, "msgID"):
            bad += 1
            continue
        seen_ids.add(str(getattr(m, "talker", "")) + str(m.msgID))
        t = getattr(m, "time", None)
        if not isinstance(t, dt.time):
            untimed += m.msgID[:3] in ("GGA", "RMC")
            continue
        e = epochs.get(t)
        if e is None:
            e = epochs[t] = {}
            order.append(t)
            if stamp is not None:
                e["stamp"], stamped = stamp, True
        mid = m.msgID
        if mid in ("GGAH", "RMCH", "GSTH", "VTGH"):  # Unicore's high-precision variants
            mid = mid[:3]
        if mid == "GGA":
            e["gga"] = m
        elif mid == "RMC":
            e["rmc"] = m
            if isinstance(getattr(m, "date", None), dt.date):
                day = day or m.date
                e["date"] = m.date
        elif mid == "GST":
            e["gst"] = m
        elif mid == "VTG":
            e["vtg"] = m
    bad += len(refused)
    fixes = [t for t in order if "gga" in epochs[t]]
    notes = []
    if not fixes:
        # RMC alone (a dashcam's or a simple tracker's log): positions without a height,
        # fused as 2-D fixes
        fixes = [t for t in order if "rmc" in epochs[t]]
        if fixes:
            notes.append(
                f"{name}: no GGA sentence: positions from RMC, which has no height "
                "(2-D fixes: the height is left to the IMU) and no accuracy (σ measured "
                "from the fixes' scatter)"
            )
    if not fixes and untimed:
        raise InputError(
            f"{where}: {untimed} GGA/RMC sentences, none with a time or a position (the "
            "receiver had no fix yet): nothing to fuse; log after the receiver has a fix"
        )
    if not fixes:
        seen = sorted(seen_ids)
        raise InputError(
            f"{where}: no NMEA GGA or RMC sentence (position) found ({bad} unreadable lines; "
            f"sentences seen: {', '.join(seen[:12]) or 'none'}); navtool needs GGA "
            "(optionally with RMC/GST/VTG) or RMC"
        )
    if bad:
        notes.append(
            f"{name}: {bad} unreadable lines (garbled, or their checksum does not match): left out"
        )
    if day is None:
        if not stamped:
            notes.append(f"{name}: no RMC sentence, so no date: fixes stamped on 1970-01-01")
        day = dt.date(1970, 1, 1)
    n = len(fixes)
    t_ns = np.zeros(n, np.int64)
    lat, lon, alt = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    cov = np.full((n, 3, 3), np.nan)
    status, sats = np.full(n, -1.0), np.full(n, -1.0)
    vel = np.full((n, 3), np.nan)
    vcov = np.full((n, 3, 3), np.nan)
    quality = np.zeros(n, int)
    from_hdop = np.zeros(n, bool)
    cur, last = day, None
    damaged = 0
    for i, t in enumerate(fixes):
        e = epochs[t]
        if "date" in e:
            cur = e["date"]
        elif last is not None and t < last:  # midnight passed without an RMC
            cur = cur + dt.timedelta(days=1)
        last = t
        stamp = dt.datetime.combine(cur, t, tzinfo=dt.timezone.utc)
        t_ns[i] = int(stamp.timestamp()) * 1_000_000_000 + t.microsecond * 1000
        if stamped:
            t_ns[i] = e.get("stamp", t_ns[i])
        try:
            from_hdop[i] = _fix(e, i, lat, lon, alt, cov, status, sats, vel, vcov, quality)
        except (AttributeError, TypeError, ValueError):  # a sentence garbled on the line
            damaged += 1
            lat[i] = lon[i] = alt[i] = np.nan
            cov[i], vel[i], vcov[i], status[i], sats[i] = np.nan, np.nan, np.nan, -1.0, -1.0
    if damaged:
        notes.append(f"{name}: {damaged} fixes with garbled sentences: left out")
    no_gst = int(from_hdop.sum())
    if no_gst:
        used = sorted({int(q) for q in quality[from_hdop]})
        uere = ", ".join(
            f"{QUALITY_NAME.get(q, q)} {UERE_BY_QUALITY_M.get(q, 2.0):g} m" for q in used
        )
        notes.append(f"{name}: {no_gst} fixes without GST: σ = HDOP × ({uere}) per axis")
    dr = int(np.isin(quality, (6, 7, 8)).sum())
    if dr:
        notes.append(
            f"{name}: {dr} fixes of GGA quality 6–8 (the receiver's dead reckoning, "
            "manual or simulated): no GNSS measurement, left out"
        )
    has_vel = np.isfinite(vel).any()
    cov = floor_float_fixes(cov, quality, reported=~from_hdop.astype(bool))
    cols = gnss_columns(
        lat, lon, alt, cov, status, sats, vel if has_vel else None, vcov if has_vel else None
    )
    kind = "nmea/GGA" if any("gga" in epochs[t] for t in fixes) else "nmea/RMC"
    return RawStream("gnss", topic, kind, source, "gps", t_ns, cols), notes


def _fix(e: dict, i: int, lat, lon, alt, cov, status, sats, vel, vcov, quality) -> int:
    """Row ``i`` of the GNSS columns from one epoch's sentences (``e``: GGA, RMC, GST, VTG);
    1 when its σ came from HDOP and the fix quality (no GST), else 0. A garbled sentence (a
    field missing or not a number) raises AttributeError / ValueError."""
    from_hdop = 0
    if "gga" not in e:
        return _rmc_fix(e["rmc"], i, lat, lon, alt, cov, status, vel, vcov, quality)
    g = e["gga"]
    q = int(g.quality or 0) if str(g.quality).strip() != "" else 0
    quality[i] = q
    if q == 0 or g.lat == "" or g.lon == "":
        return 0
    status[i] = status_from_gga_quality(q)
    sats[i] = float(g.numSV) if g.numSV != "" else -1.0
    lat[i], lon[i] = float(g.lat), float(g.lon)
    sep = float(g.sep) if g.sep != "" else 0.0
    alt[i] = (float(g.alt) if g.alt != "" else np.nan) + sep
    gst = e.get("gst")
    if gst is not None and gst.stdLat != "" and gst.stdLong != "":
        sv = float(gst.stdAlt) if gst.stdAlt != "" else 2 * float(gst.stdLat)
        cov[i] = np.diag([float(gst.stdLong) ** 2, float(gst.stdLat) ** 2, sv * sv])
    elif g.HDOP != "":
        from_hdop = 1
        s = float(sigma_from_gga_quality(q, float(g.HDOP)))
        cov[i] = np.diag([s * s, s * s, 4 * s * s])
    spd = crs = None
    r, v = e.get("rmc"), e.get("vtg")
    if r is not None and r.spd != "" and r.status == "A":
        spd, crs = float(r.spd) * KNOT_MPS, r.cog
    elif v is not None and getattr(v, "sogk", "") != "":
        spd, crs = float(v.sogk) / 3.6, getattr(v, "cogt", "")
    if spd is not None:
        c = np.radians(float(crs)) if crs != "" else 0.0
        vel[i] = [spd * np.sin(c), spd * np.cos(c), 0.0] if crs != "" or spd < 0.1 else np.nan
        vcov[i] = np.diag([SPEED_SIGMA_MPS**2, SPEED_SIGMA_MPS**2, 100.0])
    return from_hdop


# RMC's mode indicator (NMEA 0183 v2.3+): A autonomous, D differential, F RTK float, R RTK
# fixed, P precise; E (estimated, dead reckoning), M (manual), S (simulator), N: no fix. As
# a GGA quality
RMC_MODE_QUALITY = {"A": 1, "D": 2, "P": 3, "R": 4, "F": 5}


def _rmc_fix(r, i: int, lat, lon, alt, cov, status, vel, vcov, quality) -> int:
    """Row ``i`` from an RMC sentence alone: latitude/longitude, no height (NaN: a 2-D fix),
    no σ (NaN: measured later), velocity from speed and course. 0 (σ not from HDOP)."""
    mode = str(getattr(r, "posMode", "") or "A").strip() or "A"
    if r.status != "A" or r.lat == "" or r.lon == "" or mode not in RMC_MODE_QUALITY:
        return 0
    q = RMC_MODE_QUALITY[mode]
    quality[i] = q
    status[i] = status_from_gga_quality(q)
    lat[i], lon[i] = float(r.lat), float(r.lon)
    alt[i] = np.nan
    if r.spd != "":
        spd = float(r.spd) * KNOT_MPS
        if r.cog != "":
            c = np.radians(float(r.cog))
            vel[i] = [spd * np.sin(c), spd * np.cos(c), 0.0]
        elif spd < 0.1:
            vel[i] = 0.0
        vcov[i] = np.diag([SPEED_SIGMA_MPS**2, SPEED_SIGMA_MPS**2, 100.0])
    return 0
