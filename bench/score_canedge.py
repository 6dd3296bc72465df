"""Score navtool on the real CANedge car drive with the 8 masked GNSS windows of
``shared/data/css_canedge_car_mf4/scoring_windows.json`` (drift against the hidden fixes).

    python bench/score_canedge.py [DATA_DIR] [--no-smooth] [--config FILE]

Default settings unless a config is given. Prints per-window drift, the median / max, the
RMS at the unmasked fixes, the GNSS clock offset found and the fusion's warnings.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser()
    default = HERE.parent / "tests" / "data" / "css_canedge_car_mf4"
    if not default.exists():
        default = HERE.parent.parent / "shared" / "data" / "css_canedge_car_mf4"
    ap.add_argument("data", nargs="?", default=str(default))
    ap.add_argument("--no-smooth", action="store_true")
    ap.add_argument("--config")
    a = ap.parse_args()
    from navtool.io.mapping import Mapping
    from navtool.io.recording import read_recording
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track, score_masked

    d = Path(a.data)
    proto = json.loads((d / "scoring_windows.json").read_text())
    t = time.perf_counter()
    rec = read_recording(sorted(d.glob("*.MF4")), Mapping.load("canedge"))
    t_read = time.perf_counter() - t
    wins = [(w["start_s"], w["duration_s"]) for w in proto["windows"]]
    cfg = replace(FuseConfig.load(a.config), outages_s=tuple(wins))
    t = time.perf_counter()
    res = fuse(rec, cfg, smooth=not a.no_smooth)
    t_fuse = time.perf_counter() - t
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    span = (proto["estimator_start_s"] + 10, proto["t_end_s"] - 1)
    # (the protocol's clock: the log's first IMU sample — not the fusion's start, which a
    # start at the first fix moves 33 s on)
    t0_log = int(rec.imu.t_ns[0])
    sc = score_masked(sol, ant, rec.gnss, wins, t0_log, proto["gnss_shift_s"], span)
    print_score(sc, res, f"read {t_read:.1f} s fuse {t_fuse:.1f} s")
    return 0


def print_score(sc: dict, res, timing: str, rms_digits: int = 2) -> None:
    """Per window: distance, max error, drift; the summary, the counts and the warnings."""
    for w in sc["windows"]:
        print(
            f"  {w['start_s']:7.1f} s  {w['distance_m']:6.0f} m  max {w['max_error_m']:6.2f} m"
            f"  drift {w['drift_pct']:.2f} %"
        )
    print(
        f"drift median {sc['drift_pct']['median']:.2f} % max {sc['drift_pct']['max']:.2f} %; "
        f"RMS outside {sc['rms_outside_m']:.{rms_digits}f} m; GNSS offset "
        f"{res.init['gnss_time_offset_s']:+.3f} s; {timing}"
    )
    print("counts", {k: v for k, v in res.counts.items()})
    for w in res.warnings:
        print("warning:", w)


if __name__ == "__main__":
    sys.exit(main())
