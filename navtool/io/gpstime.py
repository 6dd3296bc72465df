"""GPS time (week + time of week, or a GPST calendar stamp) to UTC epoch nanoseconds.

GPS time started at 1980-01-06 00:00 UTC and has no leap seconds; UTC = GPST − (GPS−UTC
offset), 18 s since 2017-01-01 (IERS Bulletin C; IS-GPS-200 §20.3.3.5.2.4). Receivers and
RTKLIB write GPST; navtool's clock is UTC, as NavSatFix stamps and NMEA are.
"""

from __future__ import annotations

import datetime as dt

import numpy as np

GPS_EPOCH_S = int(dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc).timestamp())
WEEK_S = 604800
# (first UTC second the offset holds, GPS − UTC in s)
_LEAPS = (
    (dt.datetime(2017, 1, 1, tzinfo=dt.timezone.utc), 18),
    (dt.datetime(2015, 7, 1, tzinfo=dt.timezone.utc), 17),
    (dt.datetime(2012, 7, 1, tzinfo=dt.timezone.utc), 16),
    (dt.datetime(2009, 1, 1, tzinfo=dt.timezone.utc), 15),
    (dt.datetime(2006, 1, 1, tzinfo=dt.timezone.utc), 14),
    (dt.datetime(1999, 1, 1, tzinfo=dt.timezone.utc), 13),
)


def leap_s(gps_epoch_s: float) -> int:
    """GPS − UTC (s) at a GPS time given as seconds since the Unix epoch (GPST scale)."""
    for start, off in _LEAPS:
        if gps_epoch_s - off >= start.timestamp():
            return off
    return 13


def gps_week_tow_to_utc_ns(week, tow_s) -> np.ndarray:
    """int64 UTC epoch ns of GPS week numbers (full, not modulo 1024) and seconds of week
    (the GPS − UTC offset of the first one: a log is not split at a leap second)."""
    week = np.atleast_1d(np.asarray(week, np.int64))
    tow = np.atleast_1d(np.asarray(tow_s, float))
    whole = np.floor(tow)
    frac_ns = np.round((tow - whole) * 1e9).astype(np.int64)
    gps_s = GPS_EPOCH_S + week * WEEK_S + whole.astype(np.int64)
    off = leap_s(float(gps_s[0])) if len(gps_s) else 18
    return (gps_s - off) * 1_000_000_000 + frac_ns


def gpst_to_utc_ns(gpst_ns: np.ndarray) -> np.ndarray:
    """int64 UTC epoch ns from GPST epoch ns (a calendar stamp read in the GPST scale)."""
    gpst_ns = np.asarray(gpst_ns, np.int64)
    if gpst_ns.size == 0:
        return gpst_ns
    off = leap_s(float(gpst_ns.flat[0]) * 1e-9)
    return gpst_ns - off * 1_000_000_000
