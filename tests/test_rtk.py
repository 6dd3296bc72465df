"""The real RTK car drive (rtklibexplorer/GNSS_IMU, first 270 s): RTKLIB .pos read with its
σ and fix quality, the IMU CSV on GPS week/TOW, and the fusion scored against RTK fixes
hidden in four 30 s windows, on the GNSS clock."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from navtool.io import read_recording
from navtool.io.mapping import Mapping
from navtool.io.sniff import sniff

RTK = Path(__file__).parent / "data" / "rtklib_car_rtk_half1"
sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))


def _backward(warnings: list[str]) -> bool:
    """The mounting screen found the IMU facing backwards: its rotation from the configured
    (forward) mounting within the measurement's ~6° of upstream's misalignment (yaw 174.65°,
    pitch −6.8°: 175°); the four windows hidden it reads 180°, the whole log 173°."""
    got = [float(m.group(1)) for w in warnings if (m := re.search(r"mounted (\d+)°", w))]
    return len(got) == 1 and 168.0 <= got[0] <= 181.0


def test_rtklib_pos_reads_with_its_sigma_and_quality():
    assert sniff(RTK / "gnss_rtk.pos") == "rtklib"
    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    assert len(g) == 1080 and np.all(np.asarray(g.status) == 2)  # RTK fix/float: GBAS
    # first epoch 2025/07/08 19:34:18.499 GPST = 19:34:00.499 UTC (18 leap seconds)
    import datetime as dt

    first = dt.datetime.fromtimestamp(g.t_ns[0] * 1e-9, dt.timezone.utc)
    assert first.strftime("%H:%M:%S.%f")[:12] == "19:34:00.499"
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, [0, 1, 2], [0, 1, 2]])
    assert np.median(sig[:, 0]) == pytest.approx(0.0099, abs=1e-3)  # sde of a fixed epoch
    assert g.vel_n_mps is not None and np.isfinite(g.vel_n_mps).all()
    # the IMU on the same clock: its first sample 3.36 s before the first fix
    assert (g.t_ns[0] - rec.imu.t_ns[0]) * 1e-9 == pytest.approx(-3.355, abs=0.01)


def test_rtk_float_epochs_are_decimetres_not_the_centimetres_they_report(cli, tmp_path):
    """RTKLIB reports its 8 float epochs (39-41 s) at 1.4-1.9 cm, but a float solution's σ
    leaves out the unresolved ambiguities. Taken as meant they pulled the path and the 11
    fixed epochs after them were refused (a "GNSS outage 40.9-43.6 s (rejected fixes)" on
    good RTK): held to 0.2 m, none is refused. The fixed epochs keep their 1 cm."""
    from navtool.nav import fuse

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    sig = np.sqrt(np.asarray(rec.gnss.pos_cov_m2)[:, [0, 1, 2], [0, 1, 2]])
    fl = sig[:, 0] >= 0.2 - 1e-9
    assert fl.sum() == 8 and np.all(sig[fl, 2] >= 0.4 - 1e-9)
    assert np.max(sig[~fl, 0]) < 0.05 and np.median(sig[~fl, 0]) == pytest.approx(0.0099, 1e-2)
    res = fuse(rec)
    assert res.counts["gnss"]["rejected"] == 0, res.counts["gnss"]
    assert not [o for o in res.outages if o["reason"] == "rejected fixes"], res.outages
    # the CLI takes several windows in one --gnss-outage, as the benches write them
    out = tmp_path / "o.mcap"
    r = cli("fuse", RTK, "--gnss-outage", "60:30,120:30", "--gnss-outage", "180:30", "-o", out)
    assert r.code == 0, r.err
    assert len(re.findall(r"GNSS outage .*masked \(--gnss-outage\)", r.out)) == 3, r.out
    assert "rejected fixes" not in r.out
    bad = cli("fuse", RTK, "--gnss-outage", "60:30;120:30", "-o", tmp_path / "b.mcap")
    assert bad.code == 2 and "START:DURATION" in bad.err and "Traceback" not in bad.err


def test_causal_path_does_not_jump_over_a_bump_in_an_outage():
    """27 s into an outage at 10 m/s the RTK car pitched over a bump (0.39 rad/s for 0.1 s):
    the body and the path stayed apart a few tenths of a second after the pitch rate was
    gone, 0.23 m/s vertically at the rear axle, which the no-sideslip constraint (0.05 m/s)
    took as evidence of a pitch error and moved the causal position 6.6 m back along the
    track in one epoch. The pitch's allowance is held over a suspension's settling time now:
    no step beyond 4 m inside the outages (2.7 m measured)."""
    from dataclasses import replace

    from navtool.nav import FuseConfig, fuse

    rec = read_recording([RTK])
    wins = ((60.0, 30.0), (120.0, 30.0), (180.0, 30.0))
    res = fuse(rec, replace(FuseConfig(), outages_s=wins), smooth=False)
    sol = res.solutions["fused"]
    t = (sol.t_ns - res.t0_ns) * 1e-9
    p, v = np.asarray(sol.pos_n_m), np.asarray(sol.vel_n_mps)
    step = np.linalg.norm(np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=1)
    inside = np.zeros(len(step), bool)
    for a, d in wins:
        inside |= (t[1:] > a) & (t[1:] < a + d - 0.2)  # the re-anchoring fix after it aside
    assert step[inside].max() < 4.0, (t[1:][inside][np.argmax(step[inside])], step[inside].max())


def test_rtklib_enu_baseline_form(tmp_path):
    """RTKLIB's third position form (out-solformat = enu): baselines east/north/up from the
    base of its '% ref pos' header line, σ named sde sdn sdu sden sdnu sdue. The shared
    .pos rewritten so reads back to its fixes (4 decimals: 0.05 mm) with the same σ; without
    the '% ref pos' line it is one line naming what is missing."""
    from navtool.errors import InputError
    from navtool.geodesy import geodetic_to_enu
    from navtool.model import Origin

    src = RTK / "gnss_rtk.pos"
    rows = [ln.split() for ln in src.read_text().splitlines() if ln and ln[0] != "%"]
    base = Origin(40.09, -105.14, 1590.0)
    out = [
        "% program   : RTKLIB ver.demo5 b34",
        f"% ref pos   :  {base.lat_deg:.9f}  {base.lon_deg:.9f}  {base.alt_m:.4f}",
        "%  GPST                  e-baseline(m)  n-baseline(m)  u-baseline(m)   Q  ns"
        "   sde(m)   sdn(m)   sdu(m)  sden(m)  sdnu(m)  sdue(m) age(s)  ratio",
    ]
    llh = np.array([[float(v) for v in r[2:5]] for r in rows])
    enu = geodetic_to_enu(llh[:, 0], llh[:, 1], llh[:, 2], base)
    for r, (e, n, u) in zip(rows, enu):
        sdn, sde, sdu, sdne, sdeu, sdun = r[7:13]
        out.append(
            f"{r[0]} {r[1]} {e:.4f} {n:.4f} {u:.4f} {r[5]} {r[6]} {sde} {sdn} {sdu} "
            f"{sdne} {sdun} {sdeu} {r[13]} {r[14]}"
        )
    p = tmp_path / "enu.pos"
    p.write_text("\n".join(out) + "\n")
    assert sniff(p) == "rtklib"
    a, b = read_recording([src]).gnss, read_recording([p]).gnss
    o = Origin(float(a.lat_deg[0]), float(a.lon_deg[0]), float(a.alt_m[0]))
    pa = geodetic_to_enu(a.lat_deg, a.lon_deg, a.alt_m, o)
    pb = geodetic_to_enu(b.lat_deg, b.lon_deg, b.alt_m, o)
    assert np.abs(pa - pb).max() < 1e-3
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    np.testing.assert_allclose(np.asarray(b.pos_cov_m2), np.asarray(a.pos_cov_m2), atol=1e-12)
    p.write_text("\n".join([out[0]] + out[2:]) + "\n")
    with pytest.raises(InputError, match="ref pos"):
        read_recording([p])


def test_rtk_car_masked_windows_on_the_gnss_clock():
    """Four 30 s windows of RTK fixes hidden (no wheel speed: the IMU and the no-sideslip
    constraint bridge them). Measured: median drift 0.39 % (max 1.64 %), RMS at the unmasked
    fixes 0.019 m on the GNSS clock (0.55 % / 0.022 m while the coarse clock estimate took
    the track's speed over 2 s, not 0.5 s: 0.36 s; 0.047 m while the idling engine hid the
    leading 35 s standstill: the noise model was the datasheet's, 14× below the gyro's; 1.6 m
    on the IMU's clock: its ticks lag GPS time by ~0.17 s;
    0.14 m while the fixes after an outage were refused ten in a row; 0.057 m while the
    bench masked its windows 3.4 s after the ones it scored);
    the car's 89 standing fixes (RTK repeats the position to 1e-7°) are kept; the IMU's 176°
    yaw (mounted facing backwards) is measured without wheels, from the receiver's speed."""
    from score_rtk import score

    sc, res, _ = score(RTK)
    assert len(sc["windows"]) == 4
    assert sc["drift_pct"]["median"] < 1.0, sc["drift_pct"]
    assert sc["drift_pct"]["max"] < 2.0
    assert sc["rms_outside_m"] < 0.05
    # no run of refusals after an outage: the first fixes re-anchor (was 31: runs of 10
    # after the windows)
    n = res.nis["gnss"]
    t_rej = n[n[:, 2] == 0, 0]
    ends = [e["end_s"] for e in res.outages if e["reason"].startswith("masked")]
    assert len(ends) == 4
    after = [t for t in t_rej if any(0 <= t - e < 5.0 for e in ends)]
    assert not after, after
    assert res.counts["gnss"]["no_fix"] == 0
    assert res.init["time_base"].startswith("gnss")
    assert res.counts["nhc"]["used"] > 1000
    assert _backward(res.warnings)
    assert not any("mounting came out" in w for w in res.warnings)  # within its prior


def test_rtk_car_causal_filter_converges_with_its_mounting_and_clock():
    """The causal filter (--no-smooth) on the same windows: 95 % median drift with the IMU
    taken as facing forward and the GNSS clock held at a coarse 0.35 s; 10.7 % with the
    mounting measured and the clock a free state; 4.8 % (max 16.5 %) with the leading
    standstill found (the measured noise, the rest's gyro bias) and the gyro bias random
    walk raised from the bias's own wander (the RTK car's pitch-rate bias moved 0.1 °/s in
    100 s: 4× its model's σ on the filter's states): warned; 4.2 % (RMS 0.039 m) once the
    causal path is stamped on the receiver's clock by the filter's last offset estimate, not
    its prior (RMS 0.96 m). 2.1 % (max 7.1 %, was 17.9 %) once the car creeping off a stop
    inside an outage is no longer taken for at rest (the no-motion update held it at 0.8 m/s
    and taught the filter an accelerometer bias); 2.5 % (max 3.7 %, was 7.1 %) once the
    no-sideslip constraint's vertical σ grows with the pitch rate (a driveway's lip); 2.9 %
    (max 3.9 %, RMS 0.11 m) with the masked fixes hidden from the clock and mounting
    screens too, as a log whose fixes are missing (which had gone to 31 % while the mounting
    took the speed across the gaps)."""
    from score_rtk import score

    sc, res, _ = score(RTK, smooth=False)
    assert sc["drift_pct"]["median"] < 3.5, sc["drift_pct"]
    assert sc["drift_pct"]["max"] < 5.0, sc["drift_pct"]
    assert sc["rms_outside_m"] < 0.15
    # the data's 0.17-0.19 s (0.14 s found: traded against the antenna's lever arm along track)
    assert 0.1 < res.states["gnss_time_offset_s"][-1] < 0.3
    assert not any("starts moving" in w for w in res.warnings)  # 35 s at rest first


def test_rtk_car_causal_filter_from_a_moving_start():
    """The log cut 40 s in (moving, no standstill, the gyro bias unknown: as the held-out
    second half starts): the causal filter 21 % → 4.1 % (session 19) → 1.6 % median (max
    3.4 %) over its three windows; smoothed 0.31 % / 0.021 m. Its bias wanders more than
    the model says while it converges: the random walk is raised, warned."""
    from score_rtk import score

    sc, res, _ = score(RTK, smooth=False, start_s=40.0)
    assert len(sc["windows"]) == 3
    assert sc["drift_pct"]["median"] < 2.5, sc["drift_pct"]
    assert sc["drift_pct"]["max"] < 4.5, sc["drift_pct"]
    assert any("starts moving" in w for w in res.warnings)
    assert any("the gyro bias wanders more than" in w for w in res.warnings)


@pytest.mark.parametrize(("start", "end", "bar"), [(130.0, None, 4.0), (100.0, 195.0, 7.0)])
def test_causal_filter_holds_the_correlations_latency(start, end, bar):
    """Cut 130 s / 100 s in (moving, into a 30 °/s turn at 4 m/s 7 s later): the causal
    filter's own time-offset state locked at 0.07-0.09 s (σ 3 ms) where the whole log says
    0.144 s, and the 145 s window drifted 10.0 % / 8.5 %. It now holds the correlation's
    latency (the accelerometer against the RTK track's speed change: 0.15-0.16 s): 2.6 % /
    6.4 %, its output stamped by it (within 0.05 s of the whole log's)."""
    from score_rtk import score

    sc, res, _ = score(RTK, smooth=False, start_s=start, end_s=end)
    assert [w["start_s"] for w in sc["windows"]][:1] == [145.0]
    assert sc["windows"][0]["drift_pct"] < bar, sc["windows"]
    tau = res.states["gnss_time_offset_s"]
    assert np.ptp(tau) < 0.01 and abs(tau[-1] - 0.144) < 0.03


def test_causal_filter_refuses_no_run_of_fixes_after_close_outages():
    """Cut 90 s in (moving), 30 s windows every 40 s: the causal filter left each outage with
    velocity and attitude errors its covariance did not hold, and refused the RTK fixes after
    it in runs (7–10 in a row, each ended by one forced update). Three refused in a row now
    re-anchor it as after an outage (its covariance opened by the innovation)."""
    import score_rtk

    keep = score_rtk.WINDOWS
    try:
        score_rtk.WINDOWS = tuple((100.0 + 40.0 * k, 30.0) for k in range(4))
        sc, res, _ = score_rtk.score(RTK, False, None, "gnss", 90.0, None)
    finally:
        score_rtk.WINDOWS = keep
    refused = res.nis["gnss"][:, 2] == 0
    longest = run = 0
    for r in refused:
        run = run + 1 if r else 0
        longest = max(longest, run)
    assert longest <= 2, longest
    assert len(sc["windows"]) == 4 and sc["drift_pct"]["median"] < 5.0, sc["drift_pct"]


def test_a_car_creeping_off_a_stop_without_wheels_is_not_at_rest():
    """Without wheel speed a gentle pull-away changes |f| by a²/2g only; the RTK car at 0.6
    m/s² passed the IMU's rest test for a second at 200–210 s (inside a masked window): the
    specific force's direction against the stop's says it moves. Scored against the RTK
    track's own speed: no interval taken for at rest while the car moves > 0.2 m/s."""
    from dataclasses import replace

    from navtool.geodesy import geodetic_to_enu
    from navtool.nav import FuseConfig
    from navtool.nav.inputs import prepare
    from navtool.nav.preint import preintegrate
    from navtool.nav.standstill import static_intervals

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    cfg = FuseConfig().with_vehicle(imu_mounting_rpy_deg=(1.8, -6.5, 175.0))
    t0 = (g.t_ns[0] - rec.imu.t_ns[0]) * 1e-9
    cfg = replace(cfg, outages_s=((t0 + 195.0, 30.0),))
    inp = prepare(rec, cfg)
    z = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z)
    static = static_intervals(inp, pre, cfg)
    enu = np.asarray(geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, rec.origin))
    tg = (g.t_ns - rec.imu.t_ns[0]) * 1e-9
    sp = np.hypot(*np.gradient(enu[:, :2], tg, axis=0).T)
    t_ep = inp.t_ep[:-1] + (inp.t0_ns - rec.imu.t_ns[0]) * 1e-9
    moving = np.interp(t_ep, tg, sp) > 0.2
    assert static.sum() > 300  # the 35 s at the start and the stop inside the window
    assert not (static & moving).any(), t_ep[static & moving]


def test_report_scores_either_time_base_alike(cli, tmp_path):
    """The report puts the fixes on the solutions' clock: shifted onto the IMU's by the
    estimated offset, or as they are when `fuse --time-base gnss` stamped the solutions on
    the receiver's (a second shift doubled the error); it says which clock it used."""
    import json

    ins = [RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos", "-m", "rtklib_car"]
    rms = {}
    for tb in ("imu", "gnss"):
        assert cli("fuse", *ins, "--time-base", tb, "-o", tmp_path / f"{tb}.mcap").code == 0
        assert cli("report", tmp_path / f"{tb}.mcap", "-o", tmp_path / tb).code == 0
        m = json.loads((tmp_path / tb / "metrics.json").read_text())
        rms[tb] = m["smoothed"]["horizontal"]["rms_m"]
        assert m["time_base"].startswith(tb)
        assert f"Time base: {tb}" in (tmp_path / tb / "summary.md").read_text()
    assert rms["gnss"] == pytest.approx(rms["imu"], rel=0.05) and rms["gnss"] < 0.05


def test_outage_windows_as_stamps_equal_windows_in_seconds_from_the_imu():
    """--gnss-outage START is s from the first IMU sample (here 3.36 s after the first fix:
    a bench that counted from the fix masked 3.4 s late), or the log's own stamp (GPS s)."""
    from dataclasses import replace

    from navtool.nav import FuseConfig
    from navtool.nav.pipeline import outages_on_imu_clock

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    t_imu = int(rec.imu.t_ns[0]) * 1e-9
    assert (rec.imu.t_ns[0] - rec.gnss.t_ns[0]) * 1e-9 == pytest.approx(3.355, abs=1e-3)
    cfg = replace(FuseConfig(), outages_s=((t_imu + 100.0, 30.0), (50.0, 10.0)))
    got = outages_on_imu_clock(rec, cfg).outages_s
    assert np.allclose(got, ((100.0, 30.0), (50.0, 10.0)))


def test_silent_outages_fuse_as_masked_ones():
    """The held-out half comes with its outages as missing fixes, not --gnss-outage windows.
    The same four windows cut out of the .pos: 14 % smoothed / 31 % causal while the
    mounting screen read the receiver's speed across the gaps (a 10 m/s step taken for an
    acceleration: the backward IMU taken as forward); now the same solution as masked."""
    from dataclasses import replace

    from score_rtk import WINDOWS

    from navtool.model import replace as mreplace
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track, score_masked

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    tg = (g.t_ns - g.t_ns[0]) * 1e-9
    keep = np.ones(len(g), bool)
    for a, d in WINDOWS:
        keep &= ~((tg >= a) & (tg < a + d))
    cut = {
        f: getattr(g, f)[keep]
        for f in g.__dataclass_fields__
        if isinstance(getattr(g, f), np.ndarray) and len(getattr(g, f)) == len(g)
    }
    silent = mreplace(rec, gnss=mreplace(g, **cut))
    cfg = FuseConfig()
    res = fuse(silent, replace(cfg, filter=replace(cfg.filter, time_base="gnss")))
    assert _backward(res.warnings)
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    sc = score_masked(sol, ant, g, list(WINDOWS), int(g.t_ns[0]), 0.0, (10.0, 265.0))
    assert sc["drift_pct"]["median"] < 1.0, sc["drift_pct"]
    assert sc["rms_outside_m"] < 0.05


def test_rtk_fixes_without_a_covariance():
    """RTK fixes (NavSatStatus 2) without a covariance (a ROS driver's
    COVARIANCE_TYPE_UNKNOWN): their stand-in is centimetres, not 2.5 m, and their σ is then
    measured from the scatter about a first pass. With the 2.5 m stand-in the first pass
    smoothed them so that their scatter read 0.70 m: RMS outside the windows 0.131 m where
    the same fixes with their covariance give 0.019 m."""
    from dataclasses import replace

    from score_rtk import WINDOWS

    from navtool.model import replace as mreplace
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track, score_masked

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    unknown = mreplace(g, pos_cov_m2=np.full_like(np.asarray(g.pos_cov_m2), np.nan))
    shift = (int(g.t_ns[0]) - int(rec.imu.t_ns[0])) * 1e-9
    cfg = FuseConfig()
    cfg = replace(
        cfg,
        outages_s=tuple((a + shift, d) for a, d in WINDOWS),
        filter=replace(cfg.filter, time_base="gnss"),
    )
    res = fuse(mreplace(rec, gnss=unknown), cfg)
    said = [w for w in res.warnings if "carry no covariance" in w]
    assert len(said) == 1 and re.search(r"σ 0\.0[1-3] m horizontal", said[0]), said
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    sc = score_masked(sol, ant, g, list(WINDOWS), int(g.t_ns[0]), 0.0, (10.0, 265.0))
    assert sc["rms_outside_m"] < 0.05 and sc["drift_pct"]["median"] < 1.0, sc


def test_mounting_of_a_drive_that_never_stops():
    """Cut 40–195 s the RTK car never stands still: the mounting screen had no gravity
    reference and left its backward IMU as configured (forward). Gravity from steady straight
    driving instead: yaw 169–178° over the cuts (the whole log's standstill and turns:
    176.5°), pitch −6…−7° (the filter's estimate −6.5°; the standstill on the hill's slope
    −7.5°)."""
    from navtool.model import replace
    from navtool.nav.mounting import mounting

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    t0 = int(rec.imu.t_ns[0])
    for a, b in ((40, 195), (100, 195), (60, 100)):
        w = (t0 + int(a * 1e9), t0 + int(b * 1e9))
        m = mounting(replace(rec, imu=rec.imu.window(*w), gnss=rec.gnss.window(*w)))
        assert m["static_samples"] == 0
        r, p, y = m["rpy_deg"]
        assert abs(abs(y) - 176.0) < 8.0, m["rpy_deg"]
        assert abs(p + 6.5) < 1.5 and abs(r) < 2.5, m["rpy_deg"]
    # as a calibration it says where its roll/pitch came from
    from navtool.api import _calibration

    _, warns = _calibration(
        "mounting", replace(rec, imu=rec.imu.window(*w), gnss=rec.gnss.window(*w))
    )
    assert any("no standstill" in m for m in warns)


def test_mounting_yaw_across_gnss_gaps():
    """Upstream's drive_config.py gives the IMU's misalignment as yaw 5.35° from backward:
    174.65°. With the four 30 s windows hidden the straight stretches left hold more speeding
    up than braking, and the level frame's residual lateral tilt (camber, gravity measured
    at the stop on the hill) turned the least-squares yaw 9.4° off; fitted with a constant
    beside the acceleration, 5.4° (the whole log: 1.8° either way); each within its σ."""
    from dataclasses import replace as dreplace

    from score_rtk import WINDOWS

    from navtool.nav import FuseConfig
    from navtool.nav.logcheck import hide_masked
    from navtool.nav.mounting import mounting

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    shift = (int(rec.gnss.t_ns[0]) - int(rec.imu.t_ns[0])) * 1e-9
    cfg = dreplace(FuseConfig(), outages_s=tuple((a + shift, d) for a, d in WINDOWS))
    from navtool.api import _calibration

    for r, tol, warned in ((rec, 2.5, False), (hide_masked(rec, cfg)[0], 6.0, True)):
        m = mounting(r)
        err = abs((m["rpy_deg"][2] - 174.65 + 180) % 360 - 180)
        # its σ, the jackknife over the straight stretches (4.2° / 6.4°), covers the error
        assert err < tol and err < 1.5 * m["yaw_sigma_deg"], m
        # … and a calibration that uncertain (> 5°) says so
        _, warns = _calibration("mounting", r)
        assert any("uncertain" in w for w in warns) == warned, warns


def test_causal_path_on_the_receivers_clock_by_its_estimate_at_the_time():
    """Cut 90 s in, the causal filter's clock estimate converges from 0 to 0.10 s over the
    log: the path stamped by the last estimate sat 0.69 m RMS from the unmasked fixes (its
    early epochs shifted by a clock they did not have); each epoch stamped by the estimate
    of its time, as a real-time filter would: 0.21 m."""
    from score_rtk import score

    sc, res, _ = score(RTK, smooth=False, start_s=90.0)
    assert sc["rms_outside_m"] < 0.35, sc["rms_outside_m"]
    assert "each epoch" in res.init["time_base"]
    t = np.asarray(res.solutions["fused"].t_ns)
    assert np.all(np.diff(t) > 0)


def test_clock_estimate_takes_the_road_grade_out():
    """The accelerometer's horizontal-plane force on a hill carries g·sin(grade), the fixes'
    horizontal speed change does not, and a driver's speed changes with the slope: the lag
    came out 0.19-0.24 s (correlation 0.89) for the 0.144 s the fusion finds (upstream's
    IMU logging delay: 0.125 s). With the grade from the RTK heights: 0.12-0.18 s at 0.99."""
    from score_rtk import cut

    from navtool.nav.timesync import estimate_gnss_offset

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    for start in (0.0, 50.0, 90.0):
        est = estimate_gnss_offset(cut(rec, start) if start else rec)
        assert est.correlation > 0.98
        assert 0.10 < est.offset_s < 0.19, (start, est.offset_s)


@pytest.mark.parametrize(
    "where",
    ["first fix after the outage", "1.5 s after the outage", "a burst of three, tracking"],
)
def test_an_outlier_among_the_fixes_after_an_outage_is_not_forced_in(where):
    """The fixes of the first 3 s after an outage are applied even when the gate refuses
    them (their innovation is the outage's drift). An outlier among them (25 m, as a
    receiver re-acquiring through multipath gives) was applied too: the causal path jumped
    to it and back, the smoother was pulled metres off and then refused every later fix
    (the first fix after the outage an outlier: 90 refused, 42 m off). A refused fix is now
    forced only when it agrees with the fix before it (applied, or refused too) by the
    vehicle's motion. Likewise the causal filter's re-anchoring after three refused fixes
    in a row: three 10 m outliers among good fixes made it jump 10 m."""
    from dataclasses import replace

    from navtool.geodesy import geodetic_to_enu
    from navtool.nav import FuseConfig, fuse
    from navtool.report.masked import antenna_track

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    t_imu0 = rec.imu.t_ns[0]
    tg = (g.t_ns - t_imu0) * 1e-9
    cfg = FuseConfig()  # solutions on the GNSS clock, the fixes' (their IMU lags 0.14 s)
    cfg = replace(cfg, filter=replace(cfg.filter, time_base="gnss"))
    lat = np.array(g.lat_deg, float)
    if where == "a burst of three, tracking":
        k = int(np.searchsorted(tg, 120.0))
        lat[k : k + 3] += 10.0 / 111_320.0  # 10 m north, 0.75 s
    else:
        cfg = replace(cfg, outages_s=((80.0, 30.0),))
        k = int(np.searchsorted(tg, 110.0 if where.startswith("first") else 111.5))
        lat[k] += 25.0 / 111_320.0
    bad = replace(rec, gnss=replace(g, lat_deg=lat))
    enu = np.asarray(geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, rec.origin))
    after = (tg > 110.5) & (tg < 140.0)  # from the second fix after the outage
    for smooth in (True, False):
        res = fuse(bad, cfg, smooth=smooth)
        sol = res.solutions["fused"]
        ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
        ts = (sol.t_ns - t_imu0) * 1e-9
        at = np.stack([np.interp(tg[after], ts, ant[:, i]) for i in range(2)], axis=1)
        err = np.hypot(*(at - enu[after, :2]).T)  # against the true fixes (the outlier's too)
        assert err.max() < (0.3 if smooth else 1.0), (smooth, err.max(), tg[after][err.argmax()])
        assert res.counts["gnss"]["rejected"] <= 3, (smooth, res.counts["gnss"])


def test_one_outlier_fix_does_not_split_a_standstill():
    """The RTK car stands 35 s at the start. One fix 25 m off at 20 s read as a second of
    motion between fixes: the stop was split, the IMU noise measured from what was left
    (accel 8.7e-3 → 5.0e-3 m/s²/√Hz) and three good fixes 20 s later were refused. A fix
    away from both its neighbours is left out of the standstill test."""
    from dataclasses import replace

    from navtool.nav import FuseConfig, fuse
    from navtool.nav.inputs import prepare
    from navtool.nav.preint import preintegrate
    from navtool.nav.standstill import static_intervals

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    k = int(np.searchsorted((g.t_ns - rec.imu.t_ns[0]) * 1e-9, 20.0))
    lat = np.array(g.lat_deg, float)
    lat[k] += 25.0 / 111_320.0
    bad = replace(rec, gnss=replace(g, lat_deg=lat))
    cfg = FuseConfig().with_vehicle(imu_mounting_rpy_deg=(1.8, -6.5, 175.0))
    z = np.zeros(3)
    static = {}
    for name, r in (("good", rec), ("outlier", bad)):
        inp = prepare(r, cfg)
        pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z)
        t = inp.t_ep[:-1] + (inp.t0_ns - rec.imu.t_ns[0]) * 1e-9
        static[name] = static_intervals(inp, pre, cfg)[(t > 5.0) & (t < 30.0)]
    assert static["good"].all() and static["outlier"].all()
    res = fuse(bad)
    assert res.counts["gnss"]["rejected"] <= 1, res.counts["gnss"]


def test_one_sample_imu_glitches_are_not_motion():
    """A saturated or corrupted IMU sample (+30 rad/s on z for 10 ms: 17° of heading never
    turned; +150 m/s² on x) inside a GNSS outage of the RTK car: the smoothed path went 29 m
    off and the causal one 140 m; the accelerometer's made the smoother refuse 30 fixes.
    Replaced by its neighbours' mean, and said. Vibration at the Nyquist rate (±30 m/s²
    alternating every sample) is no glitch."""
    from dataclasses import replace

    from navtool.geodesy import geodetic_to_enu
    from navtool.nav import FuseConfig, fuse
    from navtool.nav.samplecheck import _one_sample_spikes
    from navtool.report.masked import antenna_track

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    imu, g = rec.imu, rec.gnss
    ti = (imu.t_ns - imu.t_ns[0]) * 1e-9
    gyro, acc = np.array(imu.gyro_b_rps), np.array(imu.accel_b_mps2)
    gyro[np.searchsorted(ti, 95.0), 2] += 30.0
    acc[np.searchsorted(ti, 60.0), 0] += 150.0
    bad = replace(rec, imu=replace(imu, gyro_b_rps=gyro, accel_b_mps2=acc))
    cfg = FuseConfig()
    cfg = replace(cfg, outages_s=((80.0, 30.0),), filter=replace(cfg.filter, time_base="gnss"))
    res = fuse(bad, cfg)
    assert any("one-sample glitches replaced" in w and "1 accel" in w and "1 gyro" in w
               for w in res.warnings), res.warnings  # fmt: skip
    assert res.counts["gnss"]["rejected"] == 0, res.counts["gnss"]
    sol = res.solutions["fused"]
    ant = antenna_track(sol, res.states["t_ns"], res.states["gnss_lever_m"])
    tg = (g.t_ns - imu.t_ns[0]) * 1e-9
    enu = np.asarray(geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, rec.origin))
    inside = (tg > 80.0) & (tg < 110.0)
    ts = (sol.t_ns - imu.t_ns[0]) * 1e-9
    at = np.stack([np.interp(tg[inside], ts, ant[:, i]) for i in range(2)], axis=1)
    assert np.hypot(*(at - enu[inside, :2]).T).max() < 1.0  # measured 0.49 m (clean: 0.49)
    buzz = 9.8 + 30.0 * (-1.0) ** np.arange(4000)
    assert not _one_sample_spikes(buzz, 50.0, 100).any()


def test_the_fix_held_back_after_an_outage_is_not_counted_as_refused():
    """The first fix after an outage that the gate refuses waits for the next to agree with
    it before the re-anchoring (an outlier is not forced in). When the next agrees it was no
    outlier: not counted as refused, and the outage not reported as "rejected fixes" (the
    log cut 135 s in, moving, outages 10 s after the cut and 40 s apart, as the held-out
    half's: every outage had been followed by one "rejected" fix)."""
    from score_rtk import cut

    from navtool.nav import FuseConfig, fuse

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    rec = cut(rec, 135.0)
    res = fuse(rec, FuseConfig(outages_s=((10.0, 30.0), (50.0, 30.0), (90.0, 30.0))))
    assert res.counts["gnss"]["rejected"] == 0, res.nis["gnss"][res.nis["gnss"][:, 2] == 0]
    assert [o["reason"] for o in res.outages] == ["masked (--gnss-outage)"] * 3, res.outages


@pytest.mark.parametrize("shift_s", [18.0, -18.0])
def test_gnss_stamps_a_leap_second_count_off_are_found(shift_s):
    """A driver stamping GPS time into a UTC log (or the reverse) puts the fixes 18 s off
    the IMU, beyond the ±10 s the clock correlation searches: the RTK car so shifted had
    275-404 of 1080 fixes refused and failed its self-checks, no offset found. Tried at
    ±(GPS − UTC) where nothing was found nearer: shifted, said, nothing refused."""
    from dataclasses import replace

    from navtool.nav import fuse

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    res = fuse(replace(rec, gnss=replace(g, t_ns=g.t_ns + int(shift_s * 1e9))))
    assert any("leap seconds: one of the two is GPS time" in w for w in res.warnings)
    # the unshifted log's 0.14 s latency on top (to the smoother's start dependence, 0.08 s)
    assert res.init["gnss_time_offset_s"] == pytest.approx(-shift_s + 0.14, abs=0.15)
    assert res.counts["gnss"]["rejected"] == 0, res.counts["gnss"]


def test_a_start_in_a_sharp_turn_levels_and_heads_the_filter_right():
    """The log cut 48–52 s in, in a 26 °/s turn at 5 m/s without wheels: the first second's
    specific force holds 2.3 m/s² of centripetal acceleration, which the level took for 11° of
    roll (now the receiver's course rate × speed is taken out: within 0.5°); the chords'
    courses carried back by the gyro trailed the vehicle's heading by the turn × the fixes'
    0.14 s latency (a rate term fitted beside the heading: at 50 s 4.9° → 1.0° off, its σ
    1.2° had claimed better). Against the whole log's smoothed attitude at the cut."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation
    from score_rtk import cut

    from navtool.nav import FuseConfig, fuse

    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    cfg = FuseConfig()
    cfg = replace(cfg, filter=replace(cfg.filter, time_base="gnss"))
    ref = fuse(rec, cfg).solutions["fused"]
    for start in (48.0, 50.0, 52.0):
        f = fuse(cut(rec, start), cfg, smooth=False).solutions["filter"]
        k = np.searchsorted(ref.t_ns, f.t_ns[0])
        e = Rotation.from_quat(f.quat_nb_xyzw[0]).as_euler("xyz", degrees=True)
        er = Rotation.from_quat(ref.quat_nb_xyzw[k]).as_euler("xyz", degrees=True)
        roll, yaw = e[0] - er[0], (e[2] - er[2] + 180.0) % 360.0 - 180.0
        assert abs(roll) < 1.5, (start, roll)  # measured 0.2, 0.0, 0.4 (was −7.6, −11, −11)
        assert abs(yaw) < 2.5, (start, yaw)  # measured 0.9, −1.0, 2.1 (was −1.9, −4.9, 0.4)


def test_a_causal_filter_optimistic_through_an_outage_says_so(monkeypatch):
    """Cut 50 s in (a moving start in a sharp turn), outages 10 s and 50 s later: the causal
    filter drifts 15.6 % and 4.9 % and comes out of them with corrections of 10 m where its σ
    said 1.5 m: without a smoother nothing said so. The whole log's causal run (its σ
    covering its drift) says nothing."""
    import score_rtk
    from score_rtk import score

    def said(res):
        return [w for w in res.warnings if "came out of" in w and "GNSS outage" in w]

    monkeypatch.setattr(score_rtk, "WINDOWS", ((60.0, 30.0), (100.0, 30.0)))
    _, res, _ = score(RTK, smooth=False, start_s=50.0)
    assert said(res) and "came out of 2 of 2" in said(res)[0]
    monkeypatch.undo()
    _, res, _ = score(RTK, smooth=False)
    assert not said(res)
