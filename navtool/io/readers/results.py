"""Reading a fused MCAP back: solutions, reference, outages and fusion metadata."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import InputError, NavtoolError, TopicError
from navtool.io.codecs.ros_msgs import NAVSATFIX, ODOM
from navtool.io.codecs.typestore import typestore
from navtool.io.readers.bag_read import read_mcap_metadata
from navtool.model import Origin, Trajectory, clock_rate_ns

SOLUTION_TOPICS = {
    "fused": "/navtool/fused/odom",
    "filter": "/navtool/filter/odom",
    "dead_reckoning": "/navtool/dead_reckoning/odom",
    "ins": "/navtool/ins/odom",
    "thesis": "/navtool/thesis/odom",
}


@dataclass
class FusedLog:
    path: Path
    origin: Origin
    t0_ns: int
    solutions: dict[str, Trajectory]
    reference: Trajectory | None
    reference_name: str
    outages: list[dict]
    meta: dict[str, dict[str, str]]
    states: dict[str, np.ndarray] = field(default_factory=dict)
    reference_has_attitude: bool | None = None  # None: from the reference's kind
    gnss: Trajectory | None = None  # the log's fixes (maps), whatever the reference


def _odom_to_traj(msgs, origin: Origin, name: str) -> Trajectory:
    """From (log time, message) pairs, or from the arrays of ``cdr_fast.decode_odometry``."""
    if isinstance(msgs, dict):
        t = np.asarray(msgs["t_ns"], np.int64)
        t = np.where(t != 0, t, msgs["log_t"])  # an empty header stamp: the log time
        pos, q, vb = msgs["pos"], msgs["quat"], msgs["lin"]
        cov = msgs["pose_cov"].reshape(-1, 6, 6)[:, :3, :3]
    else:
        t = np.array([_stamp(m) for m in msgs], np.int64)
        pos = np.array(
            [
                [m[1].pose.pose.position.x, m[1].pose.pose.position.y, m[1].pose.pose.position.z]
                for m in msgs
            ]
        )
        q = np.array([[o.x, o.y, o.z, o.w] for o in (m[1].pose.pose.orientation for m in msgs)])
        vb = np.array([[v.x, v.y, v.z] for v in (m[1].twist.twist.linear for m in msgs)])
        cov = np.array([np.asarray(m[1].pose.covariance).reshape(6, 6)[:3, :3] for m in msgs])
    order = np.argsort(t, kind="stable")
    keep = np.r_[True, np.diff(t[order]) > 0]
    idx = order[keep]
    qn = q[idx] / np.linalg.norm(q[idx], axis=1, keepdims=True)
    vel = Rotation.from_quat(qn).apply(vb[idx])
    has_cov = np.any(cov[idx] != 0)
    return Trajectory(
        t[idx], pos[idx], vel, qn, origin, pos_cov_m2=cov[idx] if has_cov else None, name=name
    )


def _fielddefs(schema):
    """Field definitions for ``layout.decode_rows`` from the file's own schema (ros2msg text:
    parsed in ~5 ms), else rosbags' Humble typestore (~0.2 s to build, hence only then)."""
    from rosbags.typesys import get_types_from_msg

    if schema.encoding == "ros2msg" and schema.data:
        try:
            return get_types_from_msg(schema.data.decode(), schema.name)
        except Exception:  # noqa: BLE001 - rosbags raises several parser errors: the store then
            pass
    return typestore().fielddefs


def read_fused(
    path: str | Path,
    reference: str | None = None,
    reference_origin: tuple[float, float, float] | None = None,
    alignment: str = "none",
    reference_file: str | Path | None = None,
) -> FusedLog:
    """The fused MCAP's solutions and the reference to score them against. An Odometry
    reference is in its own map frame: used as navtool's ENU frame only when the log said
    where its origin is (``navtool.origin``, the simulator) or ``reference_origin`` gives it
    (lat, lon, alt: its positions are moved to navtool's origin through WGS-84), else only
    with an alignment; otherwise a ConfigError with the fix."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    from navtool.io.sniff import foreign

    what = foreign(path)
    if what is not None:
        raise InputError(f"{path}: {what}, not a fused MCAP (the output of navtool fuse)")
    meta = read_mcap_metadata(path)
    if "navtool.fuse" not in meta:
        from navtool.io.readers.recover import MCAP_MAGIC

        size = path.stat().st_size
        with open(path, "rb") as f:
            f.seek(max(size - len(MCAP_MAGIC), 0))
            closed = f.read() == MCAP_MAGIC  # (an MCAP file ends with its magic, as it starts)
        if not closed:  # navtool writes its metadata last (and atomically): a copy cut short
            raise InputError(
                f"{path}: the file is cut off (no MCAP footer, {size} bytes): an interrupted "
                "copy or download of a fused MCAP; copy it again, or fuse again"
            )
        raise InputError(f"{path}: no navtool.fuse metadata: is this the output of navtool fuse?")
    fm = meta["navtool.fuse"]
    origin = Origin(
        float(fm["origin_lat_deg"]), float(fm["origin_lon_deg"]), float(fm["origin_alt_m"])
    )
    # the GNSS fixes: the input's own topic when the log was copied whole (a user's /fix, ...),
    # else the canonical one
    fix_topics = [*_json(fm, "topics", {}).get("gnss", []), "/gnss/fix"]
    want = set(SOLUTION_TOPICS.values()) | {"/navtool/states", *fix_topics}
    if not reference and reference_file is None:
        want.add("/ground_truth/odom")  # the default reference: not decoded when one is named
    if reference:
        want.add(reference)
    msgs: dict[str, list] = {}
    arrays: dict[str, dict] = {}  # topics decoded with numpy (navtool.io.codecs.cdr_fast)
    types: dict[str, str] = {}
    state_rows = None  # /navtool/states decoded at once: (log times, numbers)
    try:
        with open(path, "rb") as f:
            summ = make_reader(f).get_summary()
        if summ is None:
            raise ValueError("no summary section")
        schemas = {}  # topic → the file's own message definition
        for ch in summ.channels.values():
            if ch.topic in want and ch.schema_id in summ.schemas:
                schemas[ch.topic] = summ.schemas[ch.schema_id]
                types[ch.topic] = schemas[ch.topic].name
        for t in fix_topics:  # a GNSS topic of another type (gps_msgs/GPSFix) is not read
            if t != reference and types.get(t, NAVSATFIX) != NAVSATFIX:
                del types[t]
        # one compiled pass over the chunks for the wanted topics (mcap_fast), then rosbags'
        # deserializer per message; the mcap reader's record-by-record iteration was most of
        # a 1 h report's time
        from navtool.io.codecs.cdr_fast import decode_navsatfix, decode_odometry
        from navtool.io.codecs.layout import decode_rows
        from navtool.io.readers.mcap_fast import read_fast

        got = read_fast(path, types) if types else {}
        for topic, (log_t, payloads) in got.items():
            ty = types[topic]
            if ty in (ODOM, NAVSATFIX) and payloads.rows is not None:
                # all at once: ~40 000 odometry messages per topic-hour
                d = (decode_odometry if ty == ODOM else decode_navsatfix)(payloads.rows)
                if d is not None:
                    d["log_t"] = np.asarray(log_t, np.int64)
                    arrays[topic] = d
                    continue
            order = np.argsort(log_t, kind="stable")  # file order need not be time order
            if topic == "/navtool/states" and payloads.rows is not None:
                # Float64MultiArray rows of one layout: their numbers at once
                cols = decode_rows(payloads.rows, ty, _fielddefs(schemas[topic]))
                if cols is not None and "data" in cols:
                    state_rows = (np.asarray(log_t, np.int64)[order], cols["data"][order])
                    continue
            items = payloads.items()
            ts = typestore()
            msgs[topic] = [(int(log_t[i]), ts.deserialize_cdr(items[i], ty)) for i in order]
        if types and not got:  # an unchunked file: the library's reader
            ts = typestore()
            with open(path, "rb") as f:
                for schema, ch, m in make_reader(f).iter_messages(topics=sorted(types)):
                    msgs.setdefault(ch.topic, []).append(
                        (m.log_time, ts.deserialize_cdr(m.data, schema.name))
                    )
    except (McapError, OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read ({exc}); truncated?") from exc
    except NavtoolError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged chunk: zstd, lz4 or rosbags' CDR errors
        raise InputError(
            f"{path}: cannot read ({type(exc).__name__}: {exc}); the file is damaged"
        ) from exc
    for topic, d in arrays.items():
        msgs[topic] = d  # _odom_to_traj takes either form
    fix_topic = next((t for t in fix_topics if t in msgs and types[t] == NAVSATFIX), None)
    try:
        sols = {
            n: _odom_to_traj(msgs[t], origin, n) for n, t in SOLUTION_TOPICS.items() if t in msgs
        }
    except ValueError as exc:  # scipy on a zero or NaN quaternion: a damaged message
        raise InputError(f"{path}: a solution topic holds invalid poses ({exc}); damaged?") from exc
    if "fused" not in sols:
        raise TopicError(f"{path}: no /navtool/fused/odom topic")
    ref, ref_name, ref_att = None, "none", None
    if reference_file is not None:
        from navtool.io.readers.trajectory_file import read_reference_file

        ro = Origin(*map(float, reference_origin)) if reference_origin is not None else None
        ref, ref_name, ref_att = read_reference_file(reference_file, origin, ro, alignment)
        ref_name = f"file {ref_name}"
    elif reference:
        if reference not in msgs:
            raise TopicError(f"--reference {reference}: no such topic in {path}")
        ref, ref_name = _reference(msgs[reference], types[reference], origin, reference)
        if types[reference].endswith("Odometry"):
            ref, ref_name = _odom_frame(ref, ref_name, fm, origin, reference_origin, alignment)
    skipped = ""
    if ref is None and not reference and reference_file is None and "/ground_truth/odom" in msgs:
        # picked automatically: one that cannot be placed is skipped (the fixes instead),
        # with a note; only a reference the user named is an error
        from navtool.errors import ConfigError

        try:
            ref, ref_name = _odom_frame(
                _odom_to_traj(msgs["/ground_truth/odom"], origin, "truth"),
                "/ground_truth/odom",
                fm,
                origin,
                reference_origin,
                alignment,
            )
        except ConfigError:
            ref, ref_name = None, "none"
            skipped = (
                "/ground_truth/odom skipped: a map frame whose origin navtool does not know "
                "(name it with --reference /ground_truth/odom and --reference-origin or "
                "--alignment se3 to compare against it)"
            )
    if ref is None and not reference and reference_file is None and fix_topic is not None:
        # the fixes on the solutions' clock: the IMU's, as the filter used them (navtool.fuse:
        # gnss_time_offset_s), unless the solutions are stamped on the receiver's (time base)
        init = _json(fm, "init", {})
        on_gnss = str(init.get("time_base", "imu")).startswith("gnss")
        off = 0.0 if on_gnss else float(init.get("gnss_time_offset_s", 0.0) or 0.0)
        rate = (0.0, 0) if on_gnss else (
            float(init.get("gnss_clock_ppm", 0.0) or 0.0), int(init.get("gnss_clock_t0_ns", 0))
        )  # fmt: skip
        ref, ref_name = _reference(
            msgs[fix_topic], NAVSATFIX, origin, fix_topic, int(round(off * 1e9)), rate
        )
        if off or rate[0]:
            ref_name += f"; stamps shifted by {off:+.2f} s onto the IMU clock" + (
                f" after its rate, {rate[0]:+.0f} ppm" if rate[0] else ""
            )
        elif on_gnss:
            ref_name += "; solutions on the receiver's clock (--time-base gnss)"
        # the fallback reference is the fixes *outside* the outages (inside, a receiver's
        # degraded fixes are what the outage is about)
        t0 = int(sols["fused"].t_ns[0])
        ts = (ref.t_ns - t0) * 1e-9
        keep = np.ones(len(ts), bool)
        for w in json.loads(fm.get("outages", "[]")):
            if w.get("reason", "").startswith("masked"):
                continue  # --gnss-outage hid good fixes from the filter: they are the test
            keep &= ~((ts > w["start_s"]) & (ts < w["end_s"]))
        if keep.sum() >= 2:
            ref = ref.select(keep)
            ref_name += "; fixes inside GNSS outages excluded (masked windows kept)"
    if skipped:
        ref_name = f"{ref_name} ({skipped})" if ref is not None else f"none ({skipped})"
    states = {}
    if state_rows is not None:
        states["t_ns"], states["values"] = state_rows
    elif "/navtool/states" in msgs:
        states["t_ns"] = np.array([m[0] for m in msgs["/navtool/states"]])
        states["values"] = np.array([np.asarray(m[1].data) for m in msgs["/navtool/states"]])
    outages = json.loads(fm.get("outages", "[]"))
    gnss = None
    if fix_topic is not None:
        try:
            gnss = _reference(msgs[fix_topic], NAVSATFIX, origin, "fixes")[0]
        except NavtoolError:
            gnss = None  # fewer than 2 valid fixes: no dots on the map
    return FusedLog(
        path,
        origin,
        int(sols["fused"].t_ns[0]),
        sols,
        ref,
        ref_name,
        outages,
        meta,
        states,
        ref_att,
        gnss,
    )


def _json(fm: dict, key: str, default):
    """A JSON value of the navtool.fuse metadata (``default`` when absent or not JSON: a log
    fused by an older navtool)."""
    try:
        return json.loads(fm[key])
    except (KeyError, TypeError, ValueError):
        return default


def _odom_frame(ref, name: str, fm: dict, origin, reference_origin, alignment: str):
    """An Odometry reference in navtool's ENU frame, or the error that says how to get it."""
    from dataclasses import replace

    from navtool.errors import ConfigError
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu

    if reference_origin is not None:
        ro = Origin(*map(float, reference_origin))
        lat, lon, alt = enu_to_geodetic(np.asarray(ref.pos_n_m), ro)
        p = geodetic_to_enu(lat, lon, alt, origin)
        return replace(ref, pos_n_m=p, origin=origin), (
            f"{name} (its origin {ro.lat_deg:.7f}, {ro.lon_deg:.7f}, {ro.alt_m:.2f} m given by "
            "--reference-origin)"
        )
    src = fm.get("origin_source", "unknown")
    if src in ("metadata", "simulator"):
        return ref, name
    if name in _json(fm, "references_placed", []):
        return ref, f"{name} (put in navtool's ENU frame from its geodetic poses when read)"
    if alignment != "none":
        return ref, f"{name} (origin unknown: compared after {alignment} alignment only)"
    raise ConfigError(
        f"reference {name}: nav_msgs/Odometry in a map frame whose origin navtool does not know "
        f"(navtool's ENU origin here is the {src}); give it with --reference-origin LAT,LON,ALT, "
        "compare against a NavSatFix reference (--reference /ground_truth/fix), or use "
        "--alignment se3"
    )


def _stamp(item) -> int:
    """Header stamp of a (log_time, msg) pair (log time when the header stamp is empty)."""
    t, m = item
    h = getattr(m, "header", None)
    if h is not None:
        ns = int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)
        if ns:
            return ns
    return int(t)


def _fix_columns(d: dict, origin, name: str, offset_ns: int = 0, rate=(0.0, 0)):
    """A GNSS reference from NavSatFix columns (``cdr_fast.decode_navsatfix``'s, plus
    ``log_t``): the valid fixes in log-time order, one per stamp (a stamp of zero: the log
    time), ENU about ``origin``."""
    from navtool.geodesy import geodetic_to_enu

    lat, lon, alt = (d[k][:, 0] for k in ("lat", "lon", "alt"))
    order = np.argsort(d["log_t"], kind="stable")  # the per-message path's time order
    ok = order[(d["status"][order, 0] >= 0) & np.isfinite(lat[order])]
    if len(ok) < 2:
        raise TopicError(f"reference {name}: fewer than 2 valid fixes")
    stamp = np.asarray(d["t_ns"], np.int64)[ok]
    t = np.where(stamp != 0, stamp, np.asarray(d["log_t"], np.int64)[ok])
    if rate[0]:  # (a clock re-stamped for its rate: ``nav.logcheck.gnss_rate``)
        t = t + clock_rate_ns(t, rate[0], rate[1])
    t = t + offset_ns
    t, first = np.unique(t, return_index=True)
    ok = ok[first]
    p = geodetic_to_enu(lat[ok], lon[ok], alt[ok], origin)
    cov = d["cov"][ok].reshape(-1, 3, 3).astype(float)
    q = np.tile([0.0, 0, 0, 1], (len(t), 1))
    return Trajectory(
        t, p, np.zeros_like(p), q, origin, pos_cov_m2=cov, name=name
    ), f"{name} (GNSS fixes: reference has antenna lever-arm and receiver noise)"


def _reference(ms, ty, origin, name, offset_ns: int = 0, rate=(0.0, 0)):
    if ty.endswith("Odometry"):
        return _odom_to_traj(ms, origin, name), name
    if not isinstance(ms, dict):  # (log time, NavSatFix) pairs: as columns
        ms = {
            "log_t": np.array([t for t, _ in ms], np.int64),
            "t_ns": np.array([_stamp((0, m)) for _, m in ms], np.int64),
            "lat": np.array([m.latitude for _, m in ms], float).reshape(-1, 1),
            "lon": np.array([m.longitude for _, m in ms], float).reshape(-1, 1),
            "alt": np.array([m.altitude for _, m in ms], float).reshape(-1, 1),
            "status": np.array([m.status.status for _, m in ms]).reshape(-1, 1),
            "cov": np.array([np.asarray(m.position_covariance) for _, m in ms]).reshape(-1, 9),
        }
    return _fix_columns(ms, origin, name, offset_ns, rate)
