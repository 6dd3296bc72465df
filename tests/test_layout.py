"""Whole-topic decoding from message definitions (navtool.io.codecs.layout) against rosbags'
own deserializer, for CDR and ROS 1, with alignment-sensitive and variable-length fields."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from navtool.io.codecs.layout import decode_rows, stamp_ns
from navtool.io.codecs.typestore import typestore


def _gpsfix(T, i: int, sats: int):
    st = T["gps_msgs/msg/GPSStatus"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=7), frame_id="gps"
        ),
        satellites_used=sats,
        satellite_used_prn=np.arange(sats, dtype=np.int32) + i,
        satellites_visible=sats + 1,
        satellite_visible_prn=np.arange(sats + 1, dtype=np.int32),
        satellite_visible_z=np.zeros(sats + 1, np.int32),
        satellite_visible_azimuth=np.zeros(sats + 1, np.int32),
        satellite_visible_snr=np.full(sats + 1, 40, np.int32),
        status=-1 if i % 3 == 0 else 2,
        motion_source=1,
        orientation_source=2,
        position_source=3,
    )
    vals = {f: float(i) * 0.1 + k for k, f in enumerate(_GPS_FLOATS)}
    return T["gps_msgs/msg/GPSFix"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=100 + i, nanosec=123 * i),
            frame_id="antenna",
        ),
        status=st,
        **vals,
        position_covariance=np.arange(9, dtype=float) * i,
        position_covariance_type=i % 4,
    )


_GPS_FLOATS = (
    "latitude longitude altitude track speed climb pitch roll dip time gdop pdop hdop vdop "
    "tdop err err_horz err_vert err_track err_speed err_climb err_time err_pitch err_roll "
    "err_dip"
).split()


def _leaves(defs, msg, prefix=""):
    """(dotted path, value) of every numeric leaf of a rosbags message, by its definition."""
    for name, (kind, _spec) in defs[msg.__msgtype__][1]:
        v = getattr(msg, name)
        path = prefix + name
        if kind == 2:  # a nested message
            yield from _leaves(defs, v, path + ".")
        elif isinstance(v, str):
            continue
        elif isinstance(v, list):
            for k, e in enumerate(v):
                yield from _leaves(defs, e, f"{path}[{k}]." if len(v) > 1 else path + ".")
        else:
            yield path, v


@pytest.mark.parametrize("sats", [0, 3])
@pytest.mark.parametrize("ros1", [False, True])
def test_decode_rows_matches_rosbags(sats, ros1):
    ts = typestore()
    T = ts.types
    msgs = [_gpsfix(T, i, sats) for i in range(6)]
    ty = "gps_msgs/msg/GPSFix"
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    rows = np.stack([np.frombuffer(bytes(ser(m, ty)), np.uint8) for m in msgs])
    cols = decode_rows(rows, ty, ts.fielddefs, ros1=ros1)
    assert cols is not None
    assert cols["frame"] == "antenna"
    np.testing.assert_array_equal(stamp_ns(cols), [(100 + i) * 10**9 + 123 * i for i in range(6)])
    n_leaves = 0
    for i, m in enumerate(msgs):
        for path, v in _leaves(ts.fielddefs, m):
            np.testing.assert_array_equal(cols[path][i], v, err_msg=path)
            n_leaves += 1
    assert n_leaves > 6 * 35
    assert cols["status.satellite_used_prn"].shape == (6, sats)


def test_decode_rows_ros1_header_with_seq():
    """A ROS 1 bag's own Header (uint32 seq first): the layout with seq is found."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    ty = "sensor_msgs/msg/NavSatFix"
    msgs = [
        T[ty](
            header=T["std_msgs/msg/Header"](
                seq=i, stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=5), frame_id="gps"
            ),
            status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
            latitude=48.0 + i,
            longitude=11.0,
            altitude=500.0,
            position_covariance=np.eye(3).ravel() * i,
            position_covariance_type=2,
        )
        for i in range(4)
    ]
    rows = np.stack([np.frombuffer(bytes(ts.serialize_ros1(m, ty)), np.uint8) for m in msgs])
    cols = decode_rows(rows, ty, ts.fielddefs, ros1=True)
    assert cols is not None and cols["frame"] == "gps"
    np.testing.assert_array_equal(cols["latitude"], 48.0 + np.arange(4))
    np.testing.assert_array_equal(cols["header.seq"], np.arange(4))
    np.testing.assert_array_equal(cols["position_covariance"][:, 4], np.arange(4))


def test_decode_rows_refuses_rows_that_differ():
    """Different frame names (or sequence lengths) in one topic: None, the caller decodes
    message by message; a truncated row, another type: None as well."""
    ts = typestore()
    T = ts.types
    ty = "gps_msgs/msg/GPSFix"
    a, b = _gpsfix(T, 1, 2), _gpsfix(T, 2, 2)
    b.header.frame_id = "antennb"  # same length, other content
    rows = np.stack([np.frombuffer(bytes(ts.serialize_cdr(m, ty)), np.uint8) for m in (a, b)])
    assert decode_rows(rows, ty, ts.fielddefs) is None
    assert decode_rows(rows[:1, :-3], ty, ts.fielddefs) is None
    assert decode_rows(rows[:1], "sensor_msgs/msg/Imu", ts.fielddefs) is None
    assert decode_rows(rows[:1], "no_such/msg/Type", ts.fielddefs) is None
