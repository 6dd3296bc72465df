"""MCAP files written by other tools than ROS (profile "": Foxglove's SDK, a team's own
logger): their channels read from the file's own schemas — ROS 2 CDR with ``ros2msg``
schemas, JSON (objects addressed by field paths as messages are), protobuf (decoded from the
file's FileDescriptorSets by mcap-protobuf-support, ``navtool[protobuf]``); Foxglove's
``foxglove.LocationFix`` known by its schema's name, an IMU schema by sensor_msgs/Imu's
vector field names. The readers' interface is the part of rosbags' ``AnyReader`` that
``bag_read.read_bag`` uses."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from navtool.errors import InputError


def norm_type(t: str) -> str:
    """ROS 1 names (sensor_msgs/Imu) → ROS 2 (sensor_msgs/msg/Imu)."""
    p = t.split("/")
    return f"{p[0]}/msg/{p[1]}" if len(p) == 2 else t


# the stamp of a type without a ROS header (Foxglove's schemas: a "timestamp")
STAMPS = {
    "foxglove.LocationFix": "timestamp",
    # Autoware's SteeringReport carries a stamp without a header
    "autoware_vehicle_msgs/msg/SteeringReport": "stamp",
    "autoware_auto_vehicle_msgs/msg/SteeringReport": "stamp",
}


def read_imu_fields(m) -> dict:
    """An IMU message of a non-ROS schema with sensor_msgs/Imu's vector fields."""
    a, w = m.linear_acceleration, m.angular_velocity
    return {"accel": (a.x, a.y, a.z), "gyro": (w.x, w.y, w.z), "quat": (np.nan,) * 4}


def read_locationfix(m) -> dict:
    """foxglove.LocationFix (a JSON or protobuf MCAP channel): NavSatFix's fields (ENU
    covariance m², row-major; type 0 unknown) without a status: a fix."""
    cov = np.asarray(getattr(m, "position_covariance", None) or [np.nan] * 9, float)
    cov = cov.reshape(3, 3)
    if int(getattr(m, "position_covariance_type", 0) or 0) == 0:
        cov = np.full((3, 3), np.nan)
    return {
        "lat": float(m.latitude),
        "lon": float(m.longitude),
        "alt": float(getattr(m, "altitude", np.nan)),
        "cov": cov,
        "status": 0,
        "sats": -1,
    }


class PlainMcap:
    """The part of rosbags' ``AnyReader`` that ``read_bag`` uses, for MCAP files whose
    header profile is not ROS's (written by other tools): ROS 2 CDR channels with ``ros2msg``
    schemas, JSON and protobuf channels; types come from the file's own schemas; other
    channels are not sensor input and are left out (``fuse`` still copies them)."""

    def __init__(self, path: Path, ts, summary):
        from types import SimpleNamespace

        from rosbags.typesys import get_types_from_msg

        self.path, self.ts, self._summary = path, ts, summary
        self.connections = []
        self._by_id = {}
        self._json: set[str] = set()
        self._proto: dict[str, Any] = {}  # type → decoder (mcap-protobuf-support)
        for cid, ch in summary.channels.items():
            sch = summary.schemas.get(ch.schema_id)
            if ch.message_encoding == "protobuf" and sch is not None and sch.name:
                # protobuf messages (Foxglove's SDK and schemas): decoded from the file's own
                # descriptors by mcap-protobuf-support; fields by name, as JSON's
                name = sch.name
                if name not in self._proto:
                    self._proto[name] = _protobuf_decoder(path, sch)
                conn = SimpleNamespace(id=cid, topic=ch.topic, msgtype=name)
                self.connections.append(conn)
                self._by_id[cid] = conn
                continue
            if ch.message_encoding == "json":
                # JSON messages: read as objects of their fields (a field mapping, or a type
                # navtool knows by its schema's name: foxglove.LocationFix, sensor_msgs/msg/Imu)
                name = norm_type(sch.name) if sch is not None and sch.name else f"json:{ch.topic}"
                self._json.add(name)
                conn = SimpleNamespace(id=cid, topic=ch.topic, msgtype=name)
                self.connections.append(conn)
                self._by_id[cid] = conn
                continue
            if ch.message_encoding != "cdr" or sch is None or sch.encoding != "ros2msg":
                continue
            name = norm_type(sch.name)
            if name not in ts.types:
                try:
                    ts.register(get_types_from_msg(sch.data.decode(), name))
                except Exception:
                    continue  # a definition rosbags cannot parse: not a sensor topic for us
            conn = SimpleNamespace(id=cid, topic=ch.topic, msgtype=name)
            self.connections.append(conn)
            self._by_id[cid] = conn
        self.by_fields = self._imu_by_fields()

    def _imu_by_fields(self) -> dict[str, tuple[str, Callable, str]]:
        """JSON/protobuf types whose first message has sensor_msgs/Imu's vector fields
        (linear_acceleration, angular_velocity with x, y, z): type → ("imu", reader, stamp
        path). A Foxglove-SDK logger's own IMU schema usually mirrors the ROS message."""
        from mcap.reader import make_reader

        cand = {
            c.msgtype: c
            for c in self.connections
            if c.msgtype in self._json or c.msgtype in self._proto
        }
        if not cand:
            return {}
        out = {}
        topics = [c.topic for c in cand.values()]
        seen: set[str] = set()
        with open(self.path, "rb") as f:
            for _, ch, msg in make_reader(f).iter_messages(topics=topics):
                ty = self._by_id[ch.id].msgtype if ch.id in self._by_id else None
                if ty is None or ty in seen:
                    continue
                seen.add(ty)
                try:
                    m = self.deserialize(msg.data, ty)
                except Exception:  # noqa: BLE001 - not decodable: not an input
                    continue
                vec = lambda v: all(hasattr(v, a) for a in "xyz")  # noqa: E731
                a, w = getattr(m, "linear_acceleration", None), getattr(m, "angular_velocity", None)
                if a is not None and w is not None and vec(a) and vec(w):
                    stamp = "timestamp" if hasattr(m, "timestamp") else "header.stamp"
                    out[ty] = ("imu", read_imu_fields, stamp)
                if len(seen) == len(cand):
                    break
        return out

    @classmethod
    def open_or_none(cls, path: Path, ts, foreign_only: bool = False):
        """The reader, or None (not an MCAP file, no summary; ``foreign_only``: also for a
        ROS profile, which rosbags reads)."""
        from mcap.reader import make_reader

        if not (str(path).endswith(".mcap") and Path(path).is_file()):
            return None
        try:
            with open(path, "rb") as f:
                r = make_reader(f)
                if foreign_only and r.get_header().profile in ("ros1", "ros2"):
                    return None
                summary = r.get_summary()
        except Exception:
            return None
        return cls(path, ts, summary) if summary is not None else None

    def messages(self, connections=()):
        from mcap.reader import make_reader

        want = {c.id for c in connections}
        with open(self.path, "rb") as f:
            for _, ch, msg in make_reader(f).iter_messages(log_time_order=False):
                if ch.id in want:
                    yield self._by_id[ch.id], msg.log_time, msg.data

    def deserialize(self, data, msgtype):
        if msgtype in self._proto:
            return self._proto[msgtype](data)
        if msgtype in self._json:
            import json

            return json.loads(data, object_hook=lambda d: _Fields(**d))
        return self.ts.deserialize_cdr(data, msgtype)

    def close(self):
        pass


def _protobuf_decoder(path: Path, schema):
    """A decoding function for one protobuf schema of an MCAP file (its FileDescriptorSet)."""
    try:
        from mcap_protobuf.decoder import DecoderFactory
    except ImportError as exc:
        raise InputError(
            f"{path}: protobuf channels ({schema.name}); reading them needs "
            "mcap-protobuf-support: pip install 'navtool[protobuf]'"
        ) from exc
    dec = DecoderFactory().decoder_for("protobuf", schema)
    if dec is None:
        raise InputError(f"{path}: schema {schema.name}: not a protobuf FileDescriptorSet")
    return dec


class _Fields:
    """A JSON object's fields as attributes (the field paths of a mapping address them as a
    ROS message's); its keys listed as a dataclass's would be, for the errors that name them."""

    def __init__(self, **kw):
        self.__dict__.update(kw)
        self.__dataclass_fields__ = dict.fromkeys(kw)
        self.__msgtype__ = "JSON object"
