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


def _transforms(path: Path) -> dict[str, list]:
    """child frame → [(stamp ns or None for /tf_static, parent, xyz, xyzw)] of every
    transform in the log's /tf and /tf_static (message by message, through rosbags)."""
    from navtool.io.codecs.typestore import typestore
    from navtool.io.readers import containers

    got = containers.read_payloads(path, {"/tf": TF, "/tf_static": TF})
    if got is None:
        return {}
    encoding, topics = got
    ts = typestore()
    if encoding == "ros1":  # ROS 1's Header has a seq the ROS 2 types lack: through CDR

        def des(raw, ty):
            return ts.deserialize_cdr(bytes(ts.ros1_to_cdr(raw, ty)), ty)

    else:
        des = ts.deserialize_cdr
    out: dict[str, list] = {}
    for topic, (t_log, pl) in topics.items():
        for t, raw in zip(np.asarray(t_log).tolist(), pl.items()):
            for tr in des(raw, TF).transforms:
                s = tr.header.stamp
                ns = int(s.sec) * 1_000_000_000 + int(s.nanosec) or int(t)
                r, q = tr.transform.translation, tr.transform.rotation
                out.setdefault(tr.child_frame_id.lstrip("/"), []).append(
                    (
                        ns if topic == "/tf" else None,
                        tr.header.frame_id.lstrip("/"),
                        (r.x, r.y, r.z),
                        (q.x, q.y, q.z, q.w),
                    )
                )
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

    tf = _transforms(Path(path))
    if child not in tf:
        return None
    links = []  # (parent, samples) from child upwards
    frame, seen = child, {child}
    while frame in tf and len(links) < 16:
        parents = [p for _, p, _, _ in tf[frame]]
        parent = max(set(parents), key=parents.count)  # the usual publisher of this frame
        links.append((parent, [s for s in tf[frame] if s[1] == parent]))
        if parent == stop or parent in seen:
            break
        seen.add(parent)
        frame = parent
    root = links[-1][0]
    if root == stop:
        return None

    def link_pose(samples, t_ns):
        dyn = sorted((s for s in samples if s[0] is not None), key=lambda s: s[0])
        if not dyn:  # static: the last one given
            _, _, p, q = samples[-1]
            n = len(t_ns)
            return np.tile(p, (n, 1)), Rotation.from_quat(np.tile(q, (n, 1)))
        ts = np.array([s[0] for s in dyn], np.int64)
        keep = np.r_[True, np.diff(ts) > 0]
        ts = ts[keep]
        p = np.array([s[2] for s in dyn])[keep]
        q = np.array([s[3] for s in dyn])[keep]
        x = ((np.clip(t_ns, ts[0], ts[-1]) - ts[0]) * 1e-9).astype(float)
        tk = (ts - ts[0]) * 1e-9
        pos = np.column_stack([np.interp(x, tk, p[:, i]) for i in range(3)])
        if len(ts) == 1:
            return pos, Rotation.from_quat(np.tile(q[0], (len(x), 1)))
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
