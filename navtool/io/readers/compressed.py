"""rosbag2 bags recorded compressed (``ros2 bag record --compression-mode file|message
--compression-format zstd``), for the bulk path of ``containers``.

- file mode: each storage file is one zstd stream (``x.db3.zstd``, ``x.mcap.zstd``); it is
  decompressed once into a temporary directory (removed at exit; the input is not touched)
  and read and copied like any other file.
- message mode: every message's serialized bytes are a zstd frame inside an ordinary
  db3 / MCAP file; the payloads are decompressed after the bulk read, and for the fused
  output's copy of the input (the stored bytes are not CDR).

The compression is what ``metadata.yaml`` says (rosbag2's ``compression_mode`` and
``compression_format``); rosbag2 itself writes zstd only.
"""

from __future__ import annotations

import tempfile
from functools import lru_cache
from pathlib import Path

from navtool.errors import InputError

_unpacked: dict[tuple, Path] = {}  # (file, size, mtime) → its decompressed copy
_tmp: tempfile.TemporaryDirectory | None = None


def bag_info(bag_dir: Path) -> dict | None:
    """A rosbag2 directory's ``metadata.yaml`` (its ``rosbag2_bagfile_information``), or None
    when it has none or it cannot be parsed. Parsed once while the file is unchanged (a run
    asks several times), with libyaml when PyYAML has it (~10× faster than pure Python)."""
    meta = Path(bag_dir) / "metadata.yaml"
    try:
        st = meta.stat()
    except OSError:
        return None
    return _info(meta.resolve(), st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=64)
def _info(meta: Path, _mtime_ns: int, _size: int) -> dict | None:
    try:
        import yaml

        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        info = yaml.load(meta.read_text(), Loader=loader)["rosbag2_bagfile_information"]  # noqa: S506 - a safe loader
    except Exception:  # noqa: BLE001 - an odd metadata file: as if there were none
        return None
    return info if isinstance(info, dict) else None


def mode(bag_dir: Path) -> str:
    """ "file", "message" or "" (not compressed) for a rosbag2 directory."""
    info = bag_info(bag_dir)
    if info is None:
        return ""
    fmt = str(info.get("compression_format") or "").strip().lower()
    m = str(info.get("compression_mode") or "").strip().lower()
    return m if fmt and m in ("file", "message") else ""


def plain_file(f: Path) -> Path:
    """``f`` itself, or for a file-compressed ``x.db3.zstd`` / ``x.mcap.zstd`` its
    decompressed copy in navtool's temporary directory: made once for the reading and the
    copy of one bag; the files of the bag before are removed then (a batch worker going
    through many bags keeps one bag's worth of disk)."""
    global _tmp
    if f.suffix.lower() != ".zstd":
        return f
    st = f.stat()
    key = (f.resolve(), st.st_size, st.st_mtime_ns)
    if key not in _unpacked:
        import zstandard

        for old in [k for k in _unpacked if k[0].parent != key[0].parent]:
            _unpacked.pop(old).unlink(missing_ok=True)
        if _tmp is None:
            _tmp = tempfile.TemporaryDirectory(prefix="navtool-bag-")
        dst = Path(_tmp.name) / f"{len(list(Path(_tmp.name).iterdir()))}-{f.stem}"
        part = dst.with_name(dst.name + ".part")
        try:
            with open(f, "rb") as src, open(part, "wb") as out:
                zstandard.ZstdDecompressor().copy_stream(src, out)
        except zstandard.ZstdError as exc:
            part.unlink(missing_ok=True)
            raise InputError(
                f"{f}: cannot decompress ({exc}); the file is truncated or corrupt"
            ) from None
        except BaseException:
            part.unlink(missing_ok=True)
            raise
        part.replace(dst)
        _unpacked[key] = dst
    return _unpacked[key]


def inflate(items: list[bytes]) -> list[bytes]:
    """The messages of a message-compressed bag as stored bytes → their serialized bytes."""
    import zstandard

    d = zstandard.ZstdDecompressor()
    # decompressobj: a frame without its content size in the header decompresses too
    return [d.decompressobj().decompress(b) for b in items]


def copy_messages(bag_dir: Path, out, skip_prefix: str) -> None:
    """Every message of a message-compressed rosbag2 bag into ``out`` (a ``McapOut``),
    decompressed, on its own topics and types: a db3 file through the db3 copy (in batches),
    an MCAP file topic by topic through the chunk scan (its schemas kept)."""
    from navtool.io.readers import containers, mcap_fast

    for f in containers.files(bag_dir):
        if f.suffix == ".db3":
            containers._copy_db3(f, out, skip_prefix, inflate=True)
        elif f.suffix == ".mcap":
            from mcap.reader import make_reader

            with open(f, "rb") as fh:
                summ = make_reader(fh).get_summary()
            if summ is None:
                continue
            for ch in summ.channels.values():
                schema = summ.schemas.get(ch.schema_id)
                if ch.topic.startswith(skip_prefix) or schema is None:
                    continue
                got = mcap_fast.read_fast(f, {ch.topic: schema.name}).get(ch.topic)
                if got is None:
                    continue
                t, pl = containers._inflated(*got)
                out.channel(ch.topic, schema.name, bytes(schema.data).decode())
                if pl.rows is not None:
                    out.write_rows(ch.topic, schema.name, t, pl.rows)
                else:
                    for ti, d in zip(t.tolist(), pl.items()):
                        out.write_raw(ch.topic, schema.name, ti, d)
