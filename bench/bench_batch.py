"""Benchmark ``navtool batch`` (issue 12): N simulated drives of M minutes (default 16 × 10),
run as whole processes (what a CI job waits for): ``--jobs 1`` vs ``--jobs 2`` on the local
engine, and ``--engine ray --jobs 2`` (a local Ray). Prints wall times, the speed-up, Ray's
overhead per log against the local pool, and the peak memory of the workers.

    python bench/bench_batch.py [--logs 16] [--minutes 10] [--no-ray]

Goals: speed-up ≥ 1.8× on 2 cores; Ray overhead ≤ 0.5 s per log.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(args: list[str]) -> float:
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "navtool", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if p.returncode not in (0, 1):
        sys.exit(f"batch failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", type=int, default=16)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--no-ray", action="store_true")
    a = ap.parse_args()
    from navtool.io import write_recording
    from navtool.sim import simulate

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        logs = d / "logs"
        logs.mkdir()
        for i in range(a.logs):
            rec = simulate("drive", seed=100 + i, duration_s=a.minutes * 60, n_outages=2)
            write_recording(rec, logs / f"drive{i:02d}.mcap")
        # numba's cache is warm for every variant alike
        run(["batch", str(logs / "drive00.mcap"), "-o", str(d / "warm")])
        res = {}
        variants = [("serial", ["--jobs", "1"]), ("local -j2", ["--jobs", "2"])]
        if not a.no_ray:
            variants.append(("ray -j2", ["--engine", "ray", "--jobs", "2"]))
        for name, extra in variants:
            out = d / name.replace(" ", "_")
            res[name] = run(["batch", str(logs), "-o", str(out), "--force", *extra])
            rows = json.loads((out / "summary.json").read_text())["logs"]
            ok = sum(r["status"] == "ok" for r in rows)
            rss = max(r.get("peak_rss_mb") or 0 for r in rows)
            per = sum(r["wall_s"] for r in rows) / len(rows)
            print(
                f"{name:10s} {res[name]:6.1f} s for {len(rows)} logs ({ok} ok), "
                f"{per:.1f} s per log in its worker, peak worker RSS {rss:.0f} MB"
            )
        print(f"speed-up --jobs 2 vs 1: {res['serial'] / res['local -j2']:.2f}× (goal ≥ 1.8×)")
        if "ray -j2" in res:
            over = (res["ray -j2"] - res["local -j2"]) / a.logs
            print(
                f"Ray overhead per log vs the local pool: {over:+.2f} s (goal ≤ 0.5 s; "
                "includes starting the local Ray once)"
            )


if __name__ == "__main__":
    main()
