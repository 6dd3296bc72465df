"""Decoded-signal MDF files: a measurement file's physical channels as the CAN signals.

A bus log decoded once with its DBC (asammdf's ``extract_bus_logging``, its GUI's "Bus
logging → extract", CSS Electronics' MF4 decoders) or a measurement tool's recording
(Vector CANape, ETAS INCA) holds no CAN frames but channels with names and units: one
channel group per message (asammdf's comment ``CAN2 - message gnss_imu 0x9``), a channel per
signal (``AccelerationX`` "m/s^2"). Each channel is the signal ``Message.Signal`` of the
``[can]`` mapping (a bare channel name where it is unique), so one mapping serves the raw
and the decoded log; without a mapping the channels are taken by their names and units as a
DBC's signals are (``can_infer``). Time: the file's start time + the group's master channel.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from navtool.errors import ConfigError, InputError

# asammdf's decoded groups: 'CAN2 - message gnss_imu 0x9 EXT=False' (quoted with a prefix)
_MESSAGE = re.compile(r'message\s+"?([A-Za-z_][\w]*)"?')


def _open(path: Path):
    from navtool.io.readers.can_files import _collect_quietly, extra_needed

    try:
        from asammdf import MDF
    except ImportError:  # pragma: no cover - the extra is installed in the tests
        extra_needed(path.name)
    try:
        return MDF(str(path))
    except Exception as exc:  # asammdf raises many kinds
        err = InputError(f"{path}: cannot open as MDF4 ({exc}); is it truncated?")
        _collect_quietly(exc)
        raise err from None


def is_decoded(path: Path) -> bool:
    """An MDF file of physical channels, not of raw bus frames (``CAN_DataFrame``)."""
    if path.suffix.lower() not in (".mf4", ".mdf", ".dat"):
        return False
    mdf = _open(path)
    try:
        names = {c.name for g in mdf.groups for c in g.channels}
    finally:
        mdf.close()
    return not any(n.startswith("CAN_DataFrame") for n in names) and len(names) > 1


def _message_name(group, gi: int) -> str:
    cg = group.channel_group
    for text in (str(cg.comment or ""), str(cg.acq_name or "")):
        m = _MESSAGE.search(text)
        if m:
            return m.group(1)
    name = str(cg.acq_name or "")
    return name if re.fullmatch(r"[A-Za-z_]\w*", name) else f"group{gi}"


@dataclass
class Catalog:
    """Every channel of the files: ``Message.Signal`` → [(file index, group, channel)]."""

    paths: list[Path]
    where: dict[str, list[tuple[int, int, int]]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    bits: dict[str, int] = field(default_factory=dict)
    bare: dict[str, list[str]] = field(default_factory=dict)  # channel name → full names

    def messages(self) -> list[SimpleNamespace]:
        """The channels as DBC-like messages (name, signals with name/unit/length) for
        ``can_infer``."""
        by: dict[str, list[SimpleNamespace]] = {}
        for full in self.where:
            msg, sig = full.split(".", 1)
            by.setdefault(msg, []).append(
                SimpleNamespace(name=sig, unit=self.units[full], length=self.bits[full])
            )
        return [
            SimpleNamespace(name=m, signals=s, frame_id=i) for i, (m, s) in enumerate(by.items())
        ]

    def resolve(self, name: str, where: str) -> str:
        if name in self.where:
            return name
        full = self.bare.get(name) or self.bare.get(name.rsplit(".", 1)[-1], [])
        if len(full) == 1:
            return full[0]
        known = ", ".join(sorted(self.where)[:20])
        extra = f" (several: {', '.join(full)})" if len(full) > 1 else ""
        raise ConfigError(
            f"{where}: no channel '{name}' in {', '.join(p.name for p in self.paths)}{extra}; "
            f"channels are (Message.Signal): {known}"
            + (" …" if len(self.where) > 20 else "")  # fmt: skip
        )


def catalog(paths: list[Path]) -> Catalog:
    """The channels of the decoded files ``paths`` (a logger's splits are one log)."""
    cat = Catalog(list(paths))
    for fi, p in enumerate(paths):
        mdf = _open(p)
        try:
            for gi, g in enumerate(mdf.groups):
                msg = _message_name(g, gi)
                for ci, c in enumerate(g.channels):
                    if getattr(c, "channel_type", 0) == 2 or c.name in ("time", "t"):
                        continue  # the group's master (time) channel
                    parts = re.split(r"::|\.", c.name)
                    m, s = (parts[-2], parts[-1]) if len(parts) > 1 else (msg, c.name)
                    full = f"{m}.{s}"
                    cat.where.setdefault(full, []).append((fi, gi, ci))
                    cat.units.setdefault(full, str(getattr(c, "unit", "") or ""))
                    cat.bits.setdefault(full, int(getattr(c, "bit_count", 64) or 64))
                    names = cat.bare.setdefault(s, [])
                    if full not in names:
                        names.append(full)
        finally:
            mdf.close()
    if not cat.where:
        raise InputError(f"{', '.join(map(str, paths))}: MDF file without channels")
    return cat


class SignalDecoder:
    """``can_read._Decoder``'s interface over a decoded file's channels: ``signal(name)`` →
    (t_ns, value in the channel's unit), with ``units``, ``quantization`` and ``notes``."""

    def __init__(self, cat: Catalog, where: str = "[can]"):
        self.cat, self.where = cat, where
        self.units: dict[str, str] = {}
        self.quantization: dict[str, float] = {}
        self.notes: dict[str, str] = {}
        self._mdf: dict[int, object] = {}

    def _file(self, fi: int):
        if fi not in self._mdf:
            self._mdf[fi] = _open(self.cat.paths[fi])
        return self._mdf[fi]

    def close(self) -> None:
        for m in self._mdf.values():
            m.close()
        self._mdf.clear()

    def signal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        if name == "obd.speed":
            raise ConfigError(
                f"{self.where}: obd.speed is decoded from raw frames; this MDF holds decoded "
                "channels: name the speed channel instead"
            )
        full = self.cat.resolve(name, self.where)
        ts, vs = [], []
        for fi, gi, ci in self.cat.where[full]:
            mdf = self._file(fi)
            try:
                s = mdf.get(group=gi, index=ci, raw=False)
                if s.samples.dtype.kind not in "biuf":  # a value-to-text table: its codes
                    s = mdf.get(group=gi, index=ci, raw=True)
                start = mdf.header.start_time.timestamp()
                v = np.asarray(s.samples, float)
            except (ValueError, TypeError) as exc:
                raise InputError(
                    f"{self.cat.paths[fi]}: channel {full} unreadable ({exc})"
                ) from exc
            # (the start in ns first: an epoch in float seconds keeps only ~0.1 µs)
            start_ns = round(start * 1e9)
            ts.append(start_ns + np.round(np.asarray(s.timestamps, float) * 1e9).astype(np.int64))
            vs.append(v.reshape(len(v), -1)[:, 0] if v.ndim > 1 else v)
        t, v = np.concatenate(ts), np.concatenate(vs)
        o = np.argsort(t, kind="stable")
        t, v = t[o], v[o]
        u = np.unique(v[np.isfinite(v)][:200_000])
        d = np.diff(u)
        self.quantization[name] = float(d[d > 0].min()) if (d > 0).any() else 0.0
        self.units[name] = self.cat.units[full]
        return t, v
