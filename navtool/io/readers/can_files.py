"""CAN frames from the containers loggers write: ASAM MDF4 bus logging (``.mf4``, read with
``asammdf``) and the python-can formats (candump ``.log``, Vector ``.asc`` / ``.blf``, PEAK
``.trc``), into one time-sorted table (``Frames``) for ``can_read``'s DBC decoding."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from navtool.errors import ConfigError, InputError


@dataclass
class Frames:
    """All data frames of one or more CAN logs, sorted by time."""

    t_ns: np.ndarray  # int64, absolute (epoch) where the container says so
    bus: np.ndarray  # int64 channel (1-based as loggers number them; 0 unknown)
    can_id: np.ndarray  # int64 arbitration id
    data: np.ndarray  # (N, 8) uint8, zero padded (CAN FD frames are cut to 8 bytes)
    sources: list[str]


def pgn(can_id):
    """J1939 parameter group number of 29-bit IDs (SAE J1939-21): data page and PDU format;
    the PDU-specific byte too when it is a group extension (PDU2, PF ≥ 240), not a
    destination address (PDU1)."""
    i = np.asarray(can_id, np.int64)
    dp, pf, ps = (i >> 24) & 0x3, (i >> 16) & 0xFF, (i >> 8) & 0xFF
    return (dp << 16) | (pf << 8) | np.where(pf >= 240, ps, 0)


def obd_speed_frames(f: Frames) -> np.ndarray:
    """(N,) bool: OBD-II mode 01 responses of PID 0x0D, the vehicle speed (ISO 15765-4
    single frame [len, 0x41, PID, A, …]: A km/h) on the ECU response IDs 0x7E8–0x7EF or the
    29-bit 0x18DAF1xx."""
    m = (f.can_id >= 0x7E8) & (f.can_id <= 0x7EF)
    m |= (f.can_id & 0x1FFF00FF) == 0x18DAF100
    return m & (f.data[:, 1] == 0x41) & (f.data[:, 2] == 0x0D)


def extra_needed(name: str):
    raise ConfigError(f"reading {name} needs an extra: pip install 'navtool[can]'")


def _collect_quietly(exc: BaseException) -> None:
    """asammdf's half-built reader of a truncated file fails again in its ``__del__``; collect
    it now with the unraisable-exception hook muted, so the user sees one line, not that."""
    import gc
    import sys

    hook = sys.unraisablehook
    sys.unraisablehook = lambda _u: None
    try:
        exc.__traceback__ = None
        del exc
        gc.collect()
    finally:
        sys.unraisablehook = hook


def _guard_vlsd_extract() -> None:
    """asammdf's C ``extract`` reads the variable-length samples (the CAN frames' DataBytes) at
    the offsets stored in the file without checking them: a damaged file crashes the
    interpreter (a segmentation fault, found by fuzzing a CANedge log). Its caller in
    ``mdf_v4`` gets a version that checks every offset and length against the signal data
    first and raises ValueError instead (numpy, ~10 ms per 300 000 frames)."""
    import asammdf.blocks.mdf_v4 as m4

    if getattr(m4.extract, "navtool_checked", False):
        return
    unchecked = m4.extract

    def extract(signal_data, is_byte_array, offsets):
        buf = np.frombuffer(signal_data, np.uint8)
        off = np.asarray(offsets).astype(np.int64)
        if len(off):
            if off.min() < 0 or off.max() + 4 > len(buf):
                raise ValueError("variable-length sample offsets outside the signal data")
            ln = buf[off[:, None] + np.arange(4)].copy().view("<u4")[:, 0].astype(np.int64)
            if (off + 4 + ln).max() > len(buf):
                raise ValueError("a variable-length sample runs past the signal data")
        return unchecked(signal_data, is_byte_array, offsets)

    extract.navtool_checked = True
    m4.extract = extract


def _read_mdf(path: Path) -> tuple[np.ndarray, ...]:
    try:
        from asammdf import MDF
    except ImportError:  # pragma: no cover - the extra is installed in the tests
        extra_needed(path.name)
    _guard_vlsd_extract()
    try:
        mdf = MDF(str(path))
    except Exception as exc:  # asammdf raises many kinds
        err = InputError(f"{path}: cannot open as MDF4 ({exc}); is it truncated?")
        _collect_quietly(exc)
        raise err from None
    try:
        start = mdf.header.start_time.timestamp()
        for gi, g in enumerate(mdf.groups):
            names = {c.name for c in g.channels}
            if "CAN_DataFrame.ID" not in names:
                continue
            ids = mdf.get("CAN_DataFrame.ID", group=gi)
            t = np.asarray(ids.timestamps, float)
            bus = np.asarray(mdf.get("CAN_DataFrame.BusChannel", group=gi).samples, np.int64)
            raw = np.asarray(mdf.get("CAN_DataFrame.DataBytes", group=gi).samples)
            data = np.zeros((len(t), 8), np.uint8)
            w = min(8, raw.shape[1]) if raw.ndim == 2 else 0
            if w:
                data[:, :w] = raw[:, :w]
            # (the start in ns first: an epoch in float seconds keeps only ~0.1 µs)
            t_ns = round(start * 1e9) + np.round(t * 1e9).astype(np.int64)
            return t_ns, bus, np.asarray(ids.samples, np.int64) & 0x1FFFFFFF, data
    except Exception as exc:
        raise InputError(f"{path}: MDF4 without readable CAN frames ({exc})") from exc
    finally:
        mdf.close()
    raise InputError(f"{path}: MDF4 file holds no CAN_DataFrame channel group (bus logging)")


def _read_python_can(path: Path) -> tuple[np.ndarray, ...]:
    try:
        import can
    except ImportError:  # pragma: no cover
        extra_needed(path.name)
    t, bus, ids, rows = [], [], [], []
    try:
        for msg in can.LogReader(str(path)):
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            t.append(msg.timestamp)
            ch = msg.channel
            bus.append(int(ch) if isinstance(ch, int) or str(ch).isdigit() else 0)
            ids.append(msg.arbitration_id)
            rows.append(bytes(msg.data[:8]).ljust(8, b"\0"))
    except Exception as exc:
        raise InputError(f"{path}: cannot read as a CAN log ({exc}); is it truncated?") from exc
    if not t:
        raise InputError(f"{path}: no CAN data frames")
    data = np.frombuffer(b"".join(rows), np.uint8).reshape(-1, 8)
    t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
    return t_ns, np.asarray(bus, np.int64), np.asarray(ids, np.int64), data


def read_frames(paths: list[Path]) -> Frames:
    """Data frames of every file (a logger's split files are one log), sorted by time."""
    parts = []
    for p in paths:
        if p.suffix.lower() in (".mf4", ".mdf"):
            parts.append(_read_mdf(p))
        else:
            parts.append(_read_python_can(p))
    t, bus, ids, data = (np.concatenate([q[i] for q in parts]) for i in range(4))
    o = np.argsort(t, kind="stable")
    return Frames(t[o], bus[o], ids[o], data[o], [str(p) for p in paths])
