"""Assemble raw columns from any number of inputs into one cleaned ``Recording``; write the
canonical MCAP."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navtool import __version__
from navtool._memory import trim
from navtool.errors import ConfigError, DataError, InputError, TopicError
from navtool.io.cleanup import CleanupReport, clean
from navtool.io.codecs import ros_msgs as rm
from navtool.io.mapping import Mapping
from navtool.io.odometry import body_velocity, pose_height
from navtool.io.raw import FRD_TO_FLU, RawLog, RawStream
from navtool.io.readers.bag_read import read_bag
from navtool.io.readers.can_read import CAN_SUFFIXES, read_can
from navtool.io.readers.csv_read import read_csv
from navtool.io.sniff import LOG_SUFFIXES, SUPPORTED, foreign, log_files, sniff
from navtool.io.units import factor, latlon_degrees
from navtool.model import (
    DEFAULT_GNSS_SIGMA_M,
    BaroSamples,
    GnssFixes,
    ImuSamples,
    MagSamples,
    Origin,
    Recording,
    Trajectory,
    WheelOdometry,
    null_island,
)
from navtool.progress import task

_REQUIRED = {
    "imu": ["accel", "gyro"],
    "mag": ["field"],
    "gnss": [],
    "gnss_vel": ["vel"],
    "wheel": ["speed"],
    "baro": ["pressure"],
    "reference": ["pos", "quat"],
}
# |value| no sensor reaches, in SI (m/s², rad/s, T, m/s): only a damaged file or a unit off by
# orders of magnitude does (a byte flip in a float's exponent gives 1e90); the unit checks of
# `info` and `fuse` warn about the ordinary mistakes (g, deg/s, µT) long before these
_LIMITS = {
    "imu": {"accel": (1e6, "m/s²"), "gyro": (1e6, "rad/s")},
    "mag": {"field": (1e6, "T")},
    "baro": {"pressure": (1e6, "Pa")},
    "gnss_vel": {"vel": (1e5, "m/s")},
    "wheel": {"speed": (1e5, "m/s"), "steering": (1e3, "rad"), "yaw_rate": (1e6, "rad/s")},
    "gnss": {"lat": (90.0, "deg"), "lon": (180.0, "deg"), "alt": (1e7, "m"), "cov": (1e14, "m²")},
}


def _drop_spikes(topic: str, t: np.ndarray, c: dict, notes: list[str]):
    """The IMU without its isolated glitches (``cleanup.isolated_spikes``), said in a note."""
    from navtool.io.cleanup import SPIKE_ACCEL_MPS2, SPIKE_GYRO_RPS, isolated_spikes

    sa = isolated_spikes(c["accel"], SPIKE_ACCEL_MPS2)
    sg = isolated_spikes(c["gyro"], SPIKE_GYRO_RPS)
    bad = sa | sg
    if not bad.any():
        return t, c
    i = int(np.argmax(bad))
    what = " and ".join(
        f"{n} {k} samples more than {thr:g} {u} off their neighbours"
        for k, n, thr, u in (
            ("accelerometer", int(sa.sum()), SPIKE_ACCEL_MPS2, "m/s²"),
            ("gyro", int(sg.sum()), SPIKE_GYRO_RPS, "rad/s"),
        )
        if n
    )
    notes.append(
        f"{topic}: {what} (glitches: a corrupted frame or bus error; first "
        f"{(t[i] - t[0]) * 1e-9:.2f} s into the stream): left out"
    )
    return t[~bad], {k: np.asarray(v)[~bad] for k, v in c.items()}


def _gnss_velocity(t: np.ndarray, fix_cols: dict, vel_stream):
    """ENU antenna velocity per fix: the fix message's own (GPSFix speed/track/climb with a
    stated error) or, from a separate velocity topic, the sample within 0.1 s of the fix."""
    n = len(t)
    vel = np.full((n, 3), np.nan)
    vcov = np.full((n, 3, 3), np.nan)
    if "vel" in fix_cols:
        vel[:] = fix_cols["vel"]
        vcov[:] = fix_cols["vcov"].reshape(-1, 3, 3)
    if vel_stream is not None:
        tv, cv, _ = vel_stream
        i = np.clip(np.searchsorted(tv, t), 1, max(len(tv) - 1, 1))
        i = np.where(np.abs(tv[i - 1] - t) <= np.abs(tv[np.minimum(i, len(tv) - 1)] - t), i - 1, i)
        i = np.minimum(i, len(tv) - 1)
        near = np.abs(tv[i] - t) <= 100_000_000
        vel[near] = np.asarray(cv["vel"])[i[near]]
        vcov[near] = np.asarray(cv["vcov"]).reshape(-1, 3, 3)[i[near]]
    if not np.isfinite(vel).any():
        return None, None
    return vel, vcov


def _open(path: Path, mapping: Mapping, msg_dirs: tuple[str, ...], dbc=()) -> RawLog:
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    if path.is_file() and path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    kind = sniff(path)
    if kind.startswith("unknown") and foreign(path) is not None:
        raise InputError(f"{path}: not a log navtool reads ({kind[9:]}); supported: {SUPPORTED}")
    if kind == "csv" or (kind.startswith("unknown") and mapping.csv is not None):
        return read_csv(path, mapping.csv, mapping.rate_hz, mapping.units)
    if kind == "ulog":
        from navtool.io.readers.ulog_read import read_ulog

        with task(f"reading {path.name}"):
            return read_ulog(path, mapping.topics)
    if kind == "nmea":
        from navtool.io.readers.nmea_read import read_nmea

        return read_nmea(path)
    if kind == "ubx":
        from navtool.io.readers.ubx_read import read_ubx

        with task(f"reading {path.name}"):
            return read_ubx(path)
    if kind == "rtklib":
        from navtool.io.readers.rtklib_pos import read_pos

        return read_pos(path)
    if kind == "sbf":
        from navtool.io.readers.sbf_read import read_sbf

        with task(f"reading {path.name}"):
            return read_sbf(path)
    if kind == "kitti":
        from navtool.io.readers.kitti_read import read_kitti_oxts

        with task(f"reading {path.name}"):
            return read_kitti_oxts(path)
    if kind == "comma2k19":
        from navtool.io.readers.comma_read import read_comma

        return read_comma(path)
    if kind == "gpx":
        from navtool.io.readers.gpx_read import read_gpx

        return read_gpx(path)
    if kind == "sensorlog":
        from navtool.io.readers.sensorlog_read import read_sensorlog

        with task(f"reading {path.name}"):
            return read_sensorlog(path)
    if kind == "sensorlogger":
        from navtool.io.readers.sensorlogger_read import read_sensorlogger

        with task(f"reading {path.name}"):
            return read_sensorlogger(path)
    if kind == "novatel":
        from navtool.io.readers.novatel_read import read_novatel

        return read_novatel(path)
    if kind == "gnsslogger":
        from navtool.io.readers.gnsslogger_read import read_gnsslogger

        with task(f"reading {path.name}"):
            return read_gnsslogger(path)
    if kind == "tlog":
        from navtool.io.readers.tlog_read import read_tlog

        with task(f"reading {path.name}"):
            return read_tlog(path)
    if kind == "dataflash":
        from navtool.io.readers.dataflash_read import read_dataflash

        with task(f"reading {path.name}"):
            return read_dataflash(path)
    if kind.startswith("unknown"):
        raise InputError(f"{path}: not a log navtool reads ({kind[9:]}); supported: {SUPPORTED}")
    with task(f"reading {path.name}") as update:
        return read_bag(path, mapping, msg_dirs, progress=update, dbc=dbc)


def _on_folder_clocks(logs: list[RawLog], in_dir: set[Path], mapping: Mapping) -> None:
    """The CSVs of a phyphox export folder (its ``meta/time.csv``) put on UTC, said."""
    from navtool.io.readers.csv_read import folder_clock, on_folder_clock

    if mapping.csv is not None:
        return
    clocks: dict[Path, list | None] = {}
    for lg in logs:
        src = [Path(s) for s in lg.sources]
        if len(src) != 1 or src[0] not in in_dir or src[0].suffix.lower() != ".csv":
            continue
        d = src[0].parent
        if d not in clocks:
            clocks[d] = folder_clock(d)
        if clocks[d] is None:
            continue
        for r in lg.streams:
            on_folder_clock(r, clocks[d])
        lg.metadata.setdefault("navtool.notes", {})[f"folder_clock:{d}"] = (
            f"{d}: the stamps put on UTC by meta/time.csv (phyphox: each START's system time)"
        )


# ROS time's seconds are an int32 (builtin_interfaces/Time, ROS 1's time): stamps past
# 2038-01-19 cannot be written to a bag or MCAP, and no recorder made them — a time unit or
# offset mistake (µs read as ns ×1000, an epoch added twice)
_LAST_STAMP_NS = (2**31 - 1) * 1_000_000_000


def _check_epoch(raw: RawStream) -> None:
    if len(raw.t_ns) and int(np.max(raw.t_ns)) > _LAST_STAMP_NS:
        when = np.datetime64(int(np.max(raw.t_ns)) // 1_000_000_000, "s")
        raise DataError(
            f"{raw.source}: {raw.topic}: stamps reach {when} UTC, past 2038-01-19, the last "
            "time ROS messages carry: a time unit or offset mistake; give the time column's "
            "unit (and whether it is relative) in a --mapping file"
        )


def _unit_scale(raw: RawStream, units: dict[str, str]) -> None:
    """Apply the mapping's [units] to a bag stream (CSV columns are converted on reading)."""
    if raw.msgtype in ("csv", "can") or raw.msgtype.startswith(
        ("px4/", "nmea", "ardupilot/", "mavlink/")
    ):
        return  # converted on reading (or SI by the format's definition)
    if not units:
        return
    table = {
        "imu": {"accel": "accel", "gyro": "gyro"},
        "mag": {"field": "mag"},
        "wheel": {"speed": "speed", "steering": "angle"},
    }
    for col, kind in table.get(raw.stream, {}).items():
        unit = units.get(col) or units.get(kind)
        if unit and col in raw.cols:
            raw.cols[col] = np.asarray(raw.cols[col], float) * factor(kind, unit)
    if raw.stream == "gnss" and units.get("latlon"):
        for col in ("lat", "lon"):
            if col in raw.cols:
                raw.cols[col] = latlon_degrees(raw.cols[col], units["latlon"])


def _axes(raw: RawStream, axes: dict[str, str]) -> None:
    """``[axes] imu = "frd"``: a device's FRD body axes to FLU (x, −y, −z), for bag sources
    (CSV and CAN have their own ``axes`` key; ULog/DataFlash are converted on reading)."""
    if str(axes.get(raw.stream, "flu")).lower() != "frd" or raw.msgtype in ("csv", "can"):
        return
    if raw.msgtype.startswith(("px4/", "ardupilot/", "mavlink/")):
        return
    for col in ("accel", "gyro", "field"):
        if col in raw.cols:
            raw.cols[col] = np.asarray(raw.cols[col], float) * FRD_TO_FLU


def _merge(stream: str, raws: list[RawStream]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    arrs = [r.arrays() for r in raws]
    keys = [set(c) for _, c in arrs]
    if all(k == keys[0] for k in keys):
        t = np.concatenate([a[0] for a in arrs])
        cols = {k: np.concatenate([a[1][k] for a in arrs]) for k in keys[0]}
        return t, cols
    if stream == "wheel":  # e.g. steering from AckermannDrive, yaw rate from Twist: join on stamp
        t0, c0 = arrs[0]
        out = dict(c0)
        for t1, c1 in arrs[1:]:
            o = np.argsort(t1, kind="stable")
            t1 = t1[o]
            # on the same stamps (Ackermann + twist as navtool writes them) or on its own
            # (Autoware's SteeringReport beside its VelocityReport): interpolated, never
            # across more than two of its periods
            j = np.clip(np.searchsorted(t1, t0), 1, max(len(t1) - 1, 1))
            gap = np.minimum(np.abs(t1[j] - t0), np.abs(t1[j - 1] - t0))
            near = gap <= 2 * float(np.median(np.diff(t1))) if len(t1) > 1 else gap == 0
            for k, v in c1.items():
                if k not in out:
                    v = np.asarray(v, float)[o]
                    col = np.full(len(t0), np.nan)
                    col[near] = np.interp(t0[near], t1, v) if len(t1) > 1 else v[0]
                    out[k] = col
        return t0, out
    if stream == "imu":  # accelerometer and gyro on separate topics: joined on the first's stamps
        t0, c0 = max(arrs, key=lambda a: len(a[0]))  # the faster sensor sets the stamps
        out = dict(c0)
        for t1, c1 in arrs:
            if t1 is t0:
                continue
            for k, v in c1.items():
                if k in out or len(t1) < 2:
                    continue
                v = np.asarray(v, float).reshape(len(t1), -1)
                col = np.stack(
                    [
                        np.interp(t0, t1, v[:, i], left=np.nan, right=np.nan)
                        for i in range(v.shape[1])
                    ],
                    1,
                )
                # never across a gap: NaN where the other sensor has no sample within 2 periods
                per = float(np.median(np.diff(t1)))
                j = np.clip(np.searchsorted(t1, t0), 1, len(t1) - 1)
                near = np.minimum(np.abs(t1[j] - t0), np.abs(t1[j - 1] - t0)) <= 2 * per
                col[~near] = np.nan
                out[k] = col
        missing = set(_REQUIRED["imu"]) - set(out)
        if not missing:
            ok = np.all(np.isfinite(out["accel"]), axis=1) & np.all(
                np.isfinite(out["gyro"]), axis=1
            )
            return t0[ok], {k: np.asarray(v)[ok] for k, v in out.items()}
    raise TopicError(f"{stream}: inputs carry different fields ({[sorted(k) for k in keys]})")


def _wheel_speeds(raws: list[RawStream], t_wheel: np.ndarray):
    """Per-wheel speeds (sensor_msgs/JointState velocity, m/s) joined to the wheel stamps."""
    if not raws:
        return None, ()
    r = raws[0]
    tj = np.asarray(r.t_ns, np.int64)
    v = np.asarray(r.cols["wheels"], float)
    names = tuple(r.cols["names"][0]) if r.cols.get("names") else ()
    order = np.argsort(tj, kind="stable")
    tj, v = tj[order], v[order]
    i = np.clip(np.searchsorted(tj, t_wheel), 0, len(tj) - 1)
    out = np.full((len(t_wheel), v.shape[1]), np.nan)
    hit = tj[i] == t_wheel
    out[hit] = v[i[hit]]
    if not hit.all():
        return None, ()  # not on the same stamps: kept out rather than guessed
    return out, names


def _joined(raws: list[RawStream]) -> list[RawStream]:
    """Streams of one topic from several inputs (a route's segments) as one, in time order."""
    by_topic: dict[str, list[RawStream]] = {}
    for r in raws:
        by_topic.setdefault(r.topic, []).append(r)
    out = []
    for rs in by_topic.values():
        if len(rs) == 1:
            out.append(rs[0])
            continue
        parts = [r.arrays() for r in rs]
        t = np.concatenate([p[0] for p in parts])
        o = np.argsort(t, kind="stable")
        keys = set.intersection(*(set(p[1]) for p in parts))
        cols = {k: np.concatenate([np.asarray(p[1][k]) for p in parts])[o] for k in keys}
        r0 = rs[0]
        out.append(RawStream(r0.stream, r0.topic, r0.msgtype, r0.source, r0.frame_id, t[o], cols))
    return out


def _ecef_reference(c: dict, origin: Origin) -> dict:
    """Reference columns in ECEF (``ecef`` m, ``vel_ecef`` m/s, ``quat_eb`` body → ECEF) as
    the ENU ones (``pos``, ``quat`` body → ENU, ``vel_b``) about ``origin``."""
    from navtool.geodesy import geodetic_to_ecef, rot_enu_ecef

    R_ne = rot_enu_ecef(origin.lat_deg, origin.lon_deg)
    o = geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
    r_nb = Rotation.from_matrix(R_ne) * Rotation.from_quat(np.asarray(c["quat_eb"], float))
    v_n = np.asarray(c["vel_ecef"], float) @ R_ne.T
    return {
        "pos": (np.asarray(c["ecef"], float) - o) @ R_ne.T,
        "quat": r_nb.as_quat(),
        "vel_b": r_nb.inv().apply(v_n),
    }


def read_recording(
    inputs: list[str | Path] | str | Path,
    mapping: Mapping | None = None,
    msg_dirs: tuple[str, ...] = (),
    drop_invalid: bool = False,
    require: tuple[str, ...] = (),
    dbc: tuple[str, ...] = (),
) -> Recording:
    """Read one or more logs (ROS 1 bag, ROS 2 bag, MCAP, CSV) into one cleaned Recording.

    ``require`` names streams that must be present (e.g. ``("imu",)``): a clear TopicError
    otherwise. Clean-up (see ``navtool.io.cleanup``) is recorded in
    ``provenance["cleanup"]``.
    """
    if isinstance(inputs, (str, Path)):
        inputs = [inputs]
    mapping = mapping or Mapping()
    paths = [Path(p) for p in inputs]
    for p in paths:
        if not p.exists():
            raise InputError(f"{p}: no such file or directory")
    from navtool.io.readers.comma_read import route_segments

    paths = [s for p in paths for s in (route_segments(p) or [p])]  # a comma2k19 route
    # a plain directory: its log files, one log (a folder of CSV exports, a logger's splits)
    expanded: list[Path] = []
    in_dir: set[Path] = set()
    for p in paths:
        files = log_files(p)
        if files == []:
            raise InputError(
                f"{p}: a directory with no log files ({', '.join(LOG_SUFFIXES)}) and no rosbag2 "
                "metadata.yaml; give the log files themselves"
            )
        expanded += files or [p]
        in_dir.update(files or ())
    paths = expanded
    can_paths = [
        p for p in paths if p.suffix.lower() in CAN_SUFFIXES and p.is_file() and sniff(p) == "can"
    ]
    logs, passed = [], []
    for p in paths:
        if p in can_paths:
            continue
        try:
            logs.append(_open(p, mapping, msg_dirs, dbc))
        except ConfigError as exc:
            # a folder of one CSV per sensor (a phone app's export) holds others too (light,
            # proximity): left out, said, when the folder's other files are a log
            why = str(exc)
            if p not in in_dir or mapping.csv is not None or sniff(p) != "csv":
                raise
            if "no sensor columns" not in why or "carry no unit" in why:
                raise
            passed.append((p, exc))
    if passed and not logs and not can_paths:
        raise passed[0][1]
    _on_folder_clocks(logs, in_dir, mapping)
    if passed:
        logs[0].metadata.setdefault("navtool.notes", {})["csv_passed"] = (
            f"{passed[0][0].parent}: left out, no sensor columns navtool reads: "
            + ", ".join(p.name for p, _ in passed)
        )
    if can_paths:  # a logger's split files are one log: decoded together
        src = Path(mapping.source).parent if mapping.source != "default" else None
        with task(f"decoding CAN {can_paths[0].name}"):
            logs.append(read_can(can_paths, mapping.can, mapping.units, src, dbc))
    topics_seen: dict[str, str] = {}
    for lg in logs:
        topics_seen.update(lg.topics_seen)
    from navtool.io.fields import topic_key

    seen_keys = {topic_key(t) for t in topics_seen}
    for s, want in mapping.topics.items():
        for topic in [want] if isinstance(want, str) else want:
            if topics_seen and topic not in topics_seen and topic_key(topic) not in seen_keys:
                raise TopicError(
                    f"--topic {s}={topic}: no such topic in {', '.join(map(str, paths))}; "
                    f"topics are: {', '.join(sorted(topics_seen)) or 'none'}"
                )
    metadata: dict[str, dict[str, str]] = {}
    for lg in logs:
        for name, data in lg.metadata.items():
            # (the readers' notes of every input, not the last one's: each reader writes its
            # own "navtool.notes" table)
            metadata[name] = {**metadata.get(name, {}), **data} if name == "navtool.notes" else data

    by_stream: dict[str, list[RawStream]] = {}
    for lg in logs:
        for r in lg.streams:
            if r.stream in mapping.skip:  # switched off, whichever reader produced it
                continue
            _unit_scale(r, mapping.units)
            _axes(r, mapping.axes)
            by_stream.setdefault(r.stream, []).append(r)
    if not by_stream:
        listed = ", ".join(f"{k} [{v}]" for k, v in sorted(topics_seen.items())) or "none"
        raise TopicError(
            f"{', '.join(map(str, paths))}: no IMU, magnetometer, GNSS, wheel or "
            f"odometry topic of a type navtool knows (topics: {listed}); name them with "
            "--topic STREAM=TOPIC, and for vendor types map their fields ([fields.STREAM] in "
            "a --mapping file, definitions with --msg-dir)"
        )
    for rs in by_stream.values():
        for r in rs:
            _check_epoch(r)
    t0 = min(int(np.min(r.t_ns)) for rs in by_stream.values() for r in rs if len(r.t_ns))
    del logs
    trim()  # the readers' buffers are freed: give the heap back (navtool._memory)

    reports: list[CleanupReport] = []
    cleaned: dict[str, tuple[np.ndarray, dict[str, np.ndarray], list[RawStream]]] = {}
    for stream, raws in by_stream.items():
        if stream in ("reference", "wheel_speeds"):
            continue
        t, cols = _merge(stream, raws)
        name = "+".join(r.topic for r in raws)
        lacking = [k for k in _REQUIRED[stream] if k not in cols]
        if lacking:  # one sensor's file of a pair (an Accelerometer.csv without its gyro's)
            raise TopicError(
                f"{name}: the {stream} stream has no {' or '.join(lacking)} (it has "
                f"{', '.join(sorted(cols)) or 'nothing'}); give the file or topic that carries "
                "it too (a folder of per-sensor files is read as one log)"
            )
        t, cols, rep = clean(
            name, t, cols, _REQUIRED[stream], drop_invalid, t0, _LIMITS.get(stream),
            batches=stream == "imu",
        )  # fmt: skip
        reports.append(rep)
        if len(t):
            cleaned[stream] = (t, cols, raws)

    streams: dict[str, Any] = {}
    # the readers' own notes (NMEA without RMC, a ULog on its boot clock, damaged records)
    notes: list[str] = [v for v in metadata.get("navtool.notes", {}).values() if v]
    notes += [n for n in (r.order_note() for r in reports) if n]
    if "imu" in cleaned:
        t, c, raws = cleaned["imu"]
        t, c = _drop_spikes(raws[0].topic, t, c, notes)
        q = c.get("quat")
        streams["imu"] = ImuSamples(
            t,
            c["accel"],
            c["gyro"],
            q if q is not None and np.isfinite(q).any() else None,
            frame_id=raws[0].frame_id,
            topic=raws[0].topic,
        )
    if "mag" in cleaned:
        t, c, raws = cleaned["mag"]
        streams["mag"] = MagSamples(t, c["field"], frame_id=raws[0].frame_id, topic=raws[0].topic)
    if "wheel" in cleaned:
        t, c, raws = cleaned["wheel"]
        yr = c.get("yaw_rate")
        yr = yr if yr is not None and np.all(np.isfinite(yr)) else None
        if yr is not None and len(yr) > 10 and not np.any(yr):
            # a Twist whose angular.z is never filled is "not measured", not "driving straight"
            yr = None
            notes.append(f"{raws[0].topic}: yaw rate is exactly 0 in every message: ignored")
        ws, names = _wheel_speeds(by_stream.get("wheel_speeds", []), t)
        speed, left, up = body_velocity(c, t, raws[0].topic, notes)
        streams["wheel"] = WheelOdometry(
            t,
            speed,
            vel_left_mps=left,
            vel_up_mps=up,
            height_m=pose_height(c),
            steering_rad=c.get("steering"),
            yaw_rate_rps=yr,
            wheel_speeds_mps=ws,
            wheel_names=names,
            frame_id=raws[0].frame_id,
            topic=raws[0].topic,
        )
    if "baro" in cleaned:
        t, c, raws = cleaned["baro"]
        streams["baro"] = BaroSamples(
            t, c["pressure"], frame_id=raws[0].frame_id, topic=raws[0].topic
        )
    if "gnss" in cleaned:
        t, c, raws = cleaned["gnss"]
        cov = c["cov"].reshape(-1, 3, 3).copy()
        unknown = ~np.all(np.isfinite(cov.reshape(len(t), 9)), axis=1)
        # a horizontal variance of zero (or below a millimetre's) is no receiver's: a driver
        # that fills the covariance with zeros but calls it known (102 of 120 fixes refused
        # and blamed on the IMU); unknown, like no covariance
        with np.errstate(invalid="ignore"):
            zero = ~unknown & ((cov[:, 0, 0] < 1e-6) | (cov[:, 1, 1] < 1e-6))
        if zero.any():
            unknown |= zero
            notes.append(
                f"{raws[0].topic}: {int(zero.sum())} fixes with a zero covariance (a driver "
                "that does not fill it in): taken as unknown"
            )
        if unknown.any():  # kept unknown (NaN): the fusion measures it from their scatter
            cov[unknown] = np.nan
            notes.append(
                f"{raws[0].topic}: {int(unknown.sum())} fixes without covariance; the fusion "
                f"measures their σ from their scatter ({DEFAULT_GNSS_SIGMA_M} m horizontal "
                "until then)"
            )
        status = c["status"].astype(int)
        status[~np.isfinite(c["lat"]) | ~np.isfinite(c["lon"])] = -1
        zeros = (status >= 0) & null_island(c["lat"], c["lon"])
        if zeros.any():
            status[zeros] = -1
            notes.append(
                f"{raws[0].topic}: {int(zeros.sum())} fixes at 0° N 0° E (a receiver's zeros "
                "before its first fix): taken as no fix"
            )
        sats = c["sats"].astype(int)
        fixed = status >= 0
        if fixed.sum() >= 10 and np.all(sats[fixed] == 0):
            # every fix "from 0 satellites": a count the driver never fills in (gps_msgs'
            # satellites_used left at its default), not a receiver without satellites — all
            # of a drive's fixes were dropped as "< 4 satellites"
            sats = np.full(len(sats), -1)
            notes.append(
                f"{raws[0].topic}: every fix says 0 satellites used (a driver that does not "
                "fill the count in): the count taken as unknown"
            )
        vel, vcov = _gnss_velocity(t, c, cleaned.get("gnss_vel"))
        if "gnss_vel" in mapping.skip:  # switched off: the fix messages' own velocity too
            vel = vcov = None
        streams["gnss"] = GnssFixes(
            t,
            c["lat"],
            c["lon"],
            c["alt"],
            cov,
            status,
            num_sats=sats if np.any(sats >= 0) else None,
            vel_n_mps=vel,
            vel_cov_m2ps2=vcov,
            frame_id=raws[0].frame_id,
            topic=raws[0].topic,
        )

    origin, origin_source = None, "none"
    if "navtool.origin" in metadata:
        o = metadata["navtool.origin"]
        origin = Origin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_m"]))
        origin_source = "metadata"  # the log says where its ENU frame (and references) are
    elif "gnss" in streams:
        g = streams["gnss"]
        ok = np.nonzero(g.has_fix)[0]
        if len(ok):
            i = ok[0]
            alt = float(g.alt_m[i]) if np.isfinite(g.alt_m[i]) else 0.0  # a 2-D fix: 0 m
            origin = Origin(float(g.lat_deg[i]), float(g.lon_deg[i]), alt)
            origin_source = "first GNSS fix"  # an Odometry reference's own origin is unknown

    references = {}
    placed: list[str] = []  # references put in the recording's own ENU frame here
    for r in _joined(by_stream.get("reference", [])):
        t, c = r.arrays()
        if "ecef" in c:  # given in ECEF: into the recording's ENU frame
            if origin is None:
                continue
            c = _ecef_reference(c, origin)
            placed.append(r.topic)
        t, c, rep = clean(r.topic, t, c, _REQUIRED["reference"], drop_invalid, t0)
        reports.append(rep)
        if len(t) < 2:
            continue
        vel = Rotation.from_quat(np.array(c["quat"])).apply(np.array(c["vel_b"]))
        references[r.topic] = Trajectory(
            t, c["pos"], vel, c["quat"], origin or Origin(0, 0, 0), pos_cov_m2=None, name=r.topic
        )
        if origin is None:
            notes.append(f"{r.topic}: reference has no geodetic origin; lat/lon of it are unknown")

    for s in require:
        if s not in streams:
            listed = ", ".join(f"{k} [{v}]" for k, v in sorted(topics_seen.items())) or "none"
            raise TopicError(
                f"{', '.join(map(str, paths))}: no {s} stream (topics: {listed}); "
                f"name it with --topic {s}=TOPIC"
            )
    provenance = {
        "sources": [str(p) for p in paths],
        "topics": {s: [r.topic for r in rs] for s, rs in by_stream.items()},
        "types": {s: [r.msgtype for r in rs] for s, rs in by_stream.items()},
        "seen": dict(sorted(topics_seen.items())),  # every topic of the inputs, with its type
        "frames": {s: rs[0].frame_id for s, rs in by_stream.items()},
        "mapping": mapping.source,
        # the streams whose topics the user chose (--topic, a mapping's [topics])
        "mapped_topics": {k: v for k, v in mapping.topics.items() if v},
        "time": mapping.time,
        "origin_source": origin_source,
        "references_placed": placed,
        "cleanup": [r.as_dict() for r in reports],
        "notes": notes,
    }
    return Recording(
        origin=origin, references=references, provenance=provenance, metadata=metadata, **streams
    )


def cleanup_reports(rec: Recording) -> list[CleanupReport]:
    out = []
    for d in rec.provenance.get("cleanup", []):
        r = CleanupReport(topic=d["topic"])
        for k, v in d.items():
            if k != "gaps":
                setattr(r, k, v)
        r.gaps = [tuple(g) for g in d["gaps"]]
        out.append(r)
    return out


def write_streams(out, rec: Recording) -> None:
    """Write every stream and reference of ``rec`` on the canonical topics. A CDR writer
    (``write_rows``) gets the high-volume topics (IMU, magnetometer, NavSatFix, Ackermann,
    references) encoded at once (``navtool.io.codecs.cdr_fast``, the same bytes rosbags
    writes: 655 000 messages of a 1 h drive in ~1 s instead of ~30 s); others (a ROS 1 bag)
    message by message."""
    f = rm.MsgFactory(out.ts)
    bulk = hasattr(out, "write_rows")
    if rec.imu is not None:
        if bulk:
            out.write_rows(rm.TOPIC_IMU, rm.IMU, rec.imu.t_ns, rm.imu_rows(rec.imu))
        else:
            out.write_many(rm.TOPIC_IMU, rm.IMU, rm.imu_msgs(f, rec.imu))
    if rec.mag is not None:
        if bulk:
            out.write_rows(rm.TOPIC_MAG, rm.MAG, rec.mag.t_ns, rm.mag_rows(rec.mag))
        else:
            out.write_many(rm.TOPIC_MAG, rm.MAG, rm.mag_msgs(f, rec.mag))
    if rec.wheel is not None:
        rows = rm.ackermann_rows(rec.wheel) if bulk else None
        if rows is not None:
            out.write_rows(rm.TOPIC_ACKERMANN, rm.ACKERMANN, rec.wheel.t_ns, rows)
        for topic, ty, t, m in rm.wheel_msgs(f, rec.wheel, ackermann=rows is None):
            out.write(topic, ty, t, m)
    if rec.baro is not None:
        out.write_many(rm.TOPIC_BARO, rm.FLUID_PRESSURE, rm.baro_msgs(f, rec.baro))
    if rec.gnss is not None:
        if bulk:
            out.write_rows(rm.TOPIC_FIX, rm.NAVSATFIX, rec.gnss.t_ns, rm.navsat_rows(rec.gnss))
        for topic, ty, t, m in rm.gnss_msgs(f, rec.gnss, navsat=not bulk):
            out.write(topic, ty, t, m)
    # the log's own geodetic origin (metadata, a simulator): only then are an Odometry
    # reference's positions known in WGS-84; an origin navtool picked (the first GNSS fix) is
    # not the reference's, so neither it nor a NavSatFix made from the reference is written
    known = rec.provenance.get("origin_source", "metadata") in ("metadata", "simulator")
    placed = rec.provenance.get("references_placed", [])
    for name, traj in rec.references.items():
        odom = name if name.startswith("/") else f"/ground_truth/{name}"
        fix = (
            odom.rsplit("/", 1)[0] + "/fix"
            if odom == rm.TOPIC_GT_ODOM and (known or name in placed)
            else None
        )
        if bulk:
            o_rows, f_rows, _ = rm.trajectory_rows(traj)
            out.write_rows(odom, rm.ODOM, traj.t_ns, o_rows)
            if fix:
                out.write_rows(fix, rm.NAVSATFIX, traj.t_ns, f_rows)
            continue
        for topic, ty, t, m in rm.trajectory_msgs(f, traj, odom, fix):
            out.write(topic, ty, t, m)
    if rec.origin is not None and (known or placed):  # the references' frame: said
        o = rec.origin
        out.metadata(
            "navtool.origin",
            {"lat_deg": repr(o.lat_deg), "lon_deg": repr(o.lon_deg), "alt_m": repr(o.alt_m)},
        )


def write_recording(rec: Recording, path: str | Path, extra_metadata: dict | None = None) -> Path:
    """Write ``rec`` as canonical MCAP (atomic). Metadata ``navtool.ingest`` holds provenance."""
    path = Path(path)
    # imported here: the writer brings numba, which a reader need not set up
    from navtool.io.writers.mcap_write import McapOut, check_output_path

    check_output_path(path, [Path(s) for s in rec.provenance.get("sources", [])])
    if not rec.streams():
        raise DataError("nothing to write: the recording holds no sensor stream")
    with McapOut(path) as out:
        write_streams(out, rec)
        prov = rec.provenance
        out.metadata(
            "navtool.ingest",
            {
                "navtool_version": __version__,
                "sources": json.dumps(prov.get("sources", [])),
                "topics": json.dumps(prov.get("topics", {})),
                "mapping": prov.get("mapping", ""),
                "time": prov.get("time", "header"),
                "cleanup": json.dumps(prov.get("cleanup", [])),
                "notes": json.dumps(prov.get("notes", [])),
            },
        )
        for name, data in rec.metadata.items():
            if name not in ("navtool.ingest", "navtool.origin"):
                out.metadata(name, data)
        for name, data in (extra_metadata or {}).items():
            out.metadata(name, data)
    return path
