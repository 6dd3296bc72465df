"""NovAtel OEM ASCII logs: two real BESTPOSA lines (from NovAtel's public decoder tests, their
CRCs as the receiver wrote them) read as the manual defines them, and a simulated drive
written as BESTPOSA/BESTVELA beside an IMU log, fused."""

from __future__ import annotations

import numpy as np
import pytest

from navtool.errors import InputError
from navtool.io import read_recording, write_recording
from navtool.io.readers.novatel_read import crc32
from navtool.io.sniff import sniff
from navtool.model import replace
from navtool.sim import simulate

REAL = (
    b"#BESTPOSA,COM1,0,83.5,FINESTEERING,2163,329760.000,02400000,b1f6,65535;SOL_COMPUTED,"
    b"SINGLE,51.15043874397,-114.03066788586,1097.6822,-17.0000,WGS84,1.3648,1.1806,3.1112,"
    b'"",0.000,0.000,18,18,18,0,00,02,11,01*c3194e35\r\n'
    b"#BESTPOSA,COM1,0,60.5,FINESTEERING,2166,327153.000,02000000,b1f6,16248;SOL_COMPUTED,"
    b"WAAS,51.15043699323,-114.03067932462,1096.9772,-17.0000,WGS84,0.6074,0.5792,0.9564,"
    b'"131",7.000,0.000,42,34,34,28,00,0b,1f,37*47bbdc4f\r\n'
)


def _line(name: str, week: int, tow: float, body: str) -> bytes:
    core = f"{name},COM1,0,80.0,FINESTEERING,{week},{tow:.3f},02000000,b1f6,16248;{body}"
    return f"#{core}*{crc32(core.encode()):08x}\r\n".encode()


def test_real_bestpos_lines():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "span.ASC"
        p.write_bytes(REAL)
        assert sniff(p) == "novatel"
        g = read_recording(p).gnss
    np.testing.assert_allclose(g.lat_deg, [51.15043874397, 51.15043699323])
    np.testing.assert_allclose(g.alt_m, [1097.6822 - 17.0, 1096.9772 - 17.0])  # + undulation
    sd = np.sqrt(np.asarray(g.pos_cov_m2)[:, [0, 1, 2], [0, 1, 2]])
    np.testing.assert_allclose(sd[0], [1.1806, 1.3648, 3.1112])  # east = lon σ, north = lat σ
    assert list(g.status) == [0, 1]  # SINGLE, WAAS (SBAS)
    # GPS week 2163, 329760 s → UTC (18 leap seconds)
    assert int(g.t_ns[0]) == (315964800 + 2163 * 604800 + 329760 - 18) * 10**9


def test_simulated_drive_as_bestpos_fuses(tmp_path):
    from navtool.nav import fuse

    rec = simulate("drive", seed=4, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.1)
    g = rec.gnss
    out = []
    gps = (np.asarray(g.t_ns) * 1e-9) - 315964800 + 18
    for i in range(len(g)):
        week, tow = int(gps[i] // 604800), gps[i] % 604800
        sd = np.sqrt(np.asarray(g.pos_cov_m2)[i].diagonal())
        kind = "INS_RTKFIXED" if i == 50 else "SINGLE"
        body = (
            f"SOL_COMPUTED,{kind},{g.lat_deg[i]:.11f},{g.lon_deg[i]:.11f},"
            f"{g.alt_m[i] - 47.0:.4f},47.0000,WGS84,{sd[1]:.4f},{sd[0]:.4f},"
            f'{sd[2]:.4f},"",0.000,0.000,{int(g.num_sats[i])},12,12,12,0,6,0,3'
        )
        out.append(_line("BESTPOSA", week, tow, body))
        v = np.asarray(g.vel_n_mps[i])
        spd, trk = np.hypot(v[0], v[1]), np.degrees(np.arctan2(v[0], v[1])) % 360
        out.append(_line("BESTVELA", week, tow + 0.05,
                         f"SOL_COMPUTED,DOPPLER_VELOCITY,0.050,0.000,{spd:.4f},{trk:.4f},"
                         f"{v[2]:.4f},0.0"))  # fmt: skip
    bad = bytearray(out[40])
    bad[bad.index(b",SINGLE,") + 9] ^= 1  # a changed digit: the CRC no longer matches
    out[40] = bytes(bad)
    log = tmp_path / "span.gps"
    log.write_bytes(b"".join(out))
    r = read_recording(log)
    notes = " ".join(r.provenance["notes"])
    assert "1 damaged lines" in notes and "1 fixes of the receiver's INS blend" in notes, notes
    k = np.searchsorted(g.t_ns, r.gnss.t_ns)  # the damaged line's epoch is missing
    np.testing.assert_array_equal(r.gnss.t_ns, np.asarray(g.t_ns)[k])
    assert len(k) == len(g) - 1 and 20 not in k
    ok = np.isfinite(r.gnss.lat_deg)
    assert ok.sum() == len(g) - 2  # and the INS blend's is no fix
    np.testing.assert_allclose(r.gnss.lat_deg[ok], np.asarray(g.lat_deg)[k][ok], atol=1e-10)
    np.testing.assert_allclose(r.gnss.alt_m[ok], np.asarray(g.alt_m)[k][ok], atol=1e-3)
    vel = np.asarray(r.gnss.vel_n_mps)
    assert np.nanmax(np.abs(vel[5:-5, :2] - np.asarray(g.vel_n_mps)[k][5:-5, :2])) < 0.5
    imu = tmp_path / "imu.mcap"
    write_recording(replace(rec, gnss=None), imu)
    res = fuse(read_recording([imu, log]))
    sol, gt = res.solutions["fused"], rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = sol.pos_n_m[:, :2] - ref
    e -= np.median(e, axis=0)  # the ENU origins
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 1.0


def test_a_novatel_log_without_positions_says_what_it_has(tmp_path):
    p = tmp_path / "imu_only.ASC"
    p.write_bytes(_line("INSPVAXA", 2163, 1.0, "INS_SOLUTION_GOOD,INS_RTKFIXED,51.1,-114.0"))
    with pytest.raises(InputError, match="no BESTPOSA.*logs seen: INSPVAXA"):
        read_recording(p)
