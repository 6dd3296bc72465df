"""Cars that back up: a reversing start and parking manoeuvres, with a signed or an unsigned
wheel speed (many CAN speed signals read +v in reverse)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.nav import FuseConfig, fuse
from navtool.sim import simulate
from navtool.sim.profiles import SensorProfile


def _max_err(rec, sol) -> float:
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    return float(np.hypot(*(sol.pos_n_m[:, :2] - ref).T).max())


def test_unsigned_wheel_speed_of_a_reversing_car_is_signed_from_the_imu():
    # backs out of its parking space at 15 s (5 s at up to 2 m/s), a 30 s outage at 30 s.
    # Taken as forward (measured): 75 wheel updates refused, the fused path 12.7 m off in
    # the outage, the dead reckoning 1.5 km off; signed as reversing: 0, 0.96 m, 20 m
    prof = replace(SensorProfile(), reversing=True, wheel_speed_signed=False)
    rec = simulate("drive", seed=2, duration_s=90.0, profile=prof, outages=[(30.0, 30.0)])
    assert np.min(rec.wheel.speed_mps) >= 0.0
    res = fuse(rec, FuseConfig())
    back = [w for w in res.warnings if "backs up" in w]
    assert len(back) == 1 and back[0].startswith("/wheel:") and "1 time(s)" in back[0]
    assert res.counts["wheel"]["rejected"] == 0
    assert _max_err(rec, res.solutions["fused"]) < 2.0
    assert _max_err(rec, res.solutions["dead_reckoning"]) < 50.0
    assert not [w for w in res.warnings if "self-check" in w]
    # the same drive with a signed speed: nothing to sign, as good an answer (the signed
    # stretches' edges are the speed's noise about 0: not bit for bit the same)
    signed = simulate(
        "drive", seed=2, duration_s=90.0, profile=replace(prof, wheel_speed_signed=True),
        outages=[(30.0, 30.0)],
    )  # fmt: skip
    res_s = fuse(signed, FuseConfig())
    assert not [w for w in res_s.warnings if "backs up" in w]
    e_s = _max_err(signed, res_s.solutions["fused"])
    assert abs(_max_err(rec, res.solutions["fused"]) - e_s) < 1.0
    # a drive that never backs up, its speed never negative either: left as it is
    fwd = simulate("drive", seed=2, duration_s=90.0, profile=SensorProfile(), outages=[])
    assert not [w for w in fuse(fwd, FuseConfig()).warnings if "backs up" in w]


def test_simulate_cli_writes_a_reversing_drive_and_refuses_an_unknown_profile(cli, tmp_path):
    from navtool.io import read_recording

    out = tmp_path / "rev.mcap"
    r = cli("simulate", "drive", "--duration", "60", "--reversing", "--unsigned-speed", "-o", out)
    assert r.code == 0, r.err
    rec = read_recording(out)  # read back with the reader users have
    assert np.min(rec.wheel.speed_mps) >= 0.0
    gt = rec.references["/ground_truth/odom"]
    yaw = Rotation.from_quat(np.asarray(gt.quat_nb_xyzw)).as_euler("xyz")[:, 2]
    fwd = np.c_[np.cos(yaw), np.sin(yaw)]
    assert (np.einsum("ij,ij->i", np.asarray(gt.vel_n_mps)[:, :2], fwd) < -0.5).any()
    r = cli("simulate", "drive", "--profile", "phone", "-o", tmp_path / "x.mcap")
    assert r.code == 2 and "unknown profile 'phone'" in r.err and "Traceback" not in r.err
