"""Topic, field and CSV column mapping: which source data feed which navtool stream.

A mapping file is TOML (documented in the README, examples in ``navtool/io/mappings``)::

    time = "header"            # or "log": order by log (receive) time instead of header stamps

    [topics]                   # stream = topic; streams: imu, mag, gnss, wheel, reference
    imu = "/vectornav/imu"
    wheel = ""                 # "" (or --topic wheel=none): a stream switched off

    [fields.imu]               # only for custom message types: canonical field = attribute path
    stamp = "header.stamp"
    accel = "imu.linear_acceleration"
    gyro = "imu.angular_velocity"

    [units]                    # when a source is not SI
    gyro = "deg/s"

    [axes]                     # a device's body axes when they are not ROS's FLU
    imu = "frd"                # flu | frd (x forward, y right, z down: PX4, many AHRS)

    [csv]                      # CSV logs: see navtool.io.readers.csv_read
    ...

    [can]                      # raw CAN logs (MDF4, candump, asc, blf) + DBC: io/readers/can_read
    ...

``--topic imu=/some/topic`` on the command line overrides ``[topics]``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from navtool.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

STREAMS = ("imu", "mag", "gnss", "gnss_vel", "wheel", "wheel_speeds", "baro", "reference")
_BUILTIN = Path(__file__).with_name("mappings")
# [units] key → kind of quantity (navtool.io.units): what a bag stream's column is scaled by
UNIT_KEYS = {
    "accel": "accel",
    "gyro": "gyro",
    "mag": "mag",
    "field": "mag",
    "speed": "speed",
    "steering": "angle",
    "angle": "angle",
    "latlon": "latlon",  # a GNSS message's latitude/longitude (deg; rad, 1e-7deg, ddmm)
}


def builtin_names() -> str:
    """The built-in mappings' names (``navtool/io/mappings/*.toml``), comma-separated."""
    return ", ".join(sorted(f.stem for f in _BUILTIN.glob("*.toml")))


@dataclass
class Mapping:
    topics: dict[str, str | list[str]] = field(default_factory=dict)  # a list: joined streams
    fields: dict[str, dict[str, Any]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    time: str = "header"
    axes: dict[str, str] = field(default_factory=dict)  # stream → "flu" | "frd" (any source)
    csv: dict[str, Any] | None = None
    can: dict[str, Any] | None = None  # raw CAN logs: see navtool.io.readers.can_read
    source: str = "default"
    skip: tuple[str, ...] = ()  # streams not to read at all (e.g. a reference fuse ignores)
    # --rate-hz: the rate of a CSV whose rows carry no time (a sample counter, or none)
    rate_hz: float | None = None

    @classmethod
    def load(cls, spec: str | Path | None) -> Mapping:
        """From a TOML path, or a built-in mapping's name (``builtin_names``)."""
        if spec is None:
            return cls()
        p = Path(spec)
        if not p.exists() and (_BUILTIN / f"{spec}.toml").exists():
            p = _BUILTIN / f"{spec}.toml"
        if not p.exists():
            raise ConfigError(
                f"mapping {spec}: no such file or built-in mapping ({builtin_names()})"
            )
        try:
            d = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"mapping {p}: invalid TOML: {exc}") from exc
        known = {"topics", "fields", "units", "axes", "time", "csv", "can"}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(
                f"mapping {p}: unknown sections {sorted(unknown)}; known: {sorted(known)}"
            )
        m = cls(
            topics=dict(d.get("topics", {})),
            fields=dict(d.get("fields", {})),
            units=dict(d.get("units", {})),
            axes=dict(d.get("axes", {})),
            time=d.get("time", "header"),
            csv=d.get("csv"),
            can=d.get("can"),
            source=str(p),
        )
        m._check()
        return m

    def with_topics(self, overrides: list[str] | None) -> Mapping:
        """Apply ``stream=/topic`` overrides from the command line."""
        if not overrides:
            return self
        topics = dict(self.topics)
        for o in overrides:
            if "=" not in o:
                raise ConfigError(f"--topic {o}: expected STREAM=/topic, e.g. imu=/imu/data")
            k, v = o.split("=", 1)
            topics[k.strip()] = v.strip()
        m = replace(self, topics=topics)
        m._check()
        return m

    def _check(self) -> None:
        for k in list(self.topics) + list(self.fields):
            if k not in STREAMS:
                raise ConfigError(f"unknown stream name '{k}'; use one of {', '.join(STREAMS)}")
        # a stream switched off (``wheel = ""`` or ``--topic wheel=none``): never read
        off = tuple(
            k
            for k, v in self.topics.items()
            if isinstance(v, str) and v.strip().lower() in ("", "none")
        )
        if off:
            self.topics = {k: v for k, v in self.topics.items() if k not in off}
            self.skip = tuple(
                dict.fromkeys(self.skip + off + (("gnss_vel",) if "gnss" in off else ()))
            )
        from navtool.io.fields import check

        for k, spec in self.fields.items():
            check(k, spec, f"mapping {self.source}")
        for k, v in self.axes.items():
            if k not in ("imu", "mag") or str(v).lower() not in ("flu", "frd"):
                raise ConfigError(
                    f'mapping {self.source}: [axes] {k} = "{v}": use imu/mag = "flu" or "frd"'
                )
        from navtool.io.units import factor

        for k, v in self.units.items():
            if k not in UNIT_KEYS:
                raise ConfigError(
                    f"mapping {self.source}: [units] {k}: unknown key; valid: "
                    f"{', '.join(UNIT_KEYS)}"
                )
            factor(UNIT_KEYS[k], v)  # an unknown unit: the error lists the known ones
        if self.time not in ("header", "log"):
            raise ConfigError(f"time = '{self.time}': use 'header' or 'log'")
