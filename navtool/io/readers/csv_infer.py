"""A CSV's column mapping from its own header, when the columns name their quantity, axis and
unit — navtool's own frames written out (``rec.frame("imu").to_csv(...)``: ``t_s``,
``accel_x_mps2``, ``gyro_x_rps``, ``field_x_T``, ``speed_mps``, ``lat_deg``, ``sigma_e_m``),
loggers' exports (``acc_x_g``, ``gyro_z_dps``, ``gps_week`` + ``gps_tow_s``), the
"Name X (unit)" style (``Accelerometer X (g)``, ``Time (s)``), and ROS messages written out
(``rostopic echo -p``: ``%time``, ``field.header.stamp``, ``field.linear_acceleration.x``;
PlotJuggler: ``__time``, ``/imu/data/angular_velocity/x``; ROS 2 ``header.stamp.sec`` +
``.nanosec``, or a pair per sensor as ``timestamp_sec_imu`` / ``timestamp_sec_gps``), whose
fields carry the units their message defines (REP-103: m/s², rad/s, tesla, m/s; NavSatFix
degrees, metres and covariance m²).

Only what the header says without doubt is taken: a quantity of three axes in one unit, a time
column with its unit (or GPS week + time of week, or values that can only be Unix time). A
sensor column without a unit (``ax``, ``accel_x``) or a time from the log's start without one
is never guessed: the caller asks for a mapping, naming
what was missing. Body axes are taken as given (FLU, as ROS); the fusion finds a device's
mounting from the log itself.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np

# unit spellings in column names (lower case, spaces removed) → the unit names of ``io.units``
_UNITS: dict[str, dict[str, str]] = {
    "accel": {
        **dict.fromkeys(
            (
                "mps2",
                "m/s^2",
                "m/s2",
                "ms2",
                "m_s2",
                "m/s²",
                "mpss",
                "m/s/s",
                "m/sec^2",
                "m/sec2",
                "ms^-2",
                "m*s^-2",
                "m.s^-2",
                "ms⁻²",
            ),  # (the ASL/EuRoC "[m s^-2]")
            "m/s^2",
        ),
        "g": "g",
        "mg": "mg",
    },
    "gyro": {
        **dict.fromkeys(
            (
                "rps",
                "rad/s",
                "rad_s",
                "radps",
                "rads",
                "rad/sec",
                "rads^-1",
                "rad*s^-1",
                "rad.s^-1",
                "rads⁻¹",
            ),
            "rad/s",
        ),
        **dict.fromkeys(
            ("dps", "deg/s", "deg_s", "degps", "°/s", "deg/sec", "degrees/s", "°/sec"), "deg/s"
        ),
    },
    "mag": {
        **dict.fromkeys(("t", "tesla"), "T"),
        **dict.fromkeys(("ut", "µt", "μt", "microtesla"), "uT"),  # (micro sign, Greek mu)
        "nt": "nT",
        **dict.fromkeys(("gauss", "ga"), "gauss"),
        **dict.fromkeys(("mgauss", "milligauss", "mga"), "mG"),
    },
    "speed": {
        **dict.fromkeys(("mps", "m/s", "m_s", "ms"), "m/s"),  # (a speed's "ms": m/s)
        **dict.fromkeys(("kmh", "km/h", "kph"), "km/h"),
        "mph": "mph",
    },
    "angle": {"rad": "rad", "deg": "deg"},
    "time": {
        **dict.fromkeys(("s", "sec", "seconds"), "s"),
        **dict.fromkeys(("ms", "msec"), "ms"),
        **dict.fromkeys(("us", "µs", "μs", "usec"), "us"),
        **dict.fromkeys(("ns", "nsec"), "ns"),
    },
    "length": {"m": "m", "mm": "mm", "cm": "cm"},
    "deg": {**dict.fromkeys(("deg", "°", "degrees"), "deg")},  # (phyphox's "Latitude (°)")
}
# quantity names (the column name without its axis and unit) → what they are
_QUANTITY = {
    **dict.fromkeys(
        ("accel", "acc", "accelerometer", "acceleration", "linear_acceleration", "lin_acc"),
        "accel",
    ),
    **dict.fromkeys(("gyro", "gyr", "gyroscope", "angular_velocity", "ang_vel"), "gyro"),
    # the ASL dataset format (EuRoC MAV, TUM-VI, Kalibr's CSVs): w_RS_S / a_RS_S, the rate
    # and specific force of the sensor frame S relative to R, in S
    "w_rs_s": "gyro",
    "a_rs_s": "accel",
    **dict.fromkeys(("mag", "magn", "magnetometer", "magnetic_field", "field"), "mag"),
    **dict.fromkeys(("vel", "velocity"), "vel"),
    **dict.fromkeys(("sigma", "std"), "sigma"),
    **dict.fromkeys(("t", "time", "timestamp", "stamp", "datetime", "date_time"), "time"),
    **dict.fromkeys(("gps_tow", "tow", "time_of_week"), "tow"),
    **dict.fromkeys(("lat", "latitude"), "lat"),
    **dict.fromkeys(("lon", "lng", "longitude"), "lon"),
    **dict.fromkeys(("alt", "altitude", "height"), "alt"),
    **dict.fromkeys(("speed", "wheel_speed", "vehicle_speed"), "speed"),
    # ROS message fields: Odometry / TwistStamped forward velocity, NavSatFix covariance
    **dict.fromkeys(("twist_twist_linear", "twist_linear"), "odom_vel"),
    **dict.fromkeys(("header_stamp",), "time"),
    **dict.fromkeys(("steering", "steering_angle", "steer"), "steering"),
}
# a receiver's accuracy columns (phyphox's and Android's Location: "Horizontal Accuracy (m)",
# u-blox's hAcc/vAcc): the horizontal one as σ east/north, the vertical one as σ up
_ACCURACY = {
    **dict.fromkeys(("horizontal_accuracy", "hacc", "h_acc", "accuracy", "hor_acc"), "e"),
    **dict.fromkeys(("vertical_accuracy", "vacc", "v_acc", "vert_acc"), "u"),
}
# a phone's location accuracy (Android's Location.getAccuracy, iOS' horizontalAccuracy) is
# the radius of 68 % probability: σ per axis = radius / 1.515 (a circular normal's 68 %
# radius is 1.515 σ); a receiver's hAcc is taken as its σ
_RADIUS68 = ("horizontal_accuracy", "accuracy")
_KIND = {
    "accel": "accel",
    "gyro": "gyro",
    "mag": "mag",
    "vel": "speed",
    "sigma": "length",
    "time": "time",
    "tow": "time",
    "lat": "deg",
    "lon": "deg",
    "alt": "length",
    "speed": "speed",
    "steering": "angle",
    "odom_vel": "speed",
}
# the units a ROS message defines for its fields (REP-103; rostopic / PlotJuggler write them
# without one)
_ROS_UNITS = {
    "linear_acceleration": "m/s^2",
    "angular_velocity": "rad/s",
    "magnetic_field": "T",
    "twist_twist_linear": "m/s",
    "twist_linear": "m/s",
    "latitude": "deg",
    "longitude": "deg",
    "altitude": "m",
}
_WEEK = ("gps_week", "week", "gpsweek")
_STATUS = ("status", "fix_status")  # sensor_msgs/NavSatStatus (navtool's own frames)
_SATS = ("num_sats", "sats", "satellites", "num_satellites", "numsv", "nsat")
_VECTORS = ("accel", "gyro", "mag")
# a sketch's or a microcontroller's print: ax ay az, gx gy gz (or wx …), mx my mz
_LETTER = {"a": "accel", "g": "gyro", "w": "gyro", "m": "mag"}
# words naming a sensor's own stamp columns
_STREAM_WORDS = {
    "imu": {"imu"},
    "gnss": {"gps", "gnss", "fix", "navsat"},
    "mag": {"mag", "magnetometer"},
    "wheel": {"odom", "wheel"},
}


def _parse_base(name: str) -> str:
    """A column's name without its unit, lower case, words joined by ``_``."""
    s = re.sub(r"\s*[\(\[][^\)\]]+[\)\]]\s*$", "", name.strip().lower())
    return re.sub(r"[\s\-./]+", "_", s).strip("_")


def _parse(name: str) -> tuple[str, str, str | None] | None:
    """(quantity, axis, unit) of a column name, or None."""
    s = name.strip().lower().lstrip("#").strip()  # (the ASL format's "#timestamp [ns]")
    unit = None
    m = re.match(r"^(.*?)\s*[\(\[]([^\)\]]+)[\)\]]\s*$", s)
    if m:
        s, unit = m.group(1), m.group(2).replace(" ", "")
    # a message field's path: rostopic's "field.a.b", PlotJuggler's "/topic/a/b"
    path = s.startswith(("field.", "/", "%", "__")) or "/" in s.strip("/")
    s = re.sub(r"^(%|field\.)", "", s)
    base = re.sub(r"[\s\-./]+", "_", s).strip("_")
    parts = base.split("_")
    if unit is None and len(parts) > 1:
        # a unit suffix: the last token, or the last two (m_s2, rad_s)
        for k in (2, 1):
            cand = "_".join(parts[-k:])
            if len(parts) > k and any(cand in u for u in _UNITS.values()):
                unit, parts = cand, parts[:-k]
                break
    axis = ""
    if len(parts) > 1 and parts[-1] in ("x", "y", "z", "e", "n", "u"):
        axis, parts = parts[-1], parts[:-1]
    elif parts[-1][-1:] in ("x", "y", "z") and _QUANTITY.get(parts[-1][:-1]) in _VECTORS:
        axis, parts = parts[-1][-1], [*parts[:-1], parts[-1][:-1]]  # "AccX (g)", "gyroZ"
    elif len(parts) == 1 and len(base) == 2 and base[0] in _LETTER and base[1] in "xyz":
        return _LETTER[base[0]], base[1], unit and _UNITS[_LETTER[base[0]]].get(unit)
    if "_".join(parts) in _ACCURACY and not axis:  # a receiver's accuracy: a σ, m
        unit = _UNITS["length"].get(unit) if unit is not None else None
        return "sigma", _ACCURACY["_".join(parts)], unit
    q = _QUANTITY.get("_".join(parts))
    if q is None and path:  # the topic's name before the field: the longest known suffix
        for i in range(1, len(parts)):
            q = _QUANTITY.get("_".join(parts[i:]))
            if q is not None:
                parts = parts[i:]
                break
    if q is None:
        return None
    if unit is None and (path or "_".join(parts) in _ROS_UNITS):
        implied = _ROS_UNITS.get("_".join(parts))
        if implied is not None:
            return q, axis, implied
    if unit is None and q == "time" and path:
        # rostopic's %time and field.header.stamp are integer ns; PlotJuggler's __time is s
        unit = "s" if base.startswith("_time") or name.strip().startswith("__") else "ns"
    if unit is not None:
        unit = _UNITS[_KIND[q]].get(unit)
        if unit is None:
            return None
    return q, axis, unit


# a sample counter's name (imucal's n_samples, a logger's "sample", "index", "seq"): a time
# only with the sensor's rate, which nothing in the file says
_COUNTER = re.compile(
    r"(n_?)?(samples?|sample_?(no|nr|num|index|count)|index|idx|seq|counter|count)"
)


_ISO = re.compile(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?\s*(Z|[+-]\d{2}(:?\d{2})?)?")


_TOD = re.compile(r"\d{1,2}:\d{2}:\d{2}(\.\d+)?")
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")


def _epoch_unit(value: str) -> str | None:
    """The unit of a Unix timestamp by its size alone (years 2001–2286 in s, ms, µs or ns:
    ranges that do not overlap), "iso" for an ISO 8601 date-time (``2024-05-01 12:00:00.125``,
    ``…T…Z``, ``…+02:00``), else None (a time from the log's start is never guessed)."""
    if _ISO.fullmatch(str(value).strip()):
        return "iso"
    if _TOD.fullmatch(str(value).strip()):
        return "tod"
    try:
        v = float(value)
    except ValueError:
        return None
    for lo, unit in ((1e9, "s"), (1e12, "ms"), (1e15, "us"), (1e18, "ns")):
        if lo <= v < 10 * lo:
            return unit
    return None


def infer_csv_map(
    header: list[str],
    first_row: list[str] | None = None,
    rate_hz: float | None = None,
    units: dict[str, str] | None = None,
    values: Callable[[str], np.ndarray] | None = None,
) -> tuple[dict[str, Any] | None, str]:
    """The ``[csv]`` mapping a header describes, and what was taken (or, with None, what is
    missing) in words. ``first_row``: the first data row (one cell per header column), for a
    time column without a unit whose values are plainly Unix time (``timestamp`` = 1.7e12:
    milliseconds). ``rate_hz`` (``--rate-hz``): the rows' rate when no column is a time —
    a sample counter's (imucal's ``n_samples``), else the row number's. ``units`` (``--unit``,
    a mapping's ``[units]``): the unit of the columns whose names carry none, per quantity
    (accel, gyro, mag, speed, steering). ``values``: a column's numbers, for the unit the
    data suggest when none is given (an accelerometer's magnitude at rest)."""
    cols: dict[tuple[str, str], tuple[str, str | None]] = {}
    times: list[tuple[str, str | None]] = []
    given = _given_units(units or {})
    for h in header:
        p = _parse(h)
        if p is not None and p[2] is None and given.get(p[0]):
            p = (p[0], p[1], given[p[0]])
        if p is not None and (p[0], p[1]) not in cols:
            cols[(p[0], p[1])] = (h, p[2])
        if p is not None and p[0] == "time" and p[2]:
            times.append((h, p[2]))
    lower = {h.strip().lower(): h for h in header}
    m: dict[str, Any] = {}
    said: list[str] = []
    xs = _xsens(lower)
    if xs is not None:
        return xs

    def vec(q: str, axes: str = "xyz") -> dict | None:
        got = [cols.get((q, a)) for a in axes]
        if not all(got) or len({u for _, u in got}) != 1 or got[0][1] is None:
            return None
        return {"columns": [c for c, _ in got], "unit": got[0][1]}

    # ROS 2's stamp in two columns (header.stamp.sec + header.stamp.nanosec)
    pair = [
        (lower[h.replace("nanosec", "sec")], orig)
        for h, orig in lower.items()
        if "nanosec" in h and h.replace("nanosec", "sec") in lower
    ]
    week = next((lower[w] for w in _WEEK if w in lower), None)
    tow = cols.get(("tow", ""))
    # several clocks (navtool's frames: t_s from the start and stamp_ns, the log's own): the
    # nanosecond one keeps the absolute time
    # (rostopic's %time is when the message arrived, field.header.stamp when it was measured)
    t = next(
        (c for c in times if "stamp" in c[0].lower()),
        next((c for c in times if c[1] == "ns"), times[0] if times else None),
    )
    # several such pairs, one per sensor (a ROS 2 bag exported to one table: timestamp_sec_imu,
    # timestamp_sec_gps …): each sensor its own clock, named in the column
    own: dict[str, dict[str, str]] = {}
    for sec, nsec in pair:
        words = set(re.split(r"[\W_]+", sec.lower()))
        for stream, keys in _STREAM_WORDS.items():
            if words & keys:
                own[stream] = {"sec": sec, "nanosec": nsec}
    if len(pair) > 1 and own:
        first = own.get("imu") or next(iter(own.values()))
        m["time"] = first
        said.append("time per sensor: " + ", ".join(f"{k} '{v['sec']}'" for k, v in own.items()))
    elif pair:
        m["time"] = {"sec": pair[0][0], "nanosec": pair[0][1]}
        said.append(f"time '{pair[0][0]}' + '{pair[0][1]}'")
    elif week and tow:
        m["time"] = {"gps_week": week, "gps_tow": tow[0]}
        said.append(f"time GPS week '{week}' + time of week '{tow[0]}'")
    elif t and t[1]:
        m["time"] = {"column": t[0], "unit": t[1]}
        said.append(f"time '{t[0]}' in {t[1]}")
    elif (
        (c := cols.get(("time", "")))
        and first_row
        and (u := _epoch_unit(first_row[header.index(c[0])]))
    ):
        m["time"] = {"column": c[0], "unit": u}
        day = next(
            (h for h in header if h.strip().lower() == "date"
             and _DATE.fullmatch(str(first_row[header.index(h)]).strip())),
            None,
        )  # fmt: skip
        if u == "tod" and day:  # a date column beside it: date-times
            m["time"] = {"column": c[0], "unit": "iso", "date": day}
            said.append(f"time '{day}' + '{c[0]}' as date-times (UTC)")
        elif u == "tod":
            said.append(f"time '{c[0]}' as times of day (no date: from midnight)")
        else:
            said.append(
                f"time '{c[0]}' as ISO 8601 date-times (UTC where they write no offset)"
                if u == "iso"
                else f"time '{c[0]}' in {u} (its values are Unix time)"
            )
    elif rate_hz:
        counter = next((h for h in header if _COUNTER.fullmatch(h.strip().lower())), None)
        if counter:
            m["time"] = {"column": counter, "rate_hz": float(rate_hz)}
            said.append(f"time: the sample counter '{counter}' at {rate_hz:g} Hz (--rate-hz)")
        else:
            m["time"] = {"index": True, "rate_hz": float(rate_hz)}
            said.append(f"time: the row number at {rate_hz:g} Hz (--rate-hz)")
    else:
        counter = next((h for h in header if _COUNTER.fullmatch(h.strip().lower())), None)
        hint = (
            f"; '{counter}' looks like a sample counter: give its rate with --rate-hz HZ (or "
            f'time = {{ column = "{counter}", rate_hz = … }} in a mapping)'
            if counter
            else "; rows at a known rate: --rate-hz HZ"
        )
        return None, (
            "no time column with its unit (t_s, time_ns, 'Time (s)', gps_week + gps_tow_s) "
            "or of Unix time" + hint
        )
    unitless = [
        c
        for (q, _), (c, u) in cols.items()
        if u is None and q not in ("lat", "lon", "alt", "time", "tow")
    ]
    acc, gyr = vec("accel"), vec("gyro")
    if (acc is None) != (gyr is None) and not any(
        (q, a) in cols and cols[(q, a)][1] is None for q in ("accel", "gyro") for a in "xyz"
    ):
        # one sensor per file (phyphox's Accelerometer.csv and Gyroscope.csv, a logger's
        # per-sensor exports): this file's part of the IMU, joined with the other's on reading
        part = {"accel": acc} if acc else {"gyro": gyr}
        m["imu"] = {**part, "part": True}
        q, v = next(iter(part.items()))
        said.append(f"{'accelerometer' if q == 'accel' else 'gyro'} {v['columns'][0]}… in "
                    f"{v['unit']}, the IMU's other half from another file")  # fmt: skip
    if acc and gyr:
        m["imu"] = {"accel": acc, "gyro": gyr}
        # an AHRS's orientation as ROS writes it (sensor_msgs/Imu: ENU, REP-103), not a
        # pose's; bare "orientation_x" columns are left out (a device's own NED quaternion
        # read as ENU would be a mirrored heading)
        quat = {}
        for h in header:
            o = re.search(r"(^field\.|/)orientation[./]([xyzw])$", h.strip().lower())
            if o and "pose" not in h.lower():
                quat.setdefault(o.group(2), h)
        if len(quat) == 4:
            m["imu"]["orientation"] = {"columns": [quat[a] for a in "xyzw"]}
        said.append(
            f"IMU {acc['columns'][0]}… in {acc['unit']}, {gyr['columns'][0]}… in {gyr['unit']}"
        )
    fld = vec("mag")
    if fld:
        m["mag"] = {"field": fld}
        said.append(f"magnetometer {fld['columns'][0]}… in {fld['unit']}")
    lat, lon = cols.get(("lat", "")), cols.get(("lon", ""))
    if lat and lon and lat[1] in (None, "deg") and lon[1] in (None, "deg"):
        g: dict[str, Any] = {"lat": lat[0], "lon": lon[0]}
        alt = cols.get(("alt", ""))
        if alt and alt[1] in (None, "m"):
            g["alt"] = alt[0]
        sh = cols.get(("sigma", "e")) or cols.get(("sigma", "n"))
        if sh and sh[1]:
            g["sigma_h"] = {"column": sh[0], "unit": sh[1]}
            if _parse_base(sh[0]) in _RADIUS68:
                g["sigma_h"]["scale"] = 1 / 1.515
                said.append(f"'{sh[0]}' a 68 % radius: σ per axis = it / 1.515")
        su = cols.get(("sigma", "u"))
        if su and su[1]:
            g["sigma_up"] = {"column": su[0], "unit": su[1]}
        # NavSatFix position_covariance (m², ENU row-major): its diagonal 0, 4, 8
        cov = {}
        for h in header:
            c = re.search(r"position_covariance[\W_]*?(\d)[\W_]*$", h.strip().lower())
            if c:
                cov[int(c.group(1))] = h
        if 0 in cov and "sigma_h" not in g:
            g["var_h"] = cov[0]
        if 8 in cov and "sigma_up" not in g:
            g["var_up"] = cov[8]
        v = vec("vel", "enu")
        if v:
            g["vel"] = v
        ns = next((lower[s] for s in _SATS if s in lower), None)
        if ns:
            g["sats"] = ns
        st = next((lower[s] for s in _STATUS if s in lower), None) or next(
            (h for h in header if re.search(r"status\W+status$", h.strip().lower())), None
        )
        if st:
            g["status"] = st
        m["gnss"] = g
        said.append(f"GNSS {lat[0]}, {lon[0]}")
    sp = cols.get(("speed", "")) or cols.get(("odom_vel", "x"))
    if sp and sp[1]:
        w: dict[str, Any] = {"speed": {"column": sp[0], "unit": sp[1]}}
        stg = cols.get(("steering", ""))
        if stg and stg[1]:
            w["steering"] = {"column": stg[0], "unit": stg[1]}
        m["wheel"] = w
        said.append(f"wheel speed '{sp[0]}' in {sp[1]}")
    for stream in ("imu", "mag", "gnss", "wheel"):
        if stream in m and len(own) > 1:
            m[stream]["time"] = own.get(stream, m["time"])
    if not any(k in m for k in ("imu", "mag", "gnss", "wheel")):
        why = "no sensor columns with their units (accel_x_mps2 / acc_x_g, gyro_x_dps, ...)"
        if unitless:
            why += f"; these carry no unit: {', '.join(unitless[:6])}" + _unit_hint(
                cols, unitless, values
            )
        return None, why
    if unitless:  # a speed column without its unit beside an IMU: left out, and said
        said.append(
            f"left out for want of a unit: {', '.join(unitless[:6])}"
            + _unit_hint(cols, unitless, values)
        )
    if given:
        said.append("units of unnamed columns from --unit / [units]")
    return m, "; ".join(said)


def _given_units(units: dict[str, str]) -> dict[str, str]:
    """``--unit`` / ``[units]`` keys → the quantities of ``_parse`` they give a unit to."""
    out = {}
    for q, keys in (("accel", ("accel",)), ("gyro", ("gyro",)), ("mag", ("mag", "field")),
                    ("speed", ("speed",)), ("odom_vel", ("speed",)),
                    ("steering", ("steering", "angle"))):  # fmt: skip
        u = next((units[k] for k in keys if units.get(k)), None)
        if u:
            out[q] = str(u)
    return out


# nominal accelerometer sensitivities in counts per g: the powers of two of every MEMS
# part's ranges (MPU-6050 16384 at ±2 g … BMI088 1365 at ±24 g are near none: said as read)
_COUNTS_PER_G = tuple(2**k for k in range(8, 16))


def _unit_hint(cols: dict, unitless: list[str], values) -> str:
    """What to give for the unitless columns: ``--unit`` per quantity, the accelerometer's
    unit read off its median magnitude (1 g at rest or in a drive: 9.81 → m/s², 1 → g,
    1000 → mg, 2048 → counts:2048); a gyro's or magnetometer's unit the numbers do not say."""
    qs = {q for (q, _), (c, _u) in cols.items() if c in unitless}
    tips = []
    if "accel" in qs:
        tip = "accel=UNIT (m/s^2, g, mg or counts:N per g)"
        got = [cols.get(("accel", a)) for a in "xyz"]
        if values is not None and all(got):
            try:
                a = np.stack([values(c) for c, _ in got], axis=1)
                n = np.linalg.norm(a[np.isfinite(a).all(axis=1)], axis=1)
                med = float(np.median(n)) if len(n) else float("nan")
            except (ValueError, KeyError):
                med = float("nan")
            guess = _accel_unit(med)
            if guess:
                tip = f"accel={guess}: their magnitude's median is {med:.4g}"
        tips.append(tip)
    if "gyro" in qs:
        tips.append("gyro=UNIT from its datasheet (rad/s, deg/s or counts:N per °/s)")
    if "mag" in qs:
        tips.append("mag=UNIT (T, uT, gauss or counts:N per µT)")
    if qs & {"speed", "odom_vel"}:
        tips.append("speed=UNIT (m/s, km/h, mph)")
    if "steering" in qs:
        tips.append("steering=UNIT (rad, deg)")
    return f"; give their units with --unit: {', '.join(tips)}" if tips else ""


def _accel_unit(norm: float) -> str | None:
    """The unit an accelerometer's median magnitude says (gravity, within 8 %), or None."""
    if not np.isfinite(norm) or norm <= 0:
        return None
    for unit, g in (("m/s^2", 9.80665), ("g", 1.0), ("mg", 1000.0)):
        if abs(norm / g - 1.0) < 0.08:
            return unit
    best = min(_COUNTS_PER_G, key=lambda c: abs(np.log(norm / c)))
    return f"counts:{best}" if abs(norm / best - 1.0) < 0.08 else None


def _xsens(lower: dict[str, str]) -> tuple[dict[str, Any], str] | None:
    """An Xsens MT Manager export (``PacketCounter, SampleTimeFine, Acc_X …, Gyr_X …,
    Mag_X …``; MT Manager's documented export units: m/s², rad/s, the magnetic field in
    arbitrary units normalized to the field at calibration, SampleTimeFine in 10 kHz ticks),
    or None. Its ``FreeAcc_*`` (gravity removed) and orientation columns are left out; the
    field's arbitrary units are taken as ≈ 50 µT each (only its direction is used)."""
    if "sampletimefine" not in lower or not all(
        f"{q}_{a}" in lower for q in ("acc", "gyr") for a in "xyz"
    ):
        return None
    m: dict[str, Any] = {
        "time": {"column": lower["sampletimefine"], "rate_hz": 10000.0},
        "imu": {
            "accel": {"columns": [lower[f"acc_{a}"] for a in "xyz"], "unit": "m/s^2"},
            "gyro": {"columns": [lower[f"gyr_{a}"] for a in "xyz"], "unit": "rad/s"},
        },
    }
    said = "an Xsens MT Manager export (SampleTimeFine 10 kHz ticks; Acc_* m/s², Gyr_* rad/s"
    if all(f"mag_{a}" in lower for a in "xyz"):
        m["mag"] = {"field": {"columns": [lower[f"mag_{a}"] for a in "xyz"], "unit": "counts:0.02"}}
        said += "; Mag_* in arbitrary units, taken as ≈ 50 µT each"
    return m, said + ")"
