"""A car in a parking lot (``navtool simulate lot``): roof IMU turned round, RTK fixes, no
wheel speed, tight turns at 2.5-6 m/s, a moving start and seven silent 30 s outages 10 s
apart (``bench/score_lot.py``: the held-out half of the RTK drive is "tighter turns in a
flat parking lot"). Each seed below failed before the fix its comment names."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))

WINDOWS = [(10.0 + k * 40.0, 30.0) for k in range(7)]


def _lot(seed: int, lever_x: float = 1.3, reversing: bool = False):
    from score_lot import lot_profile

    from navtool.sim import simulate
    from navtool.sim.profiles import Vehicle

    veh = Vehicle(imu_lever_m=(lever_x, 0.0, 1.5), gnss_lever_m=(lever_x, -0.05, 1.5))
    prof = replace(lot_profile(), reversing=reversing)
    rec = simulate("lot", seed=seed, duration_s=295.0, profile=prof, outages=WINDOWS, vehicle=veh)
    return replace(rec, wheel=None)


def test_lot_motion_is_a_parking_lot():
    rec = _lot(1)
    gt = rec.references["/ground_truth/odom"]
    sp = np.linalg.norm(np.asarray(gt.vel_n_mps)[:, :2], axis=1)
    assert 2.5 < np.median(sp[sp > 0.5]) < 6.0 and sp.max() < 6.5
    assert np.ptp(np.asarray(gt.pos_n_m)[:, 2]) < 1e-6  # flat
    g = rec.gnss
    t = (g.t_ns - g.t_ns[0]) * 1e-9
    # silent outages: no fix at all in them, RTK status outside
    inside = np.zeros(len(t), bool)
    for a, d in WINDOWS:
        inside |= (t >= a + 0.5) & (t < a + d - 0.5)
    assert not np.asarray(g.has_fix)[inside].any()
    assert np.all(np.asarray(g.status)[~inside & np.asarray(g.has_fix)] == 2)


@pytest.mark.parametrize("seed", [2, 3])
def test_mounting_of_a_backward_imu_across_silent_outages(seed):
    """The fixes' speed across an outage's gap is the gap's mean speed: averaged into the
    fixes at its ends it made steps of metres per second, 'accelerations' of g/2, and the
    yaw fit's gain fell to 0.5: refused, the backward IMU taken as forward."""
    from navtool.nav.mounting import mounting

    m = mounting(_lot(seed))
    rpy = np.asarray(m["rpy_deg"])
    # true (180, -6.8, 185.35)° as xyz Euler: the same rotation as (±180, -6.8, -174.65)
    assert abs(abs(rpy[0]) - 180.0) < 1.0 and abs(rpy[1] + 6.8) < 1.0
    assert abs(rpy[2] + 174.65) < 1.0


@pytest.mark.parametrize(
    ("seed", "lever_x", "reversing"),
    [(4, 1.3, False), (5, 1.3, False), (8, 1.3, False), (1, 2.5, False), (5, 1.3, True)],
)
def test_no_standstill_invented_in_an_outage(seed, lever_x, reversing):
    """Seed 5: stopped in an outage, pulled away and cruised: the smooth cruise passed for a
    stop (40 m of drift). Seed 4: the stop's forward force took in the pull-away (its cruise
    'braked' to a stop in 15 s). Seed 8: pulling away as the outage began, the fixes' 3 s
    median speed said 0.1 m/s for 2.8. Seed 1 with the IMU 2.5 m ahead of the rear axle (the
    configured 1.2): the turns' centripetal pull ω²·Δl braked the integral to stops (a
    steady turn's speed, lateral acceleration over yaw rate, now bounds it). Seed 5 backing
    up at its stops: the smooth braking of a reverse, quiet too, gave the stop its force
    (0.3 m/s²), which braked the cruise after the pull-away to a "stop" (a stop now needs one
    steady force over its second). Smoothed drift was 2-60 % per window; now ≤ 0.3 %."""
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track

    rec = _lot(seed, lever_x, reversing)
    res = fuse(rec, FuseConfig(), smooth=True)
    sol = res.solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    ant_gt = antenna_track(gt, gt.t_ns, np.array([lever_x, -0.05, 1.5]))
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, ant_gt[:, i]) for i in range(2)], 1)
    e = np.hypot(*(ant[:, :2] - ref).T)
    t = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
    for a, d in WINDOWS:
        m = (t >= a) & (t < a + d)
        dist = float(np.sum(np.hypot(*np.diff(ref[m], axis=0).T)))
        assert 100 * e[m].max() / dist < 0.3, (a, e[m].max(), dist)
    out = np.ones(len(t), bool)
    for a, d in WINDOWS:
        out &= (t < a) | (t >= a + d + 1.0)
    # at the level of the 1 cm fixes (0.057 m with the lever arms 1.3 m off the configured)
    rms = np.sqrt(np.mean(e[out & (t > 2)] ** 2))
    assert rms < (0.05 if lever_x == 1.3 else 0.08)


def test_noise_measured_at_the_stops_of_a_moving_start_log():
    """A roof IMU shaken by the engine (the RTK car's measured idle: 8.7e-3 m/s²/√Hz,
    1.2e-3 rad/s/√Hz) in a log that starts moving: the noise was measured over the leading
    standstill only, so the profile's stayed and the no-motion updates were 19× too sure
    (NIS mean 367), each stop throwing the gyro bias by 0.3 °/s (causal windows median
    4.6 %, max 46 %; now 2.2 / 22 %). Measured over the log's stops now."""
    import re

    from score_lot import lot_profile

    from navtool.nav import FuseConfig, fuse
    from navtool.sim import simulate
    from navtool.sim.profiles import Vehicle

    prof = replace(lot_profile(), accel_nd_mps2_rthz=8.7e-3, gyro_nd_rps_rthz=1.2e-3)
    veh = Vehicle(imu_lever_m=(1.3, 0.0, 1.5), gnss_lever_m=(1.3, -0.05, 1.5))
    rec = simulate("lot", seed=4, duration_s=295.0, profile=prof, outages=WINDOWS, vehicle=veh)
    res = fuse(replace(rec, wheel=None), FuseConfig(), smooth=False)
    got = [w for w in res.warnings if "noisier at standstill" in w]
    assert len(got) == 1
    na, ng = (float(x) for x in re.findall(r"(\d\.\d+e-0\d)", got[0])[:2])
    assert abs(na / 8.7e-3 - 1) < 0.1 and abs(ng / 1.2e-3 - 1) < 0.1
    assert not any(w.startswith("zupt: the filter is overconfident") for w in res.warnings)


def test_self_check_track_length_ignores_degraded_fixes():
    """A lot with wheels and a 1 Hz 2 m receiver whose outages leave degraded fixes (15 m
    off, reporting 2 m): their zigzag read the GNSS track 25 % longer than the path, and the
    correct smoothed solution (outage drift ≤ 0.5 %) 'failed' path_vs_gnss_track (0.80).
    Fixes far off their neighbours' running median are not track: 0.97 now."""
    from navtool.nav import FuseConfig, fuse
    from navtool.sim import simulate

    rec = simulate("lot", seed=2, duration_s=295.0, profile="calibrated",
                   outages=[(10.0, 30.0), (50.0, 30.0), (90.0, 30.0)])  # fmt: skip
    res = fuse(rec, FuseConfig(), smooth=True)
    smoothed = {c["check"]: c for c in res.checks["smoothed"]["checks"]}
    assert 0.95 < smoothed["path_vs_gnss_track"]["value"] < 1.05
    assert res.checks["smoothed"]["verdict"] == "pass"


def test_causal_heading_holds_in_a_wheeled_lot_outage():
    """A lot with wheels (1 Hz 2 m GNSS, the first outage from 10 s): the causal filter's
    IMU lever arm and heading are a nearly unobservable pair in turns without fixes; the
    wheel and no-sideslip updates walked the lever 0.4 m sideways while the heading turned
    16° in 1.5 s inside a steady −27 °/s turn (windows 16 / 23 / 12 %). The lever is a
    consider state in such gaps now (``kernels.LEVER_HOLD_GAP_S``): 2.7 / 3.3 / 0.9 %."""
    from navtool.nav import FuseConfig, fuse
    from navtool.sim import simulate

    wins = [(10.0, 30.0), (50.0, 30.0), (90.0, 30.0)]
    rec = simulate("lot", seed=3, duration_s=295.0, profile="calibrated", outages=wins)
    res = fuse(rec, FuseConfig(), smooth=False)
    sol = res.solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    t = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = np.hypot(*(np.asarray(sol.pos_n_m)[:, :2] - ref).T)
    for a, d in wins:
        m = (t >= a) & (t < a + d)
        dist = float(np.sum(np.hypot(*np.diff(ref[m], axis=0).T)))
        assert 100 * e[m].max() / dist < 5.0, (a, e[m].max(), dist)
