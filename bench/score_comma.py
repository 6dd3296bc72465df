"""Score navtool on a real car minute of comma2k19 (comma.ai, MIT licence): a phone IMU
(gyro without the phone's bias correction, ~4 °/s about the vertical) in a windshield mount,
CAN speed and steering-wheel angle, 10 Hz u-blox fixes stamped on the device's boot clock, and
the dataset's reference (camera poses from a tightly coupled INS/GNSS/vision solution). GNSS
is masked for 20 s with ``--gnss-outage``; the reference sits at another point of the car, so
the constant ENU offset between it and the fused path outside the outage is fitted and
removed before scoring (max horizontal error in the outage over the distance driven).

    python bench/score_comma.py [SEGMENT_DIR] [--no-smooth] [--outage 30:20,20:20]

SEGMENT_DIR holds ``processed_log/`` and ``global_pose/`` (e.g. the repository's Example_1
segment ``b0c9d2329ad1606b|2018-08-02--08-34-47/40``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
STEERING_RATIO = 15.0  # not known to navtool's defaults; left to --steering-ratio


def load_segment(seg: Path):
    """The segment as navtool reads it (``navtool.io.readers.comma_read``) and its reference
    (t_ns, ENU positions of the camera about the recording's origin)."""
    from navtool.io.mapping import Mapping
    from navtool.io.recording import read_recording

    rec = read_recording([seg], Mapping.load(None))
    ref = rec.references["/ground_truth/odom"]
    return rec, (ref.t_ns, ref.pos_n_m)


def score(rec, ref, outage=(30.0, 20.0), smooth=True, ratio=STEERING_RATIO, cfg=None):
    from navtool.nav import FuseConfig, fuse

    cfg = cfg or FuseConfig()
    if ratio:
        cfg = cfg.with_vehicle(steering_ratio=ratio)
    cfg = replace(cfg, outages_s=(outage,))
    t = time.perf_counter()
    res = fuse(rec, cfg, smooth=smooth)
    took = time.perf_counter() - t
    sol = res.solutions["fused"]
    r = ref[1]
    t_s = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
    keep = (sol.t_ns >= ref[0][0]) & (sol.t_ns <= ref[0][-1])
    rr = np.stack([np.interp(sol.t_ns, ref[0], r[:, i]) for i in range(2)], 1)
    e = sol.pos_n_m[:, :2] - rr
    a, d = outage
    inside = keep & (t_s >= a) & (t_s < a + d)
    outside = keep & ~inside
    e = e - e[outside].mean(0)  # the constant offset between the two points of the car
    eh = np.hypot(*e.T)
    dist = float(np.sum(np.hypot(*np.diff(rr[inside], axis=0).T)))
    return {
        "max_m": float(eh[inside].max()),
        "drift_pct": 100 * float(eh[inside].max()) / dist,
        "dist_m": dist,
        "rms_out_m": float(np.sqrt(np.mean(eh[outside] ** 2))),
        "took_s": took,
        "res": res,
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    default = HERE.parent / "tests" / "data" / "comma2k19_car_minute"
    ap.add_argument("segment", nargs="?", default=str(default))
    ap.add_argument("--no-smooth", action="store_true")
    ap.add_argument("--outage", default="30:20")
    ap.add_argument("--ratio", type=float, default=STEERING_RATIO)
    ap.add_argument("--no-mag", action="store_true", help="without the magnetometer")
    a = ap.parse_args()
    rec, ref = load_segment(Path(a.segment))
    if a.no_mag:
        rec = replace(rec, mag=None)
    outs = [tuple(float(x) for x in o.split(":")) for o in a.outage.split(",")]
    for o in outs:
        s = score(rec, ref, o, not a.no_smooth, a.ratio)
        res = s.pop("res")
        print(
            f"outage {o[0]:.0f}+{o[1]:.0f} s: {s['dist_m']:.0f} m, max {s['max_m']:.2f} m, "
            f"drift {s['drift_pct']:.2f} %, RMS outside {s['rms_out_m']:.2f} m "
            f"(fuse {s['took_s']:.1f} s)"
        )
    for w in res.warnings if hasattr(res, "warnings") else []:
        print("  warn:", str(w)[:200])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
