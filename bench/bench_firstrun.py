"""Benchmark: the first run on a fresh install (issue 11): `navtool fuse` as a whole process with
an empty kernel cache — the shipped kernels (`navtool/_kernels.tar.xz`, see `navtool.jit`),
and without them (numba compiles everything) — and warm, on the sample drive and a 1 h drive.

Run: ``python bench/bench_firstrun.py [--minutes 60]``. Goal: sample ≤ 10 s, 1 h ≤ 15 s cold.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd: list[str], env: dict) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    a = ap.parse_args()
    nav = [sys.executable, "-m", "navtool"]
    with tempfile.TemporaryDirectory() as d:
        long = Path(d) / "long.mcap"
        subprocess.run(
            [*nav, "simulate", "drive", "--duration", str(a.minutes * 60), "-o", str(long)],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        for name, log in (
            ("sample (10 min)", "sample_logs/drive.mcap"),
            (f"{a.minutes:.0f} min", str(long)),
        ):
            row = []
            for label, extra in (
                ("cold, shipped kernels", {}),
                ("cold, compiling", {"NAVTOOL_NO_SHIPPED_KERNELS": "1"}),
            ):
                cache = tempfile.mkdtemp(dir=d)
                env = dict(os.environ, NAVTOOL_CACHE_DIR=cache, **extra)
                cold = timed([*nav, "fuse", log, "-o", f"{d}/out.mcap"], env)
                warm = timed([*nav, "fuse", log, "-o", f"{d}/out.mcap"], env)
                row.append(f"{label} {cold:.1f} s, then warm {warm:.1f} s")
            print(f"{name}: " + "; ".join(row), flush=True)


if __name__ == "__main__":
    main()
