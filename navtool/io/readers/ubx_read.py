"""u-blox UBX logs (F9P/F9R/M8 receivers, ``.ubx``) through pyubx2: NAV-PVT fixes with their
accuracy and carrier solution, NAV-COV covariance, and the ESF sensor messages (ESF-RAW,
ESF-MEAS) of a dead-reckoning receiver: its IMU and the wheel speed.

u-blox ZED-F9R Interface Description (UBX-22010984), §3.15 / §3.17: NAV-PVT gives the UTC
date and time (valid flags), ``lat``/``lon`` (1e-7°), ``height`` above the ellipsoid (mm),
``hAcc``/``vAcc`` (mm), NED velocity (mm/s) with ``sAcc``, ``fixType`` (3 = 3-D, 4 = GNSS +
dead reckoning), ``gnssFixOk``, ``diffSoln`` and ``carrSoln`` (1 float, 2 fixed RTK).
NAV-COV (same ``iTOW``) gives the NED position/velocity covariance (m², m²/s²). ESF data
types: 14/13/5 gyro x/y/z (deg/s · 2⁻¹²), 16/17/18 accelerometer x/y/z (m/s² · 2⁻¹⁰), 11 speed
(m/s · 10⁻³, signed), 6–10 wheel ticks (need the tick scale: left out, said so); 24-bit
two's-complement fields. Sensor axes: the receiver's body frame (x forward, y right, z down:
FRD) → FLU.

Time: NAV-PVT's UTC. The ESF messages carry the sensor's own time tag (``sTag`` /
``timeTag``), not GPS time: its relation to UTC (rate and offset) is fitted by least squares
to the messages' place in the stream, each interpolated between the NAV-PVT epochs around
it (a log is written in arrival order); the fit's scatter is said in the notes.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.raw import (
    DAMAGED,
    FRD_TO_FLU,
    RawLog,
    RawStream,
    floor_float_fixes,
    gnss_columns,
    parsed_frames,
)

GYRO_LSB_DPS = 2.0**-12
ACCEL_LSB_MPS2 = 2.0**-10
SPEED_LSB_MPS = 1e-3
_IMU_TYPES = {
    14: ("gyro", 0),
    13: ("gyro", 1),
    5: ("gyro", 2),
    16: ("accel", 0),
    17: ("accel", 1),
    18: ("accel", 2),
}
_TICKS = (6, 7, 8, 9, 10)


def looks_like_ubx(head: bytes) -> bool:
    """UBX frames: sync 0xB5 0x62 at the start, or several NAV/ESF frames in the first KB
    (a log cut mid-frame, or with NMEA between the frames)."""
    if head.startswith(b"\xb5\x62"):
        return True
    return head.count(b"\xb5\x62\x01") + head.count(b"\xb5\x62\x10") >= 3


def _s24(v: int) -> int:
    v &= 0xFFFFFF
    return v - (1 << 24) if v & 0x800000 else v


def read_ubx(path: Path) -> RawLog:
    """NAV-PVT (+ NAV-COV) fixes, ESF IMU and speed of one UBX log as raw streams."""
    try:
        from pyubx2 import UBX_PROTOCOL, UBXReader
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(
            f"{path}: a u-blox UBX log; reading it needs pyubx2: pip install 'navtool[ubx]'"
        ) from exc
    pvt: list = []
    cov: dict[int, object] = {}
    esf: list[tuple[int, str, int, list[tuple[int, int]]]] = []  # (n_pvt before, kind, tag, data)
    seen: dict[str, int] = {}
    with open(path, "rb") as f:
        for ident, m in parsed_frames(UBXReader(f, protfilter=UBX_PROTOCOL, quitonerror=0), seen):
            if ident == "NAV-PVT":
                pvt.append(m)
            elif ident == "NAV-COV":
                cov[int(m.iTOW)] = m
            elif ident == "ESF-RAW":
                data = []
                k = 1
                while hasattr(m, f"data_{k:02d}"):
                    word = int.from_bytes(getattr(m, f"data_{k:02d}"), "little")
                    tag = getattr(m, f"sTag_{k:02d}")
                    tag = int.from_bytes(tag, "little") if isinstance(tag, bytes) else int(tag)
                    data.append((word >> 24, _s24(word), tag))
                    k += 1
                for typ, val, tag in data:
                    esf.append((len(pvt), "raw", tag, [(typ, val)]))
            elif ident == "ESF-MEAS":
                n = int(getattr(m, "numMeas", 0))
                data = [
                    (
                        int(getattr(m, f"dataType_{k:02d}")),
                        _s24(int(getattr(m, f"dataField_{k:02d}"))),
                    )
                    for k in range(1, n + 1)
                    if hasattr(m, f"dataType_{k:02d}")
                ]
                esf.append((len(pvt), "meas", int(m.timeTag), data))
    bad = seen.pop(DAMAGED, 0)
    if not pvt and not esf:
        top = sorted(seen, key=seen.get, reverse=True)[:8]
        fused = [k for k in ("NAV-PVAT", "HNR-PVT", "NAV-ATT") if k in seen]
        raise InputError(
            f"{path}: a UBX log without NAV-PVT or ESF sensor data (ESF-RAW/MEAS; it has "
            f"{', '.join(f'{k} ×{seen[k]}' for k in top) or 'no readable frames'}): nothing "
            "navtool fuses"
            + (
                f" ({', '.join(fused)}: the receiver's own fused solution, not its "
                "measurements); log UBX-NAV-PVT and ESF-RAW/ESF-MEAS"
                if fused
                else "; log UBX-NAV-PVT (and ESF-RAW/ESF-MEAS for its IMU)"
            )
        )
    log = RawLog(sources=[str(path)])
    notes = []
    if bad:
        notes.append(f"{path.name}: {bad} damaged UBX frames left out")
    t_pvt = _pvt_times(pvt)
    if pvt:
        log.topics_seen["NAV-PVT"] = "ubx/NAV-PVT"
        log.streams.append(_gnss(pvt, cov, t_pvt, str(path)))
    if esf:
        _esf_streams(log, esf, t_pvt, str(path), notes, path.name)
    if notes:
        log.metadata["navtool.notes"] = {"ubx": "; ".join(notes)}
    return log


def _pvt_times(pvt: list) -> np.ndarray:
    """UTC epoch ns of each NAV-PVT (its date and time; 0 where not valid)."""
    t = np.zeros(len(pvt), np.int64)
    for i, m in enumerate(pvt):
        if not (int(m.validDate) and int(m.validTime)):
            continue
        try:
            d = dt.datetime(
                int(m.year), int(m.month), int(m.day), int(m.hour), int(m.min), int(m.second),
                tzinfo=dt.timezone.utc,
            )  # fmt: skip
        except ValueError:
            continue
        t[i] = int(d.timestamp()) * 1_000_000_000 + int(m.nano)
    return t


def _gnss(pvt: list, cov: dict, t: np.ndarray, source: str) -> RawStream:
    n = len(pvt)
    g = lambda k: np.array([float(getattr(m, k)) for m in pvt])  # noqa: E731
    fix_type = g("fixType")
    ok = (t > 0) & (fix_type >= 3) & (g("gnssFixOk") > 0)
    carr, diff = g("carrSoln"), g("diffSoln")
    status = np.where(carr > 0, 2, np.where(diff > 0, 1, 0)).astype(float)
    status[~ok] = -1
    lat = np.where(ok, g("lat"), np.nan)
    lon = np.where(ok, g("lon"), np.nan)
    alt = np.where(ok, g("height") / 1000.0, np.nan)
    sh = g("hAcc") / 1000.0 / np.sqrt(2)  # hAcc: the horizontal error's RMS, both axes
    sv = g("vAcc") / 1000.0
    c = np.zeros((n, 3, 3))
    c[:, 0, 0] = c[:, 1, 1] = sh**2
    c[:, 2, 2] = sv**2
    vel = np.c_[g("velE"), g("velN"), -g("velD")] / 1000.0
    ss = g("sAcc") / 1000.0
    vc = np.zeros((n, 3, 3))
    vc[:, 0, 0] = vc[:, 1, 1] = vc[:, 2, 2] = ss**2
    # NED → ENU of a covariance: swap N/E, negate the D cross terms
    perm = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], float)
    for i, m in enumerate(pvt):
        cv = cov.get(int(m.iTOW))
        if cv is None:
            continue
        if int(getattr(cv, "posCovValid", 0)):
            P = _ned(cv, "pos")
            c[i] = perm @ P @ perm.T
        if int(getattr(cv, "velCovValid", 0)):
            V = _ned(cv, "vel")
            vc[i] = perm @ V @ perm.T
    vel[~ok] = np.nan
    # NMEA-style fix quality: 4 RTK fixed, 5 float, 2 differential, 1 autonomous
    quality = np.where(carr == 2, 4, np.where(carr == 1, 5, np.where(diff > 0, 2, 1)))
    c = floor_float_fixes(c, quality)
    cols = gnss_columns(lat, lon, alt, c, status, g("numSV"), vel, vc)
    cols["fix_quality"] = quality
    return RawStream("gnss", "NAV-PVT", "ubx/NAV-PVT", source, "gps", t, cols)


def _ned(m, what: str) -> np.ndarray:
    k = lambda a, b: float(getattr(m, f"{what}Cov{a}{b}"))  # noqa: E731
    return np.array(
        [
            [k("N", "N"), k("N", "E"), k("N", "D")],
            [k("N", "E"), k("E", "E"), k("E", "D")],
            [k("N", "D"), k("E", "D"), k("D", "D")],
        ]
    )


def _tag_clock(esf, t_pvt: np.ndarray):
    """UTC ns as a linear function of the sensor time tag, fitted to each ESF message's
    arrival time (its place between the NAV-PVT epochs around it). (a, b, scatter s) with
    t = a + b·tag, or None without two valid NAV-PVT epochs."""
    good = np.nonzero(t_pvt > 0)[0]
    if len(good) < 2:
        return None
    # arrival: between the NAV-PVT before (index n−1) and after (index n) the message
    n_before = np.array([e[0] for e in esf], float)
    tags = np.array([e[2] for e in esf], float)
    # spread the messages between two epochs evenly by their order
    order = np.arange(len(esf), dtype=float)
    arr = np.zeros(len(esf))
    for n in np.unique(n_before):
        sel = n_before == n
        i0 = good[good <= n - 1]
        i1 = good[good >= n]
        if not len(i0) or not len(i1):
            arr[sel] = np.nan
            continue
        a, b = float(t_pvt[i0[-1]]), float(t_pvt[i1[0]])
        k = order[sel]
        arr[sel] = a + (b - a) * (k - k[0] + 0.5) / max(len(k), 1)
    ok = np.isfinite(arr)
    if ok.sum() < 10:
        return None
    tag, ta = tags[ok], arr[ok]
    # the tag wraps at 2³² ticks: unwrap before the fit
    tag = tag + np.r_[0, np.cumsum(np.diff(tag) < -(2.0**31))] * 2.0**32
    A = np.c_[np.ones_like(tag), tag - tag[0]]
    keep = np.ones(len(tag), bool)
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(A[keep], ta[keep], rcond=None)
        r = ta - A @ coef
        s = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1.0
        keep = np.abs(r) < 5 * s
    return coef[0] - coef[1] * tag[0], coef[1], float(np.std(r[keep]))


def _esf_streams(log: RawLog, esf, t_pvt, source: str, notes: list, name: str) -> None:
    clock = _tag_clock(esf, t_pvt)
    if clock is None and not (t_pvt > 0).any():
        # nothing else in the log to fuse: say why rather than "no IMU topic"
        raise InputError(
            f"{source}: ESF sensor data ({len(esf)} messages) but no NAV-PVT with a valid "
            "date and time to put their time tags on: log UBX-NAV-PVT with them (u-center: "
            "enable NAV-PVT output) or export the IMU to CSV"
        )
    if clock is None:
        notes.append(f"{name}: ESF sensor data without valid NAV-PVT times: left out")
        return
    a, b, s = clock
    notes.append(
        f"{name}: ESF sensor time tags put on UTC by a fit to the NAV-PVT stream "
        f"({b * 1e-6:.4g} ms per tick, scatter {s * 1e-6:.1f} ms)"
    )
    imu: dict[float, dict] = {}
    speed_t, speed = [], []
    ticks = 0
    for _, _kind, tag, data in esf:
        t = a + b * tag
        for typ, val in data:
            if typ in _IMU_TYPES:
                what, axis = _IMU_TYPES[typ]
                row = imu.setdefault(t, {"accel": [np.nan] * 3, "gyro": [np.nan] * 3})
                row[what][axis] = val * (ACCEL_LSB_MPS2 if what == "accel" else GYRO_LSB_DPS)
            elif typ == 11:
                speed_t.append(t)
                speed.append(val * SPEED_LSB_MPS)
            elif typ in _TICKS:
                ticks += 1
    if ticks:
        notes.append(
            f"{name}: {ticks} wheel-tick measurements left out (no tick scale; the speed, "
            "type 11, is read)"
        )
    full = [(t, r) for t, r in sorted(imu.items()) if np.all(np.isfinite(r["accel"] + r["gyro"]))]
    if full:
        t = np.round(np.array([x[0] for x in full])).astype(np.int64)
        acc = np.array([x[1]["accel"] for x in full]) * FRD_TO_FLU
        gyr = np.radians(np.array([x[1]["gyro"] for x in full])) * FRD_TO_FLU
        log.topics_seen["ESF-IMU"] = "ubx/ESF"
        log.streams.append(
            RawStream(
                "imu", "ESF-IMU", "ubx/ESF", source, "imu_link", t, {"accel": acc, "gyro": gyr}
            )
        )
    if speed:
        o = np.argsort(speed_t)
        t = np.round(np.asarray(speed_t)[o]).astype(np.int64)
        log.topics_seen["ESF-SPEED"] = "ubx/ESF"
        log.streams.append(
            RawStream(
                "wheel",
                "ESF-SPEED",
                "ubx/ESF",
                source,
                "base_link",
                t,
                {"speed": np.asarray(speed)[o]},
            )
        )
