"""The canonical in-memory data model: one frozen, validated container per sensor stream.

Every container holds read-only numpy arrays; transforms return new objects
(``dataclasses.replace``). Validation happens on construction: shapes, dtypes, finiteness of
required fields, and strictly increasing ``t_ns`` (ingest sorts and de-duplicates first and
reports what it did, see ``navtool.io.cleanup``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from navtool.errors import DataError

__all__ = [
    "Origin",
    "ImuSamples",
    "MagSamples",
    "WheelOdometry",
    "GnssFixes",
    "Trajectory",
    "Recording",
    "seconds",
    "clock_rate_ns",
    "null_island",
    "replace",
]

# NavSatStatus.status values (sensor_msgs/NavSatStatus)
FIX_NONE = -1
FIX_SINGLE = 0
FIX_SBAS = 1
FIX_GBAS = 2
# σ assumed for a fix that gives no covariance (NavSatFix COVARIANCE_TYPE_UNKNOWN, NaN), m
DEFAULT_GNSS_SIGMA_M = 2.5


def null_island(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """(N,) bool: positions at 0° N 0° E to a centimetre among fixes elsewhere (beyond 1 km
    of it) — a receiver's or driver's zeros before its first fix (GGA's empty fields parsed
    as 0, a message filled with its defaults): taken as no fix. Fused as one, the ENU frame
    about the first of them put the drive 5000 km away and the filter's state overflowed.
    A simulator's world about 0° N 0° E (Gazebo's default spherical coordinates) keeps its
    fixes: none of them is elsewhere."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    with np.errstate(invalid="ignore"):
        zero = (np.abs(lat) < 1e-7) & (np.abs(lon) < 1e-7)
        away = (np.abs(lat) + np.abs(lon)) > 0.01
    return zero & bool(away.any())


def clock_rate_ns(t_ns: np.ndarray, ppm: float, t0_ns: int) -> np.ndarray:
    """(N,) int64 ns a clock ``ppm`` parts per million fast has gained on ``t_ns`` since
    ``t0_ns``: the re-stamp of fixes onto such an IMU clock (``nav.logcheck.gnss_rate``)."""
    t = np.asarray(t_ns, np.int64)
    return np.round((t - np.int64(t0_ns)).astype(float) * ppm * 1e-6).astype(np.int64)


def seconds(t_ns: np.ndarray, t0_ns: int) -> np.ndarray:
    """Float seconds of ``t_ns`` relative to ``t0_ns`` (the only int-ns → float conversion)."""
    return (np.asarray(t_ns, dtype=np.int64) - np.int64(t0_ns)).astype(np.float64) * 1e-9


def _ro(
    a: Any,
    name: str,
    shape_tail: tuple[int, ...],
    n: int | None,
    dtype=np.float64,
    finite: bool = True,
    owner: str = "",
) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise DataError(f"{owner}.{name}: expected shape (N, {shape_tail}), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise DataError(f"{owner}.{name}: {arr.shape[0]} rows but t_ns has {n}")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))
        raise DataError(f"{owner}.{name}: {bad} samples are NaN/inf")
    arr.setflags(write=False)
    return arr


def _times(t_ns: Any, owner: str) -> np.ndarray:
    t = np.array(t_ns, copy=True)
    if t.ndim != 1:
        raise DataError(f"{owner}.t_ns must be 1-D, got shape {t.shape}")
    if t.dtype.kind not in "iu":
        raise DataError(f"{owner}.t_ns must be integer nanoseconds, got dtype {t.dtype}")
    t = t.astype(np.int64)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise DataError(
            f"{owner}: time not strictly increasing at sample {i + 1} "
            f"({t[i]} ns -> {t[i + 1]} ns); ingest sorts and de-duplicates, use it"
        )
    t.setflags(write=False)
    return t


class _Stream:
    """Shared helpers for time-stamped streams (mixin; dataclasses supply the fields)."""

    t_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        return (len(self) - 1) / self.duration_s if self.duration_s > 0 else 0.0

    def select(self, mask_or_index: np.ndarray):
        """A new stream holding the selected samples (boolean mask or index array)."""
        n = len(self)
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
                kw[f.name] = v[mask_or_index]
        return replace(self, **kw)

    def window(self, start_ns: int, stop_ns: int):
        """Samples in the half-open window ``[start_ns, stop_ns)``."""
        return self.select((self.t_ns >= start_ns) & (self.t_ns < stop_ns))


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the ENU navigation frame (WGS-84, degrees and metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self):
        if not (-90 <= self.lat_deg <= 90 and -180 <= self.lon_deg <= 360):
            raise DataError(f"origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")


@dataclass(frozen=True)
class ImuSamples(_Stream):
    """IMU samples in the body frame ``b`` (FLU).

    accel_b_mps2: (N, 3) specific force, m/s². gyro_b_rps: (N, 3) angular rate, rad/s.
    quat_nb_xyzw: optional (N, 4) orientation reported by the device (not used as truth).
    """

    t_ns: np.ndarray
    accel_b_mps2: np.ndarray
    gyro_b_rps: np.ndarray
    quat_nb_xyzw: np.ndarray | None = None
    frame_id: str = ""
    topic: str = ""

    def __post_init__(self):
        t = _times(self.t_ns, "ImuSamples")
        n = len(t)
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(
            self,
            "accel_b_mps2",
            _ro(self.accel_b_mps2, "accel_b_mps2", (3,), n, owner=self.topic or "imu"),
        )
        object.__setattr__(
            self,
            "gyro_b_rps",
            _ro(self.gyro_b_rps, "gyro_b_rps", (3,), n, owner=self.topic or "imu"),
        )
        if self.quat_nb_xyzw is not None:
            object.__setattr__(
                self,
                "quat_nb_xyzw",
                _ro(
                    self.quat_nb_xyzw,
                    "quat_nb_xyzw",
                    (4,),
                    n,
                    finite=False,
                    owner=self.topic or "imu",
                ),
            )


@dataclass(frozen=True)
class MagSamples(_Stream):
    """Magnetometer samples, body frame, tesla. field_b_T: (N, 3)."""

    t_ns: np.ndarray
    field_b_T: np.ndarray
    frame_id: str = ""
    topic: str = ""

    def __post_init__(self):
        t = _times(self.t_ns, "MagSamples")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(
            self,
            "field_b_T",
            _ro(self.field_b_T, "field_b_T", (3,), len(t), owner=self.topic or "mag"),
        )


@dataclass(frozen=True)
class WheelOdometry(_Stream):
    """Vehicle odometry: forward speed of the rear axle centre (m/s), and optionally the
    front-wheel steering angle (rad, positive left), per-wheel linear speeds (N, k) m/s with
    ``wheel_names``, a yaw rate (rad/s, about body z) reported by the source, and the
    velocity's other components in the source's own frame when it moves so (m/s: left,
    ``vel_left_mps``, and up, ``vel_up_mps``; an omnidirectional base, a drone's or visual
    odometry — None for a wheeled vehicle's, which reports none), and the height of its
    pose (m, up, from the odometry's own origin: an aircraft's altimeter — sonar, barometer —
    or visual odometry; None when it reports none)."""

    t_ns: np.ndarray
    speed_mps: np.ndarray
    steering_rad: np.ndarray | None = None
    wheel_speeds_mps: np.ndarray | None = None
    wheel_names: tuple[str, ...] = ()
    yaw_rate_rps: np.ndarray | None = None
    frame_id: str = ""
    topic: str = ""
    vel_left_mps: np.ndarray | None = None
    vel_up_mps: np.ndarray | None = None
    height_m: np.ndarray | None = None

    def __post_init__(self):
        t = _times(self.t_ns, "WheelOdometry")
        n = len(t)
        o = self.topic or "wheel"
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "speed_mps", _ro(self.speed_mps, "speed_mps", (), n, owner=o))
        if self.steering_rad is not None:
            object.__setattr__(
                self, "steering_rad", _ro(self.steering_rad, "steering_rad", (), n, owner=o)
            )
        for name in ("yaw_rate_rps", "vel_left_mps", "vel_up_mps", "height_m"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _ro(getattr(self, name), name, (), n, owner=o))
        if self.wheel_speeds_mps is not None:
            w = np.asarray(self.wheel_speeds_mps, dtype=float)
            k = w.shape[1] if w.ndim == 2 else 0
            object.__setattr__(
                self, "wheel_speeds_mps", _ro(w, "wheel_speeds_mps", (k,), n, owner=o)
            )
            if len(self.wheel_names) != k:
                object.__setattr__(self, "wheel_names", tuple(f"wheel{i}" for i in range(k)))


@dataclass(frozen=True)
class BaroSamples(_Stream):
    """Barometer: static pressure, Pa (an aircraft's altimeter: its height from the pressure's
    change, ``navtool.nav.inputs.pressure_height_m``)."""

    t_ns: np.ndarray
    pressure_pa: np.ndarray
    frame_id: str = ""
    topic: str = ""

    def __post_init__(self):
        t = _times(self.t_ns, "BaroSamples")
        object.__setattr__(self, "t_ns", t)
        o = self.topic or "baro"
        object.__setattr__(
            self, "pressure_pa", _ro(self.pressure_pa, "pressure_pa", (), len(t), owner=o)
        )


@dataclass(frozen=True)
class GnssFixes(_Stream):
    """GNSS fixes on WGS-84.

    lat_deg, lon_deg, alt_m: (N,). pos_cov_m2: (N, 3, 3) ENU covariance, m².
    status: (N,) int8, ``sensor_msgs/NavSatStatus`` (-1 no fix, 0 fix, 1 SBAS, 2 GBAS/RTK).
    num_sats: optional (N,) int16 satellites used (-1 unknown). vel_n_mps: optional (N, 3) ENU
    antenna velocity, m/s (NaN rows: none), with vel_cov_m2ps2 (N, 3, 3) (NaN: unknown).
    Rows without a fix keep NaN positions only when ``status == -1``.
    """

    t_ns: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    pos_cov_m2: np.ndarray
    status: np.ndarray
    num_sats: np.ndarray | None = None
    vel_n_mps: np.ndarray | None = None
    vel_cov_m2ps2: np.ndarray | None = None
    frame_id: str = ""
    topic: str = ""

    def __post_init__(self):
        t = _times(self.t_ns, "GnssFixes")
        n = len(t)
        o = self.topic or "gnss"
        object.__setattr__(self, "t_ns", t)
        st = _ro(self.status, "status", (), n, dtype=np.int8, owner=o)
        object.__setattr__(self, "status", st)
        fix = st >= 0
        for name in ("lat_deg", "lon_deg", "alt_m"):
            a = _ro(getattr(self, name), name, (), n, finite=False, owner=o)
            # a 2-D fix has no height (NaN alt_m: NMEA RMC alone)
            if name != "alt_m" and not np.all(np.isfinite(a[fix])):
                raise DataError(f"{o}.{name}: NaN in rows whose status says there is a fix")
            object.__setattr__(self, name, a)
        cov = _ro(self.pos_cov_m2, "pos_cov_m2", (3, 3), n, finite=False, owner=o)
        object.__setattr__(self, "pos_cov_m2", cov)
        if self.num_sats is not None:
            object.__setattr__(
                self, "num_sats", _ro(self.num_sats, "num_sats", (), n, dtype=np.int16, owner=o)
            )
        if self.vel_n_mps is not None:
            object.__setattr__(
                self, "vel_n_mps", _ro(self.vel_n_mps, "vel_n_mps", (3,), n, finite=False, owner=o)
            )
        if self.vel_cov_m2ps2 is not None:
            c = _ro(self.vel_cov_m2ps2, "vel_cov_m2ps2", (3, 3), n, finite=False, owner=o)
            object.__setattr__(self, "vel_cov_m2ps2", c)

    @property
    def has_fix(self) -> np.ndarray:
        """(N,) bool: a usable fix (status ≥ 0, and ≥ 4 satellites where the count is known)."""
        ok = (self.status >= 0) & np.isfinite(self.lat_deg)
        if self.num_sats is not None:
            ok &= (self.num_sats < 0) | (self.num_sats >= 4)
        return ok


@dataclass(frozen=True)
class Trajectory(_Stream):
    """A navigation solution or reference in the ENU frame about ``origin``.

    pos_n_m: (N, 3) m. vel_n_mps: (N, 3) m/s. quat_nb_xyzw: (N, 4) body→ENU.
    pos_cov_m2: optional (N, 3, 3). vel_cov_m2ps2 / att_cov_rad2: optional (N, 3, 3).
    rate_b_rps: optional (N, 3) angular rate of the body frame in its own axes, rad/s
    (``twist.angular`` of nav_msgs/Odometry).
    """

    t_ns: np.ndarray
    pos_n_m: np.ndarray
    vel_n_mps: np.ndarray
    quat_nb_xyzw: np.ndarray
    origin: Origin
    pos_cov_m2: np.ndarray | None = None
    vel_cov_m2ps2: np.ndarray | None = None
    att_cov_rad2: np.ndarray | None = None
    name: str = ""
    rate_b_rps: np.ndarray | None = None

    def __post_init__(self):
        t = _times(self.t_ns, "Trajectory")
        n = len(t)
        o = self.name or "trajectory"
        object.__setattr__(self, "t_ns", t)
        for f, tail in (("pos_n_m", (3,)), ("vel_n_mps", (3,)), ("quat_nb_xyzw", (4,))):
            object.__setattr__(self, f, _ro(getattr(self, f), f, tail, n, owner=o))
        for f in ("pos_cov_m2", "vel_cov_m2ps2", "att_cov_rad2"):
            if getattr(self, f) is not None:
                object.__setattr__(self, f, _ro(getattr(self, f), f, (3, 3), n, owner=o))
        if self.rate_b_rps is not None:
            object.__setattr__(
                self, "rate_b_rps", _ro(self.rate_b_rps, "rate_b_rps", (3,), n, owner=o)
            )


@dataclass(frozen=True)
class Recording:
    """All streams of one log, the ENU origin, and provenance.

    ``references`` holds trajectories that are not navtool's own estimate (ground truth of the
    simulator, an RTK/INS reference), keyed by topic. ``provenance`` records source files,
    topics, frames and the clean-up report; ``metadata`` carries named MCAP metadata records
    (e.g. ``navtool.sim_truth``) as str→str dicts.
    """

    imu: ImuSamples | None = None
    mag: MagSamples | None = None
    wheel: WheelOdometry | None = None
    gnss: GnssFixes | None = None
    origin: Origin | None = None
    baro: BaroSamples | None = None
    references: dict[str, Trajectory] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def streams(self) -> dict[str, _Stream]:
        return {
            k: getattr(self, k)
            for k in ("imu", "mag", "wheel", "gnss", "baro")
            if getattr(self, k) is not None
        }

    def frame(self, stream: str):
        """One stream as a pandas DataFrame (pandas needed): ``t_s`` from the recording's
        start, one column per component, the unit in its name (``accel_x_mps2``,
        ``field_z_T``, ``speed_mps``, ``lat_deg``, ``sigma_e_m`` …), and last ``stamp_ns``,
        the log's own stamps (int64 ns). Written to CSV, it reads back without a mapping."""
        import pandas as pd

        s = self.streams().get(stream)
        if s is None:
            raise KeyError(f"no {stream} stream; streams: {', '.join(self.streams())}")
        cols: dict[str, np.ndarray] = {"t_s": seconds(s.t_ns, self.t0_ns)}

        def vec(name: str, unit: str, v) -> None:
            if v is not None:
                v = np.asarray(v, float)
                for i, ax in enumerate("xyz"):
                    cols[f"{name}_{ax}_{unit}"] = v[:, i]

        if stream == "imu":
            vec("accel", "mps2", s.accel_b_mps2)
            vec("gyro", "rps", s.gyro_b_rps)
        elif stream == "mag":
            vec("field", "T", s.field_b_T)
        elif stream == "wheel":
            cols["speed_mps"] = np.asarray(s.speed_mps, float)
            if s.steering_rad is not None:
                cols["steering_rad"] = np.asarray(s.steering_rad, float)
            if s.yaw_rate_rps is not None:
                cols["yaw_rate_rps"] = np.asarray(s.yaw_rate_rps, float)
        elif stream == "baro":
            cols["pressure_pa"] = np.asarray(s.pressure_pa, float)
        else:  # gnss
            cols |= {"lat_deg": s.lat_deg, "lon_deg": s.lon_deg, "alt_m": s.alt_m}
            c = np.asarray(s.pos_cov_m2, float)
            for i, ax in enumerate("enu"):
                cols[f"sigma_{ax}_m"] = np.sqrt(c[:, i, i])
            cols["status"] = np.asarray(s.status)
            if s.num_sats is not None:
                cols["num_sats"] = np.asarray(s.num_sats)
            if s.vel_n_mps is not None:
                v = np.asarray(s.vel_n_mps, float)
                for i, ax in enumerate("enu"):
                    cols[f"vel_{ax}_mps"] = v[:, i]
        cols["stamp_ns"] = np.asarray(s.t_ns, np.int64)
        return pd.DataFrame(cols)

    def window(self, start_ns: int, stop_ns: int) -> Recording:
        """Every stream and reference cut to ``[start_ns, stop_ns)`` (the origin kept)."""
        kw = {k: v.window(start_ns, stop_ns) for k, v in self.streams().items()}
        refs = {k: v.window(start_ns, stop_ns) for k, v in self.references.items()}
        return replace(self, references=refs, **kw)

    @property
    def t0_ns(self) -> int:
        s = self.streams()
        if not s:
            raise DataError("recording holds no sensor stream")
        return int(min(v.t_ns[0] for v in s.values() if len(v)))

    @property
    def t1_ns(self) -> int:
        return int(max(v.t_ns[-1] for v in self.streams().values() if len(v)))
