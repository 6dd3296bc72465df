"""KITTI raw OXTS drives (``oxts/timestamps.txt`` + ``data/NNNNNNNNNN.txt``, the development
kit's 30-field packets): written from a simulated drive as the RT3003 logs them, read back,
fused against the simulator's truth; damaged drives are one line."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navtool.errors import InputError
from navtool.geodesy import enu_to_geodetic
from navtool.io import read_recording
from navtool.nav import FuseConfig, fuse
from navtool.sim import simulate

G = 9.80665


def _write_oxts(root, rec, step=1, gravity=True, pos_acc=0.05):
    """The drive's packets at every ``step``-th IMU sample: the truth's pose and velocity,
    the IMU's specific force (or, ``gravity=False``, with gravity taken out as some exports
    have it) and rates, FLU as the RT3003's x forward / y left / z up."""
    gt = rec.references["/ground_truth/odom"]
    imu = rec.imu
    t = imu.t_ns[::step]
    pos = np.stack([np.interp(t, gt.t_ns, gt.pos_n_m[:, i]) for i in range(3)], 1)
    vel = np.stack([np.interp(t, gt.t_ns, gt.vel_n_mps[:, i]) for i in range(3)], 1)
    rot = Rotation.from_quat(gt.quat_nb_xyzw)
    from scipy.spatial.transform import Slerp

    r = Slerp(gt.t_ns.astype(float), rot)(t.astype(float))
    ypr = r.as_euler("ZYX")
    lat, lon, alt = enu_to_geodetic(pos, gt.origin)
    acc = np.asarray(imu.accel_b_mps2)[::step].copy()
    if not gravity:
        acc -= r.inv().apply([0.0, 0.0, G])
    gyr = np.asarray(imu.gyro_b_rps)[::step]
    d = root / "oxts"
    (d / "data").mkdir(parents=True)
    lines = []
    for i, ti in enumerate(t.tolist()):
        dt = datetime.fromtimestamp(ti // 1_000_000_000, tz=timezone.utc)
        lines.append(dt.strftime("%Y-%m-%d %H:%M:%S") + f".{ti % 1_000_000_000:09d}")
        v = [lat[i], lon[i], alt[i], ypr[i, 2], ypr[i, 1], ypr[i, 0], vel[i, 1], vel[i, 0],
             0, 0, vel[i, 2], *acc[i], *acc[i], *gyr[i], *gyr[i], pos_acc, 0.02, 4, 10, 5, 5,
             6]  # fmt: skip
        (d / "data" / f"{i:010d}.txt").write_text(" ".join(f"{x:.12g}" for x in v) + "\n")
    (d / "timestamps.txt").write_text("\n".join(lines) + "\n")
    return root


@pytest.mark.parametrize("gravity", [True, False])
def test_kitti_drive_reads_and_fuses_against_the_truth(tmp_path, gravity):
    """A 60 s drive as a KITTI ``extract`` folder at 100 Hz: its IMU, positions (the RT3003's
    blended solution, said), velocities and the pose reference read back to the packets'
    precision; with the accelerations given without gravity the specific force is rebuilt
    from roll/pitch (to 1e-6 m/s²). Fused on the drive's own folder, its 100 Hz positions one
    per epoch (all of them: 44 m RMS): within 0.1 m of the truth (measured 0.05 m)."""
    rec = simulate("drive", seed=5, duration_s=60, n_outages=0)
    drive = _write_oxts(tmp_path / "2011_09_26_drive_0001_extract", rec, gravity=gravity)
    r = read_recording(drive)
    assert len(r.imu) == len(rec.imu)
    np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns)
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-6)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-9)
    assert np.allclose(np.sqrt(r.gnss.pos_cov_m2[:, 0, 0]), 0.05)
    notes = " ".join(r.provenance["notes"])
    assert "KITTI OXTS" in notes and "blended GPS/INS" in notes
    assert ("without gravity" in notes) == (not gravity)
    ref = r.references["/ground_truth/odom"]
    gt = rec.references["/ground_truth/odom"]
    np.testing.assert_allclose(
        ref.pos_n_m[::10], gt.pos_n_m[: len(ref.pos_n_m[::10])] - gt.pos_n_m[0], atol=0.01
    )
    # the packets' positions are the simulated car's reference point (its rear axle): the
    # antenna's lever arm there (a KITTI drive's are the unit's own: its lever arm)
    res = fuse(r, FuseConfig().with_vehicle(gnss_lever_m=(0.0, 0.0, 0.0)))
    assert any("fixes at 100 Hz" in w for w in res.warnings)
    sol = res.solutions["fused"]
    e = sol.pos_n_m[:, :2] - np.stack(
        [np.interp(sol.t_ns, ref.t_ns, ref.pos_n_m[:, i]) for i in range(2)], 1
    )
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.1


def test_damaged_kitti_drive_is_one_line(tmp_path, cli):
    rec = simulate("drive", seed=5, duration_s=5, n_outages=0)
    drive = _write_oxts(tmp_path / "d", rec, step=10)
    sorted((drive / "oxts" / "data").glob("*.txt"))[-1].unlink()  # a packet lost
    r = cli("info", drive)
    assert r.code == 2 and "timestamps.txt" in r.err and "incomplete" in r.err
    assert len(r.err.strip().splitlines()) == 1
    (drive / "oxts" / "timestamps.txt").write_text("yesterday\n")
    with pytest.raises(InputError, match="not a KITTI stamp"):
        read_recording(drive)
