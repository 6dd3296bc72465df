"""Score the fusion on the simulated ``consumer`` car (issue 9's acceptance): a drive with
ten 30–60 s GNSS outages, default settings (the steering-wheel ratio given: geometry).

Prints per outage the max horizontal error against the truth as % of the distance driven
(smoothed and causal filter), the RMS outside the outages against the receiver's own RMS,
the largest step of the smoothed path beyond v·dt, the share of epochs whose 2-D position
NEES lies in its χ² 95 % band, the GNSS latency found and the wall time.
Run: ``python bench/score_consumer.py [--minutes 60] [--seed 1] [--profile calibrated]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import chi2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", default="consumer", help="consumer | calibrated | raw")
    ap.add_argument("--no-smooth", action="store_true", help="the causal filter alone")
    a = ap.parse_args()
    from navtool.geodesy import geodetic_to_enu
    from navtool.nav import FuseConfig, fuse
    from navtool.sim import sim_truth, simulate

    rec = simulate(
        "drive",
        seed=a.seed,
        duration_s=a.minutes * 60,
        profile=a.profile,
        n_outages=10,
        outage_s=(30, 60),
    )
    outs = sim_truth(rec)["extra"]["outages_s"]
    t = time.perf_counter()
    ratio = 15.0 if a.profile == "consumer" else None
    res = fuse(rec, FuseConfig().with_vehicle(steering_ratio=ratio), smooth=not a.no_smooth)
    wall = time.perf_counter() - t
    gt = rec.references["/ground_truth/odom"]

    def err(sol):
        ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(3)], 1)
        return sol.pos_n_m - ref

    def dist(a_ns, b_ns):
        m = (gt.t_ns >= a_ns) & (gt.t_ns < b_ns)
        return float(np.sum(np.linalg.norm(np.diff(gt.pos_n_m[m][:, :2], axis=0), axis=1)))

    t0 = int(rec.imu.t_ns[0])  # the outages' clock (the fusion may start later)
    for name in [n for n in ("smoothed", "filter") if n in res.solutions]:
        sol = res.solutions[name]
        h = np.hypot(*err(sol)[:, :2].T)
        ts = (sol.t_ns - t0) * 1e-9
        inside = np.zeros(len(ts), bool)
        d = []
        for s, dur in outs:
            m = (ts >= s) & (ts < s + dur)
            inside |= m
            d.append(100 * h[m].max() / dist(t0 + s * 1e9, t0 + (s + dur) * 1e9))
        rms = float(np.sqrt(np.mean(h[~inside] ** 2)))
        print(
            f"{name:9s} drift median {np.median(d):.3f} % max {max(d):.3f} %, RMS out {rms:.2f} m"
        )
    g = rec.gnss
    ok = g.has_fix
    z = np.asarray(geodetic_to_enu(g.lat_deg[ok], g.lon_deg[ok], g.alt_m[ok], rec.origin))
    z = z.T if z.shape[0] == 3 else z
    p = np.stack([np.interp(g.t_ns[ok], gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    print(
        f"receiver RMS {np.sqrt(np.mean(np.sum((z[:, :2] - p) ** 2, 1))):.2f} m (antenna vs axle)"
    )
    sol = res.solutions["fused"]
    step = np.linalg.norm(np.diff(sol.pos_n_m, axis=0), axis=1)
    v = np.linalg.norm(sol.vel_n_mps, axis=1)
    jump = np.max(np.abs(step - 0.5 * (v[1:] + v[:-1]) * np.diff(sol.t_ns) * 1e-9))
    e = err(sol)[:, :2]
    C = np.asarray(sol.pos_cov_m2)[:, :2, :2]
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    band = np.mean((nees >= chi2.ppf(0.025, 2)) & (nees <= chi2.ppf(0.975, 2)))
    print(
        f"largest step beyond v·dt {jump:.3f} m; NEES in 95 % band {100 * band:.0f} % of epochs; "
        f"latency found {-res.init['gnss_time_offset_s']:.3f} s; "
        f"iterations {res.init['iterations']}; fuse {wall:.1f} s"
    )
    for w in res.warnings:
        print("warning:", w[:160])


if __name__ == "__main__":
    main()
