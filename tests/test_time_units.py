"""A time column in the wrong unit (ms read as s, s as µs): the rate no sensor has is named
with the fix, one line, exit 2 (was an 'IMU gap of 10 s' listing a thousand windows, or a
numpy error)."""

from __future__ import annotations

import numpy as np
import pytest

from navtool.errors import DataError
from navtool.model import replace
from navtool.nav import fuse
from navtool.sim import simulate


@pytest.mark.parametrize("k, says", [(1000.0, "ms or µs read as s"), (1e-3, "s read as ms")])
def test_imu_time_unit_mistake(k, says):
    rec = simulate("drive", seed=3, duration_s=60, n_outages=0)
    t0 = int(rec.imu.t_ns[0])
    imu = replace(rec.imu, t_ns=(t0 + (rec.imu.t_ns - t0) * k).astype(np.int64))
    with pytest.raises(DataError, match=f"a rate no IMU has.*{says}"):
        fuse(replace(rec, imu=imu))


def test_csv_in_ms_declared_s_is_one_line(tmp_path, cli):
    rec = simulate("drive", seed=3, duration_s=30, n_outages=0)
    t = (rec.imu.t_ns - rec.imu.t_ns[0]) * 1e-6  # ms
    a, w = np.asarray(rec.imu.accel_b_mps2), np.asarray(rec.imu.gyro_b_rps)
    rows = ["t,ax,ay,az,gx,gy,gz"] + [
        f"{t[i]:.3f},{a[i, 0]:.6f},{a[i, 1]:.6f},{a[i, 2]:.6f},{w[i, 0]:.7f},{w[i, 1]:.7f},"
        f"{w[i, 2]:.7f}"
        for i in range(len(t))
    ]
    (tmp_path / "imu.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "m.toml").write_text(
        '[csv]\ntime = { column = "t", unit = "s" }\n[csv.imu]\n'
        'accel = { columns = ["ax", "ay", "az"], unit = "m/s^2" }\n'
        'gyro = { columns = ["gx", "gy", "gz"], unit = "rad/s" }\n'
    )
    r = cli(
        "fuse", tmp_path / "imu.csv", "--mapping", tmp_path / "m.toml", "-o", tmp_path / "f.mcap"
    )
    assert r.code == 2 and "a rate no IMU has" in r.err, r.err
    assert len(r.err.strip().splitlines()) == 1


@pytest.mark.parametrize("wheels", [True, False])
def test_gnss_in_radians_read_as_degrees(wheels):
    """Latitude/longitude in radians taken for degrees: the track shrinks 57.3×, a car's turns
    at walking pace. With wheels: the wheel speed 60× the track, now with the radians named
    (it said 'check the unit, wheel radius or encoder scale'); without: the IMU's turns
    (lateral acceleration over yaw rate) against the fixes' speed (it fused, refusing 101 of
    120 fixes as an IMU worse than it says)."""
    from navtool.model import Origin

    rec = simulate("drive", seed=3, duration_s=120, n_outages=0)
    g = rec.gnss
    g = replace(g, lat_deg=np.radians(g.lat_deg), lon_deg=np.radians(g.lon_deg))
    bad = replace(rec, gnss=g, references={}, origin=Origin(float(g.lat_deg[0]),
                  float(g.lon_deg[0]), 240.0))  # fmt: skip
    if not wheels:
        bad = replace(bad, wheel=None)
    with pytest.raises(DataError, match="radians read as degrees"):
        fuse(bad)


@pytest.mark.parametrize(
    "scale, says",
    [(0.0, "zero covariance"), (1e4, "unit mistake"), (1e-4, "less than they scatter")],
)
def test_gnss_covariance_zero_or_in_the_wrong_unit(scale, says):
    """A driver's zero covariance called known (102 of 120 fixes refused, blamed on the IMU),
    one in cm² read as m² (σ 200 m for 2 m fixes: 10.6 m RMS) and one 100× too small (σ 2 cm
    for 2 m fixes: 102 of 120 refused, "the IMU is probably uncalibrated"): taken as unknown
    and measured from the fixes' scatter, said."""
    from navtool.io import read_recording, write_recording

    rec = simulate("drive", seed=3, duration_s=120, n_outages=0)
    g = rec.gnss
    bad = replace(rec, gnss=replace(g, pos_cov_m2=np.asarray(g.pos_cov_m2) * scale))
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        r = read_recording(write_recording(bad, Path(d) / "c.mcap"))
    res = fuse(r)
    said = " ".join(res.warnings + r.provenance.get("notes", []))
    assert says in said, said
    assert res.counts["gnss"]["rejected"] <= 3
    sol, gt = res.solutions["fused"], rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((sol.pos_n_m[:, :2] - ref) ** 2, axis=1))) < 1.5


@pytest.mark.parametrize("unit", ["ddmm", "1e-7deg", "rad"])
def test_csv_latlon_units(tmp_path, unit):
    """Latitude/longitude columns as NMEA ddmm.mmmm, u-blox/PX4 integer 1e-7 degrees or
    radians: without the unit the first two are beyond ±90°/±180°, said with the unit to
    map (it was 'a damaged file, or a unit wrong by orders of magnitude'); with it, read."""
    from navtool.io import read_recording
    from navtool.io.mapping import Mapping

    rec = simulate("drive", seed=3, duration_s=30, n_outages=0)
    g = rec.gnss

    def enc(x):
        if unit == "ddmm":
            d = np.floor(x)
            return d * 100 + (x - d) * 60
        return np.round(x * 1e7) if unit == "1e-7deg" else np.radians(x)

    lat, lon = enc(np.asarray(g.lat_deg)), enc(np.asarray(g.lon_deg))
    t = (g.t_ns - g.t_ns[0]) * 1e-9
    rows = ["t,lat,lon,alt"] + [f"{a:.3f},{b:.10f},{c:.10f},240" for a, b, c in zip(t, lat, lon)]
    (tmp_path / "g.csv").write_text("\n".join(rows) + "\n")
    base = '[csv]\ntime = { column = "t", unit = "s" }\n[csv.gnss]\nalt = "alt"\n'
    (tmp_path / "bare.toml").write_text(base + 'lat = "lat"\nlon = "lon"\n')
    (tmp_path / "unit.toml").write_text(
        base + f'lat = {{ column = "lat", unit = "{unit}" }}\n'
        f'lon = {{ column = "lon", unit = "{unit}" }}\n'
    )
    if unit != "rad":  # (radians are within range: the track's scale tells, test above)
        with pytest.raises(DataError, match=f'unit = "{unit}"'):
            read_recording(tmp_path / "g.csv", Mapping.load(tmp_path / "bare.toml"))
    r = read_recording(tmp_path / "g.csv", Mapping.load(tmp_path / "unit.toml"))
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=2e-7)
    np.testing.assert_allclose(r.gnss.lon_deg, g.lon_deg, atol=2e-7)


def test_gnss_in_radians_on_a_straight_drive_is_named_by_where_it_lies(tmp_path):
    """Radians read as degrees put every place on Earth within 1.6°/3.1° of 0°N 0°E, the open
    sea of the Gulf of Guinea: named there, before any fusion (a drive without turns or
    wheels gave the other checks nothing to go on). A bag's NavSatFix in radians reads with
    [units] latlon = "rad"."""
    from navtool.io import Mapping, read_recording, write_recording

    rec = simulate("drive", seed=3, duration_s=60, n_outages=0)
    g = rec.gnss
    bad = replace(
        rec, gnss=replace(g, lat_deg=np.radians(g.lat_deg), lon_deg=np.radians(g.lon_deg))
    )
    p = write_recording(bad, tmp_path / "rad.mcap")
    r = read_recording(p)
    with pytest.raises(DataError, match="open sea") as e:
        fuse(r)
    assert f"in radians they are {np.median(g.lat_deg):.2f}" in str(e.value)
    m = tmp_path / "m.toml"
    m.write_text('[units]\nlatlon = "rad"\n')
    r2 = read_recording(p, Mapping.load(m))
    r0 = read_recording(write_recording(rec, tmp_path / "d.mcap"))
    np.testing.assert_allclose(r2.gnss.lat_deg, r0.gnss.lat_deg, atol=1e-9)
    np.testing.assert_allclose(r2.gnss.lon_deg, r0.gnss.lon_deg, atol=1e-9)


def test_fixes_all_flagged_no_fix_while_they_travel_say_how_to_use_them(tmp_path):
    """A driver that never sets NavSatStatus (every fix −1) on a drive: "dead-reckoning only"
    was all it said; now the fixes' travel is named with the mapping that takes them, and
    that mapping fuses them."""
    from navtool.io import Mapping, read_recording, write_recording

    rec = simulate("drive", seed=5, duration_s=120, n_outages=0)
    g = rec.gnss
    bad = replace(rec, gnss=replace(g, status=np.full(len(g), -1, np.int8)))
    p = write_recording(bad, tmp_path / "nofix.mcap")
    res = fuse(read_recording(p))
    w = [x for x in res.warnings if "never has a usable fix" in x]
    assert len(w) == 1 and "status NO_FIX while their positions travel" in w[0]
    m = tmp_path / "m.toml"
    m.write_text("[fields.gnss]\n" + w[0].split("[fields.gnss] ")[1].split(" in a mapping")[0]
                 .replace(", ", "\n") + "\n")  # fmt: skip
    res2 = fuse(read_recording(p, Mapping.load(m)))
    assert res2.counts["gnss"]["used"] > 0.9 * len(g)


def test_fixes_all_from_zero_satellites_are_a_count_not_filled_in(tmp_path):
    """gps_msgs/GPSFix with satellites_used left at 0 on every fix: all 121 of a drive's
    fixes were dropped as "< 4 satellites" (dead reckoning only); the count is unknown."""
    from navtool.io import read_recording, write_recording

    rec = simulate("drive", seed=5, duration_s=120, n_outages=0)
    g = rec.gnss
    bad = replace(rec, gnss=replace(g, num_sats=np.zeros(len(g), np.int16)))
    r = read_recording(write_recording(bad, tmp_path / "s.mcap"))
    assert r.gnss.has_fix.all() and r.gnss.num_sats is None
    assert any("0 satellites used" in n for n in r.provenance["notes"])
    assert fuse(r).counts["gnss"]["used"] > 0.9 * len(g)


def test_a_simulator_world_about_null_island_is_not_taken_for_radians():
    """Gazebo's default spherical coordinates put a simulated robot's fixes within metres of
    0°N 0°E: real degrees there, fused (the radians check names only places that radians
    put in the open sea beyond a few km of it)."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.model import Origin

    rec = simulate("drive", seed=5, duration_s=60, n_outages=0)
    g = rec.gnss
    lat, lon, alt = enu_to_geodetic(
        geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, rec.origin), Origin(0.0, 0.0, 0.0)
    )
    r = replace(rec, gnss=replace(g, lat_deg=lat, lon_deg=lon, alt_m=alt), references={},
                origin=None)  # fmt: skip
    res = fuse(r)
    assert res.counts["gnss"]["used"] > 0.9 * len(g)
    assert not any("radians" in w for w in res.warnings)


def test_stamps_past_2038_are_one_line(tmp_path, cli):
    """An epoch added to stamps that already were epoch times (an EuRoC-style CSV in ns):
    past 2038 no ROS message carries them — one line naming the file (was a traceback from
    the MCAP writer's int32 seconds after the whole fuse)."""
    rec = simulate("drive", seed=3, duration_s=10, n_outages=0)
    t = rec.imu.t_ns + 1403636579758555392
    a, w = np.asarray(rec.imu.accel_b_mps2), np.asarray(rec.imu.gyro_b_rps)
    rows = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"] + [
        f"{t[i]},{w[i, 0]:.7f},{w[i, 1]:.7f},{w[i, 2]:.7f},{a[i, 0]:.6f},{a[i, 1]:.6f},"
        f"{a[i, 2]:.6f}"
        for i in range(len(t))
    ]  # fmt: skip
    (tmp_path / "data.csv").write_text("\n".join(rows) + "\n")
    r = cli("fuse", tmp_path / "data.csv", "-o", tmp_path / "f.mcap")
    assert r.code == 2 and "past 2038" in r.err and "data.csv" in r.err, r.err
    assert not (tmp_path / "f.mcap").exists()


def test_gnss_stamps_a_leap_second_count_off_by_the_wheels():
    """A simulated 3 min drive whose fixes are stamped 18 s late (GPS time into a UTC log):
    its speed changes fit every lag within ±2 s of the leap about alike, so the latency
    search found no peak and it fused 99.5 m off, failing without a word on the clock. The
    wheel speed against the fixes' speed, standstills included, scores 0.83 at −18 s and
    ≤ 0.3 at 0 and +18 s: shifted, said, as good as the unshifted log."""
    rec = simulate("drive", seed=2, duration_s=180.0)
    g = rec.gnss
    res = fuse(replace(rec, gnss=replace(g, t_ns=g.t_ns + 18_000_000_000)))
    assert any("leap seconds: one of the two is GPS time" in w for w in res.warnings)
    assert res.init["gnss_time_offset_s"] == pytest.approx(-18.0, abs=0.1)
    assert res.checks["fused"]["verdict"] == "pass"


@pytest.mark.parametrize("jitter_ns", [0, 1000])
def test_imu_stamped_in_batches_is_restamped(tmp_path, cli, jitter_ns):
    """A driver stamping each USB read of 4 samples on its arrival (one stamp for four, or
    four microseconds apart): the repeats were dropped as duplicate stamps (9000 of 12001
    samples lost, said as 'check them'), the microsecond steps an error ('1e+06 Hz, the time
    column's unit is wrong'). Re-stamped evenly 10 ms apart, said; every sample kept, and
    the fusion as good as from the true stamps (within 0.3 m RMS of it)."""
    from navtool.io import Mapping, read_recording

    rec = simulate("drive", seed=2, duration_s=120.0)
    i = rec.imu
    t = (i.t_ns // 40_000_000) * 40_000_000 + (np.arange(len(i.t_ns)) % 4) * jitter_ns
    df = rec.frame("imu").drop(columns=["t_s", "stamp_ns"])
    df.insert(0, "time_ns", t)
    df.to_csv(tmp_path / "imu.csv", index=False)
    got = read_recording([tmp_path / "imu.csv"], Mapping())
    assert len(got.imu) == len(i)
    steps = np.diff(got.imu.t_ns[:-1])
    assert np.all(steps == 10_000_000), np.unique(steps)
    rec.frame("gnss").to_csv(tmp_path / "gps.csv", index=False)
    rec.frame("wheel").to_csv(tmp_path / "wheel.csv", index=False)
    r = cli("fuse", tmp_path / "imu.csv", tmp_path / "gps.csv", tmp_path / "wheel.csv",
            "-o", tmp_path / "f.mcap")  # fmt: skip
    assert r.code == 0, r.err
    assert "stamped in batches of 4 every 40 ms" in r.err
    assert "starts moving" not in r.err


@pytest.mark.parametrize("shift_ms", [-30, 30])
def test_an_imu_starting_apart_from_the_wheels_starts_at_rest(shift_ms):
    """The IMU's first sample 30 ms before (or after) the first wheel speed: the epochs
    without a wheel sample counted as moving, and a drive starting at rest was fused as a
    moving start — no level from the standstill, no heading, 0.35 → 1.67 m RMS."""
    rec = simulate("drive", seed=2, duration_s=120.0)
    rec = replace(rec, mag=None)
    res = fuse(replace(rec, imu=replace(rec.imu, t_ns=rec.imu.t_ns + shift_ms * 1_000_000)))
    assert not any("starts moving" in w for w in res.warnings), res.warnings
    assert res.checks["fused"]["verdict"] == "pass"


def test_fixes_stamped_apart_from_the_wheels_keep_the_standstills():
    """Fixes stamped 0-50 ms off the wheel samples (a receiver's serial latency): an epoch
    at a fix's stamp had no wheel sample within 7.5 ms and counted as moving, so every fix
    broke a standstill and the drive, starting at rest, was fused as a moving start. The
    neighbours' wheel speed bridges it: the start at rest, ZUPTs through the stops."""
    rec = simulate("drive", seed=2, duration_s=180.0)
    g = rec.gnss
    jit = np.random.default_rng(0).uniform(0, 50e6, len(g)).astype(np.int64)
    res = fuse(replace(rec, gnss=replace(g, t_ns=g.t_ns + jit)))
    assert not any("starts moving" in w for w in res.warnings), res.warnings
    ref = fuse(rec)
    assert res.counts["zupt"]["used"] >= 0.9 * ref.counts["zupt"]["used"]


def test_a_recording_built_with_batched_stamps_is_named():
    """A Recording built by hand (the API) from a driver's batched stamps, four samples a
    microsecond apart every 40 ms: 'the time column's unit is wrong (1e+06 Hz)'. Named as
    batches, with the fix (files read by navtool.load are re-stamped)."""
    rec = simulate("drive", seed=2, duration_s=30.0)
    t = (rec.imu.t_ns // 40_000_000) * 40_000_000 + (np.arange(len(rec.imu)) % 4) * 1000
    with pytest.raises(DataError, match="stamped in batches of 4 every 40 ms"):
        fuse(replace(rec, imu=replace(rec.imu, t_ns=t)))
