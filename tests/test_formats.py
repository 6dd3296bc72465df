"""Autopilot and receiver logs: PX4 ULog (a real flight log), ArduPilot DataFlash and NMEA 0183
(written here from a simulated drive with the formats' own encoders, read back and compared
with what was written), and files navtool does not read (one line, exit 2)."""

from __future__ import annotations

import datetime as dt
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from navtool.io import read_recording
from navtool.nav import fuse
from navtool.sim import simulate

DATA = Path(__file__).parent / "data"
ULOG = DATA / "px4_ulog_small" / "sample_log_small.ulg"


def test_px4_ulog_info_and_ingest(cli, tmp_path):
    r = cli("info", ULOG)
    assert r.code == 0, r.err
    lines = {}
    for ln in r.out.splitlines():
        if ln.strip():
            lines.setdefault(ln.split()[0], ln.split())
    assert lines["imu"][1] == "sensor_combined" and lines["imu"][3] == "1298"
    assert lines["mag"][3] == "319" and lines["gnss"][3] == "32"
    out = tmp_path / "u.mcap"
    assert cli("ingest", ULOG, "-o", out).code == 0
    rec = read_recording(out)
    assert (len(rec.imu), len(rec.mag), len(rec.gnss)) == (1298, 319, 32)
    # FRD → FLU: the resting accelerometer reads +g on z; SI units
    a = np.asarray(rec.imu.accel_b_mps2)
    assert 9.5 < np.median(a[:, 2]) < 10.0 and np.abs(np.median(a[:, :2], axis=0)).max() < 0.5
    assert np.abs(np.asarray(rec.imu.gyro_b_rps)).max() < 1.0  # rad/s, not deg/s
    b = np.linalg.norm(np.asarray(rec.mag.field_b_T), axis=1)
    assert 2e-5 < np.median(b) < 8e-5  # tesla (Trondheim ≈ 52 µT; gauss × 1e-4)
    g = rec.gnss
    assert np.all(g.has_fix) and abs(g.lat_deg[0] - 63.4170622) < 1e-7
    assert abs(g.alt_m[0] - 66.814) < 1e-3  # mm → m
    # stamps on UTC from the receiver's time: 2021-04-21
    t0 = dt.datetime.fromtimestamp(int(g.t_ns[0]) // 10**9, dt.timezone.utc)
    assert t0.date() == dt.date(2021, 4, 21)
    assert np.all(np.isfinite(g.vel_n_mps))
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    assert 1.0 < np.median(sig) < 5.0  # eph, m


def test_px4_ulog_stamped_on_utc_already(cli, tmp_path):
    """A simulator's ULog whose uORB stamps are UTC already (timestamp = time_utc_usec): not
    "no GNSS UTC time: stamps are relative to the autopilot's boot" (an offset of 0 was taken
    for none); stamps on 2024-03-18, and it fuses."""
    path = DATA / "px4_ulog_sitl_utc" / "sample_px4_events.ulg"
    r = cli("info", path)
    assert r.code == 0 and "no GNSS UTC time" not in r.err
    rec = read_recording(path)
    t0 = dt.datetime.fromtimestamp(int(rec.imu.t_ns[0]) // 10**9, dt.timezone.utc)
    assert t0.date() == dt.date(2024, 3, 18)
    assert np.abs(rec.gnss.t_ns[0] - rec.imu.t_ns[0]) < 2e9  # one clock: within the log's 1 s
    r = cli("fuse", path, "-o", tmp_path / "f.mcap")
    assert r.code == 0
    # a quadrotor (MAV_TYPE 2): its IMU at its centre, held there — not "the IMU lever arm is
    # not observable" with a car's 1.2 m prior
    assert 'kind = "drone"' in r.err and "IMU taken at its centre" in r.err
    assert "IMU lever arm" not in r.err
    # its barometer (vehicle_air_data.baro_pressure_pa, 20 Hz) holds the drone's height
    assert rec.baro is not None and len(rec.baro) == 623
    assert 90_000 < float(np.median(rec.baro.pressure_pa)) < 100_000  # (Zurich, 488 m)
    assert "height    used" in r.out


def _sim_fixes():
    rec = simulate("drive", seed=4, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.1)
    return rec, rec.gnss


def _nmea_text(g, with_gst: bool = True, quality=None) -> bytes:
    """``quality``: GGA fix quality per fix (default 1, autonomous)."""
    from pynmeagps import NMEAMessage

    out = []
    sep = 47.0  # geoid separation written; the reader adds it back
    for i in range(len(g)):
        t = dt.datetime.fromtimestamp(int(g.t_ns[i]) * 1e-9, dt.timezone.utc)
        hms = t.time()
        lat, lon, alt = float(g.lat_deg[i]), float(g.lon_deg[i]), float(g.alt_m[i])
        v = np.asarray(g.vel_n_mps[i])
        spd = float(np.hypot(v[0], v[1])) / (1852 / 3600)
        cog = float(np.degrees(np.arctan2(v[0], v[1])) % 360)
        out.append(
            NMEAMessage(
                "GP",
                "RMC",
                0,
                time=hms,
                status="A",
                lat=lat,
                NS="N",
                lon=lon,
                EW="E",
                spd=spd,
                cog=cog,
                date=t.date(),
            ).serialize()
        )
        out.append(
            NMEAMessage(
                "GP",
                "GGA",
                0,
                time=hms,
                lat=lat,
                NS="N",
                lon=lon,
                EW="E",
                quality=1 if quality is None else int(quality[i]),
                numSV=int(g.num_sats[i]),
                HDOP=0.9,
                alt=alt - sep,
                altUnit="M",
                sep=sep,
                sepUnit="M",
            ).serialize()
        )
        if with_gst:
            out.append(
                NMEAMessage(
                    "GP",
                    "GST",
                    0,
                    time=hms,
                    rangeRms=1.0,
                    stdMajor=2.0,
                    stdMinor=2.0,
                    orient=0.0,
                    stdLat=2.0,
                    stdLong=2.0,
                    stdAlt=3.0,
                ).serialize()
            )
    return b"".join(out)


def test_nmea_log_read_back(tmp_path):
    rec, g = _sim_fixes()
    path = tmp_path / "drive.nmea"
    path.write_bytes(_nmea_text(g))
    r = read_recording(path)
    n = r.gnss
    assert len(n) == len(g)
    np.testing.assert_array_equal(n.t_ns, g.t_ns)  # UTC date (RMC) + time of day (GGA)
    # NMEA carries 5 decimals of arc minutes: 2 cm
    np.testing.assert_allclose(n.lat_deg, g.lat_deg, atol=2e-7)
    np.testing.assert_allclose(n.lon_deg, g.lon_deg, atol=3e-7)
    np.testing.assert_allclose(n.alt_m, g.alt_m, atol=0.06)  # MSL + separation = ellipsoid
    cov = np.asarray(n.pos_cov_m2)
    np.testing.assert_allclose(cov[:, 0, 0], 4.0)
    np.testing.assert_allclose(cov[:, 2, 2], 9.0)
    v, v0 = np.asarray(n.vel_n_mps)[:, :2], np.asarray(g.vel_n_mps)[:, :2]
    assert np.max(np.abs(v - v0)) < 0.05  # knots to 0.1 kn… to a few cm/s
    # next to an IMU log: the NMEA fixes are the GNSS stream of the pair
    from navtool.io import write_recording
    from navtool.model import replace

    imu_only = tmp_path / "imu.mcap"
    write_recording(replace(rec, gnss=None), imu_only)
    both = read_recording([imu_only, path])
    assert both.imu is not None and len(both.gnss) == len(g)
    # without GST: σ from HDOP, said so
    p2 = tmp_path / "nogst.nmea"
    p2.write_bytes(_nmea_text(g, with_gst=False))
    n2 = read_recording(p2).gnss
    np.testing.assert_allclose(np.sqrt(np.asarray(n2.pos_cov_m2)[:, 0, 0]), 0.9 * 2.0)
    # … and from the fix quality: an RTK fixed fix (4) is centimetres, a float one (5)
    # decimetres, a DGPS one 0.7 m per HDOP; 6 (the receiver dead-reckoning) is no GNSS fix
    q = np.resize([4, 5, 2, 6], len(g))
    p3 = tmp_path / "rtk.nmea"
    p3.write_bytes(_nmea_text(g, with_gst=False, quality=q))
    r3 = read_recording(p3)
    n3 = r3.gnss
    sig = np.sqrt(np.asarray(n3.pos_cov_m2)[:, 0, 0])
    for qq, want in ((4, 0.015), (5, 0.2), (2, 0.7)):
        np.testing.assert_allclose(sig[q == qq], 0.9 * want)
    assert np.all(np.asarray(n3.status)[q == 4] == 2) and not n3.has_fix[q == 6].any()
    notes = " ".join(r3.provenance["notes"])
    assert "RTK fixed 0.015 m" in notes and "quality 6–8" in notes, notes


def _dataflash(
    path: Path, rec, layout: str = "TimeUS", firmware: str | None = None, build: int | None = None
) -> None:
    """A DataFlash log as ArduPilot writes it: FMT records, then IMU, MAG, GPS, GPA
    (formats of AP_Logger's LogStructure.h; FRD body, NED, milligauss, GPS week time).
    ``layout="TimeMS"``: older firmware (ArduCopter 3.x): ms since boot, no instance field,
    the GPS record's TimeMS the GPS time of week with Week, no GPA. ``firmware``: a MSG
    record first ("ArduCopter V4.5.1 (…)"); ``build``: a VER record with that build type."""
    if layout == "TimeMS":
        fmts = {
            "IMU": (129, "Iffffff", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
            "MAG": (130, "Ihhh", "TimeMS,MagX,MagY,MagZ"),
            "GPS": (
                131,
                "BIHBcLLeeEef",
                "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ",
            ),
        }
    else:
        fmts = {
            "IMU": (129, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
            "MAG": (130, "QBhhh", "TimeUS,I,MagX,MagY,MagZ"),
            "GPS": (
                131,
                "QBBIHBcLLeffff",
                "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw",
            ),
            "GPA": (132, "QBCCCC", "TimeUS,I,VDop,HAcc,VAcc,SAcc"),
        }
        if getattr(rec, "baro", None) is not None:  # (AP_Baro's record, its first fields)
            fmts["BARO"] = (135, "QBffc", "TimeUS,I,Alt,Press,Temp")
    if firmware is not None:
        fmts["MSG"] = (133, "Z", "Message") if layout == "TimeMS" else (133, "QZ", "TimeUS,Message")
    if build is not None:
        fmts["VER"] = (134, "QBB", "TimeUS,BT,BU")
    code = {
        "Z": "64s",
        "Q": "Q",
        "B": "B",
        "f": "f",
        "h": "h",
        "I": "I",
        "H": "H",
        "c": "h",
        "L": "i",
        "e": "i",
        "C": "H",
        "E": "I",
    }
    buf = bytearray()
    for name, (tid, fmt, cols) in fmts.items():
        length = 3 + struct.calcsize("<" + "".join(code[c] for c in fmt))
        buf += struct.pack(
            "<BBBBB4s16s64s",
            0xA3,
            0x95,
            0x80,
            tid,
            length,
            name.encode(),
            fmt.encode(),
            cols.encode(),
        )

    def rec_(name, *vals):
        tid, fmt, _ = fmts[name]
        nonlocal buf
        buf += struct.pack("<BBB", 0xA3, 0x95, tid)
        buf += struct.pack("<" + "".join(code[c] for c in fmt), *vals)

    boot = int(rec.imu.t_ns[0]) - 5_000_000_000  # the autopilot booted 5 s before
    frd = np.array([1, -1, -1])
    a, w = np.asarray(rec.imu.accel_b_mps2) * frd, np.asarray(rec.imu.gyro_b_rps) * frd
    mg = np.asarray(rec.mag.field_b_T) * frd / 1e-7
    gps_epoch = int(dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc).timestamp())
    g = rec.gnss
    events = [(int(t), "IMU", i) for i, t in enumerate(rec.imu.t_ns)]
    events += [(int(t), "MAG", i) for i, t in enumerate(rec.mag.t_ns)]
    events += [(int(t), "GPS", i) for i, t in enumerate(g.t_ns)]
    if "BARO" in fmts:
        events += [(int(t), "BARO", i) for i, t in enumerate(rec.baro.t_ns)]
    old = layout == "TimeMS"
    if firmware is not None:
        rec_("MSG", *(() if old else (0,)), firmware.encode())
    if build is not None:
        rec_("VER", 0, 0, build)
    for t, kind, i in sorted(events):
        us = (t - boot) // 1000
        gps_s = (t // 10**9) - gps_epoch + 18
        wk, sow_ms = gps_s // 604800, (gps_s % 604800) * 1000 + (t % 10**9) // 10**6
        if kind == "IMU":
            rec_("IMU", *((us // 1000,) if old else (us, 0)), *w[i], *a[i])
        elif kind == "MAG":
            rec_("MAG", *((us // 1000,) if old else (us, 0)), *np.round(mg[i]).astype(int))
        elif kind == "BARO":
            rec_("BARO", us, 0, 0.0, float(rec.baro.pressure_pa[i]), 2000)
        elif old:
            v = np.asarray(g.vel_n_mps[i])
            rec_(
                "GPS",
                3,
                sow_ms,
                wk,
                10,
                90,
                round(g.lat_deg[i] * 1e7),
                round(g.lon_deg[i] * 1e7),
                round((g.alt_m[i] - g.alt_m[0]) * 100),
                round(g.alt_m[i] * 100),
                round(float(np.hypot(v[0], v[1])) * 100),
                round(float(np.degrees(np.arctan2(v[0], v[1])) % 360) * 100),
                float(-v[2]),
            )
        else:
            v = np.asarray(g.vel_n_mps[i])
            rec_(
                "GPS",
                us,
                0,
                3,
                sow_ms,
                wk,
                10,
                90,
                round(g.lat_deg[i] * 1e7),
                round(g.lon_deg[i] * 1e7),
                round(g.alt_m[i] * 100),
                float(np.hypot(v[0], v[1])),
                float(np.degrees(np.arctan2(v[0], v[1])) % 360),
                float(-v[2]),
                0.0,
            )
            rec_("GPA", us, 0, 120, 283, 300, 10)
    path.write_bytes(bytes(buf))


def test_ardupilot_dataflash_read_back(tmp_path):
    pytest.importorskip("pymavlink")
    rec, g = _sim_fixes()
    path = tmp_path / "00000042.BIN"
    _dataflash(path, rec)
    r = read_recording(path)
    assert len(r.imu) == len(rec.imu) and len(r.mag) == len(rec.mag) and len(r.gnss) == len(g)
    # the boot clock put on UTC through the GPS week time: the stamps come back to the µs
    np.testing.assert_allclose((r.imu.t_ns - rec.imu.t_ns).astype(float), 0.0, atol=1000)
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-5)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-6)
    np.testing.assert_allclose(r.mag.field_b_T, rec.mag.field_b_T, atol=1e-7)  # 1 mG steps
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1.1e-7)
    np.testing.assert_allclose(r.gnss.alt_m, g.alt_m, atol=0.01)
    np.testing.assert_allclose(
        np.sqrt(np.asarray(r.gnss.pos_cov_m2)[:, 0, 0]), 2.83 / np.sqrt(2), atol=1e-3
    )
    np.testing.assert_allclose(r.gnss.vel_n_mps, g.vel_n_mps, atol=1e-4)


def test_ardupilot_dataflash_barometer_holds_a_drones_height(tmp_path):
    """A copter's DataFlash log with its BARO records (Press, Pa): read as the barometer and
    fused as the drone's altimeter — the height within decimetres of the truth, where the
    fixes' heights alone leave it metres off."""
    pytest.importorskip("pymavlink")
    rec = simulate("flight", seed=2, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.1)
    path = tmp_path / "00000007.BIN"
    _dataflash(path, replace(rec, wheel=None), build=2)  # (VER BU 2: Copter)
    r = read_recording(path)
    np.testing.assert_allclose(r.baro.pressure_pa, rec.baro.pressure_pa, rtol=1e-6)
    res = fuse(r)
    assert res.counts["height"]["used"] > 1000
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ez = sol.pos_n_m[:, 2] - np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, 2])
    assert np.sqrt(np.mean((ez - np.median(ez)) ** 2)) < 0.4  # (measured 0.14 m; fixes: 0.84)


def test_ardupilot_dataflash_old_timems_layout(tmp_path):
    """Older firmware's layout (a real ArduCopter log: IMU 6223, MAG 1245, GPS 675 records)
    read nothing ("a DataFlash log without IMU or GPS messages"): every record was dropped
    as a damaged TimeUS. Driven by the FMT records now: ms since boot, the GPS record's
    TimeMS as the GPS time of week with Week, its boot time from the records around it."""
    pytest.importorskip("pymavlink")
    rec, g = _sim_fixes()
    path = tmp_path / "old.BIN"
    _dataflash(path, rec, layout="TimeMS")
    r = read_recording(path)
    assert len(r.imu) == len(rec.imu) and len(r.mag) == len(rec.mag) and len(r.gnss) == len(g)
    # ms ticks; the boot clock onto UTC from GPS records stamped by the IMU records before
    # them (one IMU period at most)
    dt_imu = float(np.median(np.diff(rec.imu.t_ns)))
    err = (r.imu.t_ns - rec.imu.t_ns).astype(float)
    assert np.abs(err - np.median(err)).max() <= 1.0e6 and abs(np.median(err)) <= dt_imu
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-5)
    np.testing.assert_allclose(r.mag.field_b_T, rec.mag.field_b_T, atol=1e-7)
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1.1e-7)
    np.testing.assert_allclose(r.gnss.alt_m, g.alt_m, atol=0.01)
    np.testing.assert_allclose(r.gnss.vel_n_mps[:, :2], g.vel_n_mps[:, :2], atol=0.01)
    gt = (r.gnss.t_ns - g.t_ns).astype(float)
    assert np.abs(gt).max() <= dt_imu + 1e6


def test_autopilot_logs_say_what_vehicle_they_are(tmp_path):
    """A multirotor or a plane in smooth flight turns about its horizontal axes no faster
    than a car: "auto" took the shared PX4 log (a VTOL, MAV_TYPE 22) for a car, whose
    no-sideslip constraint would have held its sideways and vertical velocity at zero through
    an outage. The log's own word decides now: PX4 MAV_TYPE, ArduPilot's firmware (MSG) or
    build type (VER); a rover is a ground vehicle; the user's [vehicle] kind still wins."""
    pytest.importorskip("pymavlink")
    from dataclasses import replace

    from conftest import ULOG

    from navtool.nav import FuseConfig, fuse

    r = read_recording(ULOG)
    assert r.metadata["navtool.vehicle"]["kind"] == "drone"
    assert "MAV_TYPE 22" in r.metadata["navtool.vehicle"]["source"]
    res = fuse(r)
    said = [w for w in res.warnings if 'fused as [vehicle] kind = "drone"' in w]
    assert len(said) == 1 and res.counts["nhc"]["used"] == 0
    assert not any("mounted" in w for w in res.warnings)  # no mounting screen for a drone
    cfg = FuseConfig()
    car = fuse(r, replace(cfg, vehicle=replace(cfg.vehicle, kind="car")))
    assert not any("fused as [vehicle] kind" in w for w in car.warnings)
    rec, _ = _sim_fixes()
    for layout, kw, kind in (
        ("TimeUS", {"firmware": "ArduCopter V4.5.1 (2ee7f3e6)"}, "drone"),
        ("TimeMS", {"firmware": "APM:Rover V2.50"}, "robot"),
        ("TimeUS", {"firmware": "ArduPlane V4.4.0"}, "drone"),
        ("TimeUS", {"build": 1}, "robot"),
        ("TimeUS", {"build": 2}, "drone"),
        ("TimeUS", {"firmware": "Frame: QUAD/X"}, None),
        ("TimeUS", {}, None),
    ):
        path = tmp_path / f"{layout}_{len(kw)}_{kind}.BIN"
        _dataflash(path, rec, layout=layout, **kw)
        got = read_recording(path).metadata.get("navtool.vehicle", {}).get("kind")
        assert got == kind, (kw, got)


@pytest.mark.parametrize(
    "name, data, says",
    [
        ("drive.zip", b"PK\x03\x04" + bytes(100), "zip archive"),
        ("drive.dat", bytes(range(256)) * 4, "unknown format"),
        ("drive.json", b'{"imu": []}', "JSON"),
        ("drive.bin", b"\x00\x01garbage" * 50, "unknown format"),
    ],
)
def test_unsupported_files_are_named_with_what_is_supported(cli, tmp_path, name, data, says):
    p = tmp_path / name
    p.write_bytes(data)
    r = cli("info", p)
    assert r.code == 2 and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1
    assert str(p) in r.err and says in r.err and "supported: ROS 1 bag" in r.err
    assert "ULog" in r.err and "NMEA" in r.err and "DataFlash" in r.err


def test_nmea_garbled_lines_are_left_out_and_said(tmp_path):
    """A digit changed in a GGA position (its checksum no longer matches: the fix would move
    silently) and a GGA cut after its longitude under a valid checksum: the first line is
    unreadable, the second's fix left out; both said in notes, the other fixes kept."""
    import functools
    import operator

    _, g = _sim_fixes()
    lines = _nmea_text(g).decode().splitlines(keepends=True)
    i = next(k for k, ln in enumerate(lines) if ln.startswith("$GPGGA") and k > 20)
    lines[i] = lines[i].replace(",45", ",46", 1)  # latitude 45° → 46°, checksum kept
    j = next(k for k, ln in enumerate(lines) if ln.startswith("$GPGGA") and k > i + 20)
    body = ",".join(lines[j][1:].split(",")[:6])  # no quality, satellites, HDOP, altitude
    cs = functools.reduce(operator.xor, body.encode(), 0)
    lines[j] = f"${body}*{cs:02X}\r\n"
    path = tmp_path / "garbled.nmea"
    path.write_text("".join(lines))
    n = read_recording(path)
    notes = " ".join(n.provenance["notes"])
    assert "1 unreadable lines" in notes and "1 fixes with garbled sentences" in notes
    fix = np.isfinite(np.asarray(n.gnss.lat_deg))
    assert len(n.gnss) == len(g) - 1 and fix.sum() == len(g) - 2
    assert np.abs(np.asarray(n.gnss.lat_deg)[fix] - 45.07).max() < 0.05  # no 46° fix


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3", ".csv", ".ulg", ".pos"])
def test_an_image_by_any_name_is_named_as_what_it_is(cli, tmp_path, suffix):
    """A file is recognised by its content: a PNG renamed .bag gave rosbags' "'utf-8' codec
    can't decode byte 0x89"; now every command names what it is and the formats."""
    p = tmp_path / f"picture{suffix}"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    for args in (("info", p), ("fuse", p, "-o", tmp_path / "o.mcap")):
        r = cli(*args)
        assert r.code == 2 and "a PNG image" in r.err and "supported:" in r.err, r.err
        assert "Traceback" not in r.err
    r = cli("info", p, "-m", "xio")  # a CSV mapping does not make it a CSV
    assert r.code == 2 and "a PNG image" in r.err
    r = cli("report", p, "-o", tmp_path / "rep")
    assert r.code == 2 and "a PNG image" in r.err


def _old_px4_ulog(src: Path, dst: Path, drop_sensor_mag: bool = True) -> int:
    """The real ULog rewritten (pyulog's own writer) as older PX4 firmware logged it: the
    magnetometer inside ``sensor_combined`` (``magnetometer_ga[3]``, held between its own
    updates, with ``magnetometer_timestamp_relative``), no ``vehicle_magnetometer``."""
    from pyulog import ULog

    u = ULog(str(src))
    vm = next(d for d in u.data_list if d.name == "vehicle_magnetometer")
    sc = next(d for d in u.data_list if d.name == "sensor_combined")
    fmt = u.message_formats["sensor_combined"]
    fmt.fields = [f for f in fmt.fields if not f[2].startswith("_padding")] + [
        ("float", 3, "magnetometer_ga"),
        ("int32_t", 0, "magnetometer_timestamp_relative"),
    ]
    ts, tm = np.asarray(sc.data["timestamp"]), np.asarray(vm.data["timestamp"])
    k = np.clip(np.searchsorted(tm, ts, side="right") - 1, 0, len(tm) - 1)
    for i in range(3):
        sc.data[f"magnetometer_ga[{i}]"] = np.asarray(vm.data[f"magnetometer_ga[{i}]"], np.float32)[
            k
        ]
    rel = (tm[k].astype(np.int64) - ts.astype(np.int64)).astype(np.int32)
    sc.data["magnetometer_timestamp_relative"] = rel
    sc.field_data = [f for f in sc.field_data if not f.field_name.startswith("_padding")]
    for n in ("magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"):
        sc.field_data.append(ULog._FieldData(n, "float"))
    sc.field_data.append(ULog._FieldData("magnetometer_timestamp_relative", "int32_t"))
    gone = {"vehicle_magnetometer"} | ({"sensor_mag"} if drop_sensor_mag else set())
    u._data_list = [d for d in u._data_list if d.name not in gone]
    u.write_ulog(str(dst))
    return len(np.unique(k))  # the magnetometer updates the rows carry


def test_px4_old_firmware_magnetometer_in_sensor_combined(tmp_path):
    """Older PX4 logs carry the magnetometer in sensor_combined: it was not read, and the
    suggested --topic mag=… did nothing. Read back: the magnetometer's own updates (not the
    held rows), at their own stamps, equal to the newer log's vehicle_magnetometer."""
    pytest.importorskip("pyulog")
    src = Path(__file__).parent / "data" / "px4_ulog_small" / "sample_log_small.ulg"
    new = read_recording(src)
    old = tmp_path / "old.ulg"
    carried = _old_px4_ulog(src, old)
    r = read_recording(old)
    assert r.mag is not None and r.mag.topic == "sensor_combined"
    # every update the rows carry found (a repeated value is a held row), at its own time
    assert abs(len(r.mag) - carried) <= 2 and len(r.mag) > 150
    i = np.searchsorted(new.mag.t_ns, r.mag.t_ns)
    i = np.clip(i, 0, len(new.mag) - 1)
    assert np.median(np.abs(new.mag.t_ns[i] - r.mag.t_ns)) == 0
    np.testing.assert_allclose(r.mag.field_b_T, np.asarray(new.mag.field_b_T)[i], atol=1e-9)
    # named: the old layout even where a sensor_mag exists
    both = tmp_path / "both.ulg"
    _old_px4_ulog(src, both, drop_sensor_mag=False)
    m = tmp_path / "m.toml"
    m.write_text('[topics]\nmag = "sensor_combined"\n')
    from navtool.io.mapping import Mapping

    assert read_recording(both, Mapping.load(m)).mag.topic == "sensor_combined"
    assert read_recording(both).mag.topic == "sensor_mag"


def _ubx(path: Path, rec, cov: bool = False) -> None:
    """A u-blox F9R log written with pyubx2's own generator: NAV-PVT per fix (RTK float and
    fixed alternating), optionally NAV-COV, ESF-RAW per IMU sample (FRD, the F9R's scales)
    and ESF-MEAS speed (type 11), interleaved in time order, the ESF on a 1 ms tick clock."""
    from pyubx2 import GET, UBXMessage

    g, imu, w = rec.gnss, rec.imu, rec.wheel
    frd = np.array([1, -1, -1])

    def fld(v, typ):
        return (int(round(v)) & 0xFFFFFF) | (typ << 24)

    events = [(int(t), "pvt", i) for i, t in enumerate(g.t_ns)]
    events += [(int(t), "imu", i) for i, t in enumerate(imu.t_ns)]
    events += [(int(t), "spd", i) for i, t in enumerate(w.t_ns)]
    buf = bytearray()
    for t, kind, i in sorted(events):
        tag = (t - int(imu.t_ns[0])) // 1_000_000 + 1000
        if kind == "pvt":
            d = dt.datetime.fromtimestamp(t // 10**9, dt.timezone.utc)
            v, c = np.asarray(g.vel_n_mps[i]), np.asarray(g.pos_cov_m2[i])
            buf += UBXMessage(
                "NAV", "NAV-PVT", GET, iTOW=i * 1000, year=d.year, month=d.month, day=d.day,
                hour=d.hour, min=d.minute, second=d.second, nano=t % 10**9, validDate=1,
                validTime=1, fullyResolved=1, fixType=3, gnssFixOk=1, carrSoln=2 if i % 2 else 1,
                numSV=18, lon=float(g.lon_deg[i]), lat=float(g.lat_deg[i]),
                height=round(g.alt_m[i] * 1000), hMSL=round(g.alt_m[i] * 1000),
                hAcc=round(np.sqrt(c[0, 0] + c[1, 1]) * 1000), vAcc=round(np.sqrt(c[2, 2]) * 1000),
                velN=round(v[1] * 1000), velE=round(v[0] * 1000), velD=round(-v[2] * 1000),
                gSpeed=round(np.hypot(v[0], v[1]) * 1000), headMot=0, sAcc=100, headAcc=1.0,
                pDOP=1.2,
            ).serialize()  # fmt: skip
            if cov:
                buf += UBXMessage(
                    "NAV", "NAV-COV", GET, iTOW=i * 1000, version=0, posCovValid=1,
                    velCovValid=1, posCovNN=0.04, posCovNE=0.01, posCovND=0.0, posCovEE=0.09,
                    posCovED=0.0, posCovDD=0.25, velCovNN=0.01, velCovNE=0.0, velCovND=0.0,
                    velCovEE=0.01, velCovED=0.0, velCovDD=0.04,
                ).serialize()  # fmt: skip
        elif kind == "imu":
            a = np.asarray(imu.accel_b_mps2[i]) * frd
            gy = np.degrees(np.asarray(imu.gyro_b_rps[i])) * frd
            pl = struct.pack("<I", 0)
            for typ, val in ((14, gy[0]), (13, gy[1]), (5, gy[2])):
                pl += struct.pack("<II", fld(val / 2**-12, typ), tag)
            for typ, val in ((16, a[0]), (17, a[1]), (18, a[2])):
                pl += struct.pack("<II", fld(val / 2**-10, typ), tag)
            buf += UBXMessage("ESF", "ESF-RAW", GET, payload=pl).serialize()
        else:
            pl = struct.pack("<IHH", tag, 1 << 11, 0) + struct.pack(
                "<I", fld(w.speed_mps[i] / 1e-3, 11)
            )
            buf += UBXMessage("ESF", "ESF-MEAS", GET, payload=pl).serialize()
    path.write_bytes(bytes(buf))


def test_ublox_ubx_nav_pvt_and_esf_read_back(tmp_path):
    """UBX written with pyubx2 and read back: fixes (UTC from NAV-PVT's date), σ from hAcc/
    vAcc (NAV-COV's covariance when present), RTK float/fixed as GBAS, the ESF IMU (FRD →
    FLU, the F9R's 2⁻¹²/2⁻¹⁰ scales) and the speed on the fix clock (the tag clock fitted:
    within 5 ms), and the fusion runs on it."""
    pytest.importorskip("pyubx2")
    rec = simulate("drive", seed=1, duration_s=60, n_outages=0, gnss_vel_sigma_mps=0.1)
    path = tmp_path / "COM3_250708.ubx"
    _ubx(path, rec)
    r = read_recording(path)
    g = rec.gnss
    assert len(r.gnss) == len(g) and np.all(np.asarray(r.gnss.status) == 2)
    assert np.abs(r.gnss.t_ns - g.t_ns).max() == 0
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1.1e-7)  # 1e-7° steps
    np.testing.assert_allclose(r.gnss.alt_m, g.alt_m, atol=1e-3)
    c = np.asarray(g.pos_cov_m2)
    np.testing.assert_allclose(
        np.sqrt(np.asarray(r.gnss.pos_cov_m2)[:, 0, 0]),
        np.sqrt(c[:, 0, 0] + c[:, 1, 1]) / np.sqrt(2),
        atol=1e-3,
    )
    np.testing.assert_allclose(r.gnss.vel_n_mps, g.vel_n_mps, atol=1e-3)
    assert len(r.imu) == len(rec.imu) and len(r.wheel) == len(rec.wheel)
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=2**-10)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=np.radians(2**-12))
    np.testing.assert_allclose(r.wheel.speed_mps, rec.wheel.speed_mps, atol=1e-3)
    assert np.abs(r.imu.t_ns - rec.imu.t_ns).max() < 5e6
    res = __import__("navtool.nav", fromlist=["fuse"]).fuse(r)
    assert res.checks["fused"]["verdict"] == "pass"
    # NAV-COV's covariance, NED → ENU
    _ubx(tmp_path / "cov.ubx", rec, cov=True)
    r2 = read_recording(tmp_path / "cov.ubx")
    np.testing.assert_allclose(
        np.asarray(r2.gnss.pos_cov_m2)[0],
        [[0.09, 0.01, 0], [0.01, 0.04, 0], [0, 0, 0.25]],
        atol=1e-6,
    )


MIXED_UBX = DATA / "pyubx2_ublox_m8_mixed" / "pygpsdata-MIXED.log"


def test_real_ublox_log_opening_with_nmea_is_read_as_ubx(cli, tmp_path):
    """A u-blox receiver's default output: NMEA text first ($GNTXT banner), UBX frames after.
    Read as UBX (it was taken for NMEA and refused: 'no GGA sentence'), its NAV-PVT fixes as
    pyubx2 itself parses them."""
    pyubx2 = pytest.importorskip("pyubx2")
    from navtool.io.sniff import sniff

    assert MIXED_UBX.read_bytes().startswith(b"$GNTXT")
    assert sniff(MIXED_UBX) == "ubx"
    pvt = []
    with open(MIXED_UBX, "rb") as f:
        for _, m in pyubx2.UBXReader(f, protfilter=pyubx2.UBX_PROTOCOL, quitonerror=0):
            if m is not None and m.identity == "NAV-PVT":
                pvt.append(m)
    rec = read_recording(MIXED_UBX)
    g = rec.gnss
    assert len(pvt) == 39 and len(g) == 39
    ok = np.array([m.fixType >= 3 and m.gnssFixOk for m in pvt])
    np.testing.assert_allclose(np.asarray(g.lat_deg)[ok], [m.lat for m in np.array(pvt)[ok]])
    np.testing.assert_allclose(np.asarray(g.alt_m)[ok], [m.height / 1e3 for m in np.array(pvt)[ok]])
    dt_s = np.diff(np.asarray(g.t_ns)) * 1e-9
    np.testing.assert_allclose(dt_s, 1.0, atol=1e-3)  # UTC from NAV-PVT's date and time
    r = cli("fuse", MIXED_UBX, "-o", tmp_path / "x.mcap")
    assert r.code == 2 and "no imu stream" in r.err and "Traceback" not in r.err


def test_ubx_with_esf_but_no_fix_time_says_so(tmp_path, cli):
    """ESF sensor frames without a NAV-PVT to put their time tags on: one line saying so (it
    said 'no IMU … topic of a type navtool knows (topics: none)')."""
    pyubx2 = pytest.importorskip("pyubx2")
    path = tmp_path / "esf_only.ubx"
    frames = []
    for k in range(20):
        m = pyubx2.UBXMessage(
            "ESF", "ESF-MEAS", pyubx2.SET, timeTag=1000 + 10 * k, numMeas=1,
            dataType_01=14, dataField_01=100,
        )  # fmt: skip
        frames.append(m.serialize())
    path.write_bytes(b"".join(frames))
    r = cli("info", path)
    assert r.code == 2 and "no NAV-PVT with a valid date and time" in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_nmea_rmc_only_log_fuses_as_2d_fixes(tmp_path, cli):
    """A log of RMC alone (no GGA: a dashcam's, a simple tracker's): 2-D fixes, no height (it
    was refused: 'no GGA sentence'), σ measured from their scatter; fused next to the IMU log,
    the horizontal track as good as from GGA and the height finite (the IMU's)."""
    from navtool.io import write_recording
    from navtool.model import replace
    from navtool.nav import fuse

    rec, g = _sim_fixes()
    text = b"".join(ln + b"\r\n" for ln in _nmea_text(g).splitlines() if b"RMC," in ln)
    assert text and b"GGA" not in text
    path = tmp_path / "dashcam.nmea"
    path.write_bytes(text)
    imu_only = tmp_path / "imu.mcap"
    write_recording(replace(rec, gnss=None), imu_only)
    both = read_recording([imu_only, path])
    n = both.gnss
    assert len(n) == len(g) and np.isnan(np.asarray(n.alt_m)).all()
    np.testing.assert_allclose(n.lat_deg, g.lat_deg, atol=2e-7)
    res = fuse(both)
    sol = res.solutions["fused"]
    p = np.asarray(sol.pos_n_m)
    assert np.isfinite(p).all()
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(3)], 1)
    # the two ENU frames' origins differ in height only (the first fix; 0 m without one)
    e = p[:, :2] - ref[:, :2]
    e -= np.median(e, axis=0)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 1.0  # m; the simulated fixes' σ is 2 m
    # the height from the IMU and the no-sideslip constraint alone: 0.9 m of the road's 15 m
    assert np.ptp(ref[:, 2]) > 10.0 and np.ptp(p[:, 2] - ref[:, 2]) < 3.0
    r = cli("info", path)
    assert r.code == 0 and "2-D fixes" in r.err and "nmea/RMC" in r.out


@pytest.mark.parametrize(
    "text, says",
    [
        # proprietary and other talkers' sentences only (Trimble, Septentrio, an AIS/bridge
        # log): NMEA, not "a CAN log needs a signal mapping"
        (b"$PTNL,AVR,212405.20,+52.1531,Yaw,-0.0806,Tilt,,,12.575,3,1.4,16*39\r\n", "PTNL"),
        (b"$IIALF,1,1,0,124304.50,A,W,A,,192,1,1,0,LOST TARGET*14\r\n", "IIALF"),
        # a receiver before its first fix: GGA/RMC without time or position
        (b"$GNRMC,,V,,,,,,,,,,N,V*37\r\n$GNGGA,,,,,,0,00,99.99,,,,,,*56\r\n", "no fix yet"),
    ],
)
def test_nmea_without_positions_says_what_it_has(tmp_path, cli, text, says):
    pytest.importorskip("pynmeagps")
    path = tmp_path / "receiver.log"
    path.write_bytes(text * 3)
    r = cli("info", path)
    assert r.code == 2 and says in r.err and "CAN" not in r.err, r.err
    assert len(r.err.strip().splitlines()) == 1


def test_unicore_high_precision_sentences_are_read(tmp_path):
    """Unicore receivers' GGAH/RMCH (pynmeagps parses them with GGA's/RMC's fields)."""
    pytest.importorskip("pynmeagps")
    p = tmp_path / "um982.nmea"
    p.write_bytes(
        b"$GNGGAH,073346.00,4004.73874301,N,11614.19077585,E,1,28,0.6,64.2831,M,8.4925,M,,*35\r\n"
    )
    g = read_recording(p).gnss
    assert len(g) == 1 and abs(g.lat_deg[0] - 40.0789790502) < 1e-9
    assert abs(g.alt_m[0] - (64.2831 + 8.4925)) < 1e-6


def test_ubx_with_only_the_receivers_fused_solution_says_so(tmp_path, cli):
    """A u-blox F9R/M8U log of NAV-PVAT / HNR-PVT only (the receiver's own fusion output, as
    pyubx2's SF-calibration sample): what it has and what to log instead, one line."""
    pyubx2 = pytest.importorskip("pyubx2")
    path = tmp_path / "f9r.ubx"
    path.write_bytes(
        b"".join(pyubx2.UBXMessage("HNR", "HNR-PVT", pyubx2.GET).serialize() for _ in range(3))
    )
    r = cli("info", path)
    assert r.code == 2 and "HNR-PVT ×3" in r.err and "fused solution" in r.err
    assert len(r.err.strip().splitlines()) == 1


def _gpx(g, ele=True, times=True, hdop=True) -> bytes:
    """A GPX 1.1 track of fixes ``g`` written with ElementTree (as a phone app writes one:
    MSL ``ele``, ISO times, HDOP)."""
    from xml.etree import ElementTree as ET

    ns = "http://www.topografix.com/GPX/1/1"
    root = ET.Element("gpx", {"version": "1.1", "creator": "test", "xmlns": ns})
    seg = ET.SubElement(ET.SubElement(root, "trk"), "trkseg")
    for i in range(len(g)):
        p = ET.SubElement(
            seg, "trkpt", {"lat": f"{g.lat_deg[i]:.9f}", "lon": f"{g.lon_deg[i]:.9f}"}
        )
        if ele:
            ET.SubElement(p, "ele").text = f"{g.alt_m[i]:.3f}"
        if times:
            t = dt.datetime.fromtimestamp(int(g.t_ns[i]) * 1e-9, dt.timezone.utc)
            ET.SubElement(p, "time").text = t.isoformat(timespec="milliseconds").replace(
                "+00:00", "Z"
            )
        if hdop:
            ET.SubElement(p, "hdop").text = "1.0"
    return ET.tostring(root, xml_declaration=True, encoding="utf-8")


def test_gpx_track_reads_and_fuses(tmp_path, cli):
    """A GPX track (a phone app's, a tracker's) next to an IMU log: the fixes as written
    (times to the ms, σ from HDOP), fused as the GNSS of the pair; a track without times
    (a drawn path) and a file of waypoints only are one line, exit 2."""
    from navtool.io import write_recording
    from navtool.model import replace
    from navtool.nav import fuse

    rec, g = _sim_fixes()
    path = tmp_path / "phone.gpx"
    path.write_bytes(_gpx(g))
    r = read_recording(path)
    assert len(r.gnss) == len(g)
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1e-9)
    np.testing.assert_allclose(r.gnss.alt_m, g.alt_m, atol=1e-3)
    assert np.abs(r.gnss.t_ns - g.t_ns).max() < 1e6  # ms
    np.testing.assert_allclose(np.sqrt(np.asarray(r.gnss.pos_cov_m2)[:, 0, 0]), 2.0)
    imu_only = tmp_path / "imu.mcap"
    write_recording(replace(rec, gnss=None), imu_only)
    res = fuse(read_recording([imu_only, path]))
    sol = res.solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = sol.pos_n_m[:, :2] - ref
    e -= np.median(e, axis=0)  # the ENU origins: the first fix vs the simulator's
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 1.0
    (tmp_path / "drawn.gpx").write_bytes(_gpx(g, times=False))
    r = cli("info", tmp_path / "drawn.gpx")
    assert r.code == 2 and "no <time>" in r.err and len(r.err.strip().splitlines()) == 1
    (tmp_path / "wpt.gpx").write_bytes(
        b'<?xml version="1.0"?><gpx version="1.1"><wpt lat="45" lon="7"/></gpx>'
    )
    r = cli("info", tmp_path / "wpt.gpx")
    assert r.code == 2 and "without track points" in r.err
