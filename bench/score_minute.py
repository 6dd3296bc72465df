"""Score the 60 s consumer minute of issue 28: the simulated ``consumer`` car (phone-grade
IMU, CAN speed and steering, 5 Hz correlated GNSS 0.15 s late, a moving start) with a
4 °/s gyro bias and a GNSS outage from 20 to 40 s; max horizontal error in the outage over
the distance driven (%), smoothed and causal filter, per seed. Bars: causal ≤ 3 %, smoothed
≤ 0.3 %. Also the error's growth from the outage's start: the receiver's Gauss–Markov error
(σ 1.5 m, τ 60 s) is a common offset of such a minute, 0.5–1 % of a 20 s window by itself.

    python bench/score_minute.py [--seeds 1-5] [--no-gm]

``--no-gm``: the same minutes from a receiver without the slow error (white 0.3 m, as the real
car minute's u-blox scatters): what the outage costs when the receiver does not.
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace

import numpy as np


def score(seed: int, gm: bool = True) -> dict[str, float]:
    from navtool.nav import FuseConfig, fuse
    from navtool.sim import simulate
    from navtool.sim.profiles import CONSUMER

    prof = replace(CONSUMER, gyro_bias_rps=np.radians(4.0))
    if not gm:
        prof = replace(prof, gnss_gm_sigma_h_m=0.0, gnss_gm_sigma_v_m=0.0, gnss_multipath_per_h=0.0)
        prof = replace(prof, gnss_reported_sigma_m=None)
    rec = simulate("drive", seed=seed, duration_s=60.0, profile=prof, outages=[(20.0, 20.0)])
    gt = rec.references["/ground_truth/odom"]
    cfg = FuseConfig().with_vehicle(steering_ratio=15.0)
    out = {}
    for smooth in (True, False):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fuse(rec, cfg, smooth=smooth)
        sol = res.solutions["fused"]
        t = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
        m = (t >= 20.0) & (t < 40.0)
        ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
        ev = (sol.pos_n_m[:, :2] - ref)[m]
        e = np.hypot(*ev.T)
        g = ref[m]
        dist = float(np.sum(np.hypot(*np.diff(g, axis=0).T)))
        name = "smoothed" if smooth else "causal"
        out[name] = 100.0 * float(e.max()) / dist
        # the outage's own drift: the error's growth from where the outage began (the
        # receiver's correlated error, σ 1.5 m over τ 60 s, is a common offset of the minute)
        out[name + "_growth"] = 100.0 * float(np.hypot(*(ev - ev[0]).T).max()) / dist
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--no-gm", action="store_true", help="a receiver without the slow error")
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split("-"))
    rows = {s: score(s, not args.no_gm) for s in range(a, b + 1)}
    for s, r in rows.items():
        print(
            f"seed {s}: smoothed {r['smoothed']:.2f} % (growth {r['smoothed_growth']:.2f} %)  "
            f"causal {r['causal']:.2f} % (growth {r['causal_growth']:.2f} %)"
        )
    for k in ("smoothed", "causal", "smoothed_growth", "causal_growth"):
        v = [r[k] for r in rows.values()]
        print(f"{k}: median {np.median(v):.2f} % max {np.max(v):.2f} %")


if __name__ == "__main__":
    main()
