"""A real handheld walk (rtklibexplorer/GNSS_IMU's walk_0827: a receiver and an IMU carried in
tight turns around a backyard at ~1 m/s, RTKLIB RTK fixes at 4 Hz, the IMU CSV as upstream's
converter writes it: GPS-scale epoch seconds, g, rad/s)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import navtool
from navtool.errors import ConfigError, DataError
from navtool.geodesy import geodetic_to_enu
from navtool.nav import FuseConfig, fuse

D = __import__("pathlib").Path(__file__).parent / "data" / "rtklib_walk_handheld"
FILES = [D / "imu_1730_sf.csv", D / "gnss_1730_sf.pos"]


def _load(mapping):
    with pytest.warns(navtool.NavtoolWarning):
        return navtool.load(FILES, mapping=mapping)


def test_the_walk_fuses_and_bridges_masked_fixes_to_centimetres():
    """With the built-in mapping, two 10 s windows of fixes hidden and scored at the
    antenna: 0.12 / 0.14 m (smoothed) over 12–13 m walked, 5 cm RMS at the other fixes."""
    rec = _load("gnss_imu_sf")
    g, t0 = rec.gnss, int(rec.imu.t_ns[0])
    wins = ((40.0, 10.0), (80.0, 10.0))
    cfg = replace(FuseConfig().with_vehicle(output_point_m="antenna"), outages_s=wins)
    res = fuse(rec, replace(cfg, filter=replace(cfg.filter, time_base="gnss")))
    sol = res.solutions["fused"]
    tg = (g.t_ns - t0) * 1e-9
    hidden = np.zeros(len(tg), bool)
    for a, d in wins:
        m = (tg >= a) & (tg < a + d) & g.has_fix
        hidden |= m
        z = geodetic_to_enu(g.lat_deg[m], g.lon_deg[m], g.alt_m[m], res.origin)[:, :2]
        p = np.stack([np.interp(g.t_ns[m], sol.t_ns, sol.pos_n_m[:, i]) for i in range(2)], 1)
        assert np.hypot(*(p - z).T).max() < 0.4
    m = g.has_fix & ~hidden
    z = geodetic_to_enu(g.lat_deg[m], g.lon_deg[m], g.alt_m[m], res.origin)[:, :2]
    p = np.stack([np.interp(g.t_ns[m], sol.t_ns, sol.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((p - z) ** 2, axis=1))) < 0.12
    assert res.checks["fused"]["verdict"] == "pass"


def test_a_gyro_in_rad_per_s_declared_deg_per_s_is_named_at_walking_pace(tmp_path):
    """At 1 m/s no course change passed the 3 m/s floor, so the gyro's unit went unchecked
    and the turns' lateral force over its 57× too small rate called the fixes' track
    "radians read as degrees". An RTK receiver's velocity has its course to degrees at a
    walk: the gyro is named."""
    bad = tmp_path / "walk.toml"
    bad.write_text(
        '[csv]\ntime = { column = 1, unit = "s", clock = "gpst" }\n[csv.imu]\n'
        'accel = { columns = [2, 3, 4], unit = "g" }\n'
        'gyro = { columns = [5, 6, 7], unit = "deg/s" }\n'
    )
    with pytest.raises(DataError, match=r"the gyro turns .*the unit is rad/s"):
        fuse(_load(str(bad)))


def test_a_sensor_key_under_csv_itself_is_named(tmp_path):
    """`accel = …` under [csv] instead of [csv.imu] (a first mapping's slip) read nothing:
    "the mapping selects no samples". Now it says where the key goes; an unknown key too."""
    m = tmp_path / "m.toml"
    m.write_text('[csv]\ntime = { column = 1, unit = "s" }\naccel = { columns = [2, 3, 4] }\n')
    with pytest.raises(ConfigError, match=r"\[csv\] accel: a key of the imu table .*\[csv.imu\]"):
        navtool.load(FILES[:1], mapping=str(m))
    m.write_text('[csv]\ntime = { column = 1, unit = "s" }\nrate = 100\n')
    with pytest.raises(ConfigError, match=r"\[csv\] rate: unknown key"):
        navtool.load(FILES[:1], mapping=str(m))


def test_a_headerless_csv_whose_first_row_is_cut_reads_its_columns(tmp_path):
    """Upstream's raw IMU file (imu_1730.csv) starts inside a line: 6 cells, then rows of 7
    (a logger opened mid-record). Its first row set the columns: "column '7' not found;
    columns are: 1 … 6". Now that row is left out, said, and column 7 (the ticks) reads."""
    rows = (D / "imu_1730_sf.csv").read_text().splitlines()[:200]
    cells = [r.split(",")[:7] for r in rows]
    text = ",".join(cells[0][1:]) + "\n" + "\n".join(",".join(c) for c in cells[1:]) + "\n"
    f = tmp_path / "raw.csv"
    f.write_text(text)
    m = tmp_path / "m.toml"
    m.write_text(
        '[csv]\ntime = { column = 1, unit = "s" }\n[csv.imu]\n'
        'accel = { columns = [2, 3, 4], unit = "g" }\ngyro = { columns = [5, 6, 7], '
        'unit = "rad/s" }\n'
    )
    with pytest.warns(navtool.NavtoolWarning, match="its first row has 6 cells"):
        rec = navtool.load([f], mapping=str(m))
    assert len(rec.imu) == 199
    np.testing.assert_allclose(rec.imu.gyro_b_rps[0], [float(x) for x in cells[1][4:7]])


def test_mounting_asked_of_a_carried_device_names_the_gnss_speed():
    """`calibrate mounting` on the walk (no wheels): refused, naming the GNSS speed and a
    carried device — it blamed "slip or a noisy wheel speed" of a log without wheels."""
    from navtool.errors import CalibrationError

    with pytest.raises(CalibrationError, match="GNSS speed's .*carried, handheld"):
        navtool.calibrate("mounting", _load("gnss_imu_sf"))


def test_without_a_mapping_the_layout_is_named(cli, tmp_path):
    """The converted file has no header: without -m it is refused, one line, naming the
    built-in mapping of its layout."""
    r = cli("fuse", *FILES, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and len(r.err.strip().splitlines()) == 1
    assert "a CSV without a header row" in r.err and "-m gnss_imu_sf" in r.err
