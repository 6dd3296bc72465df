"""MAVLink telemetry logs (.tlog, QGroundControl's and Mission Planner's): a simulated
flight written as a ground station records it — each packet encoded by pymavlink after its
arrival time — read back by navtool through pymavlink's own reader and fused. It was "not a
log navtool reads"."""

from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np
import pytest
from conftest import truth_rms

pytest.importorskip("pymavlink")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from navtool.io import read_recording  # noqa: E402
from navtool.nav import fuse  # noqa: E402
from navtool.sim import simulate  # noqa: E402

FRD = np.array([1.0, -1.0, -1.0])
BOOT_BEFORE_NS = 20_000_000_000  # the autopilot booted 20 s before the recording
LINK_LATENCY_US = 35_000


def _write_tlog(path, rec, imu_kind: str = "HIGHRES_IMU", system_time: bool = True):
    """The station's view: the vehicle (system 1) sends its IMU, GPS_RAW_INT,
    SCALED_PRESSURE, HEARTBEAT (MAV_TYPE_QUADROTOR) and SYSTEM_TIME; the station (255) its
    own HEARTBEAT."""
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    boot = int(rec.imu.t_ns[0]) - BOOT_BEFORE_NS
    out = []  # (arrival µs, packet)

    def add(t_ns, link, msg):
        out.append((t_ns // 1000 + LINK_LATENCY_US, msg.pack(link)))

    imu, mag = rec.imu, rec.mag
    field = np.stack([np.interp(imu.t_ns, mag.t_ns, mag.field_b_T[:, k]) for k in range(3)], 1)
    for i, t in enumerate(imu.t_ns.tolist()):
        a, w, m = imu.accel_b_mps2[i] * FRD, imu.gyro_b_rps[i] * FRD, field[i] * FRD
        if imu_kind == "HIGHRES_IMU":
            msg = veh.highres_imu_encode(
                (t - boot) // 1000, *a, *w, *(m * 1e4), 0, 0, 0, 25, 0x1FFF
            )
        else:  # ArduPilot's RAW_IMU: mG, mrad/s, mgauss
            a, w, m = (np.round(x) for x in (a / 9.80665 * 1000, w * 1000, m * 1e7))
            msg = veh.raw_imu_encode((t - boot) // 1000, *map(int, a), *map(int, w), *map(int, m))
        add(t, veh, msg)
    g = rec.gnss
    for i, t in enumerate(g.t_ns.tolist()):
        sig = float(np.sqrt(g.pos_cov_m2[i][0, 0]))
        msg = veh.gps_raw_int_encode(
            (t - boot) // 1000, 3, int(round(g.lat_deg[i] * 1e7)), int(round(g.lon_deg[i] * 1e7)),
            int(round(g.alt_m[i] * 1000)), 120, 180, 65535, 65535, 11,
            h_acc=int(round(sig * np.sqrt(2) * 1000)), v_acc=int(round(2 * sig * 1000)),
        )  # fmt: skip
        add(t, veh, msg)
    if rec.baro is not None:  # SCALED_PRESSURE: hPa
        for i, t in enumerate(rec.baro.t_ns.tolist()):
            hpa = float(rec.baro.pressure_pa[i]) / 100.0
            add(t, veh, veh.scaled_pressure_encode((t - boot) // 1_000_000, hpa, 0.0, 2000))
    for t in range(int(imu.t_ns[0]), int(imu.t_ns[-1]), 1_000_000_000):
        add(t, veh, veh.heartbeat_encode(2, 12, 0, 0, 4))
        add(t, gcs, gcs.heartbeat_encode(6, 8, 0, 0, 0))
        if system_time:
            add(t, veh, veh.system_time_encode(t // 1000, (t - boot) // 1_000_000))
    out.sort(key=lambda x: x[0])
    path.write_bytes(b"".join(struct.pack(">Q", us) + bytes(p) for us, p in out))


@pytest.fixture(scope="module")
def flight():
    return simulate("flight", seed=4, duration_s=120, n_outages=0, imu_rate_hz=50)


@pytest.mark.parametrize("imu_kind", ["HIGHRES_IMU", "RAW_IMU"])
def test_tlog_reads_its_vehicle_and_fuses(tmp_path, flight, imu_kind):
    """FRD → FLU, mG/mrad/s/mgauss (ArduPilot's RAW_IMU) or SI/gauss (PX4's HIGHRES_IMU),
    the boot clock on UTC by SYSTEM_TIME (not the arrival times: 35 ms of latency), the
    station's own HEARTBEAT not the vehicle's type; fused as well as its own streams."""
    path = tmp_path / "flight.tlog"
    _write_tlog(path, flight, imu_kind)
    r = read_recording(path)
    np.testing.assert_array_equal(r.imu.t_ns - r.imu.t_ns[0], flight.imu.t_ns - flight.imu.t_ns[0])
    assert abs(int(r.imu.t_ns[0]) - int(flight.imu.t_ns[0])) < 1_000_000
    tol = (1e-5, 1e-5) if imu_kind == "HIGHRES_IMU" else (9.80665e-3, 1e-3)
    np.testing.assert_allclose(r.imu.accel_b_mps2, flight.imu.accel_b_mps2, atol=tol[0])
    np.testing.assert_allclose(r.imu.gyro_b_rps, flight.imu.gyro_b_rps, atol=tol[1])
    assert r.mag is not None and np.allclose(np.linalg.norm(r.mag.field_b_T, axis=1).mean(),
                                             np.linalg.norm(flight.mag.field_b_T, axis=1).mean(),
                                             rtol=0.01)  # fmt: skip
    np.testing.assert_allclose(r.gnss.lat_deg, flight.gnss.lat_deg, atol=1e-7)
    np.testing.assert_allclose(r.gnss.alt_m, flight.gnss.alt_m, atol=1e-3)
    np.testing.assert_allclose(
        r.gnss.pos_cov_m2[:, 0, 0], flight.gnss.pos_cov_m2[:, 0, 0], rtol=1e-3
    )
    assert r.metadata["navtool.vehicle"]["kind"] == "drone"
    np.testing.assert_allclose(r.baro.pressure_pa, flight.baro.pressure_pa, rtol=1e-6)
    res = fuse(r)
    assert res.counts["height"]["used"] > 1000  # (its barometer: the drone's altimeter)
    assert any('kind = "drone"' in x for x in res.warnings)
    own = fuse(replace(flight, wheel=None))
    assert truth_rms(res, flight) < 1.2 * truth_rms(own, flight) + 0.2


def test_tlog_without_system_time_and_a_slow_imu_are_said(tmp_path, flight):
    """Without SYSTEM_TIME the arrival times put the boot clock on UTC (said); an IMU at the
    telemetry's 2 Hz is too slow for a strapdown (said, with the vehicle's own log to use)."""
    path = tmp_path / "a.tlog"
    _write_tlog(path, flight, system_time=False)
    r = read_recording(path)
    assert any("arrival times" in n for n in r.provenance["notes"])
    lag = int(r.imu.t_ns[0]) - int(flight.imu.t_ns[0])
    assert abs(lag - LINK_LATENCY_US * 1000) < 1_000_000  # the latency is in them
    slow = replace(flight, imu=flight.imu.select(np.arange(0, len(flight.imu), 25)))
    path = tmp_path / "slow.tlog"
    _write_tlog(path, slow)
    r = read_recording(path)
    assert any("2.0 Hz" in n and "too slow for a strapdown" in n for n in r.provenance["notes"])


def test_damaged_and_empty_tlogs_exit_2(tmp_path, cli, flight):
    path = tmp_path / "flight.tlog"
    _write_tlog(path, flight)
    data = path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 7])  # cut inside a packet
    r = cli("info", cut)
    assert r.code == 0, r.err  # the packets before the cut
    empty = tmp_path / "gcs.tlog"
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    pk = bytes(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs))
    empty.write_bytes(b"".join(struct.pack(">Q", 1_767_225_600_000_000 + k) + pk for k in range(5)))
    r = cli("fuse", empty, "-o", tmp_path / "x.mcap")
    assert r.code == 2 and "Traceback" not in r.err
    assert "without IMU" in r.err and "gcs.tlog" in r.err
