"""Reading CSV logs through a documented column mapping (the ``[csv]`` table of a mapping).

Mapping keys (TOML)::

    [csv]
    delimiter = ","                                      # optional; "whitespace": runs of spaces
    time = { column = "Time (s)", unit = "s" }           # s | ms | us | ns, relative or epoch
# (unit = "iso": ISO 8601 date-times, 2024-05-01 12:00:00.125 — UTC unless they say Z/±hh:mm;
    #  with date = "Date": a date column beside a time-of-day one;
    #  unit = "tod": a time of day, 14:02:11.250, without a date — seconds from midnight)
    # (clock = "gpst": seconds since 1970 on the GPS scale, as RTKLIB's tools write: → UTC)
    # a CSV without a header row: columns by their number from 1 (columns = [2, 3, 4])
    # or: time = { sec = "stamp_sec", nanosec = "stamp_nanosec" }
    # or: time = { column = "sample", rate_hz = 204.8 }  (a sample counter at a known rate)
    # or: time = { index = true, rate_hz = 100 }         (the row number: no time column)
    # or: time = { gps_week = "week", gps_tow = "tow_s" } (GPS time: turned into UTC)

    [csv.imu]                                            # each sensor table is optional
    time = { sec = "...", nanosec = "..." }              # a sensor may have its own time columns
    accel = { columns = ["ax", "ay", "az"], unit = "g" }         # m/s^2 | g | mg | counts:LSB/g
    gyro = { columns = ["gx", "gy", "gz"], unit = "deg/s" }      # rad/s | deg/s | counts:LSB/dps
    # increments per sample (Δθ, Δv: KF-GINS, navigation-grade IMUs): increment = true with
    # the integral's unit, gyro = { columns = [...], unit = "rad", increment = true } and
    # accel = { columns = [...], unit = "m/s", increment = true }
    orientation = { columns = ["qx", "qy", "qz", "qw"] }         # optional
    axes = "flu"                                         # flu (ROS) | frd (NED-style devices)

    [csv.mag]
    field = { columns = ["mx", "my", "mz"], unit = "uT" }        # T | uT | nT | gauss | mG
    held = true       # device updates slower than the rows: keep rows where the value changes

    [csv.gnss]
    lat = "latitude"                                     # degrees; or { column = ...,
                                                         # unit = "rad" | "1e-7deg" | "ddmm" }
    lon = "longitude"
    alt = "altitude"                                     # m, optional
    sats = "num_sats"                                    # optional satellites used
    sigma_m = 2.5                                        # 1-σ horizontal when no covariance
                                                         # (default: by fix_quality, else 2.5)
    sigma_h = { column = "hacc", unit = "mm" }           # per row: horizontal σ per axis
                                                     # (scale = 0.66: a phone's 68 % radius)
    sigma_up = { column = "vacc", unit = "mm" }          # per row: vertical σ
    var_h = "cov0"; var_up = "cov8"                      # or variances, m² (NavSatFix)
    fix_quality = "quality"                              # NMEA 0/1/2/4/5 (0: no fix)
    vel = { columns = ["ve", "vn", "vu"], unit = "m/s" } # receiver velocity, ENU ...
    vel_frame = "ned"                                    # ... or NED columns
    vel_sigma = "sacc"                                   # per row speed σ (or a number)

    [csv.wheel]
    speed = { column = "v", unit = "km/h" }              # m/s | km/h | mph
    steering = { column = "delta", unit = "deg" }        # rad | deg, optional

Several files of one log (an accelerometer and a gyroscope written apart): a table per file,
its keys over the common ones, and one IMU joined from them on the faster one's stamps::

    [csv.files."acc.csv"]
    time = { column = "t", unit = "s" }
    imu = { accel = { columns = ["x", "y", "z"], unit = "g" } }
    [csv.files."gyro.csv"]
    time = { column = "t", unit = "s" }
    imu = { gyro = { columns = ["x", "y", "z"], unit = "deg/s" } }

A row whose columns of a sensor are all empty is not a sample of that sensor (sensors logged
at different rates in one table). A row with some but not all of them, or a literal NaN, is
invalid: an error, or dropped and counted with ``--drop-invalid``.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import ConfigError, DataError, InputError
from navtool.io.raw import RawLog, RawStream
from navtool.io.sniff import text_encoding
from navtool.io.units import factor, latlon_degrees

_FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
# body FLU→FRD is a rotation of π about x; world ENU→NED swaps x/y and flips z
_Q_FRD_FLU = Rotation.from_matrix(_FRD_TO_FLU)
_Q_ENU_NED = Rotation.from_matrix(np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]]))


class _Table:
    def __init__(self, path: Path, delimiter: str):
        try:
            with open(path, newline="", encoding=text_encoding(path)) as f:
                lines = [ln for ln in f if not ln.lstrip().startswith("//")]  # (Xsens notes)
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not a text CSV file") from exc
        # a file cut off in the middle of its last line (a logger killed, a copy interrupted)
        cut = bool(lines) and not lines[-1].endswith(("\n", "\r"))
        try:
            if delimiter in (" ", "whitespace"):  # columns aligned by runs of spaces/tabs
                rows = [ln.split() for ln in lines]
            else:
                rows = list(csv.reader(lines, delimiter=delimiter))
        except csv.Error as exc:  # a damaged file: a quote left open, a line of 128 kB ...
            raise InputError(f"{path}: not a readable CSV file ({exc}); damaged?") from exc
        if not rows:
            raise InputError(f"{path}: empty CSV file")
        self.path = path
        rows = _header_first(rows)
        self.header = [h.strip() for h in rows[0]]
        body = [r for r in rows[1:] if r]
        # no header row (a raw logger's, an Arduino's: the first row is numbers): the columns
        # are named by their number from 1, as a mapping gives them (columns = [2, 3, 4])
        self.headerless = bool(self.header) and all(_number(h) for h in self.header)
        self.note = ""
        if self.headerless:
            body = [r for r in rows if r]
            # a logger started inside a line (a serial port opened mid-record) leaves a first
            # row short of the rest: it would set the columns (7 read as 6), so it goes, said
            nxt = [len(r) for r in body[1:21]]
            if len(nxt) >= 5 and len(body[0]) < min(nxt) and len(set(nxt)) == 1:
                self.note = (
                    f"{path.name}: its first row has {len(body[0])} cells where the rows "
                    f"after it have {nxt[0]} (a logger started inside a line): left out"
                )
                body = body[1:]
            self.header = [str(i + 1) for i in range(len(body[0]))]
        width = len(self.header)
        if cut and len(body) > 1 and _cut_row(body, width):
            # its last row's missing cells would be NaN ("fix the source") or, cut inside a
            # number, a wrong value ("2.549e-0" of 2.549e-05): the row is left out, said
            n = len(body[-1])
            body = body[:-1]
            self.note = (self.note + "; " if self.note else "") + (
                f"{path.name}: its last row is cut off (no line end"
                + (f", {n} of {width} cells" if n < width else "")
                + "): left out; the rows before it are read"
            )
        if not body:
            raise InputError(f"{path}: a header and no rows of data (truncated or empty export?)")
        # a decimal comma (a European spreadsheet's or Phyphox's export, ';'-separated):
        # "0,0123" is 0.0123 when no cell of the first rows has a decimal point
        comma = delimiter == ";" and _decimal_comma(body[:50])
        self.cells = np.full((len(body), width), "", dtype=object)
        for i, r in enumerate(body):
            r = r[:width]
            self.cells[i, : len(r)] = [
                c.strip().replace(",", ".") if comma else c.strip() for c in r
            ]

    def index(self, name: str | int, what: str) -> int:
        """A column's place: by its name (with or without the ``[unit]`` a row of units gave
        it), or its number from 1 in a CSV without a header; a missing one is a clear
        error."""
        name = str(name)
        if name in self.header:
            return self.header.index(name)
        bare = [h.split(" [", 1)[0] for h in self.header]
        if name in bare:
            return bare.index(name)
        raise DataError(
            f"{self.path}: column '{name}' ({what}) not found; columns are: "
            + ", ".join(self.header[:30])
        )

    def col(self, name: str | int, what: str) -> tuple[np.ndarray, np.ndarray]:
        """(float values, empty mask) of a column (``index``)."""
        raw = self.cells[:, self.index(name, what)]
        empty = raw == ""
        vals = np.full(len(raw), np.nan)
        try:
            vals[~empty] = np.array(raw[~empty], dtype=float)
        except ValueError as exc:
            raise DataError(f"{self.path}: column '{name}' holds non-numeric text ({exc})") from exc
        return vals, empty


def _time(tab: _Table, spec: dict | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    if not spec:
        raise ConfigError(f"{tab.path}: mapping gives no time column for {what}")
    if "sec" in spec:
        s, es = tab.col(spec["sec"], f"{what} time seconds")
        ns, en = (
            tab.col(spec.get("nanosec", spec["sec"]), f"{what} time nanoseconds")
            if "nanosec" in spec
            else (np.zeros_like(s), np.zeros_like(es))
        )
        empty = es | en
        t = np.where(
            empty,
            0,
            np.round(np.nan_to_num(s)).astype(np.int64) * 1_000_000_000
            + np.round(np.nan_to_num(ns)).astype(np.int64),
        )
        return t, empty
    if "gps_week" in spec or "gps_tow" in spec:
        # GPS week + time of week (s), as receivers and RTKLIB's tools write them: GPST,
        # turned into UTC (navtool/io/gpstime.py)
        from navtool.io.gpstime import gps_week_tow_to_utc_ns

        if "gps_week" not in spec or "gps_tow" not in spec:
            raise ConfigError(f"{tab.path}: [csv] time needs both gps_week and gps_tow columns")
        wk, ew = tab.col(spec["gps_week"], f"{what} GPS week")
        tow, et = tab.col(spec["gps_tow"], f"{what} GPS time of week")
        empty = ew | et
        t = gps_week_tow_to_utc_ns(np.nan_to_num(wk), np.nan_to_num(tow))
        return np.where(empty, 0, t), empty
    if "rate_hz" in spec:
        # a sample counter (or the row number) at a known rate: loggers of raw sensor data
        # often write no clock at all
        rate = spec["rate_hz"]
        if not isinstance(rate, (int, float)) or not rate > 0:
            raise ConfigError(f"{tab.path}: [csv] time rate_hz = {rate!r}: a rate in Hz > 0")
        if spec.get("index"):
            n = len(tab.cells)
            return np.round(np.arange(n) * (1e9 / rate)).astype(np.int64), np.zeros(n, bool)
        v, empty = tab.col(spec["column"], f"{what} sample counter")
        return np.where(empty, 0, np.round(np.nan_to_num(v) * (1e9 / rate)).astype(np.int64)), empty
    if "column" not in spec:
        raise ConfigError(
            f"{tab.path}: [csv] time needs column (+ unit), sec (+ nanosec), column + rate_hz "
            "(a sample counter), index = true + rate_hz, or gps_week + gps_tow"
        )
    if spec.get("unit") == "iso":  # ISO 8601 date-times (pandas' to_csv, many loggers)
        raw = tab.cells[:, tab.index(spec["column"], f"{what} time")]
        if spec.get("date"):  # a date column beside a time-of-day one (a logger's pair)
            day = tab.cells[:, tab.index(spec["date"], f"{what} date")]
            raw = np.char.add(np.char.add(np.asarray(day, str), "T"), np.asarray(raw, str))
        return iso_times_ns(raw, f"{tab.path}: {what} time column {spec['column']!r}")
    if spec.get("unit") == "tod":  # a time of day without a date (a logger's clock)
        raw = tab.cells[:, tab.index(spec["column"], f"{what} time")]
        return time_of_day_ns(raw, f"{tab.path}: {what} time column {spec['column']!r}")
    v, empty = tab.col(spec["column"], f"{what} time")
    f = factor("time", spec.get("unit", "s"))
    clock = spec.get("clock", "utc")
    if clock not in ("utc", "gpst"):
        raise ConfigError(f'{tab.path}: [csv] time clock = {clock!r}: "utc" (default) or "gpst"')
    t = None
    if f == 1.0:  # integer nanoseconds since 1970 are beyond a double's 2^53: read them exact
        raw = tab.cells[:, tab.index(spec["column"], f"{what} time")]
        try:
            t = np.where(empty, 0, np.array(np.where(empty, "0", raw), dtype=np.int64))
        except ValueError:  # not integers (1.5e18): as floats
            pass
    if t is None:
        t = np.where(empty, 0, np.round(np.nan_to_num(v) * f).astype(np.int64))
    if clock == "gpst":
        # seconds since 1970 on the GPS time scale (RTKLIB's gtime_t, its tools' CSVs): UTC is
        # the leap seconds behind
        from navtool.io.gpstime import gpst_to_utc_ns

        t = np.where(empty, 0, gpst_to_utc_ns(t))
    return t, empty


def iso_times_ns(raw: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """ISO 8601 date-time cells → (int64 ns since 1970 UTC, empty mask). An offset (``Z``,
    ``+02:00``) is honoured; a time without one is taken as UTC (said by the caller)."""
    from datetime import datetime, timezone

    cells = np.char.strip(np.asarray(raw, dtype=str))
    empty = cells == ""
    zoned = np.char.endswith(cells, "Z") | (np.char.rfind(cells, "+") > 10)
    zoned |= np.char.rfind(cells, "-") > 10
    t = np.zeros(len(cells), np.int64)
    plain = ~empty & ~zoned
    try:
        if plain.any():
            t[plain] = np.array(np.char.replace(cells[plain], " ", "T"), "datetime64[ns]").astype(
                np.int64
            )
        for i in np.nonzero(~empty & zoned)[0]:
            d = datetime.fromisoformat(str(cells[i]).replace("Z", "+00:00"))
            if d.tzinfo is None:
                d = d.replace(tzinfo=timezone.utc)
            t[i] = round(d.timestamp() * 1e6) * 1000
    except ValueError as exc:
        raise ConfigError(f"{where}: not ISO 8601 date-times ({exc})") from None
    return np.where(empty, 0, t), empty


def time_of_day_ns(raw: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Time-of-day cells (``HH:MM:SS[.fff]``) → (int64 ns from midnight, empty mask); a log
    running past midnight goes on into the next day (a step back of over 12 h)."""
    cells = np.char.strip(np.asarray(raw, dtype=str))
    empty = cells == ""
    t = np.zeros(len(cells), np.int64)
    try:
        for i in np.nonzero(~empty)[0]:
            h, m, sec = str(cells[i]).split(":")
            t[i] = (int(h) * 3600 + int(m) * 60) * 1_000_000_000 + round(float(sec) * 1e9)
    except ValueError:
        raise ConfigError(f"{where}: not times of day HH:MM:SS ({cells[i]!r})") from None
    full = np.nonzero(~empty)[0]
    back = np.diff(t[full]) < -43_200 * 1_000_000_000
    t[full] += np.r_[0, np.cumsum(back)] * 86_400 * 1_000_000_000
    return np.where(empty, 0, t), empty


def folder_clock(folder: Path) -> list[tuple[float, int]] | None:
    """A phyphox export's clock (``meta/time.csv``: each START's experiment time, s, and
    system time, Unix s): [(experiment time s, Unix ns at it)], or None. Its CSVs' ``Time
    (s)`` runs from the experiment's start and over its pauses; each START puts what follows
    on UTC."""
    f = folder / "meta" / "time.csv"
    if not f.is_file():
        return None
    try:
        rows = list(csv.reader(f.read_text(encoding="utf-8-sig").splitlines()))
        head = [h.strip().lower() for h in rows[0]]
        ie, ix, isys = head.index("event"), head.index("experiment time"), head.index("system time")
        out = [
            (float(r[ix]), round(float(r[isys]) * 1e9))
            for r in rows[1:]
            if len(r) > max(ie, ix, isys) and r[ie].strip().upper() == "START"
        ]
    except (ValueError, IndexError, OSError):
        return None
    return sorted(out) or None


def on_folder_clock(raw: RawStream, clock: list[tuple[float, int]]) -> None:
    """``raw``'s stamps (ns from the experiment's start) moved onto UTC by ``clock``
    (``folder_clock``), in place."""
    t = np.asarray(raw.t_ns, np.int64)
    out = t.copy()
    for exp_s, sys_ns in clock:  # each START's offset from its experiment time on
        m = t >= round(exp_s * 1e9) - 1
        out[m] = t[m] + (sys_ns - round(exp_s * 1e9))
    raw.t_ns = out


def _intervals(t_ns: np.ndarray) -> np.ndarray:
    """Each sample's interval from the previous one, s (the first: its next's)."""
    d = np.diff(np.asarray(t_ns, np.int64)) * 1e-9
    if not len(d):
        return np.ones(len(t_ns))
    d = np.r_[d[0], d]
    med = float(np.median(d[d > 0])) if (d > 0).any() else 1.0
    return np.where(d > 0, d, med)


_UNIT_CELL = re.compile(r"[\[(]?[A-Za-zµ°%/^*·.\-\s²³0-9]{1,16}[\])]?")


def _data_row(r: list[str]) -> bool:
    cells = [c for c in r if c.strip()]
    return len(cells) >= 2 and all(_number(c) for c in cells)


def _header_first(rows: list[list[str]]) -> list[list[str]]:
    """Rows starting at the header: an export's preamble before it (``# Device: …`` lines,
    ``Sample rate,100``: rows of another width) left out, and a row of units between the
    header and the data (``s, m/s^2, rad/s``) put into the header's names as ``name [unit]``,
    the form the names are read in. A header right above the data, as most files have, is
    left alone."""
    k = next((i for i, r in enumerate(rows[:200]) if _data_row(r)), None)
    if k is None or k <= 1:
        return rows
    above = [i for i in range(k) if any(c.strip() for c in rows[i])]
    if not above:
        return rows
    h, units = above[-1], None
    width = len(rows[h])
    if len(above) >= 2:
        u, h2 = rows[above[-1]], rows[above[-2]]
        if len(h2) == len(u) and all(not c.strip() or _UNIT_CELL.fullmatch(c.strip()) for c in u):
            if any(c.strip() and not _number(c) for c in u) and not _data_row(u):
                h, units = above[-2], u
                width = len(h2)
    pre = [i for i in above if i < h]
    if any(len(rows[i]) == width and not rows[i][0].lstrip().startswith(("#", "%")) for i in pre):
        return rows  # rows of the header's width before it: not a preamble, left alone
    header = [c.strip() for c in rows[h]]
    if units is not None:
        header = [
            f"{n} [{c.strip().strip('[]()')}]" if c.strip() and "[" not in n else n
            for n, c in zip(header, units)
        ]
    return [header] + rows[k:]


def _cut_row(body: list[list[str]], width: int) -> bool:
    """The last row of a file without a final line end is cut: fewer cells than the header,
    its last cell empty, or shorter than that column's shortest in the rows before it (a
    logger's fixed format; a complete row merely missing its line end is kept)."""
    last = body[-1]
    if len(last) < width or not last[-1].strip():
        return True
    before = [len(r[width - 1].strip()) for r in body[-51:-1] if len(r) >= width]
    return bool(before) and len(last[width - 1].strip()) < min(before)


def _decimal_comma(rows: list[list[str]]) -> bool:
    """Cells like "12,5" and none like "12.5": numbers written with a decimal comma."""
    cells = [c.strip() for r in rows for c in r]
    with_comma = sum(bool(re.fullmatch(r"[-+]?\d+,\d+([eE][-+]?\d+)?", c)) for c in cells)
    with_point = sum(bool(re.fullmatch(r"[-+]?\d*\.\d+([eE][-+]?\d+)?", c)) for c in cells)
    return with_comma > 0 and with_point == 0


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# a [csv] key read as its own kind → the [units] keys that give its unit (a Δv increment's
# or a GNSS velocity's column never takes the accelerometer's or the wheel's)
_UNIT_KEYS = {
    ("accel", "accel"): ("accel",),
    ("gyro", "gyro"): ("gyro",),
    ("field", "mag"): ("mag", "field"),
    ("speed", "speed"): ("speed",),
    ("steering", "angle"): ("steering", "angle"),
}


def _vec(
    tab: _Table, spec: Any, kind: str, what: str, units: dict[str, str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(spec, (str, int)):
        spec = {"column": spec}
    cols = spec.get("columns") or [spec["column"]]
    unit = spec.get("unit")
    keys = _UNIT_KEYS.get((what.split(".")[-1], kind), ())
    if unit is None and units:  # none in the [csv] table: [units]' (--unit), else SI
        unit = next((units[k] for k in keys if units.get(k)), None)
    f = factor(kind, unit) if kind and kind != "latlon" else 1.0
    f *= float(spec.get("scale", 1.0))  # (a 68 % radius as a σ per axis: 1 / 1.515)
    vals, empt = zip(*(tab.col(c, what) for c in cols))
    v = np.stack(vals, axis=1) * f
    if kind == "latlon":
        v = latlon_degrees(v, spec.get("unit"))
    e = np.stack(empt, axis=1)
    return (v[:, 0], e[:, 0]) if len(cols) == 1 else (v, e)


def _for_file(path: Path, csv_map: dict[str, Any]) -> dict[str, Any]:
    """The ``[csv]`` table for one file: with ``[csv.files."NAME"]`` tables (NAME a file name
    or glob), the matching one's keys over the common ones — one stream from several files
    (accelerometer and gyroscope logged apart), or files of different layouts."""
    import fnmatch

    files = csv_map.get("files")
    if not files:
        return csv_map
    if not isinstance(files, dict):
        raise ConfigError(f'{path}: [csv] files: a table of [csv.files."NAME"] tables')
    base = {k: v for k, v in csv_map.items() if k != "files"}
    for pattern, sub in files.items():
        if fnmatch.fnmatch(path.name, pattern) or path.name == Path(pattern).name:
            out = {**base, **sub}
            out["files"] = True
            return out
    raise ConfigError(
        f'{path}: no [csv.files."NAME"] table matches this file (tables: '
        f"{', '.join(sorted(files))}); name it or a glob that matches it"
    )


def _delimiter(path: Path) -> str:
    """The delimiter of a CSV without a mapping: the first line's most frequent of , ; tab
    (past an export's notes: ``//`` lines, and ``#`` / ``%`` ones without any of them)."""
    try:
        with open(path, encoding=text_encoding(path), errors="replace") as f:
            first = f.readline()
            for _ in range(200):
                s = first.lstrip()
                note = s.startswith(("#", "%")) and not any(d in s for d in ",;\t")
                if not (s.startswith("//") or note) or not first:
                    break
                first = f.readline()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
    best = max((",", ";", "\t"), key=first.count)
    if not first.count(best) and len(first.split()) > 1:
        return "whitespace"  # (KF-GINS, RTKLIB-style text: columns separated by spaces)
    return best


# a sensor's keys given in [csv] itself (a first mapping's usual slip): the table they belong to
_SENSOR_KEYS = {
    **dict.fromkeys(("accel", "gyro", "orientation", "axes"), "imu"),
    **dict.fromkeys(("field", "held"), "mag"),
    **dict.fromkeys(
        (
            "lat",
            "lon",
            "alt",
            "sats",
            "sigma_m",
            "sigma_h",
            "sigma_up",
            "var_h",
            "var_up",
            "fix_quality",
            "vel",
            "vel_frame",
            "vel_sigma",
        ),
        "gnss",
    ),  # fmt: skip
    **dict.fromkeys(("speed", "steering"), "wheel"),
}
_CSV_KEYS = ("delimiter", "time", "imu", "mag", "gnss", "wheel", "files")


def _check_keys(path: Path, csv_map: dict[str, Any]) -> None:
    """The ``[csv]`` table's own keys: a sensor's key there (``accel = …`` under ``[csv]``
    rather than ``[csv.imu]``) read as nothing at all ("the mapping selects no samples")."""
    for k in csv_map:
        if k in _SENSOR_KEYS:
            raise ConfigError(
                f"{path}: [csv] {k}: a key of the {_SENSOR_KEYS[k]} table — put it under "
                f"[csv.{_SENSOR_KEYS[k]}] ({k} = … there; time and delimiter stay in [csv])"
            )
        if k not in _CSV_KEYS:
            raise ConfigError(
                f"{path}: [csv] {k}: unknown key; [csv] takes {', '.join(_CSV_KEYS)} (the "
                "sensors' keys go in [csv.imu], [csv.mag], [csv.gnss], [csv.wheel])"
            )


def _known_shape(tab: _Table) -> str:
    """A hint naming the built-in mapping of a headerless layout navtool knows: rtklibexplorer/
    GNSS_IMU's converted IMU files (11 columns: epoch seconds, then 3 + 3 values, then 4
    unused zeros)."""
    try:
        c = np.array(tab.cells[: min(len(tab.cells), 50)], dtype=float)
    except ValueError:
        return ""
    if c.shape[1] == 11 and np.all((c[:, 0] > 1e9) & (c[:, 0] < 3e9)) and not c[:, 7:].any():
        return " — its layout is rtklibexplorer/GNSS_IMU's converted IMU file: -m gnss_imu_sf"
    return ""


def read_csv(
    path: Path,
    csv_map: dict[str, Any] | None,
    rate_hz: float | None = None,
    units: dict[str, str] | None = None,
) -> RawLog:
    """Read one CSV file with the ``[csv]`` mapping table into raw streams; ``rate_hz``
    (``--rate-hz``): the rows' rate when they carry no time (a sample counter, or none);
    ``units`` (``--unit``, the mapping's ``[units]``): the unit, per quantity, of the columns
    neither their name nor the ``[csv]`` table gives one."""
    units = units or {}
    inferred = None
    if not csv_map:
        # no mapping: the header's own names, when they say quantity, axis and unit
        from navtool.io.readers.csv_infer import infer_csv_map

        tab = _Table(path, _delimiter(path))
        if tab.headerless:
            raise ConfigError(
                f"{path}: a CSV without a header row ({len(tab.header)} columns of numbers): "
                "nothing says what its columns are; give --mapping FILE.toml with a [csv] "
                'table naming them by number (time = { column = 1, unit = "s" }, accel = '
                '{ columns = [2, 3, 4], unit = "g" }: see the README)' + _known_shape(tab)
            )
        csv_map, said = infer_csv_map(
            tab.header, list(tab.cells[0]), rate_hz, units, lambda c: tab.col(c, c)[0]
        )
        if csv_map is None:
            from navtool.io.mapping import builtin_names

            raise ConfigError(
                f"{path}: its columns do not say what they are ({said}): give "
                + ("them, or " if "--unit:" in said else "")
                + f"--mapping FILE.toml with a [csv] table (see the README; built-ins: "
                f"{builtin_names()})"
            )
        inferred = said
        if "mag" in csv_map:
            # a magnetometer slower than the rows repeats its last reading (x-io's 100 Hz
            # rows, ~10 Hz field): copies are not samples
            f = np.stack([tab.col(c, "mag")[0] for c in csv_map["mag"]["field"]["columns"]], 1)
            ok = np.isfinite(f).all(axis=1)
            fv = f[ok]
            if len(fv) > 10 and np.mean(np.all(fv[1:] == fv[:-1], axis=1)) > 0.5:
                csv_map["mag"]["held"] = True
                inferred += "; the magnetometer holds its readings between updates: copies dropped"
    else:
        csv_map = _for_file(path, csv_map)
        _check_keys(path, csv_map)
        tab = _Table(path, csv_map.get("delimiter") or _delimiter(path))
    ts = csv_map.get("time")
    if isinstance(ts, dict) and "rate_hz" in ts and "column" in ts and not ts.get("index"):
        # rows keyed by a sample counter may come grouped (a labelled calibration session
        # written part by part): the counter puts them in order
        n, _ = tab.col(ts["column"], "sample counter")
        tab.cells = tab.cells[np.argsort(np.nan_to_num(n, nan=np.inf), kind="stable")]
    log = RawLog(sources=[str(path)])
    if inferred:
        log.metadata["navtool.notes"] = {
            f"csv_columns:{path.name}": (
                f"{path.name}: no --mapping: columns taken from their names ({inferred}; body "
                "axes as given, FLU); give --mapping FILE.toml to read them otherwise"
            )
        }
    if tab.note:
        log.metadata.setdefault("navtool.notes", {})[f"csv_cut:{path.name}"] = tab.note
    sensors = {
        "imu": ("accel", "gyro"),
        "mag": ("field",),
        "gnss": ("lat", "lon"),
        "wheel": ("speed",),
    }
    for stream, needed in sensors.items():
        spec = csv_map.get(stream)
        if not spec:
            continue
        t, t_empty = _time(tab, spec.get("time", csv_map.get("time")), stream)
        cols: dict[str, np.ndarray] = {}
        present = np.zeros(len(t), bool)
        partial = np.zeros(len(t), bool)
        kinds = {
            "accel": "accel",
            "gyro": "gyro",
            "field": "mag",
            "speed": "speed",
            "steering": "angle",
            "orientation": "",
            "lat": "latlon",
            "lon": "latlon",
            "alt": "length",
            "sats": "",
            # GNSS accuracy and velocity per row (receivers' exports: hAcc/vAcc, NED speed)
            "sigma_h": "length",
            "sigma_up": "length",
            "vel": "speed",
            "vel_sigma": "speed",
            "fix_quality": "",
            "status": "",
            "var_h": "",  # NavSatFix position_covariance diagonal, m²
            "var_up": "",
        }
        for key, kind in kinds.items():
            if key not in spec:
                continue
            inc = isinstance(spec[key], dict) and bool(spec[key].get("increment"))
            if inc and key in ("accel", "gyro"):
                # increments over the sample interval (Δv m/s, Δθ rad: KF-GINS' and many
                # navigation-grade IMUs' output), as rates: the integral's unit, over dt
                kind = "speed" if key == "accel" else "angle"
            v, e = _vec(tab, spec[key], kind, f"{stream}.{key}", units)
            if inc and key in ("accel", "gyro"):
                v = v / _intervals(t)[:, None]
            e2 = e.reshape(len(t), -1)
            cols[key] = v
            if key in needed:
                present |= ~e2.all(axis=1)
                partial |= e2.any(axis=1) & ~e2.all(axis=1)
        missing = [k for k in needed if k not in cols]
        if stream == "imu" and ("files" in csv_map or spec.get("part")) and len(missing) == 1:
            # accelerometer and gyroscope in two files: this one has one of them, the other
            # file the other; joined on the faster one's stamps (as two bag topics)
            needed = tuple(k for k in needed if k in cols)
        elif missing:
            raise ConfigError(f"{path}: mapping [csv.{stream}] lacks {', '.join(missing)}")
        rows = present & ~t_empty
        # a sample with some sensor columns empty is invalid: NaN marks it for clean-up
        for key in needed:
            a = cols[key]
            if a.ndim == 2:
                a[partial] = np.nan
        if spec.get("axes", "flu").lower() == "frd":
            for key in ("accel", "gyro", "field"):
                if key in cols:
                    cols[key] = cols[key] @ _FRD_TO_FLU
            if "orientation" in cols:
                q = cols["orientation"]
                ok = np.all(np.isfinite(q), axis=1)
                out = np.full_like(q, np.nan)
                if ok.any():
                    r = _Q_ENU_NED * Rotation.from_quat(q[ok]) * _Q_FRD_FLU
                    out[ok] = r.as_quat()
                cols["orientation"] = out
        if stream == "mag" and spec.get("held"):
            f = cols["field"]
            changed = np.r_[True, np.any(f[1:] != f[:-1], axis=1)]
            # held rows are copies of the previous reading, not new samples
            rows &= changed | ~np.all(np.isfinite(f), axis=1)
        raw = RawStream(
            stream=stream,
            topic=f"{path.name}:{stream}",
            msgtype="csv",
            source=str(path),
            frame_id=spec.get("frame_id", ""),
        )
        raw.t_ns = t[rows]
        raw.cols = _canonical(stream, {k: v[rows] for k, v in cols.items()}, spec)
        if len(raw.t_ns):
            log.streams.append(raw)
    if not log.streams:
        raise DataError(f"{path}: the mapping selects no samples (all mapped columns empty)")
    return log


def _canonical(stream: str, c: dict[str, np.ndarray], spec: dict) -> dict[str, np.ndarray]:
    """CSV keys → the raw column names the bag reader produces."""
    n = len(next(iter(c.values())))
    if stream == "imu":  # (one of accel/gyro only: a file of a two-file IMU, joined later)
        out = {k: c[k] for k in ("accel", "gyro") if k in c}
        if "orientation" in c or len(out) == 2:
            out["quat"] = c.get("orientation", np.full((n, 4), np.nan))
        return out
    if stream == "mag":
        return {"field": c["field"]}
    if stream == "gnss":
        s = float(spec.get("sigma_m", 2.5))
        sh = np.full(n, s)
        if "fix_quality" in c and "sigma_m" not in spec:
            # no σ given: the fix quality's (an RTK fixed row is centimetres, not 2.5 m)
            from navtool.io.raw import sigma_from_gga_quality

            q = np.nan_to_num(np.asarray(c["fix_quality"], float), nan=0).astype(int)
            sh = sigma_from_gga_quality(q)
        sv = 2 * sh
        given = np.full(n, "sigma_m" in spec)  # σ the receiver/user gave, not the table's
        if "sigma_h" in c:  # a row's own horizontal accuracy (per axis), where it has one
            v = np.asarray(c["sigma_h"], float)
            given |= np.isfinite(v) & (v > 0)
            sh = np.where(np.isfinite(v) & (v > 0), v, sh)
        if "sigma_up" in c:
            v = np.asarray(c["sigma_up"], float)
            sv = np.where(np.isfinite(v) & (v > 0), v, sv)
        for key, arr in (("var_h", sh), ("var_up", sv)):
            if key in c:  # variances (NavSatFix covariance), where they are known
                v = np.asarray(c[key], float)
                if key == "var_h":
                    given |= np.isfinite(v) & (v > 0)
                arr[:] = np.where(np.isfinite(v) & (v > 0), np.sqrt(np.abs(v)), arr)
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0] = cov[:, 1, 1] = sh**2
        cov[:, 2, 2] = sv**2
        sats = c.get("sats", np.full(n, -1.0))
        status = np.zeros(n)
        if "status" in c:  # sensor_msgs/NavSatStatus as navtool writes it: -1 none … 2 RTK
            status = np.clip(np.nan_to_num(np.asarray(c["status"], float), nan=0), -1, 2)
        if "fix_quality" in c:  # NMEA GGA quality: 0 none, 1 GPS, 2 DGPS, 4/5 RTK
            from navtool.io.raw import floor_float_fixes, status_from_gga_quality

            q = np.nan_to_num(np.asarray(c["fix_quality"], float), nan=0).astype(int)
            status = np.array([status_from_gga_quality(v) for v in q], float)
            cov = floor_float_fixes(cov, q, reported=given)
        out = {
            "lat": c["lat"],
            "lon": c["lon"],
            "alt": c.get("alt", np.zeros(n)),
            "cov": cov.reshape(n, 9),
            "status": status,
            "sats": np.nan_to_num(sats, nan=-1.0),
        }
        if "vel" in c:
            v = np.asarray(c["vel"], float).reshape(n, 3)
            if str(spec.get("vel_frame", "enu")).lower() == "ned":
                v = np.c_[v[:, 1], v[:, 0], -v[:, 2]]
            sg = np.asarray(c.get("vel_sigma", np.full(n, 0.2)), float).reshape(n)
            sg = np.where(np.isfinite(sg) & (sg > 0), sg, 0.2)
            vc = np.zeros((n, 3, 3))
            vc[:, 0, 0] = vc[:, 1, 1] = sg**2
            vc[:, 2, 2] = (2 * sg) ** 2
            out["vel"], out["vcov"] = v, vc.reshape(n, 9)
        return out
    out = {"speed": c["speed"]}
    if "steering" in c:
        out["steering"] = c["steering"]
    return out
