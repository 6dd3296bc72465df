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
    """NMEA GGA fix quality (0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float) → NavSatStatus."""
    return {0: -1, 2: 1, 4: 2, 5: 2}.get(int(quality), 0)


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
