"""Vectorized ROS 2 CDR encoding of the high-volume output messages (nav_msgs/Odometry,
sensor_msgs/NavSatFix, tf2_msgs/TFMessage with one transform): every message of a topic is
laid out at once in a numpy byte array instead of building one rosbags object per message.

CDR (OMG XTypes little endian, as ROS 2 writes it): a 4-byte encapsulation header
``00 01 00 00``, then fields aligned to their size relative to the payload start; strings are
``uint32 length (with NUL)`` + bytes + NUL. The tests check every layout against rosbags'
own deserializer.
"""

from __future__ import annotations

import numpy as np


class _Layout:
    """Accumulates a fixed message layout: the byte offset of every field."""

    def __init__(self, align: bool = True):
        self.parts: list[tuple[str, int, object]] = []  # (kind, offset, payload)
        self.pos = 0
        # False: ROS 1 serialization (no alignment, no encapsulation header)
        self.aligned = align
        self.scalars: set[str] = set()  # fields of one value: decoded as (n,), not (n, 1)

    def align(self, n: int) -> None:
        if self.aligned:
            n = min(n, 8)
            self.pos = (self.pos + n - 1) // n * n

    def field(self, name: str, dtype: str, count: int = 1) -> int:
        size = np.dtype(dtype).itemsize
        self.align(size)
        off = self.pos
        self.parts.append((name, off, (dtype, count)))
        self.pos += size * count
        return off

    def raw(self, data: np.ndarray) -> None:
        """Constant bytes at the current position (no alignment)."""
        self.parts.append(("<const>", self.pos, data))
        self.pos += len(data)

    def empty(self, name: str, dtype: str) -> None:
        """An empty sequence's field: a (n, 0) column."""
        self.parts.append((name, self.pos, (dtype, 0)))

    def string(self, text: str) -> None:
        self.align(4)
        b = text.encode() + b"\0"
        self.parts.append(
            ("<const>", self.pos, np.frombuffer(np.uint32(len(b)).tobytes() + b, np.uint8))
        )
        self.pos += 4 + len(b)

    def const(self, dtype: str, value) -> None:
        size = np.dtype(dtype).itemsize
        self.align(size)
        self.parts.append(
            ("<const>", self.pos, np.frombuffer(np.array(value, dtype).tobytes(), np.uint8))
        )
        self.pos += size

    def encode(self, n: int, values: dict[str, np.ndarray]) -> np.ndarray:
        """(n, 4 + size) uint8 rows: header + payload of every message."""
        buf = np.zeros((n, 4 + self.pos), np.uint8)
        buf[:, 1] = 1  # CDR little endian
        body = buf[:, 4:]
        for name, off, p in self.parts:
            if name == "<const>":
                body[:, off : off + len(p)] = p
                continue
            dtype, count = p
            v = np.ascontiguousarray(np.asarray(values[name], dtype).reshape(n, count))
            body[:, off : off + v.itemsize * count] = v.view(np.uint8).reshape(n, -1)
        return buf

    def same_constants(self, rows: np.ndarray) -> bool:
        """Whether every row has this layout's constant bytes (strings, sequence lengths; the
        CDR header for an aligned layout) and its width."""
        head = 4 if self.aligned else 0
        if rows.ndim != 2 or rows.shape[1] != head + self.pos:
            return False
        if head and not np.all(rows[:, :4] == [0, 1, 0, 0]):
            return False
        body = rows[:, head:]
        consts = [(off, p) for name, off, p in self.parts if name == "<const>"]
        return all(np.all(body[:, off : off + len(p)] == p) for off, p in consts)

    def decode(self, rows: np.ndarray) -> dict[str, np.ndarray] | None:
        """The inverse of ``encode`` on (n, 4 + size) rows (ROS 1: (n, size)); None when the
        rows do not have this layout (length, CDR header, constant parts)."""
        head = 4 if self.aligned else 0
        if (
            rows.ndim != 2
            or rows.shape[1] != head + self.pos
            or (head and not np.all(rows[:, :4] == [0, 1, 0, 0]))
        ):
            return None
        body = rows[:, head:]
        out = {}
        for name, off, p in self.parts:
            if name == "<const>":
                if not np.all(body[:, off : off + len(p)] == p):
                    return None
                continue
            dtype, count = p
            size = np.dtype(dtype).itemsize * count
            if count == 0:  # an empty sequence
                out[name] = np.zeros((len(rows), 0), dtype)
                continue
            col = np.ascontiguousarray(body[:, off : off + size]).view(dtype).reshape(-1, count)
            out[name] = col[:, 0] if name in self.scalars else col
        return out


def _cdr_string(row: np.ndarray, at: int) -> tuple[str, int] | None:
    """(text, end offset) of the CDR string at body offset ``at`` (aligned to 4)."""
    at = (at + 3) // 4 * 4
    if len(row) < at + 4:
        return None
    n = int(row[at : at + 4].view("<u4")[0])
    if n < 1 or len(row) < at + 4 + n:
        return None
    return bytes(row[at + 4 : at + 4 + n - 1]).decode(errors="replace"), at + 4 + n


def decode_odometry(rows: np.ndarray) -> dict[str, np.ndarray] | None:
    """nav_msgs/Odometry rows (equal length, so the same frame names) → t_ns, pos, quat,
    pose_cov (36), lin (3, body frame); None if they are not in this exact layout."""
    if rows.ndim != 2 or rows.shape[1] < 20:
        return None
    body = rows[0, 4:]
    f = _cdr_string(body, 8)
    c = _cdr_string(body, f[1]) if f else None
    if c is None:
        return None
    d = _odometry_layout(f[0], c[0]).decode(rows)
    if d is None:
        return None
    d["t_ns"] = d["sec"][:, 0].astype(np.int64) * 1_000_000_000 + d["nanosec"][:, 0]
    d["frame"] = f[0]
    return d


def decode_navsatfix(rows: np.ndarray) -> dict[str, np.ndarray] | None:
    """sensor_msgs/NavSatFix rows (equal length) → t_ns, frame, status, lat, lon, alt, cov (9),
    cov_type; None if they are not in this exact layout."""
    if rows.ndim != 2 or rows.shape[1] < 16:
        return None
    f = _cdr_string(rows[0, 4:], 8)
    if f is None:
        return None
    d = _navsatfix_layout(f[0]).decode(rows)
    if d is None:
        return None
    d["t_ns"] = d["sec"][:, 0].astype(np.int64) * 1_000_000_000 + d["nanosec"][:, 0]
    d["frame"] = f[0]
    return d


def _header(lay: _Layout, frame: str) -> None:
    lay.field("sec", "<i4")
    lay.field("nanosec", "<u4")
    lay.string(frame)


def _stamp(t_ns: np.ndarray) -> dict[str, np.ndarray]:
    t = np.asarray(t_ns, np.int64)
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def _odometry_layout(frame: str, child: str) -> _Layout:
    lay = _Layout()
    _header(lay, frame)
    lay.string(child)
    lay.field("pos", "<f8", 3)
    lay.field("quat", "<f8", 4)
    lay.field("pose_cov", "<f8", 36)
    lay.field("lin", "<f8", 3)
    lay.field("ang", "<f8", 3)
    lay.field("twist_cov", "<f8", 36)
    return lay


def odometry(t_ns, frame, child, pos, quat, pose_cov, vel_b, twist_cov, rate_b=None) -> np.ndarray:
    lay = _odometry_layout(frame, child)
    n = len(t_ns)
    return lay.encode(
        n,
        {
            **_stamp(t_ns),
            "pos": pos,
            "quat": quat,
            "pose_cov": pose_cov,
            "lin": vel_b,
            "ang": np.zeros((n, 3)) if rate_b is None else rate_b,
            "twist_cov": twist_cov,
        },
    )


def _navsatfix_layout(frame: str) -> _Layout:
    lay = _Layout()
    _header(lay, frame)
    lay.field("status", "<i1")
    lay.field("service", "<u2")
    lay.field("lat", "<f8")
    lay.field("lon", "<f8")
    lay.field("alt", "<f8")
    lay.field("cov", "<f8", 9)
    lay.field("cov_type", "<u1")
    return lay


def navsatfix(t_ns, frame, lat, lon, alt, cov, cov_type, status) -> np.ndarray:
    lay = _navsatfix_layout(frame)
    n = len(t_ns)
    return lay.encode(
        n,
        {
            **_stamp(t_ns),
            "status": status,
            "service": np.ones(n),
            "lat": lat,
            "lon": lon,
            "alt": alt,
            "cov": cov,
            "cov_type": cov_type,
        },
    )


def tf_single(t_ns, frame, child, pos, quat) -> np.ndarray:
    lay = _Layout()
    lay.const("<u4", 1)  # sequence of one TransformStamped
    _header(lay, frame)
    lay.string(child)
    lay.field("pos", "<f8", 3)
    lay.field("quat", "<f8", 4)
    return lay.encode(len(t_ns), {**_stamp(t_ns), "pos": pos, "quat": quat})


def imu(t_ns, frame, quat, orient_cov, gyro, accel) -> np.ndarray:
    """sensor_msgs/Imu rows; ``orient_cov`` (n, 9) (−1 first: no orientation, REP-145); the
    rate and acceleration covariances zero (unknown), as ``ros_msgs.imu_msgs`` writes."""
    lay = _Layout()
    _header(lay, frame)
    lay.field("quat", "<f8", 4)
    lay.field("qcov", "<f8", 9)
    lay.field("gyro", "<f8", 3)
    lay.field("gcov", "<f8", 9)
    lay.field("accel", "<f8", 3)
    lay.field("acov", "<f8", 9)
    n = len(t_ns)
    z = np.zeros((n, 9))
    return lay.encode(
        n,
        {
            **_stamp(t_ns),
            "quat": quat,
            "qcov": orient_cov,
            "gyro": gyro,
            "gcov": z,
            "accel": accel,
            "acov": z,
        },
    )


def magnetic_field(t_ns, frame, field) -> np.ndarray:
    """sensor_msgs/MagneticField rows (tesla; covariance zero: unknown)."""
    lay = _Layout()
    _header(lay, frame)
    lay.field("field", "<f8", 3)
    lay.field("cov", "<f8", 9)
    n = len(t_ns)
    return lay.encode(n, {**_stamp(t_ns), "field": field, "cov": np.zeros((n, 9))})


def ackermann(t_ns, frame, steering, speed) -> np.ndarray:
    """ackermann_msgs/AckermannDriveStamped rows (float32 drive: steering angle rad, its rate,
    speed m/s, acceleration, jerk; the last three zero)."""
    lay = _Layout()
    _header(lay, frame)
    lay.field("steer", "<f4")
    lay.field("steer_rate", "<f4")
    lay.field("speed", "<f4")
    lay.field("acc", "<f4")
    lay.field("jerk", "<f4")
    n = len(t_ns)
    z = np.zeros(n)
    return lay.encode(
        n,
        {
            **_stamp(t_ns),
            "steer": steering,
            "steer_rate": z,
            "speed": speed,
            "acc": z,
            "jerk": z,
        },
    )


def _pose_stamped_rows(start: int, t_ns, frame: str, pos, quat) -> np.ndarray:
    """geometry_msgs/PoseStamped elements of a sequence, the first at body offset ``start``
    (its alignment is what matters: mod 8), as (n, size) rows without a CDR header."""
    lay = _Layout()
    lay.pos = first = start % 8
    _header(lay, frame)
    lay.field("pos", "<f8", 3)
    lay.field("quat", "<f8", 4)
    return lay.encode(len(t_ns), {**_stamp(t_ns), "pos": pos, "quat": quat})[:, 4 + first :]


def path(t0_ns: int, frame: str, t_ns, pos, quat) -> bytes:
    """One nav_msgs/Path message (header at ``t0_ns`` in ``frame``; a PoseStamped per row of
    stamps ``t_ns``, positions ``pos`` (n, 3) and quaternions ``quat`` (n, 4, xyzw), in the
    same frame), byte for byte as rosbags serializes it: an element ends with its float64
    quaternion, so every element after the first starts 8-aligned and has the same layout."""
    n = len(t_ns)
    head = _Layout()
    _header(head, frame)
    head.const("<u4", n)  # the sequence's length
    parts = [head.encode(1, _stamp([t0_ns]))[0]]
    if n:
        first = _pose_stamped_rows(head.pos, t_ns[:1], frame, pos[:1], quat[:1])
        parts.append(first[0])
        if n > 1:
            parts.append(_pose_stamped_rows(0, t_ns[1:], frame, pos[1:], quat[1:]).ravel())
    return np.concatenate(parts).tobytes()
