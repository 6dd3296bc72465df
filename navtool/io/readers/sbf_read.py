"""Septentrio SBF logs (mosaic, AsteRx, PolaRx receivers; ``.sbf``) through pysbf2: the PVT
blocks with their covariance, as the fixes.

Septentrio *SBF Reference Guide* (mosaic-X5 Firmware v4.14): ``PVTGeodetic`` (4007) gives
``Latitude``/``Longitude`` (rad) and ``Height`` above the ellipsoid (m), ``Vn``/``Ve``/``Vu``
(m/s), ``NrSV``, ``HAccuracy`` (2DRMS) and ``VAccuracy`` (2σ) in 0.01 m; ``PVTCartesian``
(4006) the same in ECEF (``X``/``Y``/``Z``, ``Vx``/``Vy``/``Vz``). The solution's ``Mode``
type: 0 no PVT, 1 standalone, 2 DGNSS, 3 fixed location, 4 RTK fixed, 5 RTK float, 6 SBAS,
7/8 moving-base RTK fixed/float, 10 PPP; ``Error`` ≠ 0: no solution. ``PosCovGeodetic``
(5906: north/east/up variances and covariances, m²) / ``PosCovCartesian`` (5905: ECEF) and
``VelCovGeodetic`` / ``VelCovCartesian`` of the same epoch (``TOW``) are the fixes' and
velocities' covariance; without them σ from the accuracies. Floats of −2·10¹⁰ are the
guide's "do not use". Time: ``WNc``/``TOW`` (GPS time) to UTC.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.geodesy import ecef_to_geodetic, rot_enu_ecef
from navtool.io.gpstime import gps_week_tow_to_utc_ns
from navtool.io.raw import (
    DAMAGED,
    RawLog,
    RawStream,
    floor_float_fixes,
    gnss_columns,
    parsed_frames,
)

DNU = -2e10  # a float field's "do not use" value
# SBF PVT mode → sensor_msgs/NavSatStatus (−1 none, 0 fix, 1 SBAS/DGNSS, 2 GBAS/RTK) and the
# GGA quality the σ floors go by (1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float)
_STATUS = {1: 0, 2: 1, 3: 0, 4: 2, 5: 2, 6: 1, 7: 2, 8: 2, 10: 1}
_QUALITY = {1: 1, 2: 2, 3: 1, 4: 4, 5: 5, 6: 2, 7: 4, 8: 5, 10: 2}


def looks_like_sbf(head: bytes) -> bool:
    """SBF blocks: sync "$@" then a CRC, an ID and a length; two of them in the first KB."""
    i = head.find(b"$@")
    return i >= 0 and head.find(b"$@", i + 8) > 0 and head.count(b"$@") >= 2


def _ok(v) -> float:
    v = float(v)
    return np.nan if v <= DNU * 0.5 else v


def read_sbf(path: Path) -> RawLog:
    """The PVT epochs (geodetic or Cartesian) of one SBF log, with their covariance."""
    try:
        from pysbf2 import SBF_PROTOCOL, SBFReader
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(
            f"{path}: a Septentrio SBF log; reading it needs pysbf2: pip install 'navtool[sbf]'"
        ) from exc
    pvt: dict[tuple[int, int], dict] = {}
    pcov: dict[tuple[int, int], np.ndarray] = {}
    vcov: dict[tuple[int, int], np.ndarray] = {}
    seen: dict[str, int] = {}
    damaged: list[Exception] = []  # blocks whose CRC or layout fails (pysbf2 reports them)
    with open(path, "rb") as f:
        rd = SBFReader(f, protfilter=SBF_PROTOCOL, quitonerror=1, errorhandler=damaged.append)
        for ident, m in parsed_frames(rd, seen):
            key = (int(m.WNc), int(m.TOW)) if hasattr(m, "TOW") else None
            if ident in ("PVTGeodetic", "PVTCartesian") and key not in pvt:
                pvt[key] = _pvt(m, ident)
            elif ident == "PosCovGeodetic":
                pcov[key] = _cov(m, "lon", "lat", "hgt")  # east, north, up
            elif ident == "PosCovCartesian":
                pcov[key] = _cov(m, "x", "y", "z", ecef=True)
            elif ident == "VelCovGeodetic":
                vcov[key] = _cov(m, "Ve", "Vn", "Vu")
            elif ident == "VelCovCartesian":
                vcov[key] = _cov(m, "Vx", "Vy", "Vz", ecef=True)
    bad = seen.pop(DAMAGED, 0) + len(damaged)
    if not pvt:
        top = sorted(seen, key=seen.get, reverse=True)[:8]
        raise InputError(
            f"{path}: an SBF log without PVTGeodetic/PVTCartesian blocks (it has "
            f"{', '.join(f'{k} ×{seen[k]}' for k in top) or 'no readable blocks'}): enable "
            "the receiver's PVT output (its 'PVTGeodetic' and 'PosCovGeodetic' blocks)"
        )
    keys = sorted(pvt)
    n = len(keys)
    e = [pvt[k] for k in keys]
    lat, lon, alt = (np.array([x[c] for x in e]) for c in ("lat", "lon", "alt"))
    mode = np.array([x["mode"] for x in e])
    status = np.array([_STATUS.get(int(q), -1) if x["ok"] else -1 for q, x in zip(mode, e)])
    quality = np.array([_QUALITY.get(int(q), 0) for q in mode])
    cov = np.full((n, 3, 3), np.nan)
    vc = np.full((n, 3, 3), np.nan)
    have = np.zeros(n, bool)
    for i, (k, x) in enumerate(zip(keys, e)):
        R = rot_enu_ecef(lat[i], lon[i]) if np.isfinite(lat[i]) else np.eye(3)
        c = pcov.get(k)
        if c is not None and np.isfinite(c[0]).all():
            cov[i] = R @ c[0] @ R.T if c[1] else c[0]
            have[i] = True
        elif np.isfinite(x["hacc"]):
            sh, sv = x["hacc"] / (2 * np.sqrt(2)), x["vacc"] / 2  # 2DRMS, 2σ
            cov[i] = np.diag([sh * sh, sh * sh, sv * sv if np.isfinite(sv) else 4 * sh * sh])
            have[i] = True
        c = vcov.get(k)
        if c is not None and np.isfinite(c[0]).all():
            vc[i] = R @ c[0] @ R.T if c[1] else c[0]
        vel = x["vel_ecef"]
        if vel is not None:
            x["vel"] = R @ vel
    cov = floor_float_fixes(cov, quality, have)
    vel = np.array([x["vel"] for x in e])
    week = np.array([k[0] for k in keys])
    tow = np.array([k[1] for k in keys]) * 1e-3
    t = gps_week_tow_to_utc_ns(week, tow)
    cols = gnss_columns(lat, lon, alt, cov, status, np.array([x["sats"] for x in e]), vel, vc)
    log = RawLog(sources=[str(path)])
    log.streams.append(RawStream("gnss", "/sbf/pvt", "septentrio/sbf", str(path), "gps", t,
                                 cols))  # fmt: skip
    log.topics_seen["/sbf/pvt"] = "septentrio/sbf"
    notes = [f"{path.name}: Septentrio SBF, {n} PVT epochs (GPS time → UTC)"]
    if bad:
        notes.append(f"{bad} damaged blocks skipped")
    if (~have).any():
        notes.append(f"{int((~have).sum())} epochs without a covariance or accuracy")
    log.metadata["navtool.notes"] = {"sbf": "; ".join(notes)}
    return log


def _pvt(m, ident: str) -> dict:
    """One PVT block as lat/lon (deg), height (m), ENU velocity, mode, accuracies."""
    mode = int(getattr(m, "Type", 0))
    ok = int(getattr(m, "Error", 0)) == 0 and mode != 0
    if ident == "PVTGeodetic":
        la, lo, h = _ok(m.Latitude), _ok(m.Longitude), _ok(m.Height)
        lat, lon = np.degrees(la), np.degrees(lo)
        vel, vel_e = np.array([_ok(m.Ve), _ok(m.Vn), _ok(m.Vu)]), None
    else:
        xyz = np.array([_ok(m.X), _ok(m.Y), _ok(m.Z)])
        if np.isfinite(xyz).all():
            a, b, h = ecef_to_geodetic(xyz)
            lat, lon, h = float(a), float(b), float(h)
        else:
            lat = lon = h = np.nan
        vel, vel_e = None, np.array([_ok(m.Vx), _ok(m.Vy), _ok(m.Vz)])
    ok &= bool(np.isfinite(lat) and np.isfinite(lon))
    acc = [float(getattr(m, k, 65535)) for k in ("HAccuracy", "VAccuracy")]
    hacc, vacc = (np.nan if a >= 655.0 else a for a in acc)  # (65535 cm: unknown)
    return {
        "lat": lat if ok else np.nan,
        "lon": lon if ok else np.nan,
        "alt": h if ok else np.nan,
        "vel": vel if vel is not None else np.full(3, np.nan),
        "vel_ecef": vel_e,
        "mode": mode,
        "ok": ok,
        "sats": float(getattr(m, "NrSV", -1)) if int(getattr(m, "NrSV", 255)) != 255 else -1.0,
        "hacc": hacc,
        "vacc": vacc,
    }


def _cov(m, a: str, b: str, c: str, ecef: bool = False) -> tuple[np.ndarray, bool]:
    """A 3×3 covariance from a PosCov/VelCov block's fields (``Cov_xx``, ``Cov_VeVn`` …) in
    the axes a, b, c; ``ecef``: to be rotated into ENU by the caller."""
    ax = (a, b, c)

    def f(p, q):
        for name in (f"Cov_{p}{q}", f"Cov_{q}{p}"):
            if hasattr(m, name):
                return _ok(getattr(m, name))
        return np.nan

    out = np.array([[f(ax[i], ax[j]) for j in range(3)] for i in range(3)])
    return out, ecef
