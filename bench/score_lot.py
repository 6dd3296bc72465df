"""Score navtool in a parking lot (``navtool simulate lot``): a car with a roof IMU turned
round (rpy 180 / -6.8 / 185 °, as the RTK car's) and RTK GNSS (4 Hz, 1 cm white, 0.125 s
late), no wheel speed, tight turns at 2.5–6 m/s on flat ground, a moving start at 3.5 m/s,
and seven silent 30 s outages GAP s apart (the fixes are missing, not masked) — the way the
held-out second half of the RTK drive is described upstream ("tighter turns in a flat
parking lot"). Per outage: max horizontal error over the distance driven (%); RMS outside.

    python bench/score_lot.py [--seeds 1-5] [--gap 10] [--no-smooth] [--reversing]

``--reversing``: the car backs up at half of its stops (a few metres at 1-2 m/s).
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace

import numpy as np

DEG = np.pi / 180


def lot_profile():
    from navtool.sim.profiles import SensorProfile

    return SensorProfile(
        name="rtk-lot",
        accel_nd_mps2_rthz=70e-6 * 9.81,
        gyro_nd_rps_rthz=0.0038 * DEG,
        gyro_bias_rps=0.3 * DEG,
        accel_offset_mps2=(0.05, 0.05, 0.05),
        gnss_rate_hz=4.0,
        gnss_sigma_h_m=0.01,
        gnss_sigma_v_m=0.02,
        gnss_outlier_prob=0.0,
        gnss_latency_s=0.125,
        gnss_status=2,
        gnss_outage_degraded=0.0,
        start_speed_mps=3.5,
        mounting_rpy_deg=(180.0, -6.8, 185.35),
    )


def score(seed: int, gap: float, smooth: bool, reversing: bool = False) -> dict:
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track
    from navtool.sim import simulate
    from navtool.sim.profiles import Vehicle

    wins = [(10.0 + k * (30.0 + gap), 30.0) for k in range(7)]
    dur = wins[-1][0] + 30.0 + 15.0
    veh = Vehicle(imu_lever_m=(1.3, 0.0, 1.5), gnss_lever_m=(1.3, -0.05, 1.5))
    prof = replace(lot_profile(), reversing=reversing)
    rec = simulate("lot", seed=seed, duration_s=dur, profile=prof, outages=wins,
                   vehicle=veh)  # fmt: skip
    rec = replace(rec, wheel=None)
    gt = rec.references["/ground_truth/odom"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fuse(rec, FuseConfig(), smooth=smooth)
    sol = res.solutions["fused"]
    t = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
    # both at the antenna (the point the checkers' RTK track measures)
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    ant_gt = antenna_track(gt, gt.t_ns, np.asarray(veh.gnss_lever_m))
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, ant_gt[:, i]) for i in range(2)], 1)
    e = np.hypot(*(ant[:, :2] - ref).T)
    out = {"drift": [], "rms_out": 0.0}
    inside = np.zeros(len(t), bool)
    for a, d in wins:
        m = (t >= a) & (t < a + d)
        inside |= m
        dist = float(np.sum(np.hypot(*np.diff(ref[m], axis=0).T)))
        out["drift"].append(100.0 * float(e[m].max()) / max(dist, 1.0))
    out["rms_out"] = float(np.sqrt(np.mean(e[~inside & (t > 2)] ** 2)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--gap", type=float, default=10.0)
    ap.add_argument("--no-smooth", action="store_true")
    ap.add_argument("--reversing", action="store_true", help="backing up at half the stops")
    a = ap.parse_args()
    s0, s1 = (int(x) for x in a.seeds.split("-"))
    allw = []
    for s in range(s0, s1 + 1):
        r = score(s, a.gap, not a.no_smooth, a.reversing)
        allw += r["drift"]
        print(
            f"seed {s}: drift median {np.median(r['drift']):.2f} % max {max(r['drift']):.2f} % "
            f"({' '.join(f'{d:.2f}' for d in r['drift'])}), RMS outside {r['rms_out']:.3f} m"
        )
    print(f"all windows: median {np.median(allw):.2f} % mean {np.mean(allw):.2f} % "
          f"max {np.max(allw):.2f} %")  # fmt: skip


if __name__ == "__main__":
    main()
