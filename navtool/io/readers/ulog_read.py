"""PX4 ULog (``.ulg``) through pyulog: IMU, magnetometer and GNSS into raw streams.

Topics (PX4 uORB, https://docs.px4.io/main/en/msg_docs/): IMU from ``sensor_combined``
(``gyro_rad``, ``accelerometer_m_s2``; the accelerometer sample is ``timestamp +
accelerometer_timestamp_relative``), else ``vehicle_imu`` (delta angle / velocity over their
dt); magnetometer from ``vehicle_magnetometer`` (``magnetometer_ga``, gauss) else
``sensor_mag`` (``x, y, z`` gauss) else, in older firmware, ``sensor_combined``'s
``magnetometer_ga`` (its updates where ``magnetometer_timestamp_relative`` moves); the
mapping's ``[topics] mag`` names one of them; GNSS from ``vehicle_gps_position`` or ``sensor_gps``
(``lat``/``lon`` 1e-7 deg and ``alt`` mm in older logs, ``latitude_deg``/``longitude_deg``/
``altitude_msl_m`` in newer ones; ``eph``/``epv`` m as σ; ``fix_type`` 3 = 3-D fix, 4 DGPS,
5/6 RTK; NED velocity with ``s_variance_m_s``); the barometer from ``vehicle_air_data``
(``baro_pressure_pa``).

Conversions at this edge: PX4's body frame is FRD and its navigation frame NED; navtool's
are FLU and ENU (REP-103): body vectors (x, −y, −z), NED velocity → ENU (e, n, −d); gauss →
tesla (1e-4). Time: PX4 stamps are µs since boot; the GNSS ``time_utc_usec`` gives the boot
epoch (median offset), else the stamps stay relative to boot with a note.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import FRD_TO_FLU as FRD_FLU
from navtool.io.raw import (
    MAV_TYPE_NAMES,
    RawLog,
    RawStream,
    gnss_columns,
    kind_from_mav_type,
    status_from_fix_type,
    vehicle_metadata,
)

GAUSS_T = 1e-4


def _ulog(path: Path):
    try:
        from pyulog import ULog
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(
            f"{path}: a PX4 ULog; reading it needs pyulog: pip install 'navtool[ulog]'"
        ) from exc
    try:
        return ULog(str(path))
    except Exception as exc:  # pyulog raises bare Exceptions on bad headers
        raise InputError(f"{path}: cannot read as a PX4 ULog ({exc}); is it truncated?") from exc


def _vec(d: dict, name: str) -> np.ndarray | None:
    keys = [f"{name}[{i}]" for i in range(3)]
    if not all(k in d for k in keys):
        return None
    return np.stack([np.asarray(d[k], float) for k in keys], 1)


def _first(u, *names):
    for n in names:
        ds = [d for d in u.data_list if d.name == n]
        if ds:
            return min(ds, key=lambda d: d.multi_id)
    return None


def _mag(u, name: str):
    """(field gauss FRD (N, 3), stamps µs) of ULog topic ``name``, or (None, None):
    vehicle_magnetometer.magnetometer_ga, sensor_mag.x/y/z, or older firmware's
    sensor_combined.magnetometer_ga (held between the magnetometer's own, slower updates:
    only the rows where it changes are samples, stamped with its relative timestamp)."""
    d = _first(u, name)
    if d is None:
        return None, None
    d = d.data
    if name == "sensor_mag" and all(k in d for k in "xyz"):
        return np.stack([np.asarray(d[k], float) for k in "xyz"], 1), d.get(
            "timestamp_sample", d["timestamp"]
        )
    f = _vec(d, "magnetometer_ga")
    if f is None:
        return None, None
    t = np.asarray(d["timestamp"], np.int64)
    if name == "sensor_combined":
        rel = np.asarray(d.get("magnetometer_timestamp_relative", np.zeros(len(t))), np.int64)
        ok = np.abs(rel) < 1_000_000  # PX4's RELATIVE_TIMESTAMP_INVALID is 0x7fffffff
        t = t + np.where(ok, rel, 0)
        # a new update where its own stamp moves (values may repeat: a quantized field);
        # without valid relative stamps, where the value changes
        if ok.any():
            new = np.r_[True, np.diff(t) != 0] & ok
        else:
            new = np.r_[True, np.any(np.diff(f, axis=0) != 0, axis=1)]
        new &= np.all(np.isfinite(f), axis=1) & (np.linalg.norm(f, axis=1) > 0)
        f, t = f[new], t[new]
        if not len(f):
            return None, None
    return f, t


def read_ulog(path: Path, topics: dict | None = None) -> RawLog:
    """The IMU, magnetometer and GNSS of one ULog as raw streams (SI, FLU/ENU, epoch ns).
    ``topics``: the mapping's [topics] (``mag = "sensor_combined"`` picks that uORB topic)."""
    u = _ulog(path)
    log = RawLog(sources=[str(path)])
    for d in u.data_list:
        log.topics_seen[f"{d.name}.{d.multi_id}" if d.multi_id else d.name] = "px4/" + d.name
    gps = _first(u, "vehicle_gps_position", "sensor_gps")
    boot_ns = 0
    have_utc = False
    if gps is not None and "time_utc_usec" in gps.data:
        utc = np.asarray(gps.data["time_utc_usec"], np.int64)
        ok = utc > 1_000_000_000_000_000  # after 2001: a real UTC time
        if ok.any():
            ts = np.asarray(gps.data["timestamp"], np.int64)
            boot_ns = int(np.median(utc[ok] - ts[ok])) * 1000
            have_utc = True  # (an offset of 0: a simulator's log stamped on UTC already)
    if not have_utc:
        log.metadata["navtool.notes"] = {
            "ulog": f"{path.name}: no GNSS UTC time: stamps are relative to the autopilot's boot"
        }
    mav_type = u.initial_parameters.get("MAV_TYPE")
    if mav_type is not None and (kind := kind_from_mav_type(int(mav_type))) is not None:
        what = f"{path.name}: PX4 MAV_TYPE {int(mav_type)} ({MAV_TYPE_NAMES[int(mav_type)]})"
        log.metadata |= vehicle_metadata(kind, what)

    def stamp(us) -> np.ndarray:
        return boot_ns + np.asarray(us, np.int64) * 1000

    sc = _first(u, "sensor_combined")
    if sc is not None and _vec(sc.data, "gyro_rad") is not None:
        d = sc.data
        t = np.asarray(d["timestamp"], np.int64)
        rel = np.asarray(d.get("accelerometer_timestamp_relative", np.zeros(len(t))), np.int64)
        # the accelerometer sample is stamped relative to the gyro's; both within a ms
        t_us = t + np.where(np.abs(rel) < 1_000_000, rel // 2, 0)
        log.streams.append(
            RawStream(
                "imu",
                "sensor_combined",
                "px4/sensor_combined",
                str(path),
                "imu_link",
                stamp(t_us),
                {
                    "accel": _vec(d, "accelerometer_m_s2") * FRD_FLU,
                    "gyro": _vec(d, "gyro_rad") * FRD_FLU,
                },
            )
        )
    else:
        vi = _first(u, "vehicle_imu")
        if vi is not None:
            d = vi.data
            da, dv = _vec(d, "delta_angle"), _vec(d, "delta_velocity")
            dta = np.asarray(d["delta_angle_dt"], float)[:, None] * 1e-6
            dtv = np.asarray(d["delta_velocity_dt"], float)[:, None] * 1e-6
            t = d.get("timestamp_sample", d["timestamp"])
            log.streams.append(
                RawStream(
                    "imu",
                    "vehicle_imu",
                    "px4/vehicle_imu",
                    str(path),
                    "imu_link",
                    stamp(t),
                    {
                        "accel": dv / np.maximum(dtv, 1e-6) * FRD_FLU,
                        "gyro": da / np.maximum(dta, 1e-6) * FRD_FLU,
                    },
                )
            )
    air = _first(u, "vehicle_air_data")
    if air is not None and "baro_pressure_pa" in air.data:
        d = air.data
        t = d.get("timestamp_sample", d["timestamp"])
        log.streams.append(
            RawStream("baro", "vehicle_air_data", "px4/vehicle_air_data", str(path), "baro",
                      stamp(t), {"pressure": np.asarray(d["baro_pressure_pa"], float)})
        )  # fmt: skip
    want = (topics or {}).get("mag")
    want = want.split(".")[0].lstrip("/") if isinstance(want, str) else None
    f, t, name = None, None, None
    for cand in [want] if want else ["vehicle_magnetometer", "sensor_mag", "sensor_combined"]:
        f, t = _mag(u, cand)
        if f is not None:
            name = cand
            break
    if want and f is None:
        raise InputError(
            f"{path}: --topic mag={want}: no magnetometer in that ULog topic (vehicle_"
            "magnetometer.magnetometer_ga, sensor_mag.x/y/z, or an old firmware's "
            "sensor_combined.magnetometer_ga)"
        )
    if f is not None:
        log.streams.append(
            RawStream(
                "mag",
                name,
                "px4/" + name,
                str(path),
                "imu_link",
                stamp(t),
                {"field": f * GAUSS_T * FRD_FLU},
            )
        )
    if gps is not None:
        log.streams.append(_gnss(gps.data, gps.name, str(path), stamp(gps.data["timestamp"])))
    if not log.streams:
        raise InputError(
            f"{path}: a PX4 ULog without sensor_combined, vehicle_imu, vehicle_magnetometer, "
            "sensor_mag or vehicle_gps_position: nothing navtool can fuse"
        )
    return log


def _gnss(d: dict, name: str, source: str, t_ns: np.ndarray) -> RawStream:
    n = len(t_ns)
    if "latitude_deg" in d:  # PX4 ≥ 1.14
        lat = np.asarray(d["latitude_deg"], float)
        lon = np.asarray(d["longitude_deg"], float)
        alt = np.asarray(d.get("altitude_msl_m", d.get("altitude_ellipsoid_m")), float)
    else:
        lat = np.asarray(d["lat"], float) * 1e-7
        lon = np.asarray(d["lon"], float) * 1e-7
        alt = np.asarray(d["alt"], float) * 1e-3
    eph = np.asarray(d.get("eph", np.full(n, np.nan)), float)
    epv = np.asarray(d.get("epv", np.full(n, np.nan)), float)
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = eph**2
    cov[:, 2, 2] = epv**2
    cov[~(np.isfinite(eph) & (eph > 0) & (eph < 1000))] = np.nan  # "unknown" (PX4 writes 999)
    status = status_from_fix_type(d.get("fix_type", np.full(n, 3)))
    nofix = status < 0
    vel = vcov = None
    if all(k in d for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")):
        vel = np.stack(
            [np.asarray(d[k], float) for k in ("vel_e_m_s", "vel_n_m_s", "vel_d_m_s")], 1
        )
        vel[:, 2] *= -1.0
        valid = np.asarray(d.get("vel_ned_valid", np.ones(n)), bool) & (status >= 0)
        vel[~valid] = np.nan
        s = np.asarray(d.get("s_variance_m_s", np.full(n, 0.5)), float)
        s = np.where(np.isfinite(s) & (s > 0), s, 0.5)
        vcov = np.zeros((n, 3, 3))
        vcov[:, 0, 0] = vcov[:, 1, 1] = s**2
        vcov[:, 2, 2] = (2 * s) ** 2
    cols = gnss_columns(
        np.where(nofix, np.nan, lat),
        np.where(nofix, np.nan, lon),
        np.where(nofix, np.nan, alt),
        cov,
        status,
        d.get("satellites_used", np.full(n, -1)),
        vel,
        vcov,
    )
    return RawStream("gnss", name, "px4/" + name, source, "gps", t_ns, cols)
