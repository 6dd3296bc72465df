"""RTKLIB solution files (``.pos``, rnx2rtkp / RTKPOST / RTKNAVI / demo5 output) as a GNSS
stream.

Format (RTKLIB 2.4.x manual, appendix B.2 "Solution status / output file"): header lines
start with ``%``; the last header line names the columns. Time is a calendar stamp
``yyyy/mm/dd hh:mm:ss.sss`` or ``week tow`` in GPST, UTC or JST (the column's name says
which); position as ``latitude(deg) longitude(deg) height(m)`` (ellipsoidal or geodetic
height, the header says), in ``ddd mm ss.ss`` form, ``x-ecef(m) y-ecef(m) z-ecef(m)``, or
``e-baseline(m) n-baseline(m) u-baseline(m)`` from the base station of the ``% ref pos``
header line (latitude, longitude, height, or ECEF x y z); then ``Q`` (1 fix, 2 float, 3 SBAS,
4 DGPS, 5 single, 6 PPP), ``ns`` satellites, the σ ``sdn sde sdu sdne sdeu sdun`` (m; the
cross terms are signed square roots of the covariance: sign(c)·√|c|; the ENU form's
``sde sdn sdu sden sdnu sdue``) or ``sdx … sdzx`` in ECEF, age, ratio, and in newer versions
the velocity ``vn ve vu`` with its σ. GPST is turned into UTC (navtool's clock); the notes
say so.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.geodesy import ecef_to_geodetic, enu_to_geodetic, rot_enu_ecef
from navtool.io.gpstime import GPS_EPOCH_S, WEEK_S, gpst_to_utc_ns
from navtool.io.raw import RawLog, RawStream, floor_float_fixes, gnss_columns

# RTKLIB's Q → sensor_msgs/NavSatStatus (−1 none, 0 fix, 1 SBAS/DGPS, 2 GBAS: RTK/PPP)
_STATUS = {1: 2, 2: 2, 3: 1, 4: 1, 5: 0, 6: 2}
# and → NMEA GGA quality (the fix quality navtool's noise model reads): 4 fixed, 5 float
_QUALITY = {1: 4, 2: 5, 3: 2, 4: 2, 5: 1, 6: 1}


def looks_like_pos(head: bytes) -> bool:
    """An RTKLIB solution file: its ``%`` header names the program or the column line."""
    text = head.decode("utf-8", "replace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("%"):
        return False
    hdr = " ".join(ln for ln in lines if ln.startswith("%"))
    return (
        "RTKLIB" in hdr
        or ("GPST" in hdr or "UTC" in hdr)
        and ("latitude" in hdr or "x-ecef" in hdr or "e-baseline" in hdr)
    )


def _ref_pos(path: Path, header: list[str]):
    """The base station of an ENU-baseline solution, from its ``% ref pos :`` line (RTKLIB
    writes it as latitude/longitude/height in degrees, or as ECEF x/y/z in metres)."""
    from navtool.model import Origin

    line = next((ln for ln in header if ln.lstrip("% ").lower().startswith("ref pos")), None)
    if line is None:
        raise InputError(
            f"{path}: an RTKLIB ENU-baseline solution without its '% ref pos' header line: "
            "the base station's position is unknown; write the solution as lat/lon/height "
            "(out-solformat = llh) or keep the header"
        )
    try:
        v = [float(x) for x in line.split(":", 1)[1].split()[:3]]
    except (IndexError, ValueError) as exc:
        raise InputError(f"{path}: the '% ref pos' line is not three numbers: {line!r}") from exc
    if max(abs(x) for x in v) > 1e5:  # ECEF metres
        lat, lon, alt = ecef_to_geodetic(np.array([v], float))
        v = [float(lat[0]), float(lon[0]), float(alt[0])]
    return Origin(v[0], v[1], v[2])


def _signed_sq(v: np.ndarray) -> np.ndarray:
    return np.sign(v) * v * v


def read_pos(path: Path) -> RawLog:
    """Fixes of one RTKLIB ``.pos`` file as a raw GNSS stream (UTC epoch ns, ENU σ)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from exc
    lines = text.splitlines()
    header = [ln for ln in lines if ln.startswith("%")]
    cols_line = next((ln for ln in reversed(header) if "Q" in ln.split()), None)
    if cols_line is None:
        raise InputError(
            f"{path}: an RTKLIB .pos file without its column header line ('%  GPST  "
            "latitude(deg) … Q ns …'); write it with the header (rnx2rtkp -t / outhead=on)"
        )
    names = cols_line.lstrip("%").split()
    scale = names[0]  # GPST | UTC | JST
    body = [ln.split() for ln in lines if ln.strip() and not ln.startswith("%")]
    if not body:
        raise InputError(f"{path}: an RTKLIB .pos file without solutions")
    # the time takes two fields (date time, or week tow); the rest map one field per name
    week_form = "/" not in body[0][0]
    rest = names[1:]
    dms = any(r.startswith("latitude(d'\")") or "latitude(d" in r and "'" in r for r in rest)
    n_pos = 9 if dms else 3  # ddd mm ss.ss ×3 takes 9 fields
    n_fields = 2 + n_pos + (len(rest) - 3)
    rows = [r for r in body if len(r) >= n_fields]
    bad = len(body) - len(rows)
    if not rows:
        raise InputError(f"{path}: no complete solution line (expected {n_fields} fields)")
    t_ns = np.zeros(len(rows), np.int64)
    ok = np.ones(len(rows), bool)
    for i, r in enumerate(rows):
        try:
            if week_form:
                wk, tow = int(r[0]), float(r[1])
                s = GPS_EPOCH_S + wk * WEEK_S + int(np.floor(tow))
                t_ns[i] = s * 1_000_000_000 + int(round((tow - np.floor(tow)) * 1e9))
            else:
                d = dt.datetime.strptime(r[0] + " " + r[1], "%Y/%m/%d %H:%M:%S.%f")
                d = d.replace(tzinfo=dt.timezone.utc)
                t_ns[i] = int(d.timestamp()) * 1_000_000_000 + d.microsecond * 1000
        except ValueError:
            ok[i] = False
    try:
        num = np.array([[float(v) for v in r[2:n_fields]] for r in rows], float)
    except ValueError as exc:
        raise InputError(f"{path}: a solution line is not numbers ({exc})") from exc
    if dms:

        def _deg(a):
            return np.sign(a[:, 0]) * (np.abs(a[:, 0]) + a[:, 1] / 60 + a[:, 2] / 3600)

        pos = np.c_[_deg(num[:, 0:3]), _deg(num[:, 3:6]), num[:, 6]]
        num = np.c_[pos, num[:, 9:]]
    col = {name: num[:, 3 + k] for k, name in enumerate(rest[3:])}
    notes = []
    if scale == "GPST":
        t_ns = gpst_to_utc_ns(t_ns)
        notes.append(f"{path.name}: GPST stamps turned into UTC (GPS − UTC leap seconds)")
    elif scale == "JST":
        t_ns = t_ns - 9 * 3600 * 1_000_000_000
    if bad:
        notes.append(f"{path.name}: {bad} incomplete solution lines left out")
    q = col.get("Q", np.full(len(num), 5.0)).astype(int)
    n = len(num)
    if rest[0].startswith("x-ecef"):
        lat, lon, alt = ecef_to_geodetic(num[:, 0:3])
    elif rest[0].startswith("e-baseline"):
        base = _ref_pos(path, header)
        lat, lon, alt = enu_to_geodetic(num[:, 0:3], base)
        # its σ named as the ENU form names them (sde, sdn, sdu, sden, sdnu, sdue)
        for a, b in (("sden(m)", "sdne(m)"), ("sdue(m)", "sdeu(m)"), ("sdnu(m)", "sdun(m)")):
            if a in col:
                col[b] = col[a]
        for a, b in (("sdven", "sdvne"), ("sdvue", "sdveu"), ("sdvnu", "sdvun")):
            if a in col:
                col[b] = col[a]
        notes.append(
            f"{path.name}: ENU baselines from the base at {base.lat_deg:.7f}, "
            f"{base.lon_deg:.7f}, {base.alt_m:.2f} m"
        )
    else:
        lat, lon, alt = num[:, 0], num[:, 1], num[:, 2]
    cov = np.full((n, 3, 3), np.nan)
    if all(k in col for k in ("sdn(m)", "sde(m)", "sdu(m)")):
        sn, se, su = col["sdn(m)"], col["sde(m)"], col["sdu(m)"]
        cne = _signed_sq(col.get("sdne(m)", np.zeros(n)))
        ceu = _signed_sq(col.get("sdeu(m)", np.zeros(n)))
        cun = _signed_sq(col.get("sdun(m)", np.zeros(n)))
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = se * se, sn * sn, su * su
        cov[:, 0, 1] = cov[:, 1, 0] = cne
        cov[:, 0, 2] = cov[:, 2, 0] = ceu
        cov[:, 1, 2] = cov[:, 2, 1] = cun
    elif all(k in col for k in ("sdx(m)", "sdy(m)", "sdz(m)")):
        c = np.zeros((n, 3, 3))
        c[:, 0, 0], c[:, 1, 1], c[:, 2, 2] = (
            col["sdx(m)"] ** 2,
            col["sdy(m)"] ** 2,
            col["sdz(m)"] ** 2,
        )
        c[:, 0, 1] = c[:, 1, 0] = _signed_sq(col.get("sdxy(m)", np.zeros(n)))
        c[:, 1, 2] = c[:, 2, 1] = _signed_sq(col.get("sdyz(m)", np.zeros(n)))
        c[:, 0, 2] = c[:, 2, 0] = _signed_sq(col.get("sdzx(m)", np.zeros(n)))
        R = rot_enu_ecef(float(np.nanmedian(lat)), float(np.nanmedian(lon)))  # one log, one place
        cov = R @ c @ R.T
    vel = vcov = None
    if all(k in col for k in ("vn(m/s)", "ve(m/s)", "vu(m/s)")):
        vel = np.c_[col["ve(m/s)"], col["vn(m/s)"], col["vu(m/s)"]]
        vcov = np.full((n, 3, 3), np.nan)
        if all(k in col for k in ("sdvn", "sdve", "sdvu")):
            vcov = np.zeros((n, 3, 3))
            vcov[:, 0, 0], vcov[:, 1, 1] = col["sdve"] ** 2, col["sdvn"] ** 2
            vcov[:, 2, 2] = col["sdvu"] ** 2
            vcov[:, 0, 1] = vcov[:, 1, 0] = _signed_sq(col.get("sdvne", np.zeros(n)))
            vcov[:, 0, 2] = vcov[:, 2, 0] = _signed_sq(col.get("sdveu", np.zeros(n)))
            vcov[:, 1, 2] = vcov[:, 2, 1] = _signed_sq(col.get("sdvun", np.zeros(n)))
    status = np.array([_STATUS.get(int(v), 0) for v in q], float)
    sats = col.get("ns", np.full(n, -1.0))
    keep = ok & np.isfinite(lat) & np.isfinite(lon)
    quality = np.array([_QUALITY.get(int(v), 1) for v in q], float)
    cov = floor_float_fixes(cov, quality)
    cols = gnss_columns(
        lat[keep], lon[keep], alt[keep], cov[keep], status[keep], sats[keep],
        None if vel is None else vel[keep], None if vcov is None else vcov[keep],
    )  # fmt: skip
    cols["fix_quality"] = quality[keep]
    log = RawLog(sources=[str(path)])
    log.topics_seen["rtklib"] = "rtklib/pos"
    log.streams.append(
        RawStream("gnss", "rtklib", "rtklib/pos", str(path), "gps", t_ns[keep], cols)
    )
    notes.append(
        f"{path.name}: RTKLIB solution, {int((q[keep] == 1).sum())} fixed / "
        f"{int((q[keep] == 2).sum())} float of {int(keep.sum())} epochs"
    )
    log.metadata["navtool.notes"] = {"rtklib": "; ".join(notes)}
    return log
