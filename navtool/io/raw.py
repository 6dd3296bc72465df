"""Raw per-stream columns as read from a source, before clean-up and model construction."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class RawStream:
    """Columns of one stream from one source topic. ``cols`` map a field to a list/array."""

    stream: str  # imu | mag | gnss | wheel | reference
    topic: str
    msgtype: str
    source: str
    frame_id: str = ""
    t_ns: list[int] | np.ndarray = field(default_factory=list)
    cols: dict[str, Any] = field(default_factory=dict)
    # a bag's record (log) time of each message, beside the header stamps in ``t_ns``
    log_t_ns: list[int] | np.ndarray = field(default_factory=list)

    def append(self, t: int, values: dict[str, Any]) -> None:
        self.t_ns.append(t)
        for k, v in values.items():
            self.cols.setdefault(k, []).append(v)

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        t = np.asarray(self.t_ns, dtype=np.int64)
        cols = {}
        for k, v in self.cols.items():
            if k == "names":
                continue
            cols[k] = np.asarray(v, dtype=float)
        return t, cols


@dataclass
class RawLog:
    streams: list[RawStream] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)
    topics_seen: dict[str, str] = field(default_factory=dict)  # topic → type, all inputs


# body-axis signs from FRD (x forward, y right, z down: PX4, ArduPilot, many AHRS) to FLU
FRD_TO_FLU = np.array([1.0, -1.0, -1.0])


def status_from_fix_type(fix_type) -> np.ndarray:
    """u-blox / PX4 / ArduPilot fix type (0–1 none, 2 2-D, 3 3-D, 4 DGPS, 5/6 RTK) →
    sensor_msgs/NavSatStatus (−1 no fix, 0 fix, 1 SBAS/DGPS, 2 GBAS/RTK); a 2-D fix is none."""
    ft = np.asarray(fix_type, int)
    return np.select([ft < 3, ft == 4, ft >= 5], [-1, 1, 2], 0)


def status_from_gga_quality(quality: int) -> int:
    """NMEA GGA fix quality (0 none, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float, 6 dead
    reckoning, 7 manual input, 8 simulator) → NavSatStatus. 6–8 are no GNSS measurement (the
    receiver's own dead reckoning through a tunnel would bridge the outage for the fusion)."""
    return {0: -1, 2: 1, 3: 1, 4: 2, 5: 2, 6: -1, 7: -1, 8: -1}.get(int(quality), 0)


# a fix's horizontal σ per axis per unit of HDOP when the receiver sends no σ (NMEA without
# GST, a table with a quality column only), by GGA quality: an autonomous consumer receiver
# ~2 m, DGPS/SBAS ~0.7 m, RTK float ~0.2 m, RTK fixed ~1.5 cm (u-blox ZED-F9P data sheet:
# 1.5 m CEP autonomous, 0.01 m + 1 ppm RTK; float: decimetres)
UERE_BY_QUALITY_M = {1: 2.0, 2: 0.7, 3: 0.7, 4: 0.015, 5: 0.2}


# an RTK float solution's σ is its own filter's, which leaves out the integer ambiguities it
# has not resolved: RTKLIB reports 1-2 cm for floats that sit decimetres off (the shared RTK
# car's 8 floats: their 2 cm taken as meant pulled the path and the 11 fixes after them were
# refused). Floats are held to the float UERE at least.
FLOAT_QUALITY = 5


def floor_float_fixes(cov: np.ndarray, quality, reported=None) -> np.ndarray:
    """``cov`` (N, 3, 3) ENU with the horizontal σ of RTK float rows (GGA quality 5) raised to
    ``UERE_BY_QUALITY_M[5]`` per axis and the vertical to twice that; other rows unchanged.
    ``reported`` (N,) bool: the rows whose σ the receiver reported (the others have the
    quality table's own σ already)."""
    q = np.asarray(quality)
    fl = q == FLOAT_QUALITY
    if reported is not None:
        fl &= np.asarray(reported, bool)
    if not fl.any():
        return cov
    out = np.array(cov, float, copy=True)
    s = UERE_BY_QUALITY_M[FLOAT_QUALITY]
    for i, lo in ((0, s * s), (1, s * s), (2, 4 * s * s)):
        d = out[fl, i, i]
        out[fl, i, i] = np.where(np.isfinite(d), np.maximum(d, lo), d)
    return out


def sigma_from_gga_quality(quality, hdop=1.0) -> np.ndarray:
    """Per-axis horizontal σ (m) of fixes without a reported σ, from their GGA quality and
    HDOP (``UERE_BY_QUALITY_M``; an unknown quality as an autonomous fix)."""
    q = np.asarray(quality, int)
    u = np.vectorize(lambda v: UERE_BY_QUALITY_M.get(int(v), 2.0), otypes=[float])(q)
    return u * np.asarray(hdop, float)


def gnss_columns(lat, lon, alt, cov, status, sats, vel=None, vcov=None) -> dict:
    """The columns of a raw GNSS stream (cov, vcov: (N, 3, 3) ENU)."""
    n = len(lat)
    cols = {
        "lat": np.asarray(lat, float),
        "lon": np.asarray(lon, float),
        "alt": np.asarray(alt, float),
        "cov": np.asarray(cov, float).reshape(n, 9),
        "status": np.asarray(status, float),
        "sats": np.asarray(sats, float),
    }
    if vel is not None:
        cols["vel"], cols["vcov"] = np.asarray(vel, float), np.asarray(vcov, float).reshape(n, 9)
    return cols


# What carries the IMU, as an autopilot log says (MAVLink MAV_TYPE, common.xml): the fusion's
# [vehicle] kind when the user left it "auto". Ground rovers are ground vehicles (the
# no-sideslip constraint holds); aircraft, boats and submarines move sideways and vertically
# in their body axes freely: no constraint ("drone").
MAV_TYPE_NAMES = {
    1: "fixed wing", 2: "quadrotor", 3: "coaxial helicopter", 4: "helicopter", 7: "airship",
    8: "balloon", 9: "rocket", 10: "ground rover", 11: "surface boat", 12: "submarine",
    13: "hexarotor", 14: "octorotor", 15: "tricopter", 16: "flapping wing", 17: "kite",
    19: "VTOL (tailsitter duo)", 20: "VTOL (tailsitter quad)", 21: "VTOL (tiltrotor)",
    22: "VTOL (fixed rotor)", 23: "VTOL (tailsitter)", 24: "VTOL (tiltwing)", 25: "VTOL",
    28: "parafoil", 29: "dodecarotor", 35: "decarotor", 43: "multirotor",
}  # fmt: skip


def kind_from_mav_type(mav_type: int) -> str | None:
    """navtool's [vehicle] kind for a MAVLink MAV_TYPE: "robot" for a ground rover, "drone"
    for anything that flies or floats, None when the type says nothing (generic, GCS…)."""
    t = int(mav_type)
    if t == 10:
        return "robot"
    return "drone" if t in MAV_TYPE_NAMES else None


def vehicle_metadata(kind: str, source: str) -> dict[str, dict[str, str]]:
    """The Recording metadata entry that carries a log's own statement of its vehicle kind
    (``navtool.vehicle``: kind, and where it was read)."""
    return {"navtool.vehicle": {"kind": kind, "source": source}}


DAMAGED = "(damaged)"  # the ``seen`` count of frames a receiver-log reader could not parse


def parsed_frames(reader, seen: dict[str, int]):
    """(identity, message) of a pyubx2 / pysbf2 reader (their common ``read()`` API: ``(raw,
    parsed)``, ``(None, None)`` at the end), each identity counted in ``seen``, a damaged
    frame (an exception, or raw bytes that do not parse) as ``seen[DAMAGED]``: the reading
    goes on."""
    while True:
        try:
            raw, m = reader.read()
        except Exception:  # noqa: BLE001 - a damaged frame: counted, the reading goes on
            seen[DAMAGED] = seen.get(DAMAGED, 0) + 1
            continue
        if raw is None:
            return
        if m is None:
            seen[DAMAGED] = seen.get(DAMAGED, 0) + 1
            continue
        ident = getattr(m, "identity", "")
        seen[ident] = seen.get(ident, 0) + 1
        yield ident, m
