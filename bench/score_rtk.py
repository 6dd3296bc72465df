"""Score navtool on the real RTK car drive (``rtklib_car_rtk_half1``: roof IMU at 100 Hz in
GPS time, RTKLIB RTK fixes at 4 Hz with cm σ, no wheel speed): 30 s windows of fixes hidden
from the estimator (``--gnss-outage``) and then used to score it (max horizontal error over
the distance driven in the window, at the antenna), and the horizontal RMS at the unmasked
fixes. The solutions are stamped on the GNSS clock (``time_base = "gnss"``), the fixes'.

    python bench/score_rtk.py [DATA_DIR] [--no-smooth] [--config FILE] [--time-base imu]
                              [--start 40] [--end 195]  (cut: the log starts moving, windows
                              inside it; ended at 195 s it never stands still)
                              [--cuts]  (nine such cuts, their windows' median / mean / max)
                              [--dense GAP]  (four cuts, 30 s windows every 30 + GAP s)
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
WINDOWS = ((45.0, 30.0), (95.0, 30.0), (145.0, 30.0), (195.0, 30.0))


def cut(rec, start_s: float, end_s: float | None = None):
    """``rec`` from ``start_s`` after its first IMU sample on (IMU and fixes), up to ``end_s``:
    the car is then moving at the first sample, as the held-out second half of this drive
    starts (and, ended at 195 s, never stands still)."""
    import numpy as np

    from navtool.model import replace

    tc = int(rec.imu.t_ns[0] + start_s * 1e9)
    te = int(rec.imu.t_ns[0] + end_s * 1e9) if end_s else np.iinfo(np.int64).max

    def sl(s):
        m = (np.asarray(s.t_ns) >= tc) & (np.asarray(s.t_ns) < te)
        kw = {}
        for f in s.__dataclass_fields__:
            v = getattr(s, f)
            if isinstance(v, np.ndarray) and len(v) == len(m):
                kw[f] = v[m]
        return replace(s, **kw)

    return replace(rec, imu=sl(rec.imu), gnss=sl(rec.gnss))


def score(
    data: Path,
    smooth: bool = True,
    config: str | None = None,
    time_base: str = "gnss",
    start_s: float = 0.0,
    end_s: float | None = None,
):
    from navtool.io.mapping import Mapping
    from navtool.io.recording import read_recording
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track, score_masked

    rec = read_recording([data / "imu_gpst.csv", data / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    t0 = int(rec.gnss.t_ns[0])  # the windows' clock: the first RTK epoch
    if start_s or end_s:
        rec = cut(rec, start_s, end_s)
    cfg = FuseConfig.load(config)
    t0_fuse = int(rec.imu.t_ns[0])  # --gnss-outage windows are on the clock of the first IMU sample
    t_end = (int(rec.imu.t_ns[-1]) - t0) * 1e-9
    windows = [
        (a, d) for a, d in WINDOWS if (t0 + a * 1e9 - t0_fuse) * 1e-9 > 3.0 and a + d < t_end - 3
    ]
    wins = tuple((a + (t0 - t0_fuse) * 1e-9, d) for a, d in windows)
    cfg = replace(cfg, outages_s=wins, filter=replace(cfg.filter, time_base=time_base))
    t = time.perf_counter()
    res = fuse(rec, cfg, smooth=smooth)
    took = time.perf_counter() - t
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    sc = score_masked(sol, ant, rec.gnss, windows, t0, 0.0, (start_s + 10.0, min(265.0, t_end)))
    return sc, res, took


CUTS = ((30, None), (50, None), (70, None), (90, None), (110, None), (130, None), (40, 195),
        (100, 195), (60, 140))  # fmt: skip


def cuts(data: Path, smooth: bool, config: str | None, time_base: str) -> None:
    """Moving starts: the windows of each cut, and over all of them."""
    import warnings

    import numpy as np

    every = []
    for a, b in CUTS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc, _, _ = score(data, smooth, config, time_base, float(a), b)
        d = [w["drift_pct"] for w in sc["windows"]]
        every += d
        print(f"cut {a}-{b or 'end'} s: " + ", ".join(f"{x:.2f} %" for x in d), flush=True)
    print(
        f"{len(every)} windows: median {np.median(every):.2f} %, mean {np.mean(every):.2f} %, "
        f"max {np.max(every):.2f} %"
    )


def dense(data: Path, smooth: bool, config: str | None, time_base: str, gap: float) -> None:
    """Moving starts with outages close together, as the held-out half's seven may come:
    from 30, 50, 70 and 90 s, a 30 s window every 30 + ``gap`` s, the first ``gap`` s after
    the cut."""
    import warnings

    import numpy as np

    global WINDOWS
    every, keep = [], WINDOWS
    try:
        for a in (30.0, 50.0, 70.0, 90.0):
            starts = a + gap + np.arange(8) * (30.0 + gap)
            WINDOWS = tuple((float(w), 30.0) for w in starts if w + 30.0 < 262.0)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sc, _, _ = score(data, smooth, config, time_base, a, None)
            d = [w["drift_pct"] for w in sc["windows"]]
            every += d
            print(
                f"cut {a:.0f} s: " + ", ".join(f"{x:.2f} %" for x in d)
                + f"; RMS outside {sc['rms_outside_m']:.3f} m", flush=True,
            )  # fmt: skip
    finally:
        WINDOWS = keep
    print(
        f"{len(every)} windows: median {np.median(every):.2f} %, mean {np.mean(every):.2f} %, "
        f"max {np.max(every):.2f} %"
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    default = HERE.parent / "tests" / "data" / "rtklib_car_rtk_half1"
    if not default.exists():
        default = HERE.parent.parent / "shared" / "data" / "rtklib_car_rtk_half1"
    ap.add_argument("data", nargs="?", default=str(default))
    ap.add_argument("--no-smooth", action="store_true")
    ap.add_argument("--config")
    ap.add_argument("--time-base", default="gnss")
    ap.add_argument("--start", type=float, default=0.0, help="cut the log to start here (s)")
    ap.add_argument("--end", type=float, help="and to end here (s)")
    ap.add_argument("--cuts", action="store_true", help="nine moving-start cuts")
    ap.add_argument("--dense", type=float, metavar="GAP", help="outages GAP s apart after cuts")
    a = ap.parse_args()
    if a.dense is not None:
        dense(Path(a.data), not a.no_smooth, a.config, a.time_base, a.dense)
        return 0
    if a.cuts:
        cuts(Path(a.data), not a.no_smooth, a.config, a.time_base)
        return 0
    sc, res, took = score(Path(a.data), not a.no_smooth, a.config, a.time_base, a.start, a.end)
    sys.path.insert(0, str(HERE))
    from score_canedge import print_score

    print_score(sc, res, f"fuse {took:.1f} s", rms_digits=3)
    return 0


if __name__ == "__main__":
    sys.exit(main())
