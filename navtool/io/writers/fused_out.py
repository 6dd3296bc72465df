"""Writing fusion results into MCAP next to everything the input had.

Topics (pure ROS 2 CDR; Foxglove's Map and 3D panels show them as they are):

==================================  ==============================  ==========================
topic                               type                            content
==================================  ==============================  ==========================
``/navtool/fused/odom``             nav_msgs/msg/Odometry           final solution (smoothed
                                                                    unless --no-smooth), frame
                                                                    ``map`` (ENU at the origin),
                                                                    child ``base_link``
``/navtool/fused/fix``              sensor_msgs/msg/NavSatFix       the same as WGS-84 fixes
                                                                    with covariance, outages too
``/navtool/filter/odom``            nav_msgs/msg/Odometry           causal filter
``/navtool/dead_reckoning/odom``    nav_msgs/msg/Odometry           bicycle-model dead reckoning
``/navtool/ins/odom``               nav_msgs/msg/Odometry           free IMU strapdown
``/navtool/thesis/odom``            nav_msgs/msg/Odometry           thesis method (when run)
``/tf``                             tf2_msgs/msg/TFMessage          map → base_link (map →
                                                                    odom when the log has
                                                                    odom → base_link)
``/navtool/fused/path``             nav_msgs/msg/Path               whole path at 1 Hz, one
                                                                    message at the start
``/navtool/outages``                diagnostic_msgs/msg/            one per outage start (level
                                    DiagnosticArray                 WARN) and end (level OK);
                                                                    values start_s, end_s,
                                                                    duration_s, reason
``/navtool/states``                 std_msgs/msg/Float64MultiArray  1 Hz: accel bias xyz m/s²,
                                                                    gyro bias xyz rad/s,
                                                                    odometer scale, steering
                                                                    offset rad, mounting r/p/y
                                                                    rad, IMU and antenna lever
                                                                    arms xyz m, gyro scale error
                                                                    (labels in the
                                                                    layout)
==================================  ==============================  ==========================

Metadata: ``navtool.fuse`` (origin, method, config, calibration used, measurement counts,
navtool version), ``navtool.calibration`` when a calibration was applied.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from navtool import __version__
from navtool.errors import InputError, NavtoolError
from navtool.io.codecs import ros_msgs as rm
from navtool.io.codecs.ros_msgs import STATE_LABELS
from navtool.io.readers import containers
from navtool.io.recording import write_streams
from navtool.io.writers.mcap_write import McapOut, check_output_path
from navtool.model import Recording, Trajectory

# files written before a label was added end earlier: readers index by label and check length


RESULT_KEY, RESULT_VALUE = containers.RESULT_KEY, containers.RESULT_VALUE


def copy_input(out: McapOut, rec: Recording) -> None:
    """Everything from the input: an MCAP, rosbag2 or db3 input is copied record by record,
    every channel as it is (ROS 2 CDR, JSON, schemaless…; ``containers.copy_raw``); a ROS 1
    bag's topics converted to CDR (``containers.copy_ros1``); anything else (CSV, CAN, ...)
    is written on the canonical topics."""
    srcs = [Path(s) for s in rec.provenance.get("sources", [])]
    if len(srcs) != 1 or rec.provenance.get("time_window_s"):  # (a window: its streams)
        write_streams(out, rec)
        return
    from navtool.io.readers.recover import copy_of

    src = copy_of(srcs[0])  # a recording its recorder did not close: the intact part read
    try:
        # one MCAP file, rosbag2 directory (MCAP or db3 storage) or db3 file: its messages
        # copied as they are, not decoded and serialized again
        if containers.copy_raw(src, out):
            return
        # a ROS 1 bag: every topic converted to CDR, as rosbags-convert does
        if containers.copy_ros1(src, out):
            return
    except NavtoolError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged part the fusion did not need to read
        raise InputError(
            f"{srcs[0]}: its messages could not be copied into the output ({type(exc).__name__}"
            f": {exc}); the file may be truncated or corrupt. --no-copy-input writes only "
            "navtool's topics"
        ) from exc
    write_streams(out, rec)


def _path_bytes(traj: Trajectory, step_s: float = 1.0) -> bytes:
    """/navtool/fused/path: the whole path at one pose per ``step_s``, serialized in one go
    (``cdr_fast.path``: 3600 rosbags objects per hour of log were 0.1 s)."""
    from navtool.io.codecs import cdr_fast

    t = traj.t_ns
    keep = np.r_[True, np.diff(np.floor((t - t[0]) * 1e-9 / step_s)) > 0]
    pos, quat = np.asarray(traj.pos_n_m, float), np.asarray(traj.quat_nb_xyzw, float)
    return cdr_fast.path(int(t[0]), "map", t[keep], pos[keep], quat[keep])


def _outage_msg(f: rm.MsgFactory, t_ns: int, w: dict, start: bool):
    kv = f.T["diagnostic_msgs/msg/KeyValue"]
    st = f.T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=1 if start else 0,
        name="navtool/gnss_outage",
        message="GNSS outage start" if start else "GNSS outage end",
        hardware_id="gnss",
        values=[
            kv(key="start_s", value=f"{w['start_s']:.3f}"),
            kv(key="end_s", value=f"{w['end_s']:.3f}"),
            kv(key="duration_s", value=f"{w['end_s'] - w['start_s']:.3f}"),
            kv(key="reason", value=w["reason"]),
        ],
    )
    return f.T["diagnostic_msgs/msg/DiagnosticArray"](header=f.header(t_ns, "map"), status=[st])


def _states_msgs(f: rm.MsgFactory, states: dict) -> tuple:
    """(1 Hz stamps, the first message, every message's numbers (n, len(STATE_LABELS)))."""
    lay = f.T["std_msgs/msg/MultiArrayLayout"](
        dim=[
            f.T["std_msgs/msg/MultiArrayDimension"](
                label=",".join(STATE_LABELS), size=len(STATE_LABELS), stride=len(STATE_LABELS)
            )
        ],
        data_offset=0,
    )
    t = states["t_ns"]
    keep = np.r_[True, np.diff(np.floor((t - t[0]) * 1e-9)) > 0]
    vals = np.c_[
        states["accel_bias_mps2"],
        states["gyro_bias_rps"],
        states["odo_scale"],
        states["steering_offset_rad"],
        states["mounting_rpy_rad"],
        states["imu_lever_m"],
        states["gnss_lever_m"],
        states["sigma_odo_scale"],
        states["sigma_steering_offset_rad"],
        states["sigma_mounting_rad"],
        states["sigma_imu_lever_m"],
        states["sigma_gnss_lever_m"],
        states["gnss_time_offset_s"],
        states["sigma_gnss_time_offset_s"],
        states["sigma_accel_bias_mps2"],
        states["sigma_gyro_bias_rps"],
        states["gyro_scale_error"],
        states["sigma_gyro_scale_error"],
    ]
    return (
        t[keep],
        f.T["std_msgs/msg/Float64MultiArray"](layout=lay, data=vals[0].copy()),
        vals[keep],
    )


def _states_rows(out: McapOut, f: rm.MsgFactory, states: dict) -> None:
    """/navtool/states at 1 Hz: one message serialized by rosbags, the others the same
    bytes with their own numbers (Float64MultiArray ends in its float64 data, after a layout
    that is the same in every message)."""
    t, first, vals = _states_msgs(f, states)
    ty = "std_msgs/msg/Float64MultiArray"
    tmpl = np.frombuffer(bytes(out.ts.serialize_cdr(first, ty)), np.uint8)
    rows = np.tile(tmpl, (len(t), 1))
    rows[:, len(tmpl) - vals.size // len(t) * 8 :] = np.ascontiguousarray(vals, "<f8").view(
        np.uint8
    )
    out.write_rows("/navtool/states", ty, t, rows)


NIS_BINS = np.linspace(0, 10, 41)


def nis_summary(nis: dict[str, np.ndarray]) -> dict:
    """Per measurement type: count, mean NIS per degree of freedom (≈ 1 when consistent),
    fraction rejected, and a histogram (bins of 0.25 up to 10) for the report."""
    out = {}
    for k, a in nis.items():
        if len(a) == 0:
            continue
        v = a[:, 1]
        h, _ = np.histogram(np.clip(v, 0, 10), NIS_BINS)
        out[k] = {
            "n": int(len(v)),
            "mean_per_dof": float(np.mean(v)),
            "median_per_dof": float(np.median(v)),
            "rejected_fraction": float(np.mean(a[:, 2] == 0)),
            "hist": h.tolist(),
            "bins": NIS_BINS.tolist(),
        }
    return out


def _tf_static(out, f, res, t0: int) -> None:
    """``/tf_static``: base_link → imu_link (the estimated lever arm and mounting) and
    base_link → gnss (the estimated antenna lever arm), the smoothed values at the end of the
    log, as the filter knows them best."""
    from scipy.spatial.transform import Rotation

    st = res.states
    if "imu_lever_m" not in st:
        return
    # the solutions carry the output point: the frames are given from it
    point = np.asarray(res.init.get("output_point_m", (0.0, 0.0, 0.0)), float)
    rot = Rotation.from_euler("xyz", np.asarray(st["mounting_rpy_rad"])[-1])
    q_vb = rot.as_quat()  # R_vb maps IMU axes to vehicle axes: imu_link's pose in base_link
    tfs = []
    for child, lever, q in (
        ("imu_link", np.asarray(st["imu_lever_m"])[-1], q_vb),
        ("gnss", np.asarray(st["gnss_lever_m"])[-1], np.array([0.0, 0, 0, 1])),
    ):
        tfs.append(
            f.T["geometry_msgs/msg/TransformStamped"](
                header=f.header(t0, "base_link"),
                child_frame_id=child,
                transform=f.T["geometry_msgs/msg/Transform"](
                    translation=f.vec3(lever - point), rotation=f.quat(q)
                ),
            )
        )
    out.write("/tf_static", rm.TFMSG, t0, f.T[rm.TFMSG](transforms=tfs))


class FusedOutput:
    """The fused MCAP being written: opened first, the input copied into it on a second
    thread while the log is fused (the filter and smoother kernels release the GIL, so the
    copy — MCAP chunks as they are, db3 blobs, ROS 1 logs encoded again — runs beside
    them), then the results (``write``), and the file renamed into place on leaving the
    ``with`` block (atomic: after an error nothing is left)."""

    def __init__(self, path: str | Path, rec: Recording, copy_inputs: bool = True):
        self.path = Path(path)
        check_output_path(self.path, [Path(s) for s in rec.provenance.get("sources", [])])
        self.rec = rec
        self.copy_inputs = copy_inputs  # else only navtool's topics (the log stays apart)
        self._out: McapOut | None = None
        self._copy = None

    def __enter__(self) -> FusedOutput:
        from concurrent.futures import ThreadPoolExecutor

        self._out = McapOut(self.path).__enter__()
        if self.copy_inputs:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="copy-input")
            self._copy = self._pool.submit(copy_input, self._out, self.rec)
        return self

    def _join(self) -> None:
        if self._copy is not None:
            try:
                self._copy.result()  # the copy's own error, if it had one
            finally:
                self._copy = None
                self._pool.shutdown(wait=True)

    def write(self, res, meta: dict, calib_json: str | None) -> Path:
        """The results (``res``: a ``navtool.nav.FuseResult``), after the input's copy."""
        self._join()
        _write_results(self._out, self.rec, res, meta, calib_json, self.copy_inputs)
        return self.path

    def __exit__(self, exc_type, exc, tb) -> None:
        err = None
        try:
            self._join()  # a copy still running is waited for, whatever happened here
        except BaseException as e:  # noqa: BLE001 - re-raised below unless one is on its way
            err = e
        if exc_type is None and err is not None:
            self._out.__exit__(type(err), err, err.__traceback__)  # nothing left behind
            raise err
        self._out.__exit__(exc_type, exc, tb)


def write_fused(
    path: str | Path,
    rec: Recording,
    res,
    meta: dict,
    calib_json: str | None,
    copy_inputs: bool = True,
) -> Path:
    """Write input + results (``res`` is a ``navtool.nav.FuseResult``) atomically."""
    with FusedOutput(path, rec, copy_inputs) as fo:
        return fo.write(res, meta, calib_json)


def _tf_rows(rec: Recording, tr: Trajectory, tf: np.ndarray, copied: bool):
    """``/tf`` rows of the fused solution and their parent→child: map → base_link, or, when
    the copied log's own /tf already places base_link under a frame (``odom``: its wheel
    odometry), map → the root of that branch (REP-105's map → odom), so that base_link keeps
    one parent and map → odom → base_link is the fused pose."""
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs import cdr_fast
    from navtool.io.readers import tf_tree
    from navtool.io.readers.recover import copy_of

    srcs = rec.provenance.get("sources", [])
    try:
        chain = tf_tree.chain_to(copy_of(srcs[0])) if copied and len(srcs) == 1 else None
    except Exception as exc:  # noqa: BLE001 - a /tf navtool cannot read: said, not fatal
        import warnings

        warnings.warn(
            f"{srcs[0]}: its /tf could not be read ({exc}); navtool's /tf is map -> base_link",
            stacklevel=2,
        )
        chain = None
    if chain is None:
        return tf, "base_link"
    root, pose = chain
    p_rb, r_rb = pose(tr.t_ns)
    r_mr = Rotation.from_quat(np.asarray(tr.quat_nb_xyzw)) * r_rb.inv()
    p_mr = np.asarray(tr.pos_n_m) - r_mr.apply(p_rb)
    return cdr_fast.tf_single(tr.t_ns, "map", root, p_mr, r_mr.as_quat()), root


def _write_results(
    out: McapOut, rec: Recording, res, meta: dict, calib_json: str | None, copied: bool = True
) -> None:
    out.channel_metadata = {RESULT_KEY: RESULT_VALUE}
    f = rm.MsgFactory(out.ts)
    sols = res.solutions
    topics = {
        "fused": ("/navtool/fused/odom", "/navtool/fused/fix"),
        "filter": ("/navtool/filter/odom", None),
        "dead_reckoning": ("/navtool/dead_reckoning/odom", None),
        "ins": ("/navtool/ins/odom", None),
        "thesis": ("/navtool/thesis/odom", None),
    }
    for name, (odom_topic, fix_topic) in topics.items():
        if name not in sols:
            continue
        tr = sols[name]
        odom, fix, tf = rm.trajectory_rows(tr)
        out.write_rows(odom_topic, rm.ODOM, tr.t_ns, odom)
        if fix_topic:
            out.write_rows(fix_topic, rm.NAVSATFIX, tr.t_ns, fix)
        if name == "fused":
            tf, parent = _tf_rows(rec, tr, tf, copied)
            out.write_rows("/tf", rm.TFMSG, tr.t_ns, tf)
            if parent != "base_link":
                meta = {**meta, "tf": f"map -> {parent} (the log's /tf has {parent} -> base_link)"}
    fused = sols["fused"]
    out.write_raw("/navtool/fused/path", rm.PATH, int(fused.t_ns[0]), _path_bytes(fused))
    for w in res.outages:
        for start in (True, False):
            t = res.t0_ns + int(round((w["start_s"] if start else w["end_s"]) * 1e9))
            out.write(
                "/navtool/outages",
                "diagnostic_msgs/msg/DiagnosticArray",
                t,
                _outage_msg(f, t, w, start),
            )
    _tf_static(out, f, res, int(sols["fused"].t_ns[0]))
    _states_rows(out, f, res.states)
    o = res.origin
    md = {
        "navtool_version": __version__,
        "origin_lat_deg": repr(o.lat_deg),
        "origin_lon_deg": repr(o.lon_deg),
        "origin_alt_m": repr(o.alt_m),
        "method": res.method,
        "counts": json.dumps(res.counts),
        "outages": json.dumps(res.outages),
        "init": json.dumps(res.init, default=float),
        "warnings": json.dumps(res.warnings),
        "nis": json.dumps(nis_summary(res.nis)),
        "consistency": json.dumps(getattr(res, "consistency", {})),
        # per solution: the self-checks against the inputs' own evidence (nav/selfcheck.py)
        "checks": json.dumps(getattr(res, "checks", {})),
        # where the ENU origin came from: an Odometry reference shares it only when the log
        # said so (navtool.origin metadata, the simulator)
        "origin_source": str(rec.provenance.get("origin_source", "unknown")),
        # references the reader put in that ENU frame itself (from geodetic or ECEF poses)
        "references_placed": json.dumps(list(rec.provenance.get("references_placed", []))),
        # the input's topics per stream: where the report finds the GNSS fixes of a copied log
        "topics": json.dumps(rec.provenance.get("topics", {})),
        # the input's frame per stream: a reference in the IMU's frame measures the IMU
        "frames": json.dumps(rec.provenance.get("frames", {})),
    }
    md.update(
        {k: (v if isinstance(v, str) else json.dumps(v, default=str)) for k, v in meta.items()}
    )
    out.metadata("navtool.fuse", md)
    if calib_json:
        out.metadata("navtool.calibration", {"json": calib_json})
