"""Benchmark: fuse + smooth a simulated drive (100 Hz IMU, 10 Hz wheel, 1 Hz GNSS), reading
the log included. Run: ``python bench/bench_fuse.py [--minutes 60]``.

Goal (issue 4): ≤ 5 s wall and ≤ 1 GB for 1 h on a 2-core machine, cost linear in length.
The log is simulated and written first; reading and fusing then run in a fresh Python process
(``--child``), so its peak memory (ru_maxrss) is the fusion's, not the simulator's. Prints wall
time per stage, IMU samples per second and peak memory.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(src: Path) -> None:
    from navtool.io import Mapping, read_recording
    from navtool.nav import fuse

    t0 = time.perf_counter()
    m = Mapping()
    m.skip = ("reference",)  # as `navtool fuse` does: the filter never reads the truth
    rec = read_recording(src, m)
    t1 = time.perf_counter()
    res = fuse(rec)
    t2 = time.perf_counter()
    fuse(rec)  # warm: without loading the compiled kernels from numba's cache
    t3 = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    n = len(rec.imu)
    print(f"{n} IMU samples, {len(res.solutions['fused'])} epochs")
    print(
        f"read {t1 - t0:.2f} s, fuse+smooth {t2 - t1:.2f} s, total {t2 - t0:.2f} s "
        f"({n / (t2 - t0):.0f} IMU samples/s); peak RSS {peak:.0f} MB — goal 5 s, 1 GB; "
        f"warm fuse+smooth {t3 - t2:.2f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child)
        return
    from navtool.io import write_recording
    from navtool.sim import simulate

    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "drive.mcap"
        write_recording(simulate("drive", seed=1, duration_s=a.minutes * 60, n_outages=10), src)
        print(f"{a.minutes:.0f} min drive:", flush=True)
        subprocess.run([sys.executable, __file__, "--child", str(src)], check=True)


if __name__ == "__main__":
    main()
