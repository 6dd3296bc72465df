"""Benchmark (issue 11): long logs. Simulated drives of 15 min, 1 h and 8 h (navtool MCAP, 100 Hz
IMU, 50 Hz magnetometer, 10 Hz wheel, 1 Hz GNSS, ten outages), and ``navtool fuse LOG -o OUT``
timed as a whole process with its peak RSS; prints seconds per hour of log (linear in length?).

    python bench/bench_long.py [--hours 0.25,1,8] [--keep DIR]

Goal: 8 h within 2.5 GB peak RSS, wall linear in length. Simulating the 8 h drive takes ~4 min;
``--keep DIR`` keeps the simulated logs there for the next run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_formats import installed_bytecode, timed  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", default="0.25,1,8")
    ap.add_argument("--keep", type=Path)
    a = ap.parse_args()
    installed_bytecode()
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        for h in (float(x) for x in a.hours.split(",")):
            log = d / f"drive_{h:g}h.mcap"
            if not log.exists():
                cmd = [sys.executable, "-m", "navtool", "simulate", "drive", "--seed", "1"]
                cmd += ["--duration", str(h * 3600), "--outages", "10", "-o", str(log)]
                subprocess.run(cmd, check=True, capture_output=True)
            wall, rss, code = timed(["fuse", str(log), "-o", str(Path(tmp) / "out.mcap")])
            print(
                f"{h:g} h: fuse {wall:.1f} s ({wall / h:.1f} s per hour of log), "
                f"peak RSS {rss:.0f} MB, exit {code}",
                flush=True,
            )


if __name__ == "__main__":
    main()
