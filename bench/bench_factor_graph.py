"""Benchmark (issue 11): navtool against a GTSAM factor graph on a held-out 1 h drive recorded
as a ``ros2 bag record``-style directory (rosbags' rosbag2 writer, MCAP storage).

    pip install -e '.[bench]'        # gtsam (optional: a 30 MB wheel)
    python bench/bench_factor_graph.py [--minutes 60] [--seed 7] [--repeat 3]

navtool is timed as a user waits for it: ``navtool fuse DIR -o OUT`` as a whole process
(interpreter start, reading the directory, filter, smoother, writing the fused MCAP with the
input copied). The factor graph is timed on arrays already in memory (the log read by navtool
beforehand, untimed), so the ratio favours GTSAM. Both run back to back, interleaved, fastest
of ``--repeat`` each (a shared machine's speed varies within minutes).

The graph is the usual GTSAM setup for a car (GTSAM's ``ImuFactorsExample``, Forster et al.
2017, "On-manifold preintegration for real-time visual-inertial odometry", IEEE T-RO 33(1)):
a keyframe per receiver epoch (1 s) with pose, velocity and IMU bias; ``ImuFactor`` between
keyframes (IMU preintegrated with the simulator's noise densities, Earth rate as
``omegaCoriolis``) and a bias random walk between them; ``GPSFactorArm`` at every fix (the
antenna lever arm and the fix's own covariance); a wheel factor per keyframe (forward speed
and the non-holonomic zero lateral and vertical speed of the rear axle, a custom factor with
analytic Jacobians); a prior on the first pose and bias. It is solved with iSAM2 as the
keyframes arrive (initial values from the IMU prediction), and its final estimate is the
smoothed one. GTSAM is *given* the true IMU mounting and lever arms (navtool estimates the
mounting and the odometer scale itself).

Printed: wall times and their ratio (navtool / GTSAM; the issue asks ≤ 1.0), and the
accuracy of both smoothed paths against the simulator's truth: horizontal RMS outside the
GNSS outages and the largest horizontal error inside them, as % of the distance driven.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def _gtsam():
    try:
        import gtsam
    except ImportError:
        sys.exit("this benchmark needs GTSAM: pip install -e '.[bench]' (or pip install gtsam)")
    return gtsam


def factor_graph(rec, truth: dict) -> dict:
    """Smoothed rear-axle positions (ENU m) at the keyframes from a GTSAM factor graph, solved
    by iSAM2 (Kaess et al. 2012) as the keyframes come, each one's initial value predicted by
    the IMU from the newest estimate. (A batch Levenberg–Marquardt solve from the fixes and
    their course did not converge: over an outage the preintegrated IMU factors are far
    stiffer than such a start is good.)"""
    gtsam = _gtsam()
    from gtsam.symbol_shorthand import B, V, X

    from navtool.geodesy import geodetic_to_enu

    prof = truth["profile"]
    veh = truth["vehicle"]
    mount = Rotation.from_quat(truth["mounting_xyzw"])  # IMU axes → vehicle axes
    imu_lever_v = np.asarray(veh["imu_lever_m"], float)
    arm_b = mount.inv().apply(np.asarray(veh["gnss_lever_m"], float) - imu_lever_v)
    axle_b = mount.inv().apply(-imu_lever_v)  # rear-axle centre seen from the IMU
    r_vb = mount.as_matrix()

    imu, gnss, wheel, o = rec.imu, rec.gnss, rec.wheel, rec.origin
    t_imu = (imu.t_ns - imu.t_ns[0]) * 1e-9
    acc, gyr = np.asarray(imu.accel_b_mps2), np.asarray(imu.gyro_b_rps)
    ok = gnss.has_fix
    enu = geodetic_to_enu(gnss.lat_deg, gnss.lon_deg, gnss.alt_m, o)
    t_fix = (gnss.t_ns - imu.t_ns[0]) * 1e-9
    inside = (t_fix >= 0) & (t_fix <= t_imu[-1])
    keys_t, fix_k = t_fix[inside], np.nonzero(inside)[0]  # a keyframe at every receiver epoch
    n = len(keys_t)

    p = gtsam.PreintegrationParams.MakeSharedU(float(truth["gravity_mps2"]))
    p.setAccelerometerCovariance(np.eye(3) * prof["accel_nd_mps2_rthz"] ** 2)
    p.setGyroscopeCovariance(np.eye(3) * prof["gyro_nd_rps_rthz"] ** 2)
    p.setIntegrationCovariance(np.eye(3) * 1e-8)
    lat = np.radians(o.lat_deg)
    p.setOmegaCoriolis(7.292115e-5 * np.array([0.0, np.cos(lat), np.sin(lat)]))
    rw = np.r_[[prof["accel_bias_rw_mps2_rts"]] * 3, [prof["gyro_bias_rw_rps_rts"]] * 3]
    zero_bias = gtsam.imuBias.ConstantBias()

    # initial attitude: level, heading along the course of the fixes (interpolated over the
    # outages), held where the car stands; a car starts where it points
    ok_k = ok[fix_k]
    pos_k = np.stack([np.interp(keys_t, keys_t[ok_k], enu[fix_k][ok_k][:, i]) for i in range(3)], 1)
    vel_k = np.gradient(pos_k, keys_t, axis=0)
    moving = np.hypot(vel_k[:, 0], vel_k[:, 1]) > 1.0
    yaw = np.arctan2(vel_k[:, 1], vel_k[:, 0])
    idx = np.where(moving, np.arange(n), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.argmax(moving))
    r_nb = Rotation.from_euler("z", yaw[idx][:, None]) * mount
    pos_imu = pos_k - r_nb.apply(arm_b)

    speed = np.interp(keys_t, (wheel.t_ns - imu.t_ns[0]) * 1e-9, np.asarray(wheel.speed_mps))
    gyr_k = np.stack([np.interp(keys_t, t_imu, gyr[:, i]) for i in range(3)], 1)
    wheel_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.1]))

    def wheel_factor(k: int):
        """Rear-axle velocity in vehicle axes = (speed, 0, 0): odometer and non-holonomy."""
        s, lever_vel = float(speed[k]), np.cross(gyr_k[k], axle_b)

        def err(this, v, H):
            pose = v.atPose3(this.keys()[0])
            vel = v.atVector(this.keys()[1])
            r = pose.rotation().matrix()
            vb = r.T @ vel
            e = r_vb @ (vb + lever_vel) - np.array([s, 0.0, 0.0])
            if H is not None:
                sk = np.array([[0, -vb[2], vb[1]], [vb[2], 0, -vb[0]], [-vb[1], vb[0], 0]])
                H[0] = np.hstack([r_vb @ sk, np.zeros((3, 3))])
                H[1] = r_vb @ r.T
            return e

        return gtsam.CustomFactor(wheel_noise, [X(k), V(k)], err)

    def keyframe_factors(k: int, pim) -> list:
        fs = [wheel_factor(k)]
        i = fix_k[k]
        if ok[i]:
            cov = gtsam.noiseModel.Gaussian.Covariance(gnss.pos_cov_m2[i])
            fs.append(gtsam.GPSFactorArm(X(k), enu[i], arm_b, cov))
        if k > 0:
            fs.append(gtsam.ImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), pim))
            walk = gtsam.noiseModel.Diagonal.Sigmas(rw * np.sqrt(max(pim.deltaTij(), 1e-3)))
            fs.append(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), zero_bias, walk))
        else:
            sig = np.array([0.05, 0.05, 0.5, 3, 3, 3])  # loose heading, roll/pitch near level
            fs.append(
                gtsam.PriorFactorPose3(
                    X(0), _pose(gtsam, r_nb[0], pos_imu[0]), gtsam.noiseModel.Diagonal.Sigmas(sig)
                )
            )
            b_sig = np.r_[[np.max(prof["accel_offset_mps2"])] * 3, [prof["gyro_bias_rps"]] * 3]
            fs.append(
                gtsam.PriorFactorConstantBias(
                    B(0), zero_bias, gtsam.noiseModel.Diagonal.Sigmas(b_sig)
                )
            )
        return fs

    def integrate(pim, j: int, k: int) -> int:
        while j < len(t_imu) - 1 and t_imu[j + 1] <= keys_t[k] + 1e-9:
            pim.integrateMeasurement(acc[j], gyr[j], t_imu[j + 1] - t_imu[j])
            j += 1
        return j

    prm = gtsam.ISAM2Params()
    prm.setFactorization("QR")  # its Cholesky calls the IMU graph indeterminate (4.3.0)
    # relinearize less often than the default 0.1: half the time, the same path (30 min drive:
    # 23.3 → 11.7 s, RMS 0.445 m both)
    prm.setRelinearizeThreshold(0.5)
    isam = gtsam.ISAM2(prm)
    state = gtsam.NavState(_pose(gtsam, r_nb[0], pos_imu[0]), np.zeros(3))
    bias = zero_bias
    pim = gtsam.PreintegratedImuMeasurements(p, bias)
    j = integrate(pim, 0, 0)
    for k in range(n):
        pim.resetIntegrationAndSetBias(bias)
        if k:
            j = integrate(pim, j, k)
            state = pim.predict(state, bias)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for f in keyframe_factors(k, pim):
            graph.add(f)
        values.insert(X(k), state.pose())
        values.insert(V(k), state.velocity())
        values.insert(B(k), bias)
        isam.update(graph, values)
        # the newest keyframe only (the whole estimate each step would cost O(n²))
        state = gtsam.NavState(
            isam.calculateEstimatePose3(X(k)), isam.calculateEstimateVector(V(k))
        )
        bias = isam.calculateEstimateConstantBias(B(k))
    est = isam.calculateEstimate()
    pos = np.empty((n, 3))
    for k in range(n):
        pose = est.atPose3(X(k))
        pos[k] = pose.translation() + pose.rotation().matrix() @ axle_b
    return {"t_ns": imu.t_ns[0] + np.round(keys_t * 1e9).astype(np.int64), "pos_n_m": pos}


def _pose(gtsam, r: Rotation, t: np.ndarray):
    return gtsam.Pose3(gtsam.Rot3(r.as_matrix()), np.asarray(t, float))


def accuracy(t_ns, pos, gt, outages_s, t0_ns) -> tuple[float, float]:
    """(horizontal RMS m outside the outages, worst outage max error as % of its distance)."""
    ref = np.stack([np.interp(t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    h = np.hypot(*(pos[:, :2] - ref).T)
    ts = (t_ns - t0_ns) * 1e-9
    inside = np.zeros(len(ts), bool)
    worst = 0.0
    for s, dur in outages_s:
        m = (ts >= s) & (ts < s + dur)
        inside |= m
        g = (gt.t_ns >= t0_ns + s * 1e9) & (gt.t_ns < t0_ns + (s + dur) * 1e9)
        dist = float(np.sum(np.linalg.norm(np.diff(gt.pos_n_m[g][:, :2], axis=0), axis=1)))
        if m.any() and dist > 0:
            worst = max(worst, 100 * float(h[m].max()) / dist)
    return float(np.sqrt(np.mean(h[~inside] ** 2))), worst


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=7, help="not bench_formats' seed: held out")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    _gtsam()
    from navtool.io import Mapping, read_recording, write_recording
    from navtool.io.writers.convert import to_rosbag2
    from navtool.nav import fuse
    from navtool.sim import sim_truth, simulate

    sim = simulate("drive", seed=a.seed, duration_s=a.minutes * 60, n_outages=10)
    truth = sim_truth(sim)
    outs = truth["extra"]["outages_s"]
    gt = sim.references["/ground_truth/odom"]
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        log = to_rosbag2(write_recording(sim, d / "drive.mcap"), d / "bag", "mcap")
        m = Mapping()
        m.skip = ("reference",)
        rec = read_recording(log, m)  # the factor graph's input, preloaded (untimed)
        cmd = [sys.executable, "-m", "navtool", "fuse", str(log), "-o", str(d / "out.mcap")]
        subprocess.run(cmd, check=True, capture_output=True)  # numba's cache warm
        ours, theirs = [], []
        for _ in range(max(a.repeat, 1)):
            t = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True)
            ours.append(time.perf_counter() - t)
            if r.returncode not in (0, 1):
                sys.exit(r.stderr.strip().splitlines()[-1])
            t = time.perf_counter()
            fg = factor_graph(rec, truth)
            theirs.append(time.perf_counter() - t)
        sm = fuse(rec).solutions["smoothed"]  # the same estimate as the CLI's, for accuracy
    t0 = sim.imu.t_ns[0]
    acc_ours = accuracy(sm.t_ns, sm.pos_n_m, gt, outs, t0)
    acc_fg = accuracy(fg["t_ns"], fg["pos_n_m"], gt, outs, t0)
    print(f"{a.minutes:.0f} min drive (seed {a.seed}), rosbag2 MCAP directory, {len(outs)} outages")
    print(
        f"  navtool fuse DIR -o OUT (whole process)   {min(ours):6.2f} s [{max(ours):.2f}]  "
        f"RMS outside {acc_ours[0]:.2f} m, worst outage {acc_ours[1]:.2f} % of distance"
    )
    print(
        f"  GTSAM iSAM2 on preloaded arrays           {min(theirs):6.2f} s [{max(theirs):.2f}]  "
        f"RMS outside {acc_fg[0]:.2f} m, worst outage {acc_fg[1]:.2f} % of distance"
    )
    print(f"  ratio navtool / GTSAM {min(ours) / min(theirs):.2f} (goal ≤ 1.0)")


if __name__ == "__main__":
    main()
