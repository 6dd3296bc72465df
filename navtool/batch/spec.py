"""What a batch runs: one :class:`LogJob` per log, from paths, globs, directories or a
manifest (TOML or CSV).

Manifest, TOML (every key but ``path`` optional; ``[defaults]`` applies to every log)::

    [defaults]
    config = "vehicles/van.toml"
    fail_if = ["smoothed.outage.drift_pct.max > 2"]

    [[log]]
    path = "drives/2026-12-16_van3.mcap"      # a file, a rosbag2 directory, or a list
    id = "van3-morning"                        # default: the file name without suffix
    config = "vehicles/van3.toml"
    calib = "calib/van3.json"                  # an existing calibration, or:
    calibrate = { noise = "rest.mcap", mounting = "drives/straight.mcap" }
    mapping = "canedge"
    reference = "/ground_truth/odom"
    outages = ["120:45", "600:30"]             # GNSS masked (START:DURATION s)
    args = ["--steering-ratio", "15"]          # any further `navtool fuse` options
    report_args = ["--reference-origin", "45.07,7.68,240"]  # ... and `navtool report` ones
    labels = { vehicle = "van3", date = "2026-12-16" }

CSV: a header row with ``path`` and any of ``id, config, calib, mapping, reference,
outages`` (``;``-separated), ``args`` (space-separated); every other column is a label
(``vehicle``, ``date``, ...). Relative paths are relative to the manifest.
"""

from __future__ import annotations

import csv
import glob
import re
import shlex
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from navtool.errors import ConfigError
from navtool.io.sniff import LOG_SUFFIXES, is_log_file, sniff

# the log files a directory may hold: the readers' own list (``LOG_SUFFIXES``); a rosbag2
# directory, a comma2k19 segment, a KITTI drive, a phone app's export directory or zip, a
# folder of one IMU log with its receiver's logs is one log

_KEYS = {"path", "id", "config", "calib", "calibrate", "mapping", "reference", "outages"}
_KEYS |= {"args", "report_args", "labels", "fail_if"}


@dataclass(frozen=True)
class LogJob:
    """One log of a batch and how to process it (paths absolute)."""

    id: str
    inputs: tuple[str, ...]
    config: str | None = None
    calib: str | None = None
    calibrate: tuple[tuple[str, str], ...] = ()  # (kind, session path) run before fuse
    mapping: str | None = None
    reference: str | None = None
    outages: tuple[str, ...] = ()
    args: tuple[str, ...] = ()
    report_args: tuple[str, ...] = ()
    fail_if: tuple[str, ...] = ()
    labels: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def _safe_id(s: str) -> str:
    return re.sub(r"[^\w.\-]+", "_", s).strip("_") or "log"


def _abs(p, base: Path) -> str:
    q = Path(p).expanduser()
    return str(q if q.is_absolute() else (base / q).resolve())


def _is_rosbag2_dir(p: Path) -> bool:
    """A directory that is one log: a rosbag2 bag (its metadata.yaml), a comma2k19 segment,
    a Sensor Logger export, a KITTI drive (its oxts/)."""
    if not p.is_dir():
        return False
    if (p / "metadata.yaml").exists():
        return True
    from navtool.io.readers.comma_read import segment_dir
    from navtool.io.readers.kitti_read import oxts_dir
    from navtool.io.readers.sensorlogger_read import is_export

    return segment_dir(p) is not None or is_export(p) or oxts_dir(p) is not None


def _is_log_file(q: Path) -> bool:
    if is_log_file(q):
        return True
    if q.suffix.lower() == ".zip":  # a phone app's zipped export
        from navtool.io.readers.sensorlogger_read import is_export

        return is_export(q)
    return False


# receivers' logs that carry no IMU: beside one IMU log in a folder they are that drive's GNSS
_GNSS_ONLY = ("rtklib", "nmea", "gpx", "sbf", "novatel", "ubx")


@lru_cache(maxsize=4096)
def _one_drive(d: Path) -> bool:
    """A plain folder whose logs are one drive: a single IMU log (a CSV, a bag …) and the
    receiver's own logs beside it (an RTKLIB .pos, NMEA, UBX, SBF, GPX) — as ``navtool fuse
    DIR`` reads it; each file alone is half a log (the GNSS without an IMU: "no imu stream")."""
    if not d.is_dir() or _is_rosbag2_dir(d):
        return False
    files = [f for f in sorted(d.iterdir()) if f.is_file() and _is_log_file(f)]
    if len(files) < 2:
        return False
    try:
        kinds = [sniff(f) for f in files]
    except OSError:
        return False
    gnss = sum(k in _GNSS_ONLY for k in kinds)
    return gnss >= 1 and len(files) - gnss == 1


def _expand(item: str) -> list[Path]:
    """A path, glob or directory → the logs it names."""
    p = Path(item).expanduser()
    if any(c in item for c in "*?["):
        hits = [Path(h) for h in sorted(glob.glob(item, recursive=True))]
        if not hits:
            raise ConfigError(f"batch: '{item}' matches no file")
        return [h for h in hits if h.is_file() or _is_rosbag2_dir(h)]
    if not p.exists():
        raise ConfigError(f"batch: {item}: no such file or directory")
    if p.is_file() or _is_rosbag2_dir(p) or _one_drive(p):
        return [p]
    found: list[Path] = []
    for q in sorted(p.rglob("*")):
        # in a log directory (a segment's processed_log/, a bag's files, one drive's IMU and
        # receiver logs): part of that log
        parents = [p / a for a in q.relative_to(p).parents if a.parts]
        if any(_is_rosbag2_dir(a) or _one_drive(a) for a in parents):
            continue
        if _is_rosbag2_dir(q) or _one_drive(q) or (q.is_file() and _is_log_file(q)):
            found.append(q)
    if not found:
        raise ConfigError(f"batch: {item}: the directory holds no log ({', '.join(LOG_SUFFIXES)})")
    return found


def _list(v, key: str, where: str) -> tuple[str, ...]:
    if v is None or v == "":
        return ()
    if isinstance(v, str):
        return (v,)
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
        return tuple(v)
    raise ConfigError(f"{where}: '{key}' must be a string or a list of strings")


def _job(row: dict, base: Path, where: str, defaults: dict) -> LogJob:
    unknown = set(row) - _KEYS
    if unknown:
        known = ", ".join(sorted(_KEYS))
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; known: {known}")
    r = {**defaults, **row}
    if "path" not in row:
        raise ConfigError(f"{where}: no 'path'")
    paths = _list(r["path"], "path", where)
    inputs = tuple(_abs(p, base) for p in paths)
    for p in inputs:
        if not Path(p).exists():
            raise ConfigError(f"{where}: {p}: no such file or directory")
    cal = r.get("calibrate") or {}
    if not isinstance(cal, dict):
        raise ConfigError(f"{where}: 'calibrate' must be a table {{kind = \"session log\"}}")
    kinds = ("accel", "gyro", "mag", "noise", "odometer", "mounting")
    for k in cal:
        if k not in kinds:
            raise ConfigError(f"{where}: calibrate.{k}: use one of {', '.join(kinds)}")
    labels = r.get("labels") or {}
    if not isinstance(labels, dict):
        raise ConfigError(f"{where}: 'labels' must be a table")

    def _args(key):
        a = r.get(key) or ()
        return tuple(shlex.split(a)) if isinstance(a, str) else _list(a, key, where)

    return LogJob(
        id=_safe_id(str(r.get("id") or Path(inputs[0]).stem)),
        inputs=inputs,
        config=_abs(r["config"], base) if r.get("config") else None,
        calib=_abs(r["calib"], base) if r.get("calib") else None,
        calibrate=tuple((k, _abs(v, base)) for k, v in cal.items()),
        mapping=r.get("mapping") or None,
        reference=r.get("reference") or None,
        outages=_list(r.get("outages"), "outages", where),
        args=_args("args"),
        report_args=_args("report_args"),
        fail_if=_list(r.get("fail_if"), "fail_if", where),
        labels={str(k): str(v) for k, v in labels.items()},
    )


def _toml(path: Path) -> list[LogJob]:
    import tomllib

    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"batch manifest {path}: {exc}") from exc
    defaults = doc.get("defaults", {})
    logs = doc.get("log")
    if not isinstance(logs, list) or not logs:
        raise ConfigError(f"batch manifest {path}: no [[log]] entries")
    return [_job(r, path.parent, f"{path} [[log]] #{i + 1}", defaults) for i, r in enumerate(logs)]


def _csv(path: Path) -> list[LogJob]:
    try:
        rows = list(csv.DictReader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"batch manifest {path}: {exc}") from exc
    if not rows or "path" not in rows[0]:
        raise ConfigError(f"batch manifest {path}: needs a header row with a 'path' column")
    jobs = []
    for i, row in enumerate(rows):
        row = {k.strip(): (v or "").strip() for k, v in row.items() if k}
        d = {k: row.pop(k) for k in list(row) if k in _KEYS and k != "labels"}
        if d.get("outages"):
            d["outages"] = [o for o in d["outages"].split(";") if o.strip()]
        d["labels"] = {k: v for k, v in row.items() if v}
        d = {k: v for k, v in d.items() if v not in ("", [], {})} | {"labels": d["labels"]}
        jobs.append(_job(d, path.parent, f"{path} row {i + 2}", {}))
    return jobs


def load_spec(items: list[str]) -> list[LogJob]:
    """Jobs from the SPEC arguments of ``navtool batch``; ids made unique."""
    jobs: list[LogJob] = []
    for item in items:
        p = Path(item)
        if p.is_file() and p.suffix.lower() == ".toml":
            jobs += _toml(p)
        elif p.is_file() and p.suffix.lower() == ".csv" and _looks_like_manifest(p):
            jobs += _csv(p)
        else:
            jobs += [LogJob(id=_safe_id(q.stem), inputs=(str(q.resolve()),)) for q in _expand(item)]
    if not jobs:
        raise ConfigError("batch: no logs given")
    seen: dict[str, int] = {}
    out = []
    for j in jobs:
        n = seen.get(j.id, 0)
        seen[j.id] = n + 1
        out.append(j if n == 0 else LogJob(**{**j.as_dict(), "id": f"{j.id}-{n + 1}"}))
    return out


def _looks_like_manifest(p: Path) -> bool:
    """A CSV whose header has a ``path`` column is a manifest; any other CSV is a log."""
    try:
        with p.open() as f:
            head = f.readline()
    except (OSError, UnicodeDecodeError):
        return False
    return "path" in [c.strip() for c in head.split(",")]
