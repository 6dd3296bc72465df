"""Raw CAN with a DBC: signal decoding against cantools, the real CANedge car drive end to end
(fused with its 8 masked GNSS windows, scored against the hidden fixes), and bad input."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import DATA, TOYOTA_DBC

from navtool.errors import ConfigError
from navtool.io import Mapping
from navtool.io.readers.can_files import Frames
from navtool.io.readers.can_read import _Decoder, _signal_bits
from navtool.io.recording import read_recording
from navtool.nav import FuseConfig, fuse
from navtool.report.masked import antenna_track, score_masked

CANEDGE = DATA / "css_canedge_car_mf4"
MF4 = sorted(CANEDGE.glob("*.MF4"))

_DBC = """VERSION ""
BS_:
BU_:
BO_ 256 TEST: 8 Vector__XXX
 SG_ IntelU : 3|12@1+ (0.5,-10) [0|0] "km/h" Vector__XXX
 SG_ IntelS : 17|11@1- (0.25,0) [0|0] "deg/s" Vector__XXX
 SG_ MotoU : 39|13@0+ (0.01,0) [0|0] "m/s^2" Vector__XXX
 SG_ MotoS : 55|10@0- (1,0) [0|0] "deg" Vector__XXX
"""


def test_vectorized_decoding_matches_cantools(tmp_path):
    import cantools

    p = tmp_path / "t.dbc"
    p.write_text(_DBC)
    db = cantools.database.load_file(p)
    msg = db.get_message_by_name("TEST")
    rng = np.random.default_rng(1)
    data = rng.integers(0, 256, (500, 8), dtype=np.uint8)
    for sig in msg.signals:
        ours = _signal_bits(data, sig) * sig.scale + sig.offset
        ref = [msg.decode(bytes(r), decode_choices=False, scaling=True)[sig.name] for r in data]
        assert np.allclose(ours, ref), sig.name
    # the decoder converts the DBC's units to SI
    f = Frames(np.arange(500, dtype=np.int64), np.ones(500, np.int64), np.full(500, 256), data, [])
    dec = _Decoder(f, [p], None, "test")
    t, v = dec.signal("TEST.IntelU")
    assert len(t) == 500 and dec.units["TEST.IntelU"] == "km/h"


def test_canedge_drive_fuses_and_bridges_the_masked_windows():
    """The real 47 min car drive, default settings. Measured (this suite's figures, on the
    protocol's clock — the log's first IMU sample; ``bench/score_canedge.py`` scored them
    33 s late, on the fusion's start, until session 34: "0.44 %"): median drift 0.48 % (max
    1.07 %) against the hidden fixes, RMS 1.30 m at the unmasked fixes; a GTSAM factor graph
    has 0.47 % (1.02 %). The OBD speed reads 0.6 % high, the
    fixes lag the IMU by 0.21–0.26 s (the data's README) and the OBD speed leads it by
    ~0.09 s (the scoring protocol): navtool finds 1.006, 0.264 s and 0.10 s.
    Fused with two CAN glitches in the speed inside the first window (0 and 70 m/s for one
    sample each): they were taken for speeds, the mounting screen (forward acceleration from
    the speed's change) and the GNSS clock lost their answer and the drift was 23 %; left
    out as samples that leave both their neighbours, the figures are the clean drive's."""
    rec = read_recording(MF4, Mapping.load("canedge"))
    assert len(rec.imu) == 286219 and rec.gnss.has_fix.sum() == 2671 and len(rec.wheel) == 5699
    assert np.median(rec.wheel.speed_mps[rec.wheel.speed_mps > 0]) > 5  # km/h → m/s
    proto = json.loads((CANEDGE / "scoring_windows.json").read_text())
    wins = [(w["start_s"], w["duration_s"]) for w in proto["windows"]]
    tw = (rec.wheel.t_ns - rec.imu.t_ns[0]) * 1e-9
    sp = np.array(rec.wheel.speed_mps, float)
    glitch = np.searchsorted(tw, [wins[0][0] + 5.0, wins[0][0] + 30.0])
    sp[glitch] = (0.0, 70.0)
    bad = replace(rec, wheel=replace(rec.wheel, speed_mps=sp))
    res = fuse(bad, replace(FuseConfig(), outages_s=tuple(wins)))
    assert any("2 wheel-speed sample(s) far from their neighbours left out" in w
               for w in res.warnings), res.warnings  # fmt: skip
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    span = (proto["estimator_start_s"] + 10, proto["t_end_s"] - 1)
    t0_log = int(rec.imu.t_ns[0])  # the protocol's clock: the log's first IMU sample
    sc = score_masked(sol, ant, rec.gnss, wins, t0_log, proto["gnss_shift_s"], span)
    assert len(sc["windows"]) == 8
    assert sc["drift_pct"]["median"] < 0.5, sc["drift_pct"]
    assert sc["drift_pct"]["max"] < 1.4
    assert sc["rms_outside_m"] < 1.5
    assert res.states["odo_scale"][-1] == pytest.approx(1.006, abs=0.003)
    # the bar: within 0.05 s of the measured 0.21–0.26 s
    assert 0.16 < -res.init["gnss_time_offset_s"] < 0.31
    assert 0.05 < res.init["wheel_time_offset_s"] < 0.13
    # no loosening cascade: the wheels are used at every moving epoch, σ well under 0.5 m/s
    assert res.counts["wheel"]["rejected"] == 0
    assert not any("σ raised to" in w for w in res.warnings)
    # continuous: every step agrees with the smoothed velocity × dt within 0.2 m
    p, v = np.asarray(sol.pos_n_m), np.asarray(sol.vel_n_mps)
    dt = np.diff(sol.t_ns) * 1e-9
    step = np.linalg.norm(np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * dt[:, None], axis=1)
    assert step.max() < 0.2
    # dead reckoning: the 2 Hz OBD speed at every 10 Hz epoch (it was integrated as zero
    # between samples: 7.9 km of 43 km); measured 43.31 km against 43.61 km of wheel distance
    # (the odometer scale 1.006 taken out)
    w = rec.wheel
    wd = np.sum(0.5 * (w.speed_mps[1:] + w.speed_mps[:-1]) * np.diff(w.t_ns) * 1e-9)
    dr = np.asarray(res.solutions["dead_reckoning"].pos_n_m)[:, :2]
    assert np.sum(np.linalg.norm(np.diff(dr, axis=0), axis=1)) / wd == pytest.approx(1, abs=0.02)
    assert res.checks["fused"]["verdict"] == "pass"
    assert res.checks["dead_reckoning"]["verdict"] == "pass"


def test_can_input_errors(cli, tmp_path):
    alone = tmp_path / "alone.MF4"  # without a mapping and without its DBC beside it
    alone.write_bytes(MF4[0].read_bytes())
    r = cli("info", alone)
    assert r.code == 2 and "[can]" in r.err and "--dbc" in r.err and "Traceback" not in r.err
    bad = tmp_path / "cut.MF4"
    bad.write_bytes(MF4[-1].read_bytes()[:5000])
    r = cli("fuse", bad, "--mapping", "canedge", "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "cut.MF4" in r.err and len(r.err.strip().splitlines()) == 1
    m = tmp_path / "m.toml"
    m.write_text('[can]\ndbc = ["canmod-gps.dbc"]\n[can.imu]\naccel = ["a", "b", "c"]\ngyr = 1\n')
    r = cli("fuse", MF4[0], "--mapping", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "gyr" in r.err and "accel" in r.err
    m.write_text('[can]\ndbc = ["canmod-gps.dbc"]\n[can.wheel]\nspeed = "gnss_speed.Sped"\n')
    r = cli("fuse", MF4[0], "--mapping", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "Sped" in r.err and "SpeedAccuracy" in r.err


def test_dbc_given_on_the_command_line_or_as_an_input(cli, tmp_path):
    # the built-in mapping without its dbc line: the DBC comes from --dbc or the input list
    from navtool.io.mapping import _BUILTIN

    text = (_BUILTIN / "canedge.toml").read_text().replace('dbc = ["canmod-gps.dbc"]\n', "")
    m = tmp_path / "nodbc.toml"
    m.write_text(text)
    dbc = MF4[0].parent / "canmod-gps.dbc"
    r = cli("info", MF4[0], "--mapping", m)
    assert r.code == 2 and "needs a DBC" in r.err and "--dbc" in r.err
    for args in (("--dbc", dbc), (dbc,)):
        r = cli("info", MF4[0], *args, "--mapping", m)
        assert r.code == 0, r.err
        assert "\nimu " in "\n" + r.out and "\ngnss " in "\n" + r.out


def test_damaged_mdf4_frames_are_an_error_not_a_crash(tmp_path):
    """asammdf's C code reads a CAN log's variable-length DataBytes at the offsets the file
    stores; a damaged offset (here one of 32 random bytes changed in a CANedge file, found by
    fuzzing) crashed the interpreter. Run in a child process: exit 2, one line naming the file."""
    import random
    import subprocess
    import sys

    import asammdf.blocks.mdf_v4 as m4

    from navtool.io.readers.can_files import _guard_vlsd_extract

    _guard_vlsd_extract()
    with pytest.raises(ValueError, match="outside the signal data"):
        m4.extract(bytes(16), True, np.array([0, 40], np.uint64))
    with pytest.raises(ValueError, match="runs past"):
        m4.extract(b"\xff\x00\x00\x00" + bytes(12), True, np.array([0], np.uint64))
    src = (CANEDGE / "00000001-60FEB68B.MF4").read_bytes()
    rng = random.Random(12)
    for _k in range(10):  # the fuzzer's 10th damaged copy
        b = bytearray(src)
        for _ in range(rng.choice([1, 4, 32])):
            i = rng.randrange(len(b))
            b[i] = rng.randrange(256)
        if rng.random() < 0.2:
            b = b[: rng.randrange(len(b))]
    bad = tmp_path / "damaged.MF4"
    bad.write_bytes(bytes(b))
    cmd = [sys.executable, "-m", "navtool", "ingest", str(bad), "--mapping", "canedge"]
    cmd += [str(CANEDGE / "canmod-gps.dbc"), "-o", str(tmp_path / "o.mcap")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert "damaged.MF4" in r.stderr and len(r.stderr.strip().splitlines()) == 1


# a J1939 DBC as the standard's DBC files write CCVS1 (PGN 0xFEF1, the wheel-based speed,
# SPN 84): its ID fixes priority 3 and source address 0xFE
_J1939_DBC = """VERSION ""
BS_:
BU_:
BO_ 2365518334 CCVS1: 8 Vector__XXX
 SG_ WheelBasedVehicleSpeed : 8|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";
BA_ "VFrameFormat" BO_ 2365518334 3;
"""


@pytest.mark.parametrize("protocol_said", [True, False])
def test_j1939_wheel_speed_by_parameter_group(tmp_path, protocol_said):
    """A truck's or tractor's CCVS1 is sent as 0x18FEF100 (priority 6, the engine ECU's
    address 0x00), not the DBC's 0x0CFEF1FE: matched by parameter group (the DBC's J1939
    frame format, or an extended ID none of whose frames match exactly), from the most
    frequent sender (a second one, 0xEE at a tenth of the rate, left out, said). It was
    'none of the mapped CAN signals occurs in the log'."""
    import can

    rec_v = np.abs(np.sin(np.linspace(0, 3, 500))) * 20.0  # m/s
    t0 = 1_767_225_600.0
    log = tmp_path / "truck.log"
    with can.Logger(str(log)) as w:
        for i, v in enumerate(rec_v):
            raw = int(round(v * 3.6 / 0.00390625))
            data = bytes([0xFF, raw & 0xFF, raw >> 8, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])
            w.on_message_received(
                can.Message(
                    timestamp=t0 + 0.1 * i,
                    arbitration_id=0x18FEF100,
                    is_extended_id=True,
                    data=data,
                    channel="can0",
                )
            )
            if i % 10 == 0:  # a tachograph's own CCVS1, another speed
                w.on_message_received(can.Message(
                    timestamp=t0 + 0.1 * i + 0.01, arbitration_id=0x18FEF1EE,
                    is_extended_id=True, data=bytes([0xFF, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]),
                    channel="can0"))  # fmt: skip
    dbc = _J1939_DBC if protocol_said else _J1939_DBC.split("BA_DEF_")[0]
    (tmp_path / "j1939.dbc").write_text(dbc)
    m = tmp_path / "m.toml"
    m.write_text(
        '[can]\ndbc = ["j1939.dbc"]\n[can.wheel]\nspeed = "CCVS1.WheelBasedVehicleSpeed"\n'
    )
    r = read_recording(log, Mapping.load(m))
    assert len(r.wheel) == len(rec_v)
    np.testing.assert_allclose(r.wheel.speed_mps, rec_v, atol=0.00390625 / 3.6)
    notes = " ".join(r.provenance["notes"])
    assert "J1939 parameter group 0xFEF1 from source address 0x00" in notes
    assert "also sent by 0xEE" in notes


def test_canedge_without_a_mapping_reads_as_its_builtin_one():
    """A CANedge file given as a new user would, without --mapping (its DBC beside it): the
    signals the DBC's names and units say (three-axis accel/gyro, latitude/longitude with
    their accuracy, validity, fix type, satellites and altitude; the OBD speed PID on the
    bus) — the same streams as the built-in 'canedge' mapping, sample for sample, said. It
    was 'a CAN log needs a signal mapping'."""
    a = read_recording(MF4[0], Mapping.load(None))
    b = read_recording(MF4[0], Mapping.load("canedge"))
    for s in ("imu", "gnss", "wheel"):
        sa, sb = getattr(a, s), getattr(b, s)
        assert len(sa) == len(sb) > 100, s
        np.testing.assert_array_equal(sa.t_ns, sb.t_ns)
    np.testing.assert_array_equal(a.imu.gyro_b_rps, b.imu.gyro_b_rps)
    np.testing.assert_array_equal(a.gnss.lat_deg, b.gnss.lat_deg)
    np.testing.assert_array_equal(a.gnss.pos_cov_m2, b.gnss.pos_cov_m2)
    np.testing.assert_array_equal(a.gnss.status, b.gnss.status)
    np.testing.assert_array_equal(a.wheel.speed_mps, b.wheel.speed_mps)
    notes = " ".join(a.provenance["notes"])
    assert "no [can] mapping: signals taken from canmod-gps.dbc" in notes
    assert "gnss_imu.AccelerationX" in notes and "obd.speed" in notes


# a car's chassis bus: the wheels (opendbc's Toyota), its ESC cluster (a yaw rate and
# accelerations named LAT/LONG — no latitude, no three-axis IMU) and an engine message
_CAR_DBC = (
    TOYOTA_DBC
    + """
BO_ 548 ESC: 8 XXX
 SG_ LAT_ACCEL : 7|16@0- (0.001,0) [-20|20] "m/s^2" XXX
 SG_ LONG_ACCEL : 23|16@0- (0.001,0) [-20|20] "m/s^2" XXX
 SG_ YAW_RATE : 39|16@0- (0.01,0) [-100|100] "deg/s" XXX
BO_ 452 ENGINE: 8 XXX
 SG_ RPM : 7|16@0+ (0.25,0) [0|16000] "rpm" XXX
"""
)


def _car_log(path, db, n=200):
    import can

    t0 = 1_767_225_600.0
    v = np.linspace(0.0, 25.0, n)  # m/s
    with can.Logger(str(path)) as w:
        for i in range(n):
            frames = (
                (
                    "WHEEL_SPEEDS",
                    {
                        f"WHEEL_SPEED_{k}": v[i] * 3.6 * (1.02 if k[0] == "F" else 1)
                        for k in ("FR", "FL", "RR", "RL")
                    },
                ),  # fmt: skip
                ("STEER_ANGLE_SENSOR", {"STEER_ANGLE": 30.0, "STEER_FRACTION": 0, "STEER_RATE": 0}),
                ("ESC", {"LAT_ACCEL": 1.0, "LONG_ACCEL": 0.5, "YAW_RATE": 2.0}),
                ("ENGINE", {"RPM": 2000}),
            )
            for k, (name, sig) in enumerate(frames):
                m = db.get_message_by_name(name)
                w.on_message_received(can.Message(
                    timestamp=t0 + 0.02 * i + 1e-4 * k, arbitration_id=m.frame_id,
                    is_extended_id=False, data=m.encode(sig), channel="can0"))  # fmt: skip
    return v


def test_car_bus_without_a_mapping_takes_the_rear_wheels_and_steering(tmp_path):
    """A candump log of a car's chassis bus with its DBC (--dbc), no mapping: the rear
    wheels' mean speed (the front ones, 2 % faster here as in a turn, left out) and the
    steering-wheel angle, said; the ESC's LAT_ACCEL / YAW_RATE are taken for neither a
    latitude nor an IMU. A DBC naming nothing navtool uses is one line naming its messages."""
    import cantools

    (tmp_path / "car.dbc").write_text(_CAR_DBC)
    db = cantools.database.load_file(str(tmp_path / "car.dbc"))
    log = tmp_path / "car.log"
    v = _car_log(log, db)
    rec = read_recording(log, Mapping.load(None), dbc=(str(tmp_path / "car.dbc"),))
    assert rec.imu is None and rec.gnss is None
    np.testing.assert_allclose(rec.wheel.speed_mps, v, atol=0.01 / 3.6)
    np.testing.assert_allclose(rec.wheel.steering_rad, np.radians(30.0))
    notes = " ".join(rec.provenance["notes"])
    assert "WHEEL_SPEEDS.WHEEL_SPEED_RR, WHEEL_SPEEDS.WHEEL_SPEED_RL (mean)" in notes
    assert "steering STEER_ANGLE_SENSOR.STEER_ANGLE" in notes and "LAT_ACCEL" not in notes
    (tmp_path / "engine.dbc").write_text('VERSION ""\nBS_:\nBU_: XXX\nBO_ 452' +
                                          _CAR_DBC.split("BO_ 452")[1])  # fmt: skip
    with pytest.raises(ConfigError, match="messages in the log: ENGINE"):
        read_recording(log, Mapping.load(None), dbc=(str(tmp_path / "engine.dbc"),))
    # without any DBC (none given, none beside the log): what to give
    (tmp_path / "alone").mkdir()
    log.rename(tmp_path / "alone" / "car.log")
    with pytest.raises(ConfigError, match="needs its DBC"):
        read_recording(tmp_path / "alone" / "car.log", Mapping.load(None))


_VW_DBC = """VERSION ""
BS_:
BU_: XXX
BO_ 178 ESP_19: 8 XXX
 SG_ ESP_HL_Radgeschw_02 : 0|16@1+ (0.0075,0) [0|491.5125] "Unit_KiloMeterPerHour" XXX
 SG_ ESP_HR_Radgeschw_02 : 16|16@1+ (0.0075,0) [0|491.5125] "Unit_KiloMeterPerHour" XXX
 SG_ ESP_VL_Radgeschw_02 : 32|16@1+ (0.0075,0) [0|491.5125] "Unit_KiloMeterPerHour" XXX
 SG_ ESP_VR_Radgeschw_02 : 48|16@1+ (0.0075,0) [0|491.5125] "Unit_KiloMeterPerHour" XXX
"""


def test_vw_bus_without_a_mapping_takes_the_rear_wheels(tmp_path):
    """A VW MQB chassis bus as opendbc's DBC describes it: German signal names (Radgeschw,
    HL/HR = hinten links/rechts) and Vector's spelled-out units ("Unit_KiloMeterPerHour"):
    the rear wheels' mean speed, in m/s (it was "no signal's name and unit say ...")."""
    import can
    import cantools

    (tmp_path / "vw.dbc").write_text(_VW_DBC)
    db = cantools.database.load_file(str(tmp_path / "vw.dbc"))
    m = db.get_message_by_name("ESP_19")
    v = np.linspace(0.0, 30.0, 100)
    with can.Logger(str(tmp_path / "vw.log")) as w:
        for i, vi in enumerate(v):
            kmh = {
                "ESP_HL_Radgeschw_02": vi * 3.6,
                "ESP_HR_Radgeschw_02": vi * 3.6,
                "ESP_VL_Radgeschw_02": vi * 3.6 * 1.03,
                "ESP_VR_Radgeschw_02": vi * 3.6 * 1.03,
            }
            w.on_message_received(can.Message(timestamp=1_767_225_600.0 + 0.02 * i,
                                              arbitration_id=m.frame_id, is_extended_id=False,
                                              data=m.encode(kmh), channel="can0"))  # fmt: skip
    rec = read_recording(tmp_path / "vw.log", Mapping.load(None))
    np.testing.assert_allclose(rec.wheel.speed_mps, v, atol=0.0075 / 3.6)
    assert "ESP_19.ESP_HL_Radgeschw_02, ESP_19.ESP_HR_Radgeschw_02 (mean)" in " ".join(
        rec.provenance["notes"]
    )
