"""The shipped numba kernels (``navtool.jit``): current with the sources, and loaded, not
compiled, by a fresh install's first run."""

from __future__ import annotations

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from navtool import jit
from navtool._target import use_baseline

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_kernels_match_the_sources():
    # a kernel edited without `python -m navtool.jit build` would compile on every fresh install
    assert jit.stale_entries() == [], "run: python -m navtool.jit build"


@pytest.mark.skipif(not use_baseline(), reason="kernels are shipped for x86-64 only")
def test_first_run_loads_the_shipped_kernels(tmp_path):
    cache = tmp_path / "cache"
    env = dict(os.environ, NAVTOOL_CACHE_DIR=str(cache))
    for k in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_CACHE_DIR", "NAVTOOL_NO_JIT"):
        env.pop(k, None)
    out = tmp_path / "fused.mcap"
    cmd = [sys.executable, "-m", "navtool", "fuse", "sample_logs/drive.mcap", "-o", str(out)]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # numba writes a data file per compiled signature and rewrites the index: the cache
    # holds the shipped files, byte for byte, and nothing else
    with tarfile.open(jit.ARCHIVE, "r:xz") as tar:
        shipped = {m.name: tar.extractfile(m).read() for m in tar.getmembers() if m.isfile()}
    tree = cache / jit.cache_dir().name
    written = {str(p.relative_to(tree)): p.read_bytes() for p in tree.rglob("*.nb?")}
    assert sorted(written) == sorted(shipped), "compiled on the first run"
    assert all(written[k] == shipped[k] for k in shipped), "recompiled on the first run"


def test_compiled_byte_copies_check_their_ranges():
    # the kernels copy payloads with memcpy (navtool.jit.copy_bytes), the MCAP writer with
    # numpy: an offset outside the source (a damaged file) raises, it never reads past it
    import numpy as np

    from navtool.io.readers.db3_scan import _gather
    from navtool.io.writers.mcap_bulk import _records

    buf = np.arange(100, dtype=np.uint8)
    rows = np.zeros((2, 10), np.uint8)
    _gather(buf, np.array([5, 90]), rows)
    assert rows[0].tolist() == list(range(5, 15)) and rows[1].tolist() == list(range(90, 100))
    for bad in ([5, 91], [-1, 0]):
        with pytest.raises(ValueError):
            _gather(buf, np.array(bad), rows)
    one = np.ones(1, np.int64)
    out = np.zeros(31 + 10, np.uint8)
    _records(buf, np.array([90]), np.array([10]), one, one, one, one, out)
    assert out[31:].tolist() == list(range(90, 100))
    with pytest.raises(ValueError):
        _records(buf, np.array([95]), np.array([10]), one, one, one, one, out)


def test_two_versions_keep_separate_caches(tmp_path, monkeypatch):
    """Two navtool versions on one machine (two venvs, a CI runner's branches) shared one
    cache directory: numba found the other version's source hash in the shared index and
    recompiled (~45 s) on every alternate run. The directory names the kernel sources."""
    import shutil

    pkg = tmp_path / "navtool"
    for m in (*jit.KERNEL_MODULES, "navtool/jit.py"):
        dst = tmp_path / m
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / m, dst)
    monkeypatch.setattr(jit, "PACKAGE", pkg)
    monkeypatch.setattr(jit, "_SOURCES_HASH", None)
    same = jit.cache_dir().name
    monkeypatch.setattr(jit, "_SOURCES_HASH", None)
    (tmp_path / "navtool/nav/kernels.py").write_text(
        (ROOT / "navtool/nav/kernels.py").read_text() + "\n# edited\n"
    )
    other = jit.cache_dir().name
    monkeypatch.setattr(jit, "_SOURCES_HASH", None)
    monkeypatch.setattr(jit, "PACKAGE", ROOT / "navtool")
    assert same == jit.cache_dir().name  # the same sources elsewhere: the same cache
    assert other != same
