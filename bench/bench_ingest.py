"""Benchmark: ingest of a 1-hour simulated drive (100 Hz IMU, 50 Hz mag, 10 Hz wheel, 1 Hz GNSS).

Run: ``python bench/bench_ingest.py [--minutes 60]``. Goal: under 60 s on a 2-core machine.
Prints wall time of simulate → write (setup), then ``navtool ingest`` proper (read + write).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from navtool.io import read_recording, write_recording
from navtool.sim import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "drive.mcap"
        t = time.perf_counter()
        rec = simulate("drive", seed=1, duration_s=a.minutes * 60, n_outages=10)
        write_recording(rec, src)
        print(
            f"setup (simulate + write): {time.perf_counter() - t:.1f} s, "
            f"{src.stat().st_size / 1e6:.1f} MB, {len(rec.imu)} IMU samples"
        )
        t = time.perf_counter()
        back = read_recording(src)
        t_read = time.perf_counter() - t
        write_recording(back, Path(d) / "out.mcap")
        total = time.perf_counter() - t
        print(
            f"ingest {a.minutes:.0f} min drive: read {t_read:.1f} s, total {total:.1f} s "
            f"({len(back.imu) / total:.0f} IMU samples/s) — goal < 60 s"
        )


if __name__ == "__main__":
    main()
