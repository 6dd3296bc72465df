"""Reading ROS 1 bags, ROS 2 bags (.db3/.mcap directories or files) and plain MCAP through
rosbags' AnyReader. Topics are found by message type; a mapping can name them and, for
custom message types, the fields to read. rosbags/mcap errors become ``InputError`` here."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from navtool.errors import ConfigError, InputError, NavtoolError, TopicError
from navtool.io.codecs import px4_msgs as px4
from navtool.io.codecs import ros_msgs as rm
from navtool.io.codecs.typestore import typestore
from navtool.io.fields import custom_reader, is_per_topic, topic_key
from navtool.io.mapping import Mapping
from navtool.io.raw import RawLog, RawStream
from navtool.io.readers.mcap_plain import STAMPS, PlainMcap, norm_type, read_locationfix

# stream → {msgtype: extractor}, in order of preference when several topics qualify
READERS: dict[str, dict[str, Callable[[Any], dict]]] = {
    "imu": {rm.IMU: rm.read_imu, px4.SENSOR_COMBINED: px4.read_sensor_combined},
    "mag": {rm.MAG: rm.read_mag, px4.MAGNETOMETER: px4.read_magnetometer},
    "gnss": {
        rm.GPSFIX: rm.read_gpsfix,
        rm.GPSFIX_ROS1: rm.read_gpsfix,
        rm.NAVSATFIX: rm.read_navsatfix,
        "foxglove.LocationFix": read_locationfix,
        **{t: px4.read_gps for t in px4.SENSOR_GPS},
        rm.NMEA_SENTENCE: rm.read_sentence,  # only without a fix topic (ranked last)
    },
    "wheel": {
        rm.ACKERMANN: rm.read_ackermann,
        # the vehicle interface's own speed before any twist or odometry (an Autoware bag's
        # /localization/kinematic_state is its localization's output, not the wheels)
        **{t: rm.read_velocity_report for t in rm.VELOCITY_REPORTS},
        **{t: rm.read_steering_report for t in rm.STEERING_REPORTS},
        rm.TWIST: rm.read_twist,
        rm.TWISTCOV: rm.read_twistcov,
        rm.ODOM: rm.read_odom_as_wheel,
    },
    "gnss_vel": {rm.TWISTCOV: rm.read_gnss_vel, rm.TWIST: rm.read_gnss_vel},
    "reference": {rm.ODOM: rm.read_odom_as_traj},
    "wheel_speeds": {rm.JOINTSTATE: rm.read_jointstate},
    "baro": {rm.FLUID_PRESSURE: rm.read_fluid_pressure},
}
CANONICAL = {
    "imu": rm.TOPIC_IMU,
    "mag": rm.TOPIC_MAG,
    "gnss": rm.TOPIC_GPSFIX,
    "wheel": rm.TOPIC_ACKERMANN,
    "baro": rm.TOPIC_BARO,
    "reference": rm.TOPIC_GT_ODOM,
}
# topics that auto-detection never takes as sensor input: our own outputs, truth, raw copies
_NOT_SENSORS = ("/navtool/", "/ground_truth/", "/raw/")


def _resolve(msg: Any, path: str) -> Any:
    v = msg
    for part in path.split("."):
        if not hasattr(v, part):
            have = [f for f in getattr(v, "__dataclass_fields__", {}) if f != "__msgtype__"]
            typ = getattr(v, "__msgtype__", type(v).__name__.replace("__", "/"))
            raise ConfigError(
                f"field path '{path}': '{part}' not found in {typ}; its fields: "
                f"{', '.join(have) or 'none'}"
            )
        v = getattr(v, part)
    if hasattr(v, "sec") and hasattr(v, "nanosec"):
        return rm.stamp_ns(v)
    if hasattr(v, "sec") and hasattr(v, "nsec"):  # (Foxglove's and ROS 1's JSON time)
        return int(v.sec) * 1_000_000_000 + int(v.nsec)
    if hasattr(v, "seconds") and hasattr(v, "nanos"):  # google.protobuf.Timestamp
        return int(v.seconds) * 1_000_000_000 + int(v.nanos)
    if hasattr(v, "w") and hasattr(v, "x"):
        return (v.x, v.y, v.z, v.w)
    if hasattr(v, "x") and hasattr(v, "z"):
        return (v.x, v.y, v.z)
    return v


def _spec(mapping: Mapping, stream: str, topic: str) -> dict | None:
    """The ``[fields.<stream>]`` table for ``topic`` (per-topic tables: that topic's)."""
    spec = mapping.fields.get(stream)
    if spec and is_per_topic(spec, stream):
        byname = {topic_key(k): v for k, v in spec.items()}
        return byname.get(topic_key(topic))
    return spec or None


def _choose(
    stream: str, conns: dict[str, str], mapping: Mapping, path: Path, readers=READERS
) -> list[str]:
    """Topics of ``stream`` in one input (topic → type dict of that input)."""
    if stream in mapping.topics:
        want = mapping.topics[stream]
        # with or without the leading slash (ROS 1 bags may name topics either way)
        named = {topic_key(t): t for t in conns}
        wants = [want] if isinstance(want, str) else want
        return [
            w if w in conns else named[topic_key(w)]
            for w in wants
            if w in conns or topic_key(w) in named
        ]
    types = readers[stream]
    if stream == "reference":
        cands = [t for t, ty in conns.items() if ty in types and t.startswith("/ground_truth/")]
        return cands[:1]
    if stream == "wheel_speeds":  # JointState is too generic to take by type alone
        return [rm.TOPIC_WHEELS] if conns.get(rm.TOPIC_WHEELS) == rm.JOINTSTATE else []
    cands = [t for t, ty in conns.items() if ty in types and not t.startswith(_NOT_SENSORS)]
    # a receiver's velocity twist is ENU, not a vehicle's body twist: never wheel odometry
    if stream == "baro":  # (not an airspeed sensor's differential pressure: MAVROS')
        cands = [t for t in cands if "diff" not in t]
    if stream == "gnss_vel":
        cands = [t for t in cands if rm.is_gnss_velocity_topic(t)]
        return [rm.TOPIC_GNSS_VEL] if rm.TOPIC_GNSS_VEL in cands else cands[:1]
    if stream == "wheel":
        cands = [t for t in cands if not rm.is_gnss_velocity_topic(t) and not _is_estimate(t)]
    if stream == "wheel" and rm.TOPIC_ACKERMANN in cands and rm.TOPIC_TWIST in cands:
        return [rm.TOPIC_ACKERMANN, rm.TOPIC_TWIST]  # canonical: steering + yaw rate
    steer = [t for t in cands if conns[t] in rm.STEERING_REPORTS]
    if stream == "wheel" and steer:
        # a steering-only topic joins the speed topic (Autoware's SteeringReport beside its
        # VelocityReport); alone it is no wheel odometry
        speed = _choose(stream, {t: conns[t] for t in cands if t not in steer}, mapping, path,
                        readers)  # fmt: skip
        return speed + steer[:1] if speed else []
    if len(cands) <= 1:
        return cands
    if CANONICAL[stream] in cands:
        return [CANONICAL[stream]]
    if stream == "gnss" and rm.TOPIC_FIX in cands:
        return [rm.TOPIC_FIX]
    ranked = sorted(cands, key=lambda t: list(types).index(conns[t]))
    best = [t for t in ranked if conns[t] == conns[ranked[0]]]
    if len(best) == 1:
        return best
    raw = _raw_of_filtered(best)
    if raw is not None:
        return [raw]
    raise TopicError(
        f"{path}: several {stream} topics ({', '.join(best)}); "
        f"choose one with --topic {stream}=TOPIC"
    )


def _is_raw(topic: str) -> bool:
    return topic.endswith("_raw") or "/raw/" in topic + "/"


def _raw_of_filtered(topics: list[str]) -> str | None:
    """Of topics of one sensor's data, the raw one when exactly one is and the others are a
    filter's output from it, else None: imu_filter_madgwick and the complementary filter
    read ``/imu/data_raw`` and publish ``/imu/data`` (the same rates and accelerations with
    an orientation added); MAVROS publishes the receiver's fixes on
    ``/mavros/global_position/raw/fix`` and the autopilot's fused position on
    ``/mavros/global_position/global`` (fusing that is fusing the autopilot's own
    estimate, which already holds the IMU)."""
    if len(topics) < 2:
        return None
    raw = [t for t in topics if _is_raw(t)]
    if len(raw) != 1:
        return None
    # (the others in its namespace: a second device's IMU beside them is another sensor)
    ns = raw[0].strip("/").split("/")[0]
    same = all(t.strip("/").split("/")[0] == ns for t in topics)
    return raw[0] if same else None


# an estimator's output, not a sensor: the autopilot's (MAVROS local_position/*,
# global_position/local, odometry/out) or robot_localization's (odometry/filtered, the
# fixes it turned into odometry: odometry/gps) — fused, the solution follows that
# estimate, which already holds the IMU and the fixes
_ESTIMATE_WORDS = ("/local_position/", "/global_position/local", "/odometry/out",
                   "/odometry/filtered", "/odometry/gps")  # fmt: skip


def _is_estimate(topic: str) -> bool:
    return any(w in topic + "/" for w in _ESTIMATE_WORDS)


def _read_recovered(
    path: Path, mapping: Mapping, msg_dirs, progress, dbc, skip_damaged: bool = False
) -> RawLog | None:
    """A ROS 1 bag or MCAP file its recorder never closed (or, ``skip_damaged``, with damaged
    chunks), read from a closed temporary copy of its intact records (``recover``), said;
    None when there is nothing to recover."""
    from navtool.io.readers.recover import recovered_copy

    # (kept to the process's end: the output's copy of the input reads it too)
    got = recovered_copy(path, skip_damaged, progress)
    if got is None or (skip_damaged and not got.damaged):
        return None  # (nothing skipped: the error was not a damaged chunk's)
    try:
        log = read_bag(got.path, mapping, msg_dirs, progress, dbc)
    except NavtoolError as exc:  # named by the input, not by its temporary copy
        raise type(exc)(str(exc).replace(str(got.path), str(path))) from exc
    log.sources = [str(path)]
    for s in log.streams:
        s.source = str(path)
    log.metadata.setdefault("navtool.notes", {})["recovered"] = got.note(path)
    return log


def read_bag(
    path: Path,
    mapping: Mapping,
    msg_dirs: tuple[str, ...] = (),
    progress: Callable[[int], None] | None = None,
    dbc: tuple[str, ...] = (),
) -> RawLog:
    """Read one ROS 1 bag, ROS 2 bag (dir, .db3, .mcap) or plain MCAP file into raw columns;
    its CAN frame topics through the ``[can]`` mapping with the DBCs (``bag_can``)."""
    ts = typestore(msg_dirs)
    log = RawLog(sources=[str(path)])
    try:
        # an MCAP of another profile than ROS's (Foxglove's, a custom logger's): its own
        # schemas (ROS 2 CDR, JSON)
        reader = PlainMcap.open_or_none(path, ts, foreign_only=True)
        if reader is None:
            reader = _LazyReader.open_or_none(path, ts)
        if reader is None:
            from rosbags.highlevel import AnyReader

            reader = AnyReader([path], default_typestore=ts)
            reader.open()
    except Exception as exc:  # rosbags raises many reader-specific errors
        reader = PlainMcap.open_or_none(path, ts)  # an MCAP not written by ROS (profile "")
        if reader is None:
            log = _read_recovered(path, mapping, msg_dirs, progress, dbc)
            if log is not None:
                return log
            raise InputError(
                f"{path}: cannot open as a ROS bag or MCAP file ({exc}); "
                "is it truncated or of another format?"
            ) from exc
    try:
        conns = {c.topic: norm_type(c.msgtype) for c in reader.connections}
        log.topics_seen.update(conns)
        # a non-ROS MCAP's IMU messages known by their fields' names (``PlainMcap.by_fields``)
        extra = getattr(reader, "by_fields", {})
        readers = {
            st: {**r, **{ty: fn for ty, (s2, fn, _) in extra.items() if s2 == st}}
            for st, r in READERS.items()
        }
        stamps = {**STAMPS, **{ty: stamp for ty, (_, _, stamp) in extra.items()}}
        if extra:
            log.metadata["navtool.notes"] = {
                "fields": "; ".join(
                    f"{path.name}: {ty} read as IMU by its fields' names (linear_acceleration, "
                    "angular_velocity: m/s², rad/s, as sensor_msgs/Imu); give [fields.imu] to "
                    "read it otherwise"
                    for ty in extra
                )
            }
        # topic → [(stream, reader)]: one vendor message can feed several streams
        plan: dict[str, list[tuple[str, Callable]]] = {}
        for stream in READERS:
            if stream in mapping.skip:
                continue
            for topic in _choose(stream, conns, mapping, path, readers):
                custom = _spec(mapping, stream, topic)
                if custom:
                    fn = custom_reader(stream, custom, _resolve)
                elif conns[topic] in readers[stream]:
                    fn = readers[stream][conns[topic]]
                else:
                    raise ConfigError(
                        f"{path}: topic {topic} has type {conns[topic]}, which navtool does not "
                        f"read as {stream}; give [fields.{stream}] in a mapping file"
                    )
                plan.setdefault(topic, []).append((stream, fn))
        notes = log.metadata.setdefault("navtool.notes", {})
        for st in ("imu", "mag", "gnss"):
            same = [t for t, ty in conns.items() if ty in READERS[st]]
            chosen = [t for t, lst in plan.items() if any(s2 == st for s2, _ in lst)]
            if st not in mapping.topics and chosen and _raw_of_filtered(same) == chosen[0]:
                other = ", ".join(t for t in same if t != chosen[0])
                notes[f"raw_{st}"] = (
                    f"{path.name}: {st} from {chosen[0]}, not {other} (a filter's output from "
                    f"it); --topic {st}=TOPIC to choose another"
                )
        if "wheel" not in mapping.topics and "wheel" not in mapping.skip:
            est = [t for t, ty in conns.items() if ty in READERS["wheel"] and _is_estimate(t)]
            if est:
                notes["estimates"] = (
                    f"{path.name}: {', '.join(est)} left out: an estimator's output (the "
                    "autopilot's or robot_localization's), not a sensor — fused, the solution "
                    "would follow it; --topic wheel=TOPIC to fuse it as odometry"
                )
        if not notes:
            del log.metadata["navtool.notes"]
        raws = {
            (t, s): RawStream(stream=s, topic=t, msgtype=conns[t], source=str(path))
            for t, lst in plan.items()
            for s, _ in lst
        }
        stamp_path = {
            (t, s): (_spec(mapping, s, t) or {}).get("stamp", stamps.get(conns[t], "header.stamp"))
            for t, lst in plan.items()
            for s, _ in lst
        }
        fast = _fast_streams(path, plan, conns, mapping, raws, ts, reader.deserialize)
        sel = [c for c in reader.connections if c.topic in plan and c.topic not in fast]
        n = 0
        # an empty selection means "everything" to rosbags: skip the loop then
        for conn, log_t, data in reader.messages(connections=sel) if sel else ():
            try:
                msg = reader.deserialize(data, conn.msgtype)
            except KeyError as exc:  # a type the typestore has no definition of
                raise InputError(
                    f"{path}: topic {conn.topic}: message definition missing for "
                    f"{conn.msgtype}; give its .msg files with --msg-dir DIR (DIR/"
                    f"{conn.msgtype.split('/')[0]}/msg/*.msg)"
                ) from exc
            for stream, fn in plan[conn.topic]:
                raw = raws[(conn.topic, stream)]
                if mapping.time == "log":
                    t = int(log_t)
                else:
                    try:
                        t = _resolve(msg, stamp_path[(conn.topic, stream)])
                    except ConfigError:
                        t = int(log_t)  # message without header: log time is all there is
                if not raw.frame_id and hasattr(msg, "header"):
                    raw.frame_id = msg.header.frame_id
                raw.append(int(t), fn(msg))
                raw.log_t_ns.append(int(log_t))
            n += 1
            if progress and n % 5000 == 0:
                progress(n)
        for r in raws.values():
            _unstamped(r, log)
        log.streams = [_parsed(r, log) for r in raws.values()]
        _one_clock(log)
        _add_can(log, path, reader, conns, mapping, ts, dbc)
        if any(conns.get(t) == px4.SENSOR_COMBINED for t in plan):
            _px4_vehicle(log, path, reader, conns)
    except (ConfigError, TopicError, InputError):
        raise
    except Exception as exc:
        # a damaged chunk (a bad disk or copy): read around it when the format allows
        log = _read_recovered(path, mapping, msg_dirs, progress, dbc, skip_damaged=True)
        if log is not None:
            return log
        raise InputError(
            f"{path}: error while reading messages ({type(exc).__name__}: {exc}); "
            "the file may be truncated or corrupt"
        ) from exc
    finally:
        reader.close()
    from navtool.io.readers import containers

    if containers.kind(path) in ("mcap", "rosbag2"):
        for f in containers.files(path):  # a rosbag2 directory's MCAP files carry it too
            if f.suffix == ".mcap" and f.is_file():
                for k, v in read_mcap_metadata(f).items():
                    log.metadata.setdefault(k, v)
    return log


def _px4_vehicle(log: RawLog, path: Path, reader, conns) -> None:
    """A PX4 bag's IMU is in its airframe's body axes (no mounting to screen), and its
    VehicleStatus says what the airframe is (``system_type``, a MAVLink MAV_TYPE): the
    ``navtool.vehicle`` metadata the autopilot logs carry (``kind`` only when said)."""
    from navtool.io.raw import MAV_TYPE_NAMES, kind_from_mav_type

    meta = {"source": f"{path.name} (PX4, px4_msgs)"}
    st = [c for c in reader.connections if conns.get(c.topic) == px4.VEHICLE_STATUS]
    for conn, _, data in reader.messages(connections=st) if st else ():
        try:
            t = int(reader.deserialize(data, conn.msgtype).system_type)
        except Exception:  # noqa: BLE001 - another version's layout: the kind stays unsaid
            break
        kind = kind_from_mav_type(t)
        if kind:
            meta["kind"] = kind
            meta["source"] += f", a {MAV_TYPE_NAMES.get(t, t)}"
        break
    log.metadata["navtool.vehicle"] = meta


def _add_can(log: RawLog, path: Path, reader, conns, mapping: Mapping, ts, dbc) -> None:
    """The streams of the bag's CAN frame topics (a ``[can]`` mapping), or a note that they
    are there to be decoded when the bag has no wheel topic."""
    from navtool.io.readers.bag_can import read_bag_can

    got = read_bag_can(path, reader, conns, mapping, ts, dbc)
    if got is not None:
        have = {s.stream for s in log.streams}
        log.streams += [s for s in got.streams if s.stream not in have]
        log.metadata.update(got.metadata)
        return
    frames = [t for t, ty in conns.items() if ty == rm.CAN_FRAME]
    if frames and not any(s.stream == "wheel" for s in log.streams):
        log.metadata.setdefault("navtool.notes", {})["can"] = (
            f"{path.name}: {', '.join(frames)} hold raw CAN frames: give a [can] mapping with "
            "a DBC (--mapping FILE.toml, --dbc FILE) to read the wheel speed and steering from "
            "them"
        )


def _unstamped(raw: RawStream, log: RawLog) -> None:
    """A topic whose header stamps are all one value (a driver that never fills them in: 0)
    is put on the bag's record time, with a note: its samples were all "duplicates" of one
    instant, and the stream was left with one sample."""
    t = np.asarray(raw.t_ns, np.int64)
    lt = np.asarray(raw.log_t_ns, np.int64)
    if len(t) < 2 or len(lt) != len(t) or np.ptp(t) != 0 or np.ptp(lt) == 0:
        return
    raw.t_ns = lt
    log.metadata.setdefault("navtool.notes", {})[f"stamps {raw.topic}"] = (
        f"{raw.topic}: every header stamp is {int(t[0]) * 1e-9:.9f} s (the driver does not "
        "stamp its messages): on the bag's record time instead, which includes the "
        'recorder\'s delay; set the driver to stamp them (or time = "log" in a --mapping '
        "file to say so)"
    )


FAR_NS = 3_600_000_000_000  # stamps an hour or more off the bag's record time: another clock


def _one_clock(log: RawLog) -> None:
    """Header stamps on another clock than the rest of the bag: messages of a topic stamped
    far from its others (zeros before the driver had a clock) are left out; a topic whose
    stamps sit hours from the others' against the record time (a driver stamping with the
    time since boot beside UTC ones) is put on the record time plus the others' offset —
    with notes. Both made one recording span years: an "IMU gap of 1.8e9 s", or a fusion
    grid of 132 GiB."""
    notes: dict[str, str] = {}
    st = [r for r in log.streams if len(r.t_ns) > 1 and len(r.log_t_ns) == len(r.t_ns)]
    off = {}
    for r in st:
        t, lt = np.asarray(r.t_ns, np.int64), np.asarray(r.log_t_ns, np.int64)
        d = t - lt
        med = int(np.median(d))
        far = np.abs(d - med) > FAR_NS
        if far.any() and far.sum() < len(t):
            keep = ~far
            r.t_ns, r.log_t_ns = t[keep], lt[keep]
            r.cols = {k: _take(v, keep) for k, v in r.cols.items()}
            notes[f"far stamps {r.topic}"] = (
                f"{r.topic}: {int(far.sum())} messages stamped an hour or more from the "
                f"others (zero stamps before the driver had a clock?): left out"
            )
        off[id(r)] = med
    vals = list(off.values())
    best = max(vals, key=lambda v: sum(abs(w - v) < FAR_NS for w in vals)) if vals else 0
    for r in st:
        if len(vals) > 1 and abs(off[id(r)] - best) > FAR_NS:
            r.t_ns = np.asarray(r.log_t_ns, np.int64) + best
            notes[f"clock {r.topic}"] = (
                f"{r.topic}: its header stamps are {abs(off[id(r)] - best) * 1e-9:.0f} s from "
                "the other topics' against the record time (a driver stamping on another "
                "clock, e.g. the time since boot): on the record time instead, as the others "
                "are; fix the driver's stamps for its own timing"
            )
    if notes:
        log.metadata.setdefault("navtool.notes", {}).update(notes)


def _take(v, keep: np.ndarray):
    if isinstance(v, np.ndarray) and len(v) == len(keep):
        return v[keep]
    if isinstance(v, list) and len(v) == len(keep):
        return [x for x, k in zip(v, keep.tolist()) if k]
    return v


def _parsed(raw: RawStream, log: RawLog) -> RawStream:
    """A topic of raw NMEA sentences as the fixes they hold (other streams as they are)."""
    if raw.msgtype != rm.NMEA_SENTENCE:
        return raw
    from navtool.io.readers.nmea_read import sentence_stream

    t = np.asarray(raw.t_ns, np.int64)
    out, notes = sentence_stream(raw.cols.get("sentence", []), t, raw.topic, raw.source)
    out.frame_id = raw.frame_id or out.frame_id
    if notes:
        log.metadata.setdefault("navtool.notes", {})[raw.topic] = "; ".join(notes)
    return out


class _LazyReader:
    """A bag's connections listed from the container itself (a ROS 1 bag's index records,
    ``bag1_fast.connections``; the db3 files' topics tables; a ROS 2 MCAP's summary), and
    rosbags' ``AnyReader`` opened only if a topic needs the generic reader: opening it reads
    every index entry of a ROS 1 bag, or counts a db3's messages (~1 s per hour of log each),
    before the first message, and for MCAP storage imports and parses what the bulk path
    does not need (~0.15 s)."""

    def __init__(self, path: Path, ts, conns: list[tuple[str, str]]):
        from types import SimpleNamespace

        self.path, self.ts = path, ts
        self.connections = [
            SimpleNamespace(id=i, topic=topic, msgtype=ty) for i, (topic, ty) in enumerate(conns)
        ]
        self._reader = None

    @classmethod
    def open_or_none(cls, path: Path, ts):
        from navtool.io.readers import containers

        k = containers.kind(path)
        try:
            if k == "ros1":
                from navtool.io.readers import bag1_fast

                conns = [(t, ty) for t, ty, _ in bag1_fast.connections(Path(path)).values()]
            elif k in ("rosbag2", "db3", "mcap"):
                fs = containers.files(Path(path))
                if fs and all(f.suffix == ".db3" for f in fs):
                    conns = containers.db3_topics(fs)
                elif fs and all(f.suffix == ".mcap" for f in fs):
                    conns = containers.mcap_topics(fs)
                else:
                    return None
            else:
                return None
        except Exception:  # noqa: BLE001 - AnyReader reads it, or says what is wrong with it
            return None  # AnyReader reads it, or says what is wrong with it
        return cls(path, ts, conns) if conns else None

    def _open(self):
        from rosbags.highlevel import AnyReader

        if self._reader is None:
            r = AnyReader([self.path], default_typestore=self.ts)
            r.open()  # kept only once open: close() after a failed open must not raise over it
            self._reader = r
        return self._reader

    def deserialize(self, data, msgtype):
        return self._open().deserialize(data, msgtype)

    def messages(self, connections=()):
        r = self._open()
        want = {c.topic for c in connections}
        return r.messages(connections=[c for c in r.connections if c.topic in want])

    def close(self):
        if self._reader is not None:
            self._reader.close()


def _fast_streams(path: Path, plan, conns, mapping: Mapping, raws, ts, deserialize) -> set[str]:
    """Read the planned topics in bulk, whatever the container (``navtool.io.readers.containers``:
    MCAP, rosbag2 directory with MCAP or db3 files, db3, ROS 1 bag): IMU, magnetometer and
    Ackermann topics decoded with numpy, other standard types message by message with the
    reader's ``deserialize`` (which knows a ROS 1 bag's own definitions). Returns the topics
    done; the rest (custom field mappings, types we do not know) go to the generic reader."""
    from navtool.io.codecs import cdr_fast, layout
    from navtool.io.readers import containers, mcap_fast

    if containers.kind(path) is None:
        return set()
    cand = {
        t: conns[t]
        for t, lst in plan.items()
        if not any(mapping.fields.get(st) for st, _ in lst)
        and (conns[t] in mcap_fast.FAST_TYPES or conns[t] in ts.types)
    }
    if not cand:
        return set()
    try:
        res = containers.read_payloads(Path(path), cand)
    except Exception:
        return set()  # the generic reader will read (or report) it
    if res is None:
        return set()
    encoding, got = res
    decode = containers.decode_ros1 if encoding == "ros1" else mcap_fast.decode
    done = set()

    def _bulk(rows, ty: str, topic: str) -> bool:
        """Odometry and NavSatFix topics decoded at once (``cdr_fast``) when every use of them
        is one of the standard readers: the columns those would give, for all messages."""
        fns = {fn for _, fn in plan[topic]}
        ros1 = encoding == "ros1"
        if ty == rm.ODOM and fns <= {rm.read_odom_as_traj, rm.read_odom_as_wheel}:
            d = _ros1_odometry(rows, ts) if ros1 else cdr_fast.decode_odometry(rows)
            if d is None:
                return False
            n = len(rows)
            pc = d["pose_cov"].reshape(n, 6, 6)[:, :3, :3]
            cols = {
                rm.read_odom_as_traj: {
                    "pos": d["pos"], "quat": d["quat"], "vel_b": d["lin"], "cov": pc,
                },
                rm.read_odom_as_wheel: {
                    "speed": d["lin"][:, 0], "yaw_rate": d["ang"][:, 2], "speed_y": d["lin"][:, 1],
                    "speed_z": d["lin"][:, 2], "pose_yaw": rm.quat_yaw(d["quat"]),
                    "pose_z": d["pos"][:, 2],
                },
            }  # fmt: skip
        elif ty == rm.NAVSATFIX and fns == {rm.read_navsatfix}:
            d = _ros1_navsatfix(rows, ts) if ros1 else cdr_fast.decode_navsatfix(rows)
            if d is None:
                return False
            n = len(rows)
            cov = d["cov"].reshape(n, 3, 3).copy()
            cov[d["cov_type"][:, 0] == 0] = np.nan  # unknown covariance (read_navsatfix)
            cols = {
                rm.read_navsatfix: {
                    "lat": d["lat"][:, 0], "lon": d["lon"][:, 0], "alt": d["alt"][:, 0],
                    "cov": cov, "status": d["status"][:, 0].astype(float),
                    "sats": np.full(n, -1.0),
                },
            }  # fmt: skip
        elif ty in (rm.GPSFIX, rm.GPSFIX_ROS1) and fns == {rm.read_gpsfix}:
            d = layout.decode_rows(rows, ty, ts.fielddefs, ros1=ros1)
            if d is None:
                return False
            d["t_ns"] = layout.stamp_ns(d)
            d.setdefault("frame", "")
            cols = {rm.read_gpsfix: rm.gpsfix_columns(d)}
        else:
            return False
        for stream, fn in plan[topic]:
            raw = raws[(topic, stream)]
            raw.t_ns = got[topic][0] if mapping.time == "log" else d["t_ns"]
            raw.log_t_ns = got[topic][0]
            raw.frame_id = raw.frame_id or d["frame"]
            raw.cols = dict(cols[fn])
        return True

    for topic, (log_t, payloads) in got.items():
        ty = cand[topic]
        r = payloads.rows if ty in mcap_fast.FAST_TYPES and len(plan[topic]) == 1 else None
        dec = decode(r, ty) if r is not None else None
        if dec is not None:
            stamp, frame, v = dec
            raw = raws[(topic, plan[topic][0][0])]
            raw.t_ns = log_t if mapping.time == "log" else stamp
            raw.log_t_ns = log_t
            raw.frame_id = frame
            if ty == rm.IMU:
                q = v["quat"]
                q[(v["quat_cov0"] < 0) | ~np.any(q != 0, axis=1)] = np.nan  # no orientation
                raw.cols = {"accel": v["accel"], "gyro": v["gyro"], "quat": q}
            elif ty == rm.ACKERMANN:
                raw.cols = {"speed": v["speed"], "steering": v["steering"]}
            else:
                raw.cols = {"field": v["field"]}
            done.add(topic)
            continue
        if payloads.rows is not None and _bulk(payloads.rows, ty, topic):
            done.add(topic)
            continue
        if encoding == "cdr" and ty not in ts.types:
            continue
        try:
            msgs = [
                ts.deserialize_cdr(d, ty) if encoding == "cdr" else deserialize(d, ty)
                for d in payloads.items()
            ]
        except Exception:
            continue  # leave it to the generic reader
        for stream, fn in plan[topic]:
            raw = raws[(topic, stream)]
            for lt, m in zip(log_t.tolist(), msgs):
                if mapping.time == "log":
                    t = lt
                elif hasattr(m, "header"):
                    t = rm.stamp_ns(m.header.stamp)
                elif hasattr(getattr(m, "stamp", None), "nanosec"):  # a stamp, no header
                    t = rm.stamp_ns(m.stamp)
                else:
                    t = lt
                if not raw.frame_id and hasattr(m, "header"):
                    raw.frame_id = m.header.frame_id
                raw.append(int(t), fn(m))
                raw.log_t_ns.append(int(lt))
        done.add(topic)
    return done


def _ros1_odometry(rows: np.ndarray, ts) -> dict[str, np.ndarray] | None:
    """ROS 1 nav_msgs/Odometry rows → the columns of ``cdr_fast.decode_odometry``."""
    from navtool.io.codecs import layout

    c = layout.decode_rows(rows, rm.ODOM, ts.fielddefs, ros1=True)
    if c is None:
        return None
    p, t = "pose.pose.", "twist.twist."
    xyz = ("x", "y", "z")
    return {
        "pos": np.c_[tuple(c[f"{p}position.{a}"] for a in xyz)],
        "quat": np.c_[tuple(c[f"{p}orientation.{a}"] for a in ("x", "y", "z", "w"))],
        "pose_cov": c["pose.covariance"],
        "lin": np.c_[tuple(c[f"{t}linear.{a}"] for a in xyz)],
        "ang": np.c_[tuple(c[f"{t}angular.{a}"] for a in xyz)],
        "t_ns": layout.stamp_ns(c),
        "frame": c.get("frame", ""),
    }


def _ros1_navsatfix(rows: np.ndarray, ts) -> dict[str, np.ndarray] | None:
    """ROS 1 sensor_msgs/NavSatFix rows → the columns of ``cdr_fast.decode_navsatfix``."""
    from navtool.io.codecs import layout

    c = layout.decode_rows(rows, rm.NAVSATFIX, ts.fielddefs, ros1=True)
    if c is None:
        return None
    col = {k: c[k][:, None] for k in ("latitude", "longitude", "altitude")}
    return {
        "lat": col["latitude"], "lon": col["longitude"], "alt": col["altitude"],
        "cov": c["position_covariance"],
        "cov_type": c["position_covariance_type"][:, None],
        "status": c["status.status"][:, None],
        "t_ns": layout.stamp_ns(c),
        "frame": c.get("frame", ""),
    }  # fmt: skip


def read_mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    except Exception:
        return {}  # a file without a summary section still has its messages


def wheel_names(raw: RawStream) -> tuple[str, ...]:
    names = raw.cols.get("names")
    return tuple(names[0]) if names else ()


def as_array(v: Any) -> np.ndarray:
    return np.asarray(v, dtype=float)
