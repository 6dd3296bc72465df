"""``[fields.<stream>]`` of a mapping: canonical fields of custom (vendor) messages.

Every canonical field takes one of (README, "Mapping custom messages")::

    accel = "imu.linear_acceleration"          # an attribute path (a Vector3: three values)
    gyro = ["w_x", "w_y", "w_z"]               # three scalar paths → one vector
    sigma_m = 1.5                              # a constant
    accel = { path = "acc", scale = [1, -1, -1] }   # with a scale / sign per axis (or one)
    axes = "frd"                               # the source's body axes: flu (REP-103) | frd

and a stream fed by two topics (accelerometer and gyro in separate bags) gives one table per
topic: ``[fields.imu."/acc"] accel = "vector"`` and ``[fields.imu."/gyro"] gyro = "vector"``;
the streams are joined on the first topic's stamps (``navtool.io.recording``).

GNSS from a custom message: ``lat``, ``lon``, ``alt`` (deg, deg, m) and its σ as any of
``cov`` (9, ENU m²), ``sigma_enu_m`` (3), ``sigma_m`` (horizontal, per axis) with
``sigma_up_m``; the fix as ``status`` (sensor_msgs/NavSatStatus: −1 none, 0 fix, 1 SBAS,
2 GBAS), ``fix_quality`` (NMEA GGA: 0 none, 1 GPS, 2 DGPS, 4/5 RTK) or ``fix_type``
(u-blox/PX4: < 3 no 3-D fix, 4 DGPS, 5/6 RTK); ``sats``. Unknown keys are errors naming the
valid ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from navtool.errors import ConfigError
from navtool.io.raw import FRD_TO_FLU, status_from_fix_type, status_from_gga_quality

KEYS = {
    "imu": {"accel", "gyro", "quat"},
    "mag": {"field"},
    "gnss": {
        "lat",
        "lon",
        "alt",
        "cov",
        "sigma_m",
        "sigma_up_m",
        "sigma_enu_m",
        "status",
        "fix_quality",
        "fix_type",
        "sats",
    },
    "gnss_vel": {"vel", "vcov", "sigma_mps"},
    "wheel": {"speed", "steering", "yaw_rate"},
    "reference": {"pos", "quat", "vel_b"},
}
COMMON = {"stamp", "axes"}
VECTOR = {"accel", "gyro", "field", "vel", "pos", "vel_b", "sigma_enu_m"}


def is_per_topic(spec: dict, stream: str | None = None) -> bool:
    """``[fields.imu."/acc"]`` (or ``"acc"``: ROS 1 topics need no leading slash): tables
    keyed by topic instead of field names — every value a table, no key a field name."""
    if not spec or not all(isinstance(v, dict) for v in spec.values()):
        return False
    names = KEYS.get(stream, set()) | COMMON if stream else set()
    return all(k.startswith("/") or k not in names for k in spec)


def topic_key(topic: str) -> str:
    """A topic as mappings may name it: with or without its leading slash."""
    return "/" + topic.strip().lstrip("/")


def check(stream: str, spec: dict, where: str) -> None:
    """Unknown streams, keys and malformed values: one error naming the key and the valid ones."""
    if stream not in KEYS:
        raise ConfigError(f"{where}: [fields.{stream}]: unknown stream; use {', '.join(KEYS)}")
    if is_per_topic(spec, stream):
        for topic, sub in spec.items():
            check(stream, sub, f'{where} [fields.{stream}."{topic}"]')
        return
    valid = KEYS[stream] | COMMON
    for k, v in spec.items():
        if k not in valid:
            raise ConfigError(
                f"{where}: [fields.{stream}] {k}: unknown key; valid: {', '.join(sorted(valid))}"
            )
        if k == "axes" and str(v).lower() not in ("flu", "frd"):
            raise ConfigError(f'{where}: [fields.{stream}] axes = "{v}": use "flu" or "frd"')
        if isinstance(v, dict):
            bad = set(v) - {"path", "paths", "scale"}
            if bad or not ({"path", "paths"} & set(v)):
                raise ConfigError(
                    f"{where}: [fields.{stream}] {k}: a table needs path (or paths) and may "
                    f"have scale; got {sorted(v)}"
                )
        elif (
            isinstance(v, list)
            and v
            and not (
                all(isinstance(x, str) for x in v) or all(isinstance(x, (int, float)) for x in v)
            )
        ):
            raise ConfigError(
                f"{where}: [fields.{stream}] {k}: a list is three field paths or numbers"
            )


def _getter(v: Any, resolve: Callable[[Any, str], Any]) -> Callable[[Any], Any]:
    if isinstance(v, dict):
        inner = _getter(v.get("paths", v.get("path")), resolve)
        scale = np.asarray(v.get("scale", 1.0), float)
        return lambda m: np.asarray(inner(m), float) * scale
    if isinstance(v, str):
        return lambda m: resolve(m, v)
    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        return lambda m: tuple(resolve(m, p) for p in v)
    const = v  # a number, or a list of numbers
    return lambda m: const


def custom_reader(stream: str, spec: dict, resolve: Callable[[Any, str], Any]):
    """message → canonical columns of ``stream`` for one (topic's) ``spec``."""
    getters = {k: _getter(v, resolve) for k, v in spec.items() if k not in COMMON}
    frd = str(spec.get("axes", "flu")).lower() == "frd"

    def read(msg) -> dict:
        out = {k: g(msg) for k, g in getters.items()}
        if frd:
            for k in ("accel", "gyro", "field"):
                if k in out:
                    out[k] = np.asarray(out[k], float) * FRD_TO_FLU
        if stream == "gnss":
            out = _gnss(out)
        elif stream == "gnss_vel":
            s = float(out.pop("sigma_mps", 0.1))
            out.setdefault("vcov", tuple(np.diag([s * s, s * s, 4 * s * s]).ravel()))
        return out

    return read


def _gnss(c: dict) -> dict:
    """Canonical GNSS columns (lat, lon, alt, cov 9, status, sats) from a custom mapping."""
    out = {k: c[k] for k in ("lat", "lon", "alt") if k in c}
    if "cov" in c:
        cov = np.asarray(c["cov"], float).ravel()
        if cov.size == 3:
            cov = np.diag(cov).ravel()
    elif "sigma_enu_m" in c:
        cov = np.diag(np.asarray(c["sigma_enu_m"], float) ** 2).ravel()
    elif "sigma_m" in c:
        sh = float(c["sigma_m"])
        sv = float(c.get("sigma_up_m", 2 * sh))
        cov = np.diag([sh * sh, sh * sh, sv * sv]).ravel()
    else:
        cov = np.full(9, np.nan)  # "unknown": the recording assumes and says so
    out["cov"] = cov
    if "status" in c:
        st = int(c["status"])
    elif "fix_quality" in c:
        st = status_from_gga_quality(c["fix_quality"])
    elif "fix_type" in c:
        st = int(status_from_fix_type(c["fix_type"]))
    else:
        st = 0
    out["status"] = st
    out["sats"] = int(c.get("sats", -1))
    return out
