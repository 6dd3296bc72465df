"""comma2k19 segments (comma.ai's driving dataset, github.com/commaai/comma2k19): a directory
per minute of driving with ``processed_log/`` (numpy arrays: a ``t`` of seconds on the
device's boot clock and a ``value`` per signal) and ``global_pose/`` (the dataset's
reference: camera poses from comma's tightly coupled INS/GNSS/vision solution, ECEF).

What is read, as the dataset's README defines it:

- IMU: ``IMU/accelerometer`` (m/s²) and ``IMU/gyro_uncalibrated`` (rad/s; the phone's own
  bias-corrected ``IMU/gyro`` is an online Android estimate that can jump, the raw rate
  with its bias is what the fusion should see), axes forward-right-down → FLU;
- magnetometer ``IMU/magnetometer`` (µT → T; the raw ``magnetometer_uncalibrated`` carries
  the phone's own ~160 µT), same axes;
- wheel: ``CAN/speed`` (m/s) and ``CAN/steering_angle`` (steering-wheel angle, deg, positive
  left; the road-wheel angle is it over ``[vehicle] steering_ratio``);
- GNSS: ``GNSS/live_gnss_ublox`` (lat, lon, speed, UTC ms, alt, bearing), else the phone's
  ``live_gnss_qcom``; no accuracy in the arrays: the fixes' σ is "unknown" (the reader's
  default is assumed and said);
- reference ``/ground_truth/odom``: ``frame_positions`` / ``frame_orientations``
  (ECEF → camera forward-right-down, Hamilton wxyz) at the video frames' ``frame_times``, put
  in the recording's ENU frame (about the first fix) by ``read_recording``.

A route directory (its numbered segments inside) reads as all its segments in order.

All stamps stay on the boot clock the log has (the receiver's UTC is 0.2 s behind its
arrival there: the fusion estimates that offset).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import InputError
from navtool.io.raw import RawLog, RawStream, gnss_columns

FRD_FLU = np.array([1.0, -1.0, -1.0])


def route_segments(path: Path) -> list[Path]:
    """The segment directories of a comma2k19 route directory (numbered, in order), or []."""
    if not path.is_dir() or segment_dir(path) is not None:
        return []
    segs = [p for p in path.iterdir() if p.is_dir() and p.name.isdigit() and segment_dir(p)]
    return sorted(segs, key=lambda p: int(p.name))


def segment_dir(path: Path) -> Path | None:
    """The segment directory ``path`` is (or whose ``processed_log`` it is), else None."""
    if (path / "processed_log").is_dir():
        return path
    if path.name == "processed_log" and (path / "IMU").is_dir():
        return path.parent
    return None


def _load(seg: Path, *parts: str, required: bool = True):
    p = seg.joinpath(*parts)
    if not p.exists():
        if required:
            raise InputError(
                f"{seg}: a comma2k19 segment without {'/'.join(parts)}; copy the whole "
                "segment directory (processed_log/ and global_pose/ as the dataset has them)"
            )
        return None
    try:
        return np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"{p}: not a numpy array ({exc}); the file is damaged") from exc


def _signal(seg: Path, group: str, name: str, required: bool = True):
    t = _load(seg, "processed_log", group, name, "t", required=required)
    if t is None:
        return None, None
    v = _load(seg, "processed_log", group, name, "value")
    if len(t) != len(v):
        raise InputError(
            f"{seg}/processed_log/{group}/{name}: {len(t)} stamps for {len(v)} values; "
            "the segment is truncated"
        )
    return np.round(np.asarray(t, float) * 1e9).astype(np.int64), np.asarray(v, float)


def read_comma(path: Path) -> RawLog:
    seg = segment_dir(path)
    if seg is None:
        raise InputError(f"{path}: not a comma2k19 segment (no processed_log/ inside)")
    src = str(seg)
    log = RawLog(sources=[src])
    notes = []
    t, acc = _signal(seg, "IMU", "accelerometer")
    tg, gyr = _signal(seg, "IMU", "gyro_uncalibrated", required=False)
    if tg is None:
        tg, gyr = _signal(seg, "IMU", "gyro")
        notes.append("IMU/gyro (the phone's bias-corrected rate: no gyro_uncalibrated)")
    if not np.array_equal(t, tg):
        # (the example segment's share one clock tick; another phone may log them apart):
        # the gyro interpolated to the accelerometer's stamps, within their common span
        o, og = np.argsort(t, kind="stable"), np.argsort(tg, kind="stable")
        t, acc, tg, gyr = t[o], acc[o], tg[og], gyr[og]
        keep = (t >= tg[0]) & (t <= tg[-1])
        if keep.sum() < 2:
            raise InputError(
                f"{seg}: the accelerometer and gyro stamps do not overlap; the segment is damaged"
            )
        t, acc = t[keep], acc[keep]
        gyr = np.stack([np.interp(t, tg, gyr[:, k]) for k in range(3)], axis=1)
        notes.append("the gyro interpolated to the accelerometer's stamps (they differ)")
    log.streams.append(
        RawStream(
            "imu", "/comma/imu", "comma2k19/IMU", src, "imu", t,
            {"accel": acc * FRD_FLU, "gyro": gyr * FRD_FLU},
        )
    )  # fmt: skip
    # Android's hard-iron-corrected field (the raw one carries the phone's ~160 µT)
    tm, mag = _signal(seg, "IMU", "magnetometer", required=False)
    if tm is not None and len(tm):
        log.streams.append(
            RawStream("mag", "/comma/mag", "comma2k19/IMU", src, "imu", tm,
                      {"field": mag * 1e-6 * FRD_FLU})
        )  # fmt: skip
    tw, speed = _signal(seg, "CAN", "speed", required=False)
    if tw is not None:
        cols = {"speed": speed.reshape(len(tw), -1)[:, 0]}
        ts, steer = _signal(seg, "CAN", "steering_angle", required=False)
        if ts is not None and len(ts) > 1 and np.all(np.diff(ts) > 0):
            # its own CAN frame: interpolated to the speed's stamps (both ~80 Hz)
            a = np.radians(steer.reshape(len(ts), -1)[:, 0])
            cols["steering"] = np.interp(tw, ts, a)
            notes.append(
                "CAN/steering_angle is the steering-wheel angle: set [vehicle] steering_ratio"
            )
        log.streams.append(RawStream("wheel", "/comma/can", "comma2k19/CAN", src, "base_link",
                                     tw, cols))  # fmt: skip
    for name in ("live_gnss_ublox", "live_gnss_qcom"):
        tf, fix = _signal(seg, "GNSS", name, required=False)
        if tf is not None and len(tf):
            break
    else:
        tf = None
    if tf is not None:
        if fix.ndim != 2 or fix.shape[1] < 6:
            raise InputError(f"{seg}/processed_log/GNSS/{name}: expected 6 columns per fix")
        n = len(tf)
        # (speed and bearing are left out: a course without a vertical or a σ, and measured
        # on this dataset's minute it did not help the fusion)
        # a row without a fix (NaN, or the 0°/0° a phone reports before its first): status -1
        nofix = ~(np.isfinite(fix[:, 0]) & np.isfinite(fix[:, 1]))
        nofix |= (fix[:, 0] == 0.0) & (fix[:, 1] == 0.0)
        cols = gnss_columns(
            fix[:, 0], fix[:, 1], fix[:, 4], np.full((n, 3, 3), np.nan),
            np.where(nofix, -1.0, 0.0), np.full(n, -1.0),
        )  # fmt: skip
        log.streams.append(RawStream("gnss", f"/comma/{name}", "comma2k19/GNSS", src, "gps", tf,
                                     cols))  # fmt: skip
    ref = _reference(seg)
    if ref is not None:
        log.streams.append(ref)
    log.topics_seen.update({s.topic: s.msgtype for s in log.streams})
    notes.insert(0, f"{seg.name}: comma2k19 segment")
    log.metadata["navtool.notes"] = {"comma2k19": "; ".join(notes)}
    return log


def _reference(seg: Path) -> RawStream | None:
    """The dataset's camera poses as a reference trajectory, in ECEF (``ecef``, ``vel_ecef``
    and ``quat_eb``: body FLU → ECEF); the recording puts them in its ENU frame. Its frame
    is the IMU's ("imu"): the device frame of the phone that holds both the camera and the
    IMU (comma2k19's README), so the report compares it at the IMU."""
    gp = seg / "global_pose"
    if not (gp / "frame_positions").exists():
        return None
    t = _load(seg, "global_pose", "frame_times")
    pos = _load(seg, "global_pose", "frame_positions")
    vel = _load(seg, "global_pose", "frame_velocities")
    q = _load(seg, "global_pose", "frame_orientations")
    if not (len(t) == len(pos) == len(vel) == len(q)):
        raise InputError(f"{gp}: frame_times and the poses differ in length; damaged")
    r_ce = Rotation.from_quat(np.c_[q[:, 1:4], q[:, 0]])  # Hamilton wxyz → xyzw
    R_ec = r_ce.inv().as_matrix() if _maps_ecef_to_camera(r_ce, vel) else r_ce.as_matrix()
    # camera forward-right-down → body FLU, then camera → ECEF
    quat = Rotation.from_matrix(R_ec * FRD_FLU[None, None, :]).as_quat()
    ts = np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    return RawStream(
        "reference", "/ground_truth/odom", "comma2k19/global_pose", str(seg), "imu", ts,
        {"ecef": np.asarray(pos, float), "vel_ecef": np.asarray(vel, float), "quat_eb": quat},
    )  # fmt: skip


def _maps_ecef_to_camera(r: Rotation, vel_ecef: np.ndarray) -> bool:
    """The dataset says its quaternions rotate ECEF into the camera frame; which way a
    library applies them is a convention: the one whose camera x points along the velocity."""
    fast = np.linalg.norm(vel_ecef, axis=1) > 3.0
    if not fast.any():
        return True
    fwd_a = r.apply(vel_ecef[fast])[:, 0]  # ECEF velocity in camera axes, if r is ECEF → cam
    fwd_b = r.inv().apply(vel_ecef[fast])[:, 0]
    return float(np.median(fwd_a)) >= float(np.median(fwd_b))
