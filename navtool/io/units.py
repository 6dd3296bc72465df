"""Unit names accepted at the edges (CSV columns, mapping files) and their SI factors."""

from __future__ import annotations

import math

from navtool.errors import ConfigError

G_STANDARD = 9.80665

_FACTORS: dict[str, dict[str, float]] = {
    "accel": {"m/s^2": 1.0, "m/s2": 1.0, "mps2": 1.0, "g": G_STANDARD, "mg": G_STANDARD * 1e-3},
    "gyro": {"rad/s": 1.0, "rps": 1.0, "deg/s": math.pi / 180, "dps": math.pi / 180},
    "mag": {
        "T": 1.0,
        "tesla": 1.0,
        "uT": 1e-6,
        "µT": 1e-6,
        "nT": 1e-9,
        "gauss": 1e-4,
        "G": 1e-4,
        "mG": 1e-7,
        "mgauss": 1e-7,
    },
    "speed": {
        "m/s": 1.0,
        "mps": 1.0,
        "mm/s": 1e-3,
        "cm/s": 1e-2,
        "km/h": 1 / 3.6,
        "kph": 1 / 3.6,
        "mph": 0.44704,
    },
    "angle": {"rad": 1.0, "deg": math.pi / 180},
    "time": {"s": 1e9, "ms": 1e6, "us": 1e3, "µs": 1e3, "ns": 1.0},
    "length": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "ft": 0.3048},
    "deg": {"deg": 1.0},
    # latitude/longitude columns: degrees, radians, the integer 1e-7 degrees of u-blox/PX4;
    # NMEA's ddmm.mmmm is not a factor ("ddmm": ``latlon_degrees``)
    "latlon": {"deg": 1.0, "rad": 180 / math.pi, "1e-7deg": 1e-7, "ddmm": 1.0},
}


def latlon_degrees(v, unit: str | None):
    """Latitude/longitude values in ``unit`` (see ``_FACTORS["latlon"]``) as degrees; NMEA's
    ddmm.mmmm (degrees × 100 + minutes, sign kept) as dd + mm/60."""
    import numpy as np

    v = np.asarray(v, float)
    if unit == "ddmm":
        a = np.abs(v)
        return np.sign(v) * (np.floor(a / 100.0) + (a % 100.0) / 60.0)
    return v * factor("latlon", unit)


# what a sensor's nominal sensitivity is given per (datasheets: LSB/g, LSB/(°/s), LSB/µT,
# LSB/gauss): "counts:2048" for accel is 2048 counts per g
_COUNTS_PER = {"accel": "g", "gyro": "deg/s", "mag": "uT", "speed": "m/s", "angle": "deg"}


def factor(kind: str, unit: str | None) -> float:
    """SI factor of ``unit`` for a quantity ``kind`` ('accel', 'gyro', 'mag', 'speed', …).

    Raw sensor counts: ``counts:SCALE`` with SCALE the nominal sensitivity in counts per g
    (accel), per °/s (gyro), per µT (mag), per m/s (speed), per degree (angle) — e.g. an
    MPU-6050's ``counts:16384`` / ``counts:131`` at ±2 g / ±250 °/s. A calibration of such
    data then finds the true sensitivity relative to the nominal one."""
    table = _FACTORS[kind]
    if unit is None:
        return 1.0
    if isinstance(unit, str) and unit.startswith("counts:") and kind in _COUNTS_PER:
        try:
            scale = float(unit.split(":", 1)[1])
        except ValueError:
            scale = float("nan")
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError(
                f"{kind} unit '{unit}': counts:SCALE needs a positive number of counts per "
                f"{_COUNTS_PER[kind]} (the sensor's nominal sensitivity)"
            )
        return table[_COUNTS_PER[kind]] / scale
    if unit not in table:
        extra = f", counts:SCALE (counts per {_COUNTS_PER[kind]})" if kind in _COUNTS_PER else ""
        raise ConfigError(f"unknown {kind} unit '{unit}'; use one of {', '.join(table)}{extra}")
    return table[unit]


def dbc_unit(unit: str | None) -> str | None:
    """A DBC's unit as ``navtool.io.units`` names it: the symbols ("m/s²", "°/s", "kph") and
    the spelled-out names of Vector-style DBCs (VW's "Unit_KiloMeterPerHour",
    "Unit_DegreOfArcPerSecon": truncated at 24 characters)."""
    if not unit:
        return None
    u = unit.strip()
    k = u.lower().replace(" ", "")
    if k.startswith("unit_"):
        if "kilometerperhour" in k:
            return "km/h"
        if "meterpersecon" in k:
            return "m/s^2" if "squar" in k else "m/s"
        if "degreofarc" in k:
            return "deg/s" if "persecon" in k else "deg"
        if "radian" in k:
            return "rad/s" if "persecon" in k else "rad"
    return {"m/s²": "m/s^2", "m/s2": "m/s^2", "°/s": "deg/s", "°": "deg", "kph": "km/h",
            "kmh": "km/h", "km/hr": "km/h"}.get(k, u)  # fmt: skip
