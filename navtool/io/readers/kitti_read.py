"""KITTI raw OXTS data (Geiger et al., "Vision meets Robotics: The KITTI Dataset", IJRR 2013;
the raw data development kit's ``dataformat.txt``): a drive's ``oxts/`` directory with
``timestamps.txt`` (one ``YYYY-MM-DD HH:MM:SS.fffffffff`` per packet) and ``data/NNNNNNNNNN.txt``
(one packet each, 30 numbers) from the car's OXTS RT3003 GPS/IMU — 10 Hz in the synced
drives, 100 Hz in the unsynced ``extract`` ones.

What is read, as the development kit defines it:

- IMU: ``ax, ay, az`` (m/s²) and ``wx, wy, wz`` (rad/s), the unit's body axes x forward,
  y left, z up (FLU). Where the accelerations come without gravity (a median magnitude far
  below g), the specific force is rebuilt from the packet's own roll/pitch, said;
- GNSS: ``lat, lon`` (deg), ``alt`` (m) with ``pos_accuracy`` (m, north/east) as σ and
  ``numsats``; velocity ``ve, vn, vu`` (ENU m/s) with ``vel_accuracy``. These are the RT3003's
  blended GPS/INS output (its RTK-aided solution), not raw receiver fixes: said;
- reference ``/ground_truth/odom``: the same packets' position and ``roll, pitch, yaw`` (rad; yaw 0
  = east, counter-clockwise: ENU), the dataset's usual ground truth.

Stamps: the timestamps as UTC (the development kit gives no zone).
"""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import InputError
from navtool.io.raw import RawLog, RawStream, gnss_columns

FIELDS = (
    "lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl wu "
    "pos_accuracy vel_accuracy navstat numsats posmode velmode orimode"
).split()
G = 9.80665


def oxts_dir(path: Path) -> Path | None:
    """The ``oxts`` directory ``path`` is or holds (a drive's ``*_sync``/``*_extract``
    folder), else None."""
    for d in (path, path / "oxts"):
        if d.is_dir() and (d / "timestamps.txt").is_file() and (d / "data").is_dir():
            return d
    return None


def _stamps(path: Path) -> np.ndarray:
    out = []
    for i, line in enumerate(path.read_text().splitlines()):
        s = line.strip()
        if not s:
            continue
        day, _, frac = s.partition(".")
        try:
            t = datetime.strptime(day, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
        except ValueError:
            raise InputError(
                f"{path}:{i + 1}: '{s[:40]}' is not a KITTI stamp (YYYY-MM-DD HH:MM:SS.fff…)"
            ) from None
        ns = int((frac + "000000000")[:9]) if frac else 0
        out.append(int(t.timestamp()) * 1_000_000_000 + ns)
    return np.asarray(out, np.int64)


def read_kitti_oxts(path: Path) -> RawLog:
    d = oxts_dir(path)
    if d is None:
        raise InputError(f"{path}: no KITTI oxts/ directory (timestamps.txt and data/)")
    t = _stamps(d / "timestamps.txt")
    files = sorted((d / "data").glob("*.txt"))
    if len(files) != len(t):
        raise InputError(
            f"{d}: {len(t)} stamps in timestamps.txt but {len(files)} packets in data/; the "
            "drive is incomplete"
        )
    rows = np.full((len(files), len(FIELDS)), np.nan)
    bad = 0
    for i, f in enumerate(files):
        v = f.read_text().split()
        try:
            rows[i, : len(v)] = np.asarray(v[: len(FIELDS)], float)
        except ValueError:
            bad += 1
        if len(v) < 23:
            bad += 1
    if bad > len(files) // 2 or len(files) < 2:
        raise InputError(f"{d}/data: not KITTI OXTS packets (30 numbers a file)")
    c = {k: rows[:, i] for i, k in enumerate(FIELDS)}
    ok = np.isfinite(rows[:, :23]).all(axis=1)
    o = np.argsort(t, kind="stable")
    t, c, ok = t[o], {k: v[o] for k, v in c.items()}, ok[o]
    src, notes = str(d), [f"{d.parent.name or d.name}: KITTI OXTS (RT3003)"]
    acc = np.c_[c["ax"], c["ay"], c["az"]]
    gyr = np.c_[c["wx"], c["wy"], c["wz"]]
    r_nb = Rotation.from_euler("ZYX", np.c_[c["yaw"], c["pitch"], c["roll"]][ok])
    if float(np.nanmedian(np.linalg.norm(acc[ok], axis=1))) < 0.3 * G:
        # accelerations with gravity taken out: the specific force is a − g in body axes
        acc[ok] = acc[ok] + r_nb.inv().apply([0.0, 0.0, G])
        notes.append("its accelerations come without gravity: the specific force rebuilt "
                     "from the packets' roll/pitch")  # fmt: skip
    log = RawLog(sources=[src])
    log.streams.append(RawStream("imu", "/oxts/imu", "kitti/oxts", src, "imu_link", t[ok],
                                 {"accel": acc[ok], "gyro": gyr[ok]}))  # fmt: skip
    n = int(ok.sum())
    sig = np.where(c["pos_accuracy"][ok] > 0, c["pos_accuracy"][ok], np.nan)
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = sig**2
    cov[:, 2, 2] = (2.0 * sig) ** 2
    cov[~np.isfinite(sig)] = np.nan
    vs = np.where(c["vel_accuracy"][ok] > 0, c["vel_accuracy"][ok], np.nan)
    vcov = np.zeros((n, 3, 3))
    vcov[:, 0, 0] = vcov[:, 1, 1] = vs**2
    vcov[:, 2, 2] = (2.0 * vs) ** 2
    vcov[~np.isfinite(vs)] = np.nan
    sats = np.nan_to_num(c["numsats"][ok], nan=-1.0)
    cols = gnss_columns(c["lat"][ok], c["lon"][ok], c["alt"][ok], cov, np.zeros(n), sats,
                        np.c_[c["ve"], c["vn"], c["vu"]][ok], vcov)  # fmt: skip
    log.streams.append(RawStream("gnss", "/oxts/gps", "kitti/oxts", src, "gps", t[ok], cols))
    from navtool.geodesy import geodetic_to_ecef, rot_enu_ecef

    ecef = geodetic_to_ecef(c["lat"][ok], c["lon"][ok], c["alt"][ok])
    R_en = np.stack([rot_enu_ecef(a, b).T for a, b in zip(c["lat"][ok], c["lon"][ok])])
    v_e = np.einsum("nij,nj->ni", R_en, np.c_[c["ve"], c["vn"], c["vu"]][ok])
    q_eb = (Rotation.from_matrix(R_en) * r_nb).as_quat()
    ref = {"ecef": ecef, "vel_ecef": v_e, "quat_eb": q_eb}
    log.streams.append(
        RawStream("reference", "/ground_truth/odom", "kitti/oxts", src, "imu_link", t[ok], ref)
    )
    notes.append("its positions are the unit's blended GPS/INS solution (fused as fixes; "
                 "the same packets are the reference /ground_truth/odom)")  # fmt: skip
    if n < len(t):
        notes.append(f"{len(t) - n} packets without a full record left out")
    log.topics_seen.update({s.topic: s.msgtype for s in log.streams})
    log.metadata["navtool.notes"] = {"kitti": "; ".join(notes)}
    return log
