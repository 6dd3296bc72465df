"""``calibrate apply``: calibrated streams on the canonical topics, raw ones under ``/raw/``."""

from __future__ import annotations

from pathlib import Path

from navtool.io.codecs import ros_msgs as rm
from navtool.io.recording import write_streams
from navtool.io.writers.mcap_write import McapOut, check_output_path
from navtool.model import MagSamples, Recording, replace


def write_calibrated(rec: Recording, cal, path: str | Path) -> Path:
    path = Path(path)
    check_output_path(path, [Path(s) for s in rec.provenance.get("sources", [])])
    acc, gyr, mag = (
        cal.apply_imu(
            rec.imu.accel_b_mps2 if rec.imu else None,
            rec.imu.gyro_b_rps if rec.imu else None,
            rec.mag.field_b_T if rec.mag else None,
        )
        if rec.imu
        else (None, None, None)
    )
    new = rec
    if rec.imu is not None:
        new = replace(new, imu=replace(rec.imu, accel_b_mps2=acc, gyro_b_rps=gyr))
    if rec.mag is not None and mag is not None:
        new = replace(new, mag=MagSamples(rec.mag.t_ns, mag, rec.mag.frame_id, rec.mag.topic))
    with McapOut(path) as out:
        write_streams(out, new)
        f = rm.MsgFactory(out.ts)
        if rec.imu is not None:
            out.write_many("/raw/imu", rm.IMU, rm.imu_msgs(f, rec.imu))
        if rec.mag is not None:
            out.write_many("/raw/mag", rm.MAG, rm.mag_msgs(f, rec.mag))
        for name, data in rec.metadata.items():
            if name != "navtool.origin":
                out.metadata(name, data)
        out.metadata("navtool.calibration", {"json": cal.to_json()})
    return path
