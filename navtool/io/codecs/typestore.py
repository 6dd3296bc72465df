"""The rosbags typestore navtool reads and writes with: ROS 2 Humble's standard types plus
message definitions that bags often lack (ackermann_msgs, gps_msgs), plus user ``.msg`` dirs."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from navtool.errors import ConfigError

_BUILTIN_MSG_DIR = Path(__file__).parent.parent / "msg"


def _msg_files(root: Path) -> dict[str, str]:
    """Map ``pkg/msg/Name`` → definition text for every ``.msg`` below ``root``.

    Layouts: ``root/pkg/msg/Name.msg`` (ROS), ``root/pkg__msg__Name.msg`` (navtool's own), or
    flat ``root/Name.msg`` whose package is the folder name (``pkg:DIR`` on the CLI overrides).
    """
    out: dict[str, str] = {}
    for f in sorted(root.rglob("*.msg")):
        rel = f.relative_to(root).with_suffix("")
        parts = rel.parts
        if "__" in f.stem:
            name = f.stem.replace("__", "/")
        elif len(parts) >= 3 and parts[-2] == "msg":
            name = f"{parts[-3]}/msg/{parts[-1]}"
        else:
            name = f"{root.name}/msg/{f.stem}"
        out[name] = f.read_text()
    return out


def register_msg_dir(ts: Typestore, spec: str | Path) -> list[str]:
    """Register the ``.msg`` files of a directory (``DIR`` or ``pkg:DIR``); returns the names."""
    spec = str(spec)
    pkg = None
    if ":" in spec and not Path(spec).exists():
        pkg, spec = spec.split(":", 1)
    root = Path(spec)
    if not root.is_dir():
        raise ConfigError(f"--msg-dir {root}: not a directory of .msg files")
    defs = _msg_files(root)
    if pkg:
        defs = {f"{pkg}/msg/{k.rsplit('/', 1)[-1]}": v for k, v in defs.items()}
    if not defs:
        raise ConfigError(f"--msg-dir {root}: holds no .msg files")
    types = {}
    try:
        for name, text in defs.items():
            types.update(get_types_from_msg(text, name))
        ts.register(types)
    except Exception as exc:  # rosbags raises several parser error types
        raise ConfigError(f"--msg-dir {root}: cannot parse message definitions: {exc}") from exc
    return sorted(defs)


@lru_cache(maxsize=1)
def _base() -> Typestore:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    register_msg_dir(ts, _BUILTIN_MSG_DIR)
    return ts


def typestore(msg_dirs: tuple[str, ...] = ()) -> Typestore:
    """The typestore with navtool's extra types; a fresh one when ``msg_dirs`` adds more."""
    if not msg_dirs:
        return _base()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    register_msg_dir(ts, _BUILTIN_MSG_DIR)
    for d in msg_dirs:
        register_msg_dir(ts, d)
    return ts
