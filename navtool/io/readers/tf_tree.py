"""The input log's own transform tree above the vehicle frame (``/tf``, ``/tf_static``).

Why: a robot's log usually carries ``odom → base_link`` on ``/tf`` (its wheel odometry or
robot_localization's ``odom`` frame). Copied into the fused output beside navtool's
``map → base_link``, base_link would have two parents, and tf2 (RViz, Foxglove, any node
replaying the bag) refuses such a tree. REP-105: a global localization publishes ``map →
odom`` so that ``map → odom → base_link`` gives its pose. ``chain_to(path, child)`` gives the
log's transform from the root of base_link's branch to base_link over time, so the writer can
publish ``map → root`` instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TF = "tf2_msgs/msg/TFMessage"


class _TfLog:
    """The log's /tf and /tf_static payloads, decoded only where a frame is asked for: a
    topic of equal-length single-transform messages (one publisher: a robot's odometry) at
    once through its byte layout, others message by message, and only the messages whose
    bytes hold the frame's name (a robot's /tf at 50 Hz is 180 000 messages an hour)."""

    def __init__(self, path: Path):
        from navtool.io.codecs.typestore import typestore
        from navtool.io.readers import containers

        got = containers.read_payloads(path, {"/tf": TF, "/tf_static": TF})
        self.ros1 = got is not None and got[0] == "ros1"
        self.topics = [] if got is None else sorted(got[1].items())
        self.ts = typestore()
        self._cols: dict[str, object] = {}

    def _msg(self, raw):
        ts = self.ts
        if self.ros1:  # ROS 1's Header has a seq the ROS 2 types lack: through CDR
            raw = bytes(ts.ros1_to_cdr(raw, TF))
        return ts.deserialize_cdr(raw, TF)

    def _columns(self, topic: str, pl):
        """(parent, child, stamp sec, nanosec, xyz (n, 3), xyzw (n, 4)) of a topic whose
        messages all hold one transform between the same frames, else None."""
        if topic in self._cols:
            return self._cols[topic]
        out = None
        if pl.rows is not None:
            from navtool.io.codecs.layout import decode_rows

            c = decode_rows(pl.rows, TF, self.ts.fielddefs, ros1=self.ros1)
            k = "transforms.transform."
            if c is not None and k + "translation.x" in c and c[k + "translation.x"].ndim == 1:
                m = self._msg(pl.rows[0].tobytes()).transforms
                if len(m) == 1:
                    out = (
                        m[0].header.frame_id.lstrip("/"),
                        m[0].child_frame_id.lstrip("/"),
                        c["transforms.header.stamp.sec"].astype(np.int64),
                        c["transforms.header.stamp.nanosec"].astype(np.int64),
                        np.column_stack([c[k + f"translation.{a}"] for a in "xyz"]),
                        np.column_stack([c[k + f"rotation.{a}"] for a in "xyzw"]),
                    )
        self._cols[topic] = out
        return out

    def links(self, frame: str) -> dict[str, tuple]:
        """parent → (stamps ns, or None for /tf_static; xyz (n, 3); xyzw (n, 4)) of the
        transforms whose child is ``frame``."""
        parts: dict[tuple[str, bool], list] = {}
        needle = frame.encode() + b"\0"
        for topic, (t_log, pl) in self.topics:
            static = topic == "/tf_static"
            t_log = np.asarray(t_log, np.int64)
            cols = self._columns(topic, pl)
            if cols is not None:
                parent, child, sec, nsec, xyz, q = cols
                if child == frame:
                    ns = sec * 1_000_000_000 + nsec
                    ns = np.where(ns == 0, t_log, ns)  # no stamp: the log time
                    parts.setdefault((parent, static), []).append((ns, xyz, q))
                continue
            for t, raw in zip(t_log.tolist(), pl.items()):
                if needle not in raw:
                    continue
                for tr in self._msg(raw).transforms:
                    if tr.child_frame_id.lstrip("/") != frame:
                        continue
                    st, r, q = tr.header.stamp, tr.transform.translation, tr.transform.rotation
                    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec) or t
                    parts.setdefault((tr.header.frame_id.lstrip("/"), static), []).append(
                        (
                            np.array([ns]),
                            np.array([[r.x, r.y, r.z]]),
                            np.array([[q.x, q.y, q.z, q.w]]),
                        )
                    )
        out: dict[str, tuple] = {}
        # dynamic links first: one also given as static (a latched first value) stays dynamic
        for (parent, static), ps in sorted(parts.items(), key=lambda kv: kv[0][1]):
            if parent not in out:
                ns, xyz, q = (np.concatenate([p[i] for p in ps]) for i in range(3))
                out[parent] = (None if static else ns, xyz, q)
        return out


def chain_to(
    path: str | Path, child: str = "base_link", stop: str = "map"
) -> tuple[str, callable] | None:
    """(root frame, pose(t_ns) → (xyz (n, 3), Rotation)) of ``child`` in the root of its
    branch of the log's transform tree (composed through every parent up to a frame with no
    parent, or ``stop``); None when the log does not place ``child`` under another frame, or
    places it under ``stop`` itself (nothing to reconcile). Dynamic transforms interpolated
    (positions linearly, rotations by slerp, held beyond their ends); static ones constant."""
    from scipy.spatial.transform import Rotation, Slerp

    tf = _TfLog(Path(path))
    links = []  # (parent, (stamps | None, xyz, xyzw)) from child upwards
    frame, seen = child, {child}
    while len(links) < 16:
        found = tf.links(frame)
        if not found:
            break
        parent = max(found, key=lambda p: len(found[p][1]))  # the usual publisher of it
        links.append((parent, found[parent]))
        if parent == stop or parent in seen:
            break
        seen.add(parent)
        frame = parent
    if not links or links[-1][0] == stop:
        return None
    root = links[-1][0]

    def link_pose(samples, t_ns):
        ts, p, q = samples
        n = len(t_ns)
        if ts is None:  # static: the last one given
            return np.tile(p[-1], (n, 1)), Rotation.from_quat(np.tile(q[-1], (n, 1)))
        order = np.argsort(ts, kind="stable")
        ts, p, q = ts[order], p[order], q[order]
        keep = np.r_[True, np.diff(ts) > 0]
        ts, p, q = ts[keep], p[keep], q[keep]
        x = ((np.clip(t_ns, ts[0], ts[-1]) - ts[0]) * 1e-9).astype(float)
        tk = (ts - ts[0]) * 1e-9
        pos = np.column_stack([np.interp(x, tk, p[:, i]) for i in range(3)])
        if len(ts) == 1:
            return pos, Rotation.from_quat(np.tile(q[0], (n, 1)))
        return pos, Slerp(tk, Rotation.from_quat(q))(x)

    def pose(t_ns: np.ndarray):
        t_ns = np.asarray(t_ns, np.int64)
        pos = np.zeros((len(t_ns), 3))
        rot = Rotation.identity(len(t_ns))
        for _, samples in links:  # T_root_child = T_root_a · … · T_parent_child
            p, r = link_pose(samples, t_ns)
            pos = p + r.apply(pos)
            rot = r * rot
        return pos, rot

    return root, pose
