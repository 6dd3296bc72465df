"""What a file is, from its first bytes (not its name): which reader gets it, and for a file no
reader takes, a one-line description for the error.

Signatures: ROS 1 ``#ROSBAG V2.0``; MCAP ``\\x89MCAP0\\r\\n``; SQLite (rosbag2 db3)
``SQLite format 3``; PX4 ULog ``ULog\\x01\\x12\\x35``; ArduPilot DataFlash: records start
``\\xa3\\x95`` and the first is a FMT (0x80); a MAVLink tlog: an 8-byte UNIX µs time before
each packet's 0xFE/0xFD; ASAM MDF ``MDF     ``; Vector BLF ``LOGG``;
NMEA 0183 sentences ``$GPGGA,…``; candump ``(1627…) can0 123#…``; Vector ASC ``date …`` /
``base hex``; PEAK TRC ``;$FILEVERSION``.
"""

from __future__ import annotations

import re
from pathlib import Path

SUPPORTED = (
    "ROS 1 bag, ROS 2 bag (directory, .db3, .mcap), MCAP, CSV, raw CAN with a DBC (MDF4, "
    "candump .log, Vector .asc/.blf, PEAK .trc), PX4 ULog (.ulg), ArduPilot DataFlash (.bin), "
    "MAVLink telemetry logs (.tlog), "
    "NMEA 0183 (.nmea), RTKLIB solutions (.pos), u-blox UBX (.ubx), Septentrio SBF (.sbf), "
    "comma2k19 segments (directory), KITTI raw drives (oxts/ directory), Sensor Logger phone "
    "exports (directory or .zip), SensorLog iOS CSVs, GPX tracks (.gpx), GnssLogger phone logs "
    "(gnss_log_*.txt), NovAtel ASCII logs (#BESTPOSA)"
)
_NMEA = re.compile(rb"\$(GP|GN|GL|GA|GB|BD|GQ)[A-Z]{3},")
# any NMEA 0183 sentence: a talker's ($IIALF, $AIVDM) or proprietary ($PTNL, $PSSN), with
# its checksum
_NMEA_ANY = re.compile(rb"[$!][A-Z][A-Z0-9]{2,9},[^\r\n]*\*[0-9A-Fa-f]{2}")
_CANDUMP = re.compile(rb"^\(\d+\.\d+\)\s+\w+\s+[0-9A-Fa-f]+#", re.M)


# what a log file is named (a directory of them, as a folder of CSV exports or a logger's split
# files, reads as one log; ``navtool batch`` takes each as a log of its own)
LOG_SUFFIXES = (
    ".mcap", ".bag", ".db3", ".csv", ".ulg", ".bin", ".mf4", ".nmea", ".ubx", ".sbf", ".pos",
    ".gpx", ".tlog",
)  # fmt: skip


def log_files(path: Path) -> list[Path] | None:
    """The log files of a plain directory (sorted; [] when it holds none): one that is neither
    a rosbag2 bag (its ``metadata.yaml``) nor a comma2k19 segment or route. None for a file or
    such a directory."""
    from navtool.io.readers.comma_read import route_segments, segment_dir
    from navtool.io.readers.kitti_read import oxts_dir
    from navtool.io.readers.sensorlogger_read import is_export

    if not path.is_dir() or (path / "metadata.yaml").exists():
        return None
    if segment_dir(path) is not None or route_segments(path) or is_export(path):
        return None
    if oxts_dir(path) is not None:  # a KITTI drive (its oxts/): one log
        return None
    return sorted(f for f in path.iterdir() if f.is_file() and is_log_file(f))


# names many other files share: a log only when its content says so (a GnssLogger or NMEA
# text log, a candump/Vector/PEAK CAN log; not a README.txt)
_MAYBE_LOG = (".txt", ".log", ".asc", ".blf", ".trc", ".gps")


def is_log_file(f: Path) -> bool:
    """A file a directory of logs holds as a log: by its suffix, or for ``_MAYBE_LOG``
    names by its content."""
    suf = f.suffix.lower()
    if suf in LOG_SUFFIXES:
        return True
    if suf not in _MAYBE_LOG:
        return False
    try:
        return sniff(f) in ("gnsslogger", "nmea", "can", "ubx", "sbf", "novatel")
    except OSError:
        return False


def sniff(path: Path) -> str:
    """One of: bag (rosbags handles it), csv, can, ulog, dataflash, tlog, nmea, rtklib, ubx, sbf
    (Septentrio), comma2k19 (a segment directory), kitti (a KITTI raw drive's oxts/),
    sensorlogger (a phone app's export directory or zip), sensorlog (the iOS app SensorLog's
    CSV), gpx, gnsslogger (Google's
    GnssLogger app's text log), novatel (NovAtel ASCII logs), or ``unknown: <what it looks
    like>``."""
    from navtool.io.readers.sensorlogger_read import is_export

    if path.is_dir():
        from navtool.io.readers.comma_read import segment_dir

        if segment_dir(path) is not None:
            return "comma2k19"
        from navtool.io.readers.kitti_read import oxts_dir

        if oxts_dir(path) is not None:
            return "kitti"
        return "sensorlogger" if is_export(path) else "bag"
    with open(path, "rb") as f:
        head = f.read(4096)
    if head.startswith(b"PK\x03\x04") and is_export(path):
        return "sensorlogger"
    if head.startswith((b"#ROSBAG", b"\x89MCAP", b"SQLite format 3")):
        return "bag"
    if head.startswith(b"ULog"):
        return "ulog"
    if head.startswith(b"\xa3\x95\x80"):
        return "dataflash"
    if head.startswith((b"MDF     ", b"UnFinMF", b"LOGG")):
        return "can"
    from navtool.io.readers.tlog_read import looks_like_tlog

    if looks_like_tlog(head):
        return "tlog"
    from navtool.io.readers.sensorlog_read import looks_like_sensorlog

    if looks_like_sensorlog(head.lstrip(b"\xef\xbb\xbf")):  # (a CSV of its own layout)
        return "sensorlog"
    from navtool.io.readers.gnsslogger_read import looks_like_gnsslogger

    if looks_like_gnsslogger(head):  # before NMEA: its NMEA rows are records of its own
        return "gnsslogger"
    from navtool.io.readers.novatel_read import looks_like_novatel

    if looks_like_novatel(head):
        return "novatel"
    from navtool.io.readers.sbf_read import looks_like_sbf
    from navtool.io.readers.ubx_read import looks_like_ubx

    # before NMEA: a u-blox receiver's default output is NMEA text with the UBX frames
    # between the sentences (a log opening with $GNTXT lines and carrying NAV-PVT); a
    # Septentrio's SBF blocks may come with NMEA beside them too
    if looks_like_sbf(head):
        return "sbf"
    if looks_like_ubx(head):
        return "ubx"
    if _NMEA.search(head) and head.lstrip()[:1] in (b"$", b"!") or _nmea_lines(head):
        return "nmea"
    if _CANDUMP.search(head) or head.startswith((b"date ", b";$FILEVERSION", b"base hex")):
        return "can"
    from navtool.io.readers.gpx_read import looks_like_gpx

    if looks_like_gpx(head):
        return "gpx"
    if head.startswith(b"%"):
        from navtool.io.readers.rtklib_pos import looks_like_pos

        if looks_like_pos(head):
            return "rtklib"
    suffix = path.suffix.lower()
    foreign = _foreign(head)
    if foreign is not None:  # whatever its name says (a PNG renamed .bag)
        return "unknown: " + foreign
    if suffix in (".csv", ".tsv", ".txt") and (_is_text(head) or _utf16_text(head)):
        return "csv"
    if suffix in (".mf4", ".mdf", ".asc", ".blf", ".trc", ".log"):
        return "can"  # the CAN reader names what is wrong with it
    if suffix in (".bag", ".mcap", ".db3"):
        return "bag"  # truncated or damaged: the bag reader says so
    return "unknown: " + _describe(head, suffix)


def _nmea_lines(head: bytes) -> bool:
    """Text whose lines are mostly NMEA sentences (perhaps after a timestamp column)."""
    lines = [ln for ln in head.splitlines()[:20] if ln.strip()]
    return bool(lines) and sum(bool(_NMEA_ANY.search(ln)) for ln in lines) >= 0.6 * len(lines)


def _utf16_text(head: bytes) -> bool:
    """UTF-16 text with its byte-order mark (Excel's "Unicode text", Windows loggers)."""
    if not head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return False
    text = head[: len(head) // 2 * 2].decode("utf-16", "replace")
    return sum(c.isprintable() or c in "\r\n\t" for c in text) >= 0.95 * len(text)


def text_encoding(path: Path) -> str:
    """The encoding to read a text log in: UTF-16 by its byte-order mark, else UTF-8 (a
    UTF-8 byte-order mark skipped)."""
    with open(path, "rb") as f:
        bom = f.read(2)
    return "utf-16" if bom in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"


def _is_text(head: bytes) -> bool:
    """No NUL bytes and nearly all printable (a cut multi-byte character at the end is fine)."""
    if not head or b"\x00" in head:
        return not head
    text = head.decode("utf-8", "replace")
    ok = sum(c.isprintable() or c in "\r\n\t" for c in text)
    return ok >= 0.95 * len(text)


# files that are certainly no log, by their magic numbers (file(1)'s magic database)
_FOREIGN = (
    (b"PK\x03\x04", "a zip archive (unpack it first)"),
    (b"\x1f\x8b", "a gzip file (gunzip it first)"),
    (b"BZh", "a bzip2 file (bunzip2 it first)"),
    (b"\xfd7zXZ", "an xz file (unxz it first)"),
    (b"(\xb5/\xfd", "a zstd file (unzstd it first)"),
    (b"7z\xbc\xaf\x27\x1c", "a 7-zip archive (unpack it first)"),
    (b"Rar!", "a RAR archive (unpack it first)"),
    (b"%PDF", "a PDF document"),
    (b"\x89HDF", "an HDF5 file"),
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"),
    (b"\x7fELF", "an executable (ELF)"),
    (b"MZ", "a Windows executable"),
    (b"\xd0\xcf\x11\xe0", "a Microsoft Office document"),
    (b"<!DOCTYPE html", "an HTML page"),
    (b"<html", "an HTML page"),
)


def foreign(path: Path) -> str | None:
    """What a file certainly not a log is (an image, an archive, …), or None."""
    if path.is_dir():
        return None
    with open(path, "rb") as f:
        return _foreign(f.read(64))


def _foreign(head: bytes) -> str | None:
    for sig, what in _FOREIGN:
        if head.startswith(sig):
            return what
    if head[:4] == b"RIFF" and head[8:12] in (b"WAVE", b"AVI ", b"WEBP"):
        return "a RIFF media file"
    return None


def _describe(head: bytes, suffix: str) -> str:
    if not head:
        return "an empty file"
    foreign = _foreign(head)
    if foreign is not None:
        return foreign
    if _is_text(head):
        first = head.decode("utf-8", "replace").strip().splitlines()[:1]
        if head.lstrip()[:1] in (b"{", b"["):
            return "JSON text"
        if first and "," in first[0]:
            return f"CSV-like text (name it .csv to read it as CSV; first line: {first[0][:60]!r})"
        return f"text (first line: {first[0][:60]!r})" if first else "empty text"
    return f"binary data of an unknown format (first bytes {head[:8].hex(' ')})"
