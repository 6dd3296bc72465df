"""An odometry message's velocity in the vehicle's frame, and its pose's height: a twist
that moves sideways is either in the odometry's world frame (REP-105 puts it in
``child_frame_id``; some publishers do not) or the vehicle's own (an omnidirectional base, a
drone's or visual odometry); which one, from the odometry's own heading."""

from __future__ import annotations

import numpy as np

ODOM_MOVING_MPS = 0.3  # an odometry's speed above which its direction is judged
ODOM_SIDEWAYS_MPS = 0.05  # … and its sideways/vertical velocity (RMS) that is measured


def _heading_of(c: dict, t_ns: np.ndarray) -> np.ndarray | None:
    """The odometry's own heading (rad): its pose's yaw, else its yaw rate integrated."""
    yaw = c.get("pose_yaw")
    if yaw is not None:
        yaw = np.asarray(yaw, float)
        # a pose never filled in (all zero, identity) says nothing
        if np.isfinite(yaw).all() and np.ptp(yaw) > 1e-6:
            return np.unwrap(yaw)
    yr = c.get("yaw_rate")
    if yr is None:
        return None
    yr = np.nan_to_num(np.asarray(yr, float))
    if not yr.any():
        return None
    t = (np.asarray(t_ns, np.int64) - int(t_ns[0])) * 1e-9
    return np.r_[0.0, np.cumsum(0.5 * (yr[1:] + yr[:-1]) * np.diff(t))]


def body_velocity(
    c: dict, t_ns: np.ndarray, topic: str, notes: list[str]
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The odometry's velocity in the vehicle's frame: (forward, left or None, up or None)
    m/s. A twist that moves sideways as much as forward is one of two things. In the
    odometry's world frame (REP-105 puts the twist in ``child_frame_id``; some publishers do
    not) its direction follows the vehicle's heading — its x is v·cos(heading), through zero
    and backwards on a loop: then its magnitude is the forward speed, said. In the vehicle's
    own frame (an omnidirectional base, a drone's or visual odometry) it does not: then its
    sideways and vertical parts are measured velocities (the fusion uses them in place of
    the no-sideslip constraint), said. Which of the two: in the world frame the direction's
    offset from the odometry's own heading (its pose's yaw, else its yaw rate integrated)
    stays within 25° (circular σ) of a mean within 30° of zero; without a heading, a twist
    sideways as much as forward (|y|/|v| ≥ 0.3) is taken for the world frame (a ground
    vehicle's odometry far more often than an omnidirectional one's). Small sideways and
    vertical parts (RMS ≤ 0.05 m/s: a skid-steer robot's sideslip, a driver's zeros) are
    none."""
    vx = np.asarray(c["speed"], float)
    vy = c.get("speed_y")
    vz = c.get("speed_z")
    vy = None if vy is None else np.asarray(vy, float)
    vz = None if vz is None else np.asarray(vz, float)
    if vy is None:
        return vx, None, None
    sp = np.sqrt(vx * vx + vy * vy + (0.0 if vz is None else vz * vz))
    moving = np.isfinite(sp) & (sp > ODOM_MOVING_MPS)
    if moving.sum() < 20:
        return vx, None, None

    def _measured(v):
        if v is None:
            return None
        m = moving & np.isfinite(v)
        return v if m.any() and float(np.sqrt(np.mean(v[m] ** 2))) > ODOM_SIDEWAYS_MPS else None

    left = _measured(vy)
    if left is None:  # (a skid-steer robot's sideslip: a few %; a driver's zeros)
        return vx, None, _measured(vz)
    ratio = float(np.median(np.abs(vy[moving]) / sp[moving]))
    head = _heading_of(c, t_ns)
    if head is not None:
        d = np.exp(1j * (np.arctan2(vy[moving], vx[moving]) - head[moving]))
        mean = np.mean(d)
        spread = float(np.sqrt(-2.0 * np.log(max(abs(mean), 1e-12))))
        world = spread < np.radians(25.0) and abs(np.angle(mean)) < np.radians(30.0)
    else:
        world = ratio >= 0.3
    if not world:
        if ratio >= 0.1:
            notes.append(
                f"{topic}: its twist moves sideways in the vehicle's own frame (median "
                f"|y|/|v| {ratio:.2f}"
                + ("" if head is None else ", its direction not the odometry's heading")
                + "): an omnidirectional base, a drone's or visual odometry — its sideways "
                "and vertical velocities are fused as measured, in place of the no-sideslip "
                "constraint"
            )
        return vx, left, _measured(vz)
    notes.append(
        f"{topic}: its twist moves sideways (median |y|/|v| {ratio:.2f}) along the "
        + ("odometry's heading" if head is not None else "way as much as forward")
        + ": a velocity in the odometry's world frame, not the vehicle's (REP-105: the twist "
        "is in child_frame_id); its magnitude taken as the forward speed — publish the body "
        "twist, or map the speed with [fields.wheel]"
    )
    return np.where(np.isfinite(sp), np.hypot(vx, vy), vx), None, None


def pose_height(c: dict) -> np.ndarray | None:
    """The odometry pose's height (m), or None when it has none that varies by more than
    5 cm (a ground robot's 2-D odometry keeps 0)."""
    z = c.get("pose_z")
    if z is None:
        return None
    z = np.asarray(z, float)
    return z if np.isfinite(z).all() and np.ptp(z) > 0.05 else None
