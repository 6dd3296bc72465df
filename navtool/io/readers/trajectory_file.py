"""Reference trajectories from files (``navtool report --reference-file``).

- **TUM** (``.tum``, ``.txt``; the format of evo and the TUM RGB-D benchmark): one pose per
  line, ``timestamp tx ty tz qx qy qz qw`` (s, m, unit quaternion body→frame), ``#`` comments.
  Positions are in a local frame: navtool takes it as ENU about ``--reference-origin``.
- **CSV** with a header: a time column (``timestamp``, ``time``, ``t``, ``stamp``; seconds, or
  nanoseconds when the name ends in ``_ns`` or the values exceed 1e15), and either
  ``lat, lon, alt`` (WGS-84 deg, deg, m: no origin needed) or ``x, y, z`` (m, ENU about
  ``--reference-origin``); optional ``qx, qy, qz, qw`` (attitude; else heading from the
  track is not assumed and attitude metrics are left out).

Time stamps must be on the log's clock (UNIX time for ROS logs).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.model import Origin, Trajectory

_TIME = ("timestamp", "time", "t", "stamp", "t_s", "timestamp_s", "t_ns", "timestamp_ns")


def _ns(t: np.ndarray, name: str) -> np.ndarray:
    if name.endswith("_ns") or (len(t) and np.nanmax(np.abs(t)) > 1e15):
        return t.astype(np.int64)
    return np.round(t * 1e9).astype(np.int64)


def _trajectory(path, t_ns, p, q, origin: Origin) -> Trajectory:
    if len(t_ns) < 2:
        raise InputError(f"--reference-file {path}: fewer than 2 poses")
    if not np.all(np.isfinite(p)):
        raise InputError(f"--reference-file {path}: NaN or empty positions")
    if np.any(np.diff(t_ns) < 0):
        k = int(np.argmax(np.diff(t_ns) < 0)) + 1
        raise InputError(
            f"--reference-file {path}: time goes backwards at pose {k}; sort the file by time"
        )
    dt = np.diff(t_ns) * 1e-9
    v = np.zeros_like(p)
    ok = dt > 0
    v[1:][ok] = np.diff(p, axis=0)[ok] / dt[ok, None]
    if q is None:
        q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t_ns), 1))
    else:
        n = np.linalg.norm(q, axis=1)
        if not np.all(np.isfinite(n)) or np.any(np.abs(n - 1) > 1e-3):
            raise InputError(f"--reference-file {path}: quaternions are not unit (qx qy qz qw)")
        q = q / n[:, None]
    return Trajectory(t_ns, p, v, q, origin, name="reference-file")


def read_reference_file(
    path: str | Path, origin: Origin, reference_origin: Origin | None, alignment: str = "none"
) -> tuple[Trajectory, str, bool]:
    """(trajectory in navtool's ENU frame about ``origin``, description, has attitude).
    Local positions need ``reference_origin`` (or an alignment, which makes the frame
    irrelevant); without either a ConfigError names the fix."""
    from navtool.errors import ConfigError
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu

    path = Path(path)
    if not path.is_file():
        raise InputError(f"--reference-file {path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--reference-file {path}: cannot read as text ({exc})") from exc

    def local_to_enu(p):
        if reference_origin is None and alignment != "none":
            return p  # compared after alignment only: the frame's origin does not matter
        if reference_origin is None:
            raise ConfigError(
                f"--reference-file {path}: positions in a local frame whose origin navtool does "
                "not know: give it with --reference-origin LAT,LON,ALT (the frame is taken as "
                "ENU about it), or use --alignment se3"
            )
        lat, lon, alt = enu_to_geodetic(p, reference_origin)
        return geodetic_to_enu(lat, lon, alt, origin)

    first = next((ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")), "")
    if path.suffix.lower() == ".csv" or ("," in first and any(c.isalpha() for c in first)):
        rows = list(csv.reader(text.splitlines()))
        head = [h.strip().lower().lstrip("#").strip() for h in rows[0]] if rows else []
        col = {h: i for i, h in enumerate(head)}
        tname = next((h for h in _TIME if h in col), None)
        if tname is None:
            raise InputError(
                f"--reference-file {path}: no time column (one of {', '.join(_TIME)}) in the "
                f"header {rows[0] if rows else '(empty)'}"
            )
        try:
            a = np.array([[float(x) if x.strip() else np.nan for x in r] for r in rows[1:] if r])
        except ValueError as exc:
            raise InputError(f"--reference-file {path}: a non-numeric value ({exc})") from exc
        if a.ndim != 2 or len(a) < 2:
            raise InputError(f"--reference-file {path}: fewer than 2 rows")
        t_ns = _ns(a[:, col[tname]], tname)
        q = None
        if all(k in col for k in ("qx", "qy", "qz", "qw")):
            q = a[:, [col["qx"], col["qy"], col["qz"], col["qw"]]]
        if all(k in col for k in ("lat", "lon", "alt")):
            p = geodetic_to_enu(a[:, col["lat"]], a[:, col["lon"]], a[:, col["alt"]], origin)
            what = "WGS-84 lat/lon/alt"
        elif all(k in col for k in ("x", "y", "z")):
            p = local_to_enu(a[:, [col["x"], col["y"], col["z"]]])
            what = "local x/y/z as ENU about --reference-origin"
        else:
            raise InputError(
                f"--reference-file {path}: needs lat,lon,alt (WGS-84) or x,y,z columns; "
                f"has {', '.join(head)}"
            )
        traj = _trajectory(path, t_ns, np.asarray(p, float), q, origin)
        return traj, f"{path.name} ({what})", q is not None
    # TUM: timestamp tx ty tz qx qy qz qw
    vals = []
    for k, ln in enumerate(text.splitlines(), start=1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        parts = ln.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(
                f"--reference-file {path} line {k}: expected 8 numbers (TUM: timestamp tx ty tz "
                f"qx qy qz qw), got {len(parts)}"
            )
        try:
            vals.append([float(x) for x in parts])
        except ValueError as exc:
            raise InputError(f"--reference-file {path} line {k}: {exc}") from exc
    a = np.asarray(vals, float).reshape(-1, 8)
    t_ns = _ns(a[:, 0], "timestamp")
    traj = _trajectory(path, t_ns, np.asarray(local_to_enu(a[:, 1:4]), float), a[:, 4:8], origin)
    return traj, f"{path.name} (TUM, ENU about --reference-origin)", True
