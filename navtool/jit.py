"""numba for navtool's kernels, with the compiled kernels shipped in the package.

Why: the filter, smoother, preintegration and MCAP kernels take ~50 s to compile, and a CI job
or a Ray worker on a fresh install would pay that on every first run. numba's own on-disk cache
(``cache=True``) is keyed by the source file's content hash, the numba version, the Python
version and the CPU target, not by where the files lie; so ``navtool/_kernels.tar.xz`` holds the
cache numba writes when it compiles the kernels for a *baseline* x86-64 target (generic CPU,
SSE2; measured on the 1 h drive: no slower than the host's AVX-512 build, and bit-identical
results, since numba does not contract or reorder floating point without fastmath). On first
use it is unpacked into navtool's cache directory and numba loads from there; on another numba
or Python version, another architecture, or after a kernel is edited, numba compiles as usual
and caches the result in the same directory.

The cache directory is ``$NAVTOOL_CACHE_DIR``, else ``$NUMBA_CACHE_DIR/navtool``, else
``~/.cache/navtool`` (``$XDG_CACHE_HOME``), with a subdirectory per numba and Python version
and kernel sources (two navtool versions on one machine keep apart):
point a CI cache there. ``NAVTOOL_NATIVE_JIT=1`` compiles for the host CPU instead (no shipped
kernels); ``NAVTOOL_NO_JIT=1`` runs the kernels as plain Python (debugging).

Rebuild the archive after changing a kernel: ``python -m navtool.jit build`` (a test checks
that the archive matches the sources).
"""

from __future__ import annotations

import hashlib
import io
import os
import sys
import tarfile
import tempfile
from pathlib import Path

from navtool._target import BASELINE_CPU, BASELINE_FEATURES, use_baseline

PACKAGE = Path(__file__).resolve().parent
ARCHIVE = PACKAGE / "_kernels.tar.xz"
# (numba's target was set to the baseline by navtool/__init__, before numba is imported)

try:  # pragma: no cover - exercised by whichever environment runs
    if os.environ.get("NAVTOOL_NO_JIT"):
        raise ImportError
    import numba
    from numba.core import caching
except ImportError:  # pragma: no cover
    numba = None

    def njit(*a, **k):
        """Without numba: the function itself."""
        if a and callable(a[0]):
            return a[0]
        return lambda f: f

else:
    njit = numba.njit


def _slice_copy(dst, doff, src, soff, n):
    dst[doff : doff + n] = src[soff : soff + n]


def copy_bytes(dst, doff, src, soff, n):
    """``dst[doff:doff+n] = src[soff:soff+n]`` (1-D uint8 arrays; ranges checked: a damaged
    file's offsets raise ValueError, never read outside the arrays). Compiled, a memcpy."""
    if n < 0 or doff < 0 or soff < 0 or doff + n > dst.size or soff + n > src.size:
        raise ValueError("byte range outside the array")
    _raw_copy(dst, doff, src, soff, n)


_raw_copy = _slice_copy

if numba is not None:
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def _memcpy(typingctx, dst, doff, src, soff, n):
        """``dst[doff:doff+n] = src[soff:soff+n]`` for 1-D uint8 arrays with unit stride, as
        LLVM's memcpy: numba's slice assignment allocates a temporary (the two may overlap)
        and loops, ~0.3 µs per 300-byte row, 6x slower than this."""
        if not (isinstance(dst, types.Array) and isinstance(src, types.Array)):
            return None
        sig = types.void(dst, types.intp, src, types.intp, types.intp)

        def codegen(context, builder, signature, args):
            d = context.make_array(signature.args[0])(context, builder, args[0])
            s = context.make_array(signature.args[2])(context, builder, args[2])
            dp = builder.gep(d.data, [args[1]])
            sp = builder.gep(s.data, [args[3]])
            cgutils.raw_memcpy(builder, dp, sp, args[4], 1)
            return context.get_dummy_value()

        return sig, codegen

    _slice_copy_jit = numba.njit(inline="always")(_slice_copy)

    @numba.njit(inline="always")
    def _raw_copy(dst, doff, src, soff, n):
        if dst.strides[0] == 1 and src.strides[0] == 1:
            _memcpy(dst, doff, src, soff, n)
        else:
            _slice_copy_jit(dst, doff, src, soff, n)

    # (the kernels calling it are cached by their own source's hash: after editing this,
    # rebuild the shipped kernels and clear the cache directory)
    copy_bytes = numba.njit(inline="always")(copy_bytes)


def cache_dir() -> Path:
    """Where navtool's compiled kernels are cached (see the module docstring)."""
    if os.environ.get("NAVTOOL_CACHE_DIR"):
        base = Path(os.environ["NAVTOOL_CACHE_DIR"])
    elif os.environ.get("NUMBA_CACHE_DIR"):
        base = Path(os.environ["NUMBA_CACHE_DIR"]) / "navtool"
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(xdg) / "navtool"
    ver = numba.__version__ if numba is not None else "none"
    return base / f"numba-{ver}-py{sys.version_info[0]}{sys.version_info[1]}-{_sources_hash()}"


_SOURCES_HASH: str | None = None


def _sources_hash() -> str:
    """A short hash of the kernel sources (and of this module: its ``copy_bytes`` is inlined
    into them): two navtool versions on one machine (two venvs, a CI runner's branches) kept
    one cache between them, and numba, finding the other's source hash in the shared index,
    recompiled (~45 s) on every alternate run."""
    global _SOURCES_HASH
    if _SOURCES_HASH is None:
        h = hashlib.sha256()
        for m in (*KERNEL_MODULES, "navtool/jit.py"):
            f = PACKAGE.parent / m
            h.update(f.read_bytes() if f.exists() else b"")
        _SOURCES_HASH = h.hexdigest()[:10]
    return _SOURCES_HASH


def _subdir(py_file: str) -> str | None:
    """The cache subdirectory of a navtool source file ('nav', 'io_readers'), or None."""
    try:
        rel = Path(py_file).resolve().relative_to(PACKAGE)
    except ValueError:
        return None
    return "_".join(rel.parent.parts) or "navtool"


_seeded = False


def _seed(root: Path) -> None:
    """Unpack the shipped kernels into ``root`` once (each file written atomically, so two
    processes starting together do not see half a file); a marker names the archive's hash."""
    global _seeded
    _seeded = True
    if not ARCHIVE.exists() or not use_baseline() or os.environ.get("NAVTOOL_NO_SHIPPED_KERNELS"):
        return
    if os.environ.get("NUMBA_CPU_NAME") != BASELINE_CPU:
        return  # another target asked for: the shipped kernels would not match
    data = ARCHIVE.read_bytes()
    marker = root / f".seeded-{hashlib.sha256(data).hexdigest()[:16]}"
    if marker.exists():
        return
    root.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:xz") as tar:
        for m in tar.getmembers():
            if not m.isfile() or m.name.startswith("/") or ".." in Path(m.name).parts:
                continue
            dst = root / m.name
            dst.parent.mkdir(parents=True, exist_ok=True)
            src = tar.extractfile(m)
            fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=".tmp-")
            with os.fdopen(fd, "wb") as f:
                f.write(src.read())
            os.replace(tmp, dst)
    marker.touch()


if numba is not None:

    class _NavtoolLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """numba cache locator for navtool's own modules: navtool's cache directory, seeded
        with the shipped kernels."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(cache_dir() / _subdir(py_file))

        def get_cache_path(self):
            return self._cache_path

        def ensure_cache_path(self):
            if not _seeded:
                try:
                    _seed(cache_dir())
                except OSError:
                    pass  # unwritable or full: numba compiles, as without the archive
            super().ensure_cache_path()

        @classmethod
        def from_function(cls, py_func, py_file):
            if _subdir(py_file) is None:
                return None
            return super().from_function(py_func, py_file)

    _impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    if _NavtoolLocator not in _impl._locator_classes:
        _impl._locator_classes.insert(0, _NavtoolLocator)


# the modules whose kernels are shipped, and the runs that compile every signature they use
KERNEL_MODULES = (
    "navtool/nav/kernels.py",
    "navtool/nav/sync_kernels.py",
    "navtool/io/readers/mcap_scan.py",
    "navtool/io/readers/bag1_scan.py",
    "navtool/io/readers/db3_scan.py",
)


def stale_entries(archive: Path = ARCHIVE) -> list[str]:
    """Index files in the archive whose source hash is not the current source's (empty: the
    shipped kernels are current). Reads numba's index format: version, then (stamp, ...)."""
    import pickle

    out = []
    with tarfile.open(archive, "r:xz") as tar:
        names = [m.name for m in tar.getmembers() if m.name.endswith(".nbi")]
        found = set()
        for name in names:
            f = tar.extractfile(name)
            pickle.load(f)  # numba version
            stamp, _ = pickle.loads(f.read())
            sub, base = name.split("/", 1)
            mod = base.split(".", 1)[0]
            src = PACKAGE / Path(*([] if sub == "navtool" else sub.split("_"))) / f"{mod}.py"
            found.add(str(src.relative_to(PACKAGE.parent)))
            if not src.exists() or hashlib.sha256(src.read_bytes()).digest() != stamp:
                out.append(name)
    out += [f"{m} (no kernels shipped)" for m in KERNEL_MODULES if m not in found]
    return out


def build(out: Path = ARCHIVE) -> None:
    """Compile every kernel for the baseline target into an empty cache (a fresh process
    running the sample logs through fuse, ingest, report and the fast MCAP reader) and pack
    that cache into ``out``."""
    import subprocess

    root = PACKAGE.parent
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NAVTOOL_CACHE_DIR=d, NUMBA_CPU_NAME=BASELINE_CPU)
        env["NUMBA_CPU_FEATURES"] = BASELINE_FEATURES
        env.pop("NAVTOOL_NATIVE_JIT", None)
        env.pop("NAVTOOL_NO_JIT", None)
        # the archive must not seed the cache it is rebuilt from
        env["NAVTOOL_NO_SHIPPED_KERNELS"] = "1"
        nav = [sys.executable, "-m", "navtool"]
        runs = [
            [*nav, "fuse", "sample_logs/drive.mcap", "-o", f"{d}/fused.mcap"],
            [*nav, "report", f"{d}/fused.mcap", "-o", f"{d}/report"],
            [*nav, "ingest", "sample_logs/drive.mcap", "-o", f"{d}/canon.mcap"],
            [*nav, "ingest", "sample_logs/drive.mcap", "-o", f"{d}/drive.bag"],
            [*nav, "ingest", f"{d}/drive.bag", "-o", f"{d}/canon1.mcap"],
            [*nav, "fuse", "sample_logs/drive.mcap", "--no-smooth", "-o", f"{d}/f2.mcap"],
            [*nav, "calibrate", "accel", "sample_logs/tumble.mcap", "-o", f"{d}/calib.json"],
            [*nav, "fuse", "sample_logs/drive.mcap", "--calib", f"{d}/calib.json"]
            + ["-o", f"{d}/f3.mcap"],
            # the MCAP record scan of chunks without message indexes (none in the sample logs),
            # and the db3 page reader
            [
                sys.executable,
                "-c",
                "from navtool.io.readers import mcap_scan as m; m.scan(bytes(64))",
            ],
            [sys.executable, "-c", "from navtool.io.readers import db3_scan; db3_scan.warm_up()"],
            # the ROS 1 record scan, for chunks without a usable index (a closed bag has one)
            [sys.executable, "-c", "from navtool.io.readers import bag1_scan; bag1_scan.warm_up()"],
        ]
        for cmd in runs:
            subprocess.run(cmd, cwd=root, env=env, check=True, capture_output=True)
        sub = Path(cache_dir().name)
        tree = Path(d) / sub
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:xz", preset=9) as tar:
            for p in sorted(tree.rglob("*")):
                if p.is_file() and p.suffix in (".nbi", ".nbc"):
                    info = tar.gettarinfo(str(p), arcname=str(p.relative_to(tree)))
                    info.mtime, info.uid, info.gid, info.uname, info.gname = 0, 0, 0, "", ""
                    with open(p, "rb") as f:
                        tar.addfile(info, f)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
        os.replace(tmp, out)


if __name__ == "__main__":  # python -m navtool.jit build | check
    cmd = sys.argv[1] if len(sys.argv) > 1 else "check"
    if cmd == "build":
        build()
        print(f"wrote {ARCHIVE} ({ARCHIVE.stat().st_size / 1e6:.1f} MB)")
    else:
        bad = stale_entries()
        print("\n".join(bad) if bad else "shipped kernels are current")
        sys.exit(1 if bad else 0)
