"""The calibration file: versioned JSON with units in the key names (README: "Calibration
file"). ``Calibration`` is the fitted result, separate from the fitters; it knows how to apply
itself and how to seed the fusion filter."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navtool import __version__
from navtool.errors import ConfigError

FORMAT_VERSION = 1
SECTIONS = ("accel", "gyro", "mag", "noise", "odometer", "mounting")
_REQUIRED = {
    "accel": ("matrix", "offset_mps2"),
    "gyro": ("matrix", "bias_rps"),
    "mag": ("soft_iron", "hard_iron_T", "mode"),
    "noise": (),
    "odometer": ("scale",),
    "mounting": ("rotation_xyzw",),
}


@dataclass
class Calibration:
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    path: str = ""

    # ---------------------------------------------------------------- file
    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"calibration {p}: no such file")
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"calibration {p}: not valid JSON ({exc})") from exc
        return cls.from_dict(d, str(p))

    @classmethod
    def from_dict(cls, d: dict, where: str = "calibration") -> Calibration:
        if not isinstance(d, dict) or "navtool_calibration" not in d:
            raise ConfigError(
                f"{where}: not a navtool calibration file (no 'navtool_calibration' version key)"
            )
        if d["navtool_calibration"] != FORMAT_VERSION:
            raise ConfigError(
                f"{where}: calibration format version {d['navtool_calibration']}"
                f", this navtool reads version {FORMAT_VERSION}; re-run "
                "navtool calibrate"
            )
        secs = {}
        for name in SECTIONS:
            if name in d:
                missing = [k for k in _REQUIRED[name] if k not in d[name]]
                if missing:
                    raise ConfigError(f"{where}: section '{name}' lacks {', '.join(missing)}")
                secs[name] = d[name]
        return cls(secs, d.get("source", {}), where)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"navtool_calibration": FORMAT_VERSION}
        d.update(self.sections)
        d["source"] = self.source | {"navtool_version": __version__}
        return d

    def to_json(self) -> str:
        return json.dumps(_no_nan(self.to_dict()), indent=2, default=_json_default)

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
        with os.fdopen(fd, "w") as f:
            f.write(self.to_json() + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, p)
        return p

    def merged(self, other: Calibration) -> Calibration:
        """Sections of ``other`` replace ours (running several subcommands into one file)."""
        src = dict(self.source)
        for k, v in other.source.items():
            src[k] = v
        return Calibration(self.sections | other.sections, src, self.path)

    # ---------------------------------------------------------------- use
    def apply_imu(self, accel: np.ndarray, gyro: np.ndarray, mag: np.ndarray | None):
        """Calibrated copies: ``matrix @ (raw − offset)`` per sensor (row-vector form)."""
        if "accel" in self.sections:
            a = self.sections["accel"]
            accel = (accel - np.asarray(a["offset_mps2"])) @ np.asarray(a["matrix"]).T
        if "gyro" in self.sections:
            g = self.sections["gyro"]
            gyro = (gyro - np.asarray(g["bias_rps"])) @ np.asarray(g["matrix"]).T
        if mag is not None and "mag" in self.sections:
            m = self.sections["mag"]
            # a 2-D fit has no z offset (null): the vertical channel passes as it is
            h = np.array([0.0 if v is None else v for v in m["hard_iron_T"]])
            mag = (mag - h) @ np.asarray(m["soft_iron"]).T
        return accel, gyro, mag

    def filter_prior(self) -> dict:
        out: dict[str, Any] = {}
        if "gyro" in self.sections:  # its scale is calibrated: the filter's prior tightens
            out["gyro_scaled"] = True
        if "odometer" in self.sections:
            o = self.sections["odometer"]
            out["odo_scale"] = float(o["scale"])
            out["steering_offset"] = float(o.get("steering_offset_rad", 0.0))
        if "mounting" in self.sections:
            from scipy.spatial.transform import Rotation

            out["mounting"] = Rotation.from_quat(
                self.sections["mounting"]["rotation_xyzw"]
            ).as_matrix()
        return out

    def check_source(self, topic: str, frame: str) -> list[str]:
        """Warnings when the calibration was made for another IMU topic/frame."""
        w = []
        st, sf = self.source.get("imu_topic"), self.source.get("imu_frame")
        if st and topic and st != topic and not {st, topic} <= {"/imu", st}:
            w.append(f"calibration {self.path} was made for IMU topic {st}, the log's is {topic}")
        if sf and frame and sf != frame:
            w.append(
                f"calibration {self.path} was made for IMU frame '{sf}', the log's is '{frame}'"
            )
        return w


def _no_nan(o):
    """NaN/inf (a figure that could not be estimated) → null: strict JSON for every reader."""
    if isinstance(o, dict):
        return {k: _no_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_no_nan(v) for v in o]
    if isinstance(o, np.ndarray):
        return _no_nan(o.tolist())
    if isinstance(o, (float, np.floating)) and not np.isfinite(o):
        return None
    return o


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o))
