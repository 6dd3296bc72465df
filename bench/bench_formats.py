"""Benchmark (issue 11): a simulated drive written in the containers users record, and
``navtool fuse LOG -o OUT`` / ``navtool ingest`` / ``navtool report`` timed as whole processes
(what a user waits for), with their peak RSS.

    python bench/bench_formats.py [--minutes 60] [--only mcap-dir,db3]

Containers: navtool's own MCAP; a ``ros2 bag record``-style rosbag2 directory with MCAP
storage and one with sqlite3 (db3) storage, both written by rosbags' rosbag2 writer; a ROS 1
bag (rosbags' rosbag1 writer); plain MCAP files with zstd and with lz4 chunks (the mcap
library's writer). Goals: fuse ≤ 5 s, ingest ≤ 3 s, report ≤ 3 s for 1 h on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def write_rosbag2(src: Path, dst: Path, storage: str) -> Path:
    from navtool.io.writers.convert import to_rosbag2

    return to_rosbag2(src, dst, storage)


def write_ros1(src: Path, dst: Path) -> Path:
    from navtool.io import read_recording
    from navtool.io.writers.bag1 import write_ros1_bag

    return write_ros1_bag(read_recording(src), dst)


def write_plain_mcap(src: Path, dst: Path, compression: str) -> Path:
    from navtool.io.writers.convert import to_plain_mcap

    return to_plain_mcap(src, dst, compression)


# the simulator's truth as a NavSatFix twin: containers other than navtool's carry no origin
REF = ["--reference", "/ground_truth/fix"]


def timed(args: list[str]) -> tuple[float, float, int]:
    """(wall s, peak RSS MB of the child, exit code) of ``python -m navtool ARGS``."""
    t = time.perf_counter()
    p = subprocess.Popen(
        [sys.executable, "-m", "navtool", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    err = p.stderr.read()
    _, status, ru = os.wait4(p.pid, 0)  # this child's own peak RSS
    wall = time.perf_counter() - t
    code = os.waitstatus_to_exitcode(status)
    if code not in (0, 1):
        print("   ", err.strip().splitlines()[-1] if err.strip() else code)
    return wall, ru.ru_maxrss / 1024, code


def installed_bytecode() -> None:
    """Compile navtool's modules to ``__pycache__`` as an installed navtool has them (pip
    compiles a wheel's modules at install; Python writes them on a first import), also where
    PYTHONDONTWRITEBYTECODE is set, as on the machine these goals are measured on: without
    them every process compiles navtool's source again (~0.5-1 s of each command there)."""
    import compileall

    import navtool

    compileall.compile_dir(Path(navtool.__file__).parent, quiet=1)


def machine_speed() -> str:
    """This shared machine's speed at the moment, in a fresh interpreter: a fixed pure-Python
    loop (10 million additions; ~0.9 s on its quiet minutes) and copying 256 MB of numpy
    arrays into fresh memory (0.2-0.3 s on a quiet minute, by a fresh 117 MB array filled
    in 0.1 s then; 0.4-1.1 s in the slow phases of session 12, when the fuse of the same log
    took twice as long while the loop was only 1.2-1.6x slower).
    Printed beside the timings so that runs made at different times compare."""
    code = (
        "import time, numpy as np\n"
        "t = time.perf_counter()\ns = 0\nfor i in range(10_000_000): s += i\n"
        "u = time.perf_counter() - t\na = np.ones(1 << 24)\nt = time.perf_counter()\n"
        "for _ in range(2): b = a.copy(); del b\nprint(u, time.perf_counter() - t)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    loop, copy = (float(x) for x in out.stdout.split())
    return f"loop {loop:.2f} s, copy {copy:.2f} s"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--only", default="")
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs of each command; the fastest is printed (a shared machine's load varies "
        "up to 2x within minutes), with the slowest in brackets",
    )
    a = ap.parse_args()
    from navtool.io import write_recording
    from navtool.sim import simulate

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        src = write_recording(
            simulate("drive", seed=1, duration_s=a.minutes * 60, n_outages=10), d / "drive.mcap"
        )
        logs = {
            "navtool-mcap": lambda: src,
            "mcap-dir": lambda: write_rosbag2(src, d / "bag_mcap", "mcap"),
            "db3-dir": lambda: write_rosbag2(src, d / "bag_db3", "sqlite3"),
            "ros1": lambda: write_ros1(src, d / "drive.bag"),
            "mcap-zstd": lambda: write_plain_mcap(src, d / "zstd.mcap", "zstd"),
            "mcap-lz4": lambda: write_plain_mcap(src, d / "lz4.mcap", "lz4"),
        }
        only = [x for x in a.only.split(",") if x]
        # numba's cache is warm for every container alike, and navtool's bytecode written
        installed_bytecode()
        timed(["fuse", str(src), "-o", str(d / "warm.mcap")])
        print(
            f"{a.minutes:.0f} min drive; wall s, fastest of {a.repeat} [slowest] (peak RSS "
            "MB); goals fuse 5 s, ingest 3 s, report 3 s; [machine: a 10M-step Python loop "
            f"~0.9 s and a 256 MB copy 0.2-0.3 s when quiet] now {machine_speed()}"
        )
        for name, make in logs.items():
            if only and name not in only:
                continue
            log = make()
            cmds = {
                "fuse": ["fuse", str(log), "-o", str(d / f"{name}.fused.mcap")],
                "ingest": ["ingest", str(log), "-o", str(d / f"{name}.ingest.mcap")],
                "report": [
                    "report", str(d / f"{name}.fused.mcap"), "-o", str(d / f"rep_{name}"), *REF
                ],
            }  # fmt: skip
            runs: dict[str, list] = {k: [] for k in cmds}
            for _ in range(max(a.repeat, 1)):  # interleaved: a slow minute hits all three
                for k, c in cmds.items():
                    runs[k].append(timed(c))
            cols = []
            for k, rs in runs.items():
                walls = [r[0] for r in rs]
                rss = max(r[1] for r in rs)
                spread = f" [{max(walls):4.1f}]" if len(walls) > 1 else ""
                cols.append(f"{k} {min(walls):5.1f}{spread} ({rss:4.0f})")
            print(f"  {name:13s} " + "  ".join(cols) + f"  [{machine_speed()}]")


if __name__ == "__main__":
    main()
