"""Raw CAN logs decoded with a DBC: which signals are the IMU, GNSS and wheels (``[can]``).

Containers: ASAM MDF4 bus logging (``.mf4``, as CANedge and most loggers write; read with
``asammdf``) and the python-can formats candump ``.log``, Vector ``.asc`` / ``.blf``,
PEAK ``.trc`` (``python-can``). Signals are decoded with the DBC's definitions
(``cantools``), vectorized over all frames of a message. OBD-II mode 01 PID 0x0D (vehicle
speed, km/h, on the ECU response IDs 0x7E8–0x7EF) is understood without a DBC as
``obd.speed``.

Mapping keys (TOML)::

    [can]
    dbc = ["canmod-gps.dbc"]     # files; relative paths: next to the mapping, the log, or
                                 # navtool's bundled DBCs. --dbc FILE adds one.
    bus = 2                      # optional: only frames of this bus channel (all by default)
    topic = "/can0/rx"           # a ROS bag's can_msgs/Frame topics (all by default; bag_can)

    [can.imu]
    accel = ["gnss_imu.AccelerationX", "gnss_imu.AccelerationY", "gnss_imu.AccelerationZ"]
    gyro = ["gnss_imu.AngularRateX", "gnss_imu.AngularRateY", "gnss_imu.AngularRateZ"]
    valid = "gnss_imu.ImuValid"  # optional: frames whose signal is 0 are dropped
    scale = [1, 1, 1]            # optional per-axis sign/scale, applied after units
    axes = "flu"                 # flu | frd

    [can.gnss]                   # signals of several messages are joined per epoch (±0.5 s)
    lat = "gnss_pos.Latitude"    # degrees
    lon = "gnss_pos.Longitude"
    alt = "gnss_altitude.Altitude"                 # optional
    sigma_m = "gnss_pos.PositionAccuracy"          # a signal (m) or a number
    sigma_up_m = "gnss_altitude.AltitudeAccuracy"  # optional
    valid = ["gnss_pos.PositionValid", "gnss_altitude.AltitudeValid"]
    fix_type = "gnss_status.FixType"               # optional: u-blox fix type, ≥ 2 is a fix
    sats = "gnss_status.Satellites"                # optional

    [can.wheel]
    speed = "obd.speed"          # or a DBC signal; a list of signals is averaged (4 wheels)
    steering = "SAS.Angle"       # optional; steering-wheel angle needs [vehicle] steering_ratio

A decoded MDF (channels, not frames: ``mdf_signals``) is read with the same table, its
channels as ``Message.Signal``, without a DBC.

Units come from the DBC (``m/s^2``, ``deg/s``, ``km/h``, ``deg``, …) and are converted to SI;
``[units]`` in the mapping overrides them. The quantization step of each decoded signal (the
DBC scale) is recorded in the provenance (``quantization``), so noise can be judged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from navtool.errors import ConfigError, InputError
from navtool.io.raw import RawLog, RawStream
from navtool.io.readers.can_files import (
    Frames,
    extra_needed,
    obd_speed_frames,
    pgn,
    read_frames,
)
from navtool.io.units import dbc_unit, factor

CAN_SUFFIXES = (".mf4", ".mdf", ".log", ".asc", ".blf", ".trc")
_BUNDLED = Path(__file__).parent.parent / "mappings"
_FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
_KEYS = {
    "imu": {"accel", "gyro", "valid", "scale", "axes", "frame_id"},
    "gnss": {"lat", "lon", "alt", "sigma_m", "sigma_up_m", "valid", "fix_type", "sats"},
    "wheel": {"speed", "steering", "valid", "scale"},
}


def _signal_bits(data: np.ndarray, sig) -> np.ndarray:
    """Raw integer of a cantools signal for every row of ``data`` (N, 8), vectorized.
    Intel (little endian): bit ``start`` is the LSB in the little-endian 64-bit word.
    Motorola (big endian): ``start`` is the MSB in DBC's sawtooth numbering (byte start//8,
    bit start%8 counted from the byte's LSB)."""
    n = sig.length
    if sig.byte_order == "little_endian":
        word = data.view("<u8").ravel()
        lsb = sig.start
    else:
        word = data.view(">u8").ravel()
        msb = (7 - sig.start // 8) * 8 + sig.start % 8
        lsb = msb - n + 1
    v = (word >> np.uint64(lsb)) & np.uint64((1 << n) - 1 if n < 64 else 0xFFFFFFFFFFFFFFFF)
    if sig.is_signed:
        v = v.astype(np.int64)
        v = np.where(v >= (1 << (n - 1)), v - (1 << n), v)
    return v.astype(np.float64)


class _Decoder:
    """Signals by ``Message.Signal`` name from the DBCs (and the built-in ``obd.*``)."""

    def __init__(self, frames: Frames, dbcs: list[Path], bus: int | None, where: str):
        self.f, self.where = frames, where
        self.bus = bus
        self.db = None
        if dbcs:
            try:
                import cantools
            except ImportError:  # pragma: no cover
                extra_needed("a DBC")
            self.db = cantools.database.Database()
            for d in dbcs:
                try:
                    self.db.add_dbc_file(str(d))
                except Exception as exc:
                    raise InputError(f"{d}: not a readable DBC file ({exc})") from exc
        self.quantization: dict[str, float] = {}
        self.units: dict[str, str] = {}
        self.notes: dict[str, str] = {}

    def _rows(self, can_id: int, name: str = "", j1939: bool = False) -> np.ndarray:
        """The frames of ``can_id``; for a J1939 message (the DBC says so, or an extended ID
        none of whose frames carry it exactly) those of its parameter group from the most
        frequent source address: a J1939 ID holds the priority and the sender's address,
        which the DBC's ID fixes to one ECU (CCVS1 0x0CFEF1FE) while the vehicle's ECU sends
        0x18FEF100."""
        m = self.f.can_id == can_id
        if self.bus is not None:
            m &= self.f.bus == self.bus
        if (j1939 or (can_id > 0x7FF and not m.any())) and can_id > 0x7FF:
            ext = self.f.can_id > 0x7FF
            mm = ext & (pgn(self.f.can_id) == pgn(np.int64(can_id)))
            if self.bus is not None:
                mm &= self.f.bus == self.bus
            if mm.any():
                sa = self.f.can_id[mm] & 0xFF
                vals, counts = np.unique(sa, return_counts=True)
                top = int(vals[np.argmax(counts)])
                m = mm & ((self.f.can_id & 0xFF) == top)
                also = ", ".join(f"0x{int(v):02X}" for v in vals if v != top)
                self.notes[name] = (
                    f"{name}: J1939 parameter group 0x{int(pgn(np.int64(can_id))):04X} from "
                    f"source address 0x{top:02X}"
                    + (f" (also sent by {also}: left out)" if also else "")  # fmt: skip
                )
        return np.nonzero(m)[0]

    def signal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(t_ns, value in the DBC's unit) of every frame carrying ``name``."""
        if name == "obd.speed":
            return self._obd_speed()
        if "." not in name:
            raise ConfigError(f"{self.where}: signal '{name}': write it as Message.Signal")
        mname, sname = name.split(".", 1)
        if self.db is None:
            raise ConfigError(
                f"{self.where}: signal '{name}' needs a DBC: [can] dbc = [...] or --dbc FILE"
            )
        try:
            msg = self.db.get_message_by_name(mname)
        except KeyError:
            known = ", ".join(sorted(m.name for m in self.db.messages))
            raise ConfigError(
                f"{self.where}: no message '{mname}' in the DBC; messages are: {known}"
            ) from None
        sig = next((s for s in msg.signals if s.name == sname), None)
        if sig is None:
            known = ", ".join(s.name for s in msg.signals)
            raise ConfigError(
                f"{self.where}: message {mname} has no signal '{sname}'; signals are: {known}"
            )
        if sig.is_float:
            raise ConfigError(f"{self.where}: {name} is an IEEE float signal (not supported)")
        j1939 = str(getattr(msg, "protocol", "") or "").lower() == "j1939"
        rows = self._rows(msg.frame_id, mname, j1939)
        data = self.f.data[rows]
        keep = np.ones(len(rows), bool)
        if sig.multiplexer_ids:
            mux = next(s for s in msg.signals if s.is_multiplexer)
            keep = np.isin(_signal_bits(data, mux), sig.multiplexer_ids)
        raw = _signal_bits(data[keep], sig)
        self.quantization[name] = float(sig.scale)
        self.units[name] = sig.unit or ""
        return self.f.t_ns[rows][keep], raw * float(sig.scale) + float(sig.offset)

    def _obd_speed(self) -> tuple[np.ndarray, np.ndarray]:
        m = obd_speed_frames(self.f)
        if self.bus is not None:
            m &= self.f.bus == self.bus
        self.quantization["obd.speed"] = 1.0
        self.units["obd.speed"] = "km/h"
        return self.f.t_ns[m], self.f.data[m, 3].astype(float)


def _si(dec: _Decoder, name: str, kind: str, units: dict[str, str], key: str):
    t, v = dec.signal(name)
    unit = dbc_unit(units.get(key) or dec.units.get(name) or None)
    if kind and unit:
        v = v * factor(kind, unit)
    return t, v


def _nearest(t_ref: np.ndarray, t: np.ndarray, v: np.ndarray, tol_ns: int) -> np.ndarray:
    """``v`` at the sample nearest each ``t_ref`` within ``tol_ns`` (NaN elsewhere)."""
    out = np.full(len(t_ref), np.nan)
    if len(t) == 0:
        return out
    i = np.clip(np.searchsorted(t, t_ref), 1, max(len(t) - 1, 1))
    i0 = np.maximum(i - 1, 0)
    i = np.where(np.abs(t[i0] - t_ref) <= np.abs(t[np.minimum(i, len(t) - 1)] - t_ref), i0, i)
    i = np.minimum(i, len(t) - 1)
    ok = np.abs(t[i] - t_ref) <= tol_ns
    out[ok] = v[i[ok]]
    return out


def _names(spec: Any, key: str, where: str, n: int | None = None) -> list[str]:
    v = spec[key]
    names = [v] if isinstance(v, str) else list(v)
    if n is not None and len(names) != n:
        raise ConfigError(f"{where}.{key}: give {n} signals (x, y, z), got {len(names)}")
    return names


def _vector(dec, spec, key, kind, units, where) -> tuple[np.ndarray, np.ndarray]:
    """Three signals of one message (or of messages on the same stamps) → (t, (N, 3))."""
    cols = [_si(dec, s, kind, units, key) for s in _names(spec, key, where, 3)]
    t = cols[0][0]
    if all(len(c[0]) == len(t) and np.array_equal(c[0], t) for c in cols):
        return t, np.stack([c[1] for c in cols], axis=1)
    return t, np.stack([_nearest(t, c[0], c[1], 5_000_000) for c in cols], axis=1)


def _resolve_dbc(names: list[str], bases: list[Path]) -> list[Path]:
    out = []
    for n in names:
        p = Path(n)
        cands = [p] if p.is_absolute() else [b / p for b in bases] + [_BUNDLED / p]
        hit = next((c for c in cands if c.exists()), None)
        if hit is None:
            raise ConfigError(
                f"DBC {n}: not found (looked in {', '.join(str(b) for b in bases)} and "
                "navtool's bundled DBCs); give its path with --dbc FILE"
            )
        out.append(hit)
    return out


def read_can(
    paths: list[Path],
    can_map: dict[str, Any] | None,
    units: dict[str, str],
    mapping_dir: Path | None = None,
    extra_dbc: tuple[str, ...] = (),
) -> RawLog:
    """Decode the CAN logs ``paths`` (one recording, e.g. a logger's split files) with the
    ``[can]`` mapping into raw streams."""
    names = ", ".join(p.name for p in paths)
    label = paths[0].stem if len(paths) == 1 else f"{paths[0].stem}+{len(paths) - 1}"
    from navtool.io.readers.mdf_signals import is_decoded

    decoded = [is_decoded(p) for p in paths]
    if any(decoded):
        if not all(decoded):
            dec = ", ".join(p.name for p, d in zip(paths, decoded) if d)
            raise InputError(
                f"{names}: decoded MDF channels ({dec}) beside raw CAN logs: give one kind at "
                "a time"
            )
        return _read_decoded(paths, can_map, units, label, names)
    if not can_map:
        # no mapping: the DBC's own names and units (the one given, else those beside the log)
        dbcs = [Path(d) for d in extra_dbc] or sorted(
            {q for p in paths for q in p.parent.glob("*") if q.suffix.lower() == ".dbc"}
        )
        if not dbcs:
            check_can_map(can_map, names)  # (refuses, saying what to give)
        frames = read_frames(paths)
        can_map, said = inferred_map(frames, dbcs, names)
        log = decode_frames(frames, can_map, units, dbcs, label, names)
        log.metadata.setdefault("navtool.notes", {})["can_signals"] = (
            f"{names}: no [can] mapping: signals taken from {', '.join(d.name for d in dbcs)} "
            f"by their names and units ({said}); give --mapping FILE.toml with a [can] table "
            "to choose others"
        )
        return log
    check_can_map(can_map, names)
    bases = ([mapping_dir] if mapping_dir else []) + sorted({p.parent for p in paths})
    dbcs = dbc_paths(can_map, bases, extra_dbc)
    return decode_frames(read_frames(paths), can_map, units, dbcs, label, names)


def _read_decoded(
    paths: list[Path], can_map: dict[str, Any] | None, units: dict[str, str], label: str,
    names: str,
) -> RawLog:  # fmt: skip
    """A decoded MDF's channels as the ``[can]`` mapping's signals (``mdf_signals``); without
    a mapping, taken by their names and units."""
    from navtool.io.readers.mdf_signals import SignalDecoder, catalog

    cat = catalog(paths)
    said = ""
    if not can_map:
        from navtool.io.readers.can_infer import infer_from_messages

        can_map, said = infer_from_messages(cat.messages())
        if can_map is None:
            listed = ", ".join(sorted(cat.where)[:15]) + (" …" if len(cat.where) > 15 else "")
            raise ConfigError(
                f"{names}: an MDF of decoded channels whose names and units do not say which "
                f"are the sensors ({said.split('; messages')[0]}; channels: {listed}): give "
                "--mapping FILE.toml with a [can] table naming them as Message.Signal"
            )
    else:
        check_can_map(can_map, names)
    dec = SignalDecoder(cat)
    try:
        log = _decode(dec, can_map, units, label, names, [str(p) for p in paths], [])
    finally:
        dec.close()
    if said:
        log.metadata.setdefault("navtool.notes", {})["can_signals"] = (
            f"{names}: decoded MDF channels without a [can] mapping, taken by their names and "
            f"units ({said}); give --mapping FILE.toml with a [can] table to choose others"
        )
    return log


def inferred_map(frames: Frames, dbcs: list[Path], names: str) -> tuple[dict[str, Any], str]:
    """The ``[can]`` mapping the DBCs' names and units give for ``frames`` (``can_infer``)."""
    from navtool.io.readers.can_infer import infer_can_map

    db = _Decoder(frames, dbcs, None, "[can]").db
    can_map, said = infer_can_map(db, frames)
    if can_map is None:
        raise ConfigError(
            f"{names}: no [can] mapping, and the DBC's names do not say which signals are "
            f"the sensors ({said}): give --mapping FILE.toml with a [can] table (see the "
            "README; built-in: 'canedge')"
        )
    return can_map, said


def check_can_map(can_map: dict[str, Any] | None, names: str) -> None:
    """Refuse a missing or misspelt ``[can]`` table, naming the keys known."""
    if not can_map:
        raise ConfigError(
            f"{names}: a CAN log needs its DBC (--dbc FILE: signals are then taken by their "
            "names and units) or a signal mapping: --mapping FILE.toml with a [can] table "
            "(see the README; built-in: 'canedge')"
        )
    bad = set(can_map) - {"dbc", "bus", "imu", "gnss", "wheel", "topic"}
    if bad:
        raise ConfigError(
            f"[can]: unknown keys {sorted(bad)}; known: bus, dbc, gnss, imu, topic, wheel"
        )
    for s in ("imu", "gnss", "wheel"):
        bad = set(can_map.get(s, {})) - _KEYS[s]
        if bad:
            raise ConfigError(
                f"[can.{s}]: unknown keys {sorted(bad)}; known: {', '.join(sorted(_KEYS[s]))}"
            )


def dbc_paths(
    can_map: dict[str, Any], bases: list[Path], extra_dbc: tuple[str, ...] = ()
) -> list[Path]:
    """The DBC files of ``[can] dbc`` (relative: next to the mapping, the log, or bundled) and
    ``--dbc``."""
    dbc_names = can_map.get("dbc", [])
    dbc_names = [dbc_names] if isinstance(dbc_names, str) else list(dbc_names)
    dbcs = _resolve_dbc(dbc_names, bases) + [Path(d) for d in extra_dbc]
    for d in dbcs:
        if not d.exists():
            raise ConfigError(f"--dbc {d}: no such file")
    return dbcs


def decode_frames(
    frames: Frames,
    can_map: dict[str, Any],
    units: dict[str, str],
    dbcs: list[Path],
    label: str,
    names: str,
) -> RawLog:
    """The IMU, GNSS and wheel streams the ``[can]`` mapping names, decoded from ``frames``
    (a CAN log's, or a ROS bag's can_msgs/Frame topics)."""
    dec = _Decoder(frames, dbcs, can_map.get("bus"), "[can]")
    return _decode(dec, can_map, units, label, names, list(frames.sources), dbcs)


def _decode(dec, can_map, units, label, names, sources, dbcs) -> RawLog:
    """The streams of ``can_map`` from a decoder's signals (frames with a DBC, or a decoded
    MDF's channels)."""
    log = RawLog(sources=sources)
    if "imu" in can_map:
        log.streams.append(_imu(dec, can_map["imu"], units, label))
    if "gnss" in can_map:
        log.streams.append(_gnss(dec, can_map["gnss"], label))
    if "wheel" in can_map:
        log.streams.append(_wheel(dec, can_map["wheel"], units, label))
    log.streams = [s for s in log.streams if len(s.t_ns)]
    if not log.streams:
        raise InputError(
            f"{names}: none of the mapped CAN signals occurs in the log (wrong bus, IDs or DBC?)"
        )
    for s in log.streams:
        log.topics_seen[s.topic] = s.msgtype
    if dec.notes:
        log.metadata["navtool.notes"] = {f"can {k}": v for k, v in dec.notes.items()}
    log.metadata["navtool.can"] = {
        "quantization": repr(dec.quantization),
        "units": repr(dec.units),
        "dbc": repr([str(d) for d in dbcs]),
    }
    return log


def _valid(dec, spec, t: np.ndarray, where: str) -> np.ndarray:
    ok = np.ones(len(t), bool)
    if "valid" in spec:
        for s in _names(spec, "valid", where):
            tv, v = dec.signal(s)
            vv = v if len(tv) == len(t) and np.array_equal(tv, t) else _nearest(t, tv, v, 5e8)
            ok &= np.nan_to_num(vv, nan=0.0) != 0
    return ok


def _imu(dec, spec, units, label) -> RawStream:
    where = "[can.imu]"
    t, acc = _vector(dec, spec, "accel", "accel", units, where)
    tg, gyr = _vector(dec, spec, "gyro", "gyro", units, where)
    if not (len(tg) == len(t) and np.array_equal(tg, t)):
        gyr = np.stack([_nearest(t, tg, gyr[:, i], 5_000_000) for i in range(3)], axis=1)
    ok = _valid(dec, spec, t, where)
    sc = np.asarray(spec.get("scale", [1, 1, 1]), float)
    acc, gyr = acc * sc, gyr * sc
    if str(spec.get("axes", "flu")).lower() == "frd":
        acc, gyr = acc @ _FRD_TO_FLU, gyr @ _FRD_TO_FLU
    r = RawStream("imu", f"{label}:imu", "can", label, spec.get("frame_id", "imu_link"))
    r.t_ns = t[ok]
    n = int(ok.sum())
    r.cols = {"accel": acc[ok], "gyro": gyr[ok], "quat": np.full((n, 4), np.nan)}
    return r


def _gnss(dec, spec, label) -> RawStream:
    where = "[can.gnss]"
    for k in ("lat", "lon"):
        if k not in spec:
            raise ConfigError(f"{where}: '{k}' is required")
    t, lat = dec.signal(spec["lat"])
    tl, lon = dec.signal(spec["lon"])
    tol = 500_000_000
    if not (len(tl) == len(t) and np.array_equal(tl, t)):
        lon = _nearest(t, tl, lon, tol)

    def at(key, default):
        v = spec.get(key)
        if v is None:
            return np.full(len(t), default)
        if isinstance(v, (int, float)):
            return np.full(len(t), float(v))
        tv, vv = dec.signal(v)
        return _nearest(t, tv, vv, tol)

    alt = at("alt", 0.0)
    sig = at("sigma_m", 2.5)
    sig_up = at("sigma_up_m", np.nan)
    sig_up = np.where(np.isfinite(sig_up), sig_up, 2 * sig)
    # a receiver's "accuracy" of 0 m is a missing figure, not a perfect fix
    sig = np.where(sig > 0, sig, np.nan)
    sig_up = np.where(sig_up > 0, sig_up, np.nan)
    ok = _valid(dec, spec, t, where) & np.isfinite(lat) & np.isfinite(lon)
    if "fix_type" in spec:
        ok &= np.nan_to_num(at("fix_type", 0.0), nan=0.0) >= 2
    sats = np.nan_to_num(at("sats", -1.0), nan=-1.0)
    cov = np.full((len(t), 9), np.nan)
    cov[:, 0] = cov[:, 4] = sig**2
    cov[:, 8] = sig_up**2
    cov[:, [1, 2, 3, 5, 6, 7]] = 0.0
    r = RawStream("gnss", f"{label}:gnss", "can", label, "gnss_link")
    r.t_ns = t
    r.cols = {
        "lat": np.where(ok, lat, np.nan),
        "lon": np.where(ok, lon, np.nan),
        "alt": np.where(ok, np.nan_to_num(alt), np.nan),
        "cov": cov,
        "status": np.where(ok, 0.0, -1.0),
        "sats": sats,
    }
    return r


def _wheel(dec, spec, units, label) -> RawStream:
    where = "[can.wheel]"
    if "speed" not in spec:
        raise ConfigError(f"{where}: 'speed' is required")
    sp = [_si(dec, s, "speed", units, "speed") for s in _names(spec, "speed", where)]
    t = sp[0][0]
    v = np.nanmean(np.stack([_nearest(t, a, b, 50_000_000) for a, b in sp]), axis=0)
    v = v * float(spec.get("scale", 1.0))
    r = RawStream("wheel", f"{label}:wheel", "can", label, "base_link")
    r.t_ns = t
    r.cols = {"speed": v}
    if "steering" in spec:
        ts, st = _si(dec, spec["steering"], "angle", units, "steering")
        r.cols["steering"] = _nearest(t, ts, st, 100_000_000)
    keep = _valid(dec, spec, t, where)
    r.t_ns = t[keep]
    r.cols = {k: c[keep] for k, c in r.cols.items()}
    return r
