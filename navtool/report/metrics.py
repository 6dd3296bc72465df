"""Metrics of navigation solutions against a reference (documented in the README, versioned
as ``metrics_version``).

Per solution: horizontal/vertical position error (RMS, mean, max, CEP50, CEP95), heading and
speed error RMS; APE (evo's absolute pose error, translation part, alignment ``none`` or
``se3`` by Umeyama 1991) and RPE over distance windows with KITTI-style drift in % of the
distance (Geiger et al., CVPR 2012); per GNSS outage: duration, distance, error at the end and
maximum, drift %; consistency: position NEES and the fraction of errors within 1/2/3 σ.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.model import Trajectory
from navtool.nav.chi2 import band_test

METRICS_VERSION = 2  # 2: rpe is evo's; the former rpe is segment_error
RPE_WINDOWS_M = (100.0, 200.0, 400.0, 800.0)


def _interp(ref: Trajectory, t_ns: np.ndarray):
    t = (t_ns - ref.t_ns[0]) * 1e-9
    tr = (ref.t_ns - ref.t_ns[0]) * 1e-9
    inside = (t >= tr[0]) & (t <= tr[-1])
    p = np.stack([np.interp(t, tr, ref.pos_n_m[:, i]) for i in range(3)], 1)
    v = np.stack([np.interp(t, tr, ref.vel_n_mps[:, i]) for i in range(3)], 1)
    yaw = np.unwrap(Rotation.from_quat(np.array(ref.quat_nb_xyzw)).as_euler("ZYX")[:, 0])
    return p, v, np.interp(t, tr, yaw), inside


def _resample(sol: Trajectory, t_ns: np.ndarray) -> Trajectory:
    """``sol`` at the stamps ``t_ns`` inside its span (positions/velocities linear, attitude and
    covariance from the nearest sample)."""
    t = np.asarray(t_ns)
    t = t[(t >= sol.t_ns[0]) & (t <= sol.t_ns[-1])]
    if len(t) < 2:
        return sol
    x = (t - sol.t_ns[0]) * 1e-9
    xs = (sol.t_ns - sol.t_ns[0]) * 1e-9
    pos = np.stack([np.interp(x, xs, sol.pos_n_m[:, i]) for i in range(3)], 1)
    vel = np.stack([np.interp(x, xs, sol.vel_n_mps[:, i]) for i in range(3)], 1)
    k = np.clip(np.searchsorted(sol.t_ns, t), 0, len(sol) - 1)
    cov = None if sol.pos_cov_m2 is None else sol.pos_cov_m2[k]
    return Trajectory(t, pos, vel, sol.quat_nb_xyzw[k], sol.origin, pos_cov_m2=cov, name=sol.name)


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid R, t minimizing ‖dst − (R src + t)‖ (Umeyama 1991, no scale)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((dst - md).T @ (src - ms))
    d = np.sign(np.linalg.det(u @ vt))
    R = u @ np.diag([1, 1, d]) @ vt
    return R, md - R @ ms


def _stats(e: np.ndarray) -> dict:
    if len(e) == 0:
        return {}
    a = np.abs(e)
    return {
        "rms_m": float(np.sqrt(np.mean(e**2))),
        "mean_m": float(np.mean(a)),
        "max_m": float(np.max(a)),
        "cep50_m": float(np.percentile(a, 50)),
        "cep95_m": float(np.percentile(a, 95)),
    }


def _roll_pitch_errors(sol: Trajectory, r_ref: Rotation, inside: np.ndarray) -> dict:
    """Roll and pitch error (deg) against the reference's attitude ``r_ref`` at the solution's
    stamps (ZYX Euler angles of both)."""
    e_ref = r_ref.as_euler("ZYX")
    e_sol = Rotation.from_quat(np.asarray(sol.quat_nb_xyzw)[inside]).as_euler("ZYX")
    d = (e_sol - e_ref + np.pi) % (2 * np.pi) - np.pi
    return {
        "roll_rms_deg": float(np.degrees(np.sqrt(np.mean(d[:, 2] ** 2)))),
        "pitch_rms_deg": float(np.degrees(np.sqrt(np.mean(d[:, 1] ** 2)))),
        "roll_max_deg": float(np.degrees(np.max(np.abs(d[:, 2])))),
        "pitch_max_deg": float(np.degrees(np.max(np.abs(d[:, 1])))),
    }


def _course_and_speed(sol: Trajectory, ref: Trajectory, inside, pr, chord_m: float = 20.0) -> dict:
    """Heading (course of travel) and speed against a position-only reference: over chords
    5–10 s long and ≥ ``chord_m`` (so metre-level fix noise is a few degrees), the solution's
    displacement against the reference's; reference samples more than 3× the median error
    off the solution (multipath) are left out."""
    t = np.asarray(sol.t_ns, float)[inside] * 1e-9
    if len(t) < 3:
        return {}
    p = np.asarray(sol.pos_n_m)[inside][:, :2]
    q = pr[:, :2]
    k = np.searchsorted(t, t + 5.0)
    ok = k < len(t)
    a, b = np.nonzero(ok)[0], k[ok]
    # a reference sample far off the solution (multipath in a GNSS reference) is no course
    h = np.linalg.norm(p - q, axis=1)
    good = h <= 3.0 * np.median(h) + 1.0
    keep = (t[b] - t[a] <= 10.0) & good[a] & good[b]
    keep &= np.linalg.norm(q[b] - q[a], axis=1) >= chord_m
    a, b = a[keep], b[keep]
    if len(a) < 3:
        return {}
    dq, dp = q[b] - q[a], p[b] - p[a]
    dc = np.angle(np.exp(1j * (np.arctan2(dp[:, 1], dp[:, 0]) - np.arctan2(dq[:, 1], dq[:, 0]))))
    dt = t[b] - t[a]
    ds = (np.linalg.norm(dp, axis=1) - np.linalg.norm(dq, axis=1)) / dt
    return {
        "heading": {
            "rms_deg": float(np.degrees(np.sqrt(np.mean(dc**2)))),
            "max_deg": float(np.degrees(np.max(np.abs(dc)))),
            "against": f"course of the reference track over 5–10 s chords ≥ {chord_m:g} m",
        },
        "speed": {
            "rms_mps": float(np.sqrt(np.mean(ds**2))),
            "against": f"speed of the reference track over 5–10 s chords ≥ {chord_m:g} m",
        },
    }


def solution_metrics(
    sol: Trajectory,
    ref: Trajectory,
    outages: list[dict],
    t0_ns: int,
    has_attitude_ref: bool,
    alignment: str = "none",
    cache: dict | None = None,
) -> dict:
    """Errors of one solution against the reference. ``cache`` (one dict per reference)
    keeps the reference's interpolated attitude for solutions sharing stamps (a slerp of an
    hour is ~0.1 s)."""
    # the solution's own extent, whatever the reference covers (fleet summaries)
    p_all = np.asarray(sol.pos_n_m)
    extent = {
        "duration_s": float((sol.t_ns[-1] - sol.t_ns[0]) * 1e-9) if len(sol) else 0.0,
        "distance_m": float(np.sum(np.linalg.norm(np.diff(p_all[:, :2], axis=0), axis=1))),
    }
    if (
        len(ref) > 1
        and len(sol) > 1
        and np.median(np.diff(ref.t_ns)) > 1.5 * np.median(np.diff(sol.t_ns))
    ):
        # a sparse reference (GNSS fixes, with gaps): compare at its own stamps, never
        # interpolate the reference across its gaps
        sol = _resample(sol, ref.t_ns)
    p_ref, v_ref, yaw_ref, inside = _interp(ref, sol.t_ns)
    if inside.sum() < 2:
        return {"samples": 0, **extent}
    pos = np.array(sol.pos_n_m)[inside]
    pr = p_ref[inside]
    ts = (sol.t_ns[inside] - t0_ns) * 1e-9
    r_align = np.eye(3)
    if alignment == "se3":
        R, t = umeyama(pos, pr)
        pos = pos @ R.T + t
        r_align = R
    err = pos - pr
    h = np.hypot(err[:, 0], err[:, 1])
    out: dict = {"samples": int(inside.sum()), "alignment": alignment, **extent}
    out["horizontal"] = _stats(h)
    out["vertical"] = _stats(err[:, 2])
    out["ape"] = {"translation_rmse_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1))))}
    r_ref = None  # the reference's attitude at the solution's stamps
    if has_attitude_ref:
        yaw = np.unwrap(
            Rotation.from_quat(np.array(sol.quat_nb_xyzw)[inside]).as_euler("ZYX")[:, 0]
        )
        dy = (yaw - yaw_ref[inside] + np.pi) % (2 * np.pi) - np.pi
        out["heading"] = {
            "rms_deg": float(np.degrees(np.sqrt(np.mean(dy**2)))),
            "max_deg": float(np.degrees(np.max(np.abs(dy)))),
        }
        sp = np.linalg.norm(np.array(sol.vel_n_mps)[inside], axis=1)
        out["speed"] = {
            "rms_mps": float(np.sqrt(np.mean((sp - np.linalg.norm(v_ref[inside], axis=1)) ** 2)))
        }
        if len(ref.t_ns) >= 2:
            r_ref = _ref_rotation(ref, np.asarray(sol.t_ns)[inside], cache)
            out["attitude"] = _roll_pitch_errors(sol, r_ref, inside)
    else:
        # a position-only reference (GNSS fixes): heading as the course of travel and speed
        # from the reference track itself, where it moves (≥ 3 m/s between samples)
        out.update(_course_and_speed(sol, ref, inside, pr))
    out["segment_error"] = segment_error(pos, pr)
    if r_ref is not None:
        r_est = Rotation.from_quat(np.asarray(sol.quat_nb_xyzw)[inside])
        if alignment == "se3":
            r_est = Rotation.from_matrix(r_align) * r_est
        out["rpe"] = rpe(pos, r_est, pr, r_ref)
    # outages
    o_list = []
    for w in outages:
        m = (ts >= w["start_s"]) & (ts <= w["end_s"])
        if m.sum() < 2:
            continue
        dist = float(np.sum(np.linalg.norm(np.diff(pr[m][:, :2], axis=0), axis=1)))
        o_list.append(
            {
                "start_s": w["start_s"],
                "duration_s": w["end_s"] - w["start_s"],
                "distance_m": dist,
                "end_error_m": float(h[m][-1]),
                "max_error_m": float(h[m].max()),
                "drift_pct": float(100 * h[m].max() / dist) if dist > 1 else None,
                "reason": w.get("reason", ""),
            }
        )
    inside_o = np.zeros(len(ts), bool)
    for w in outages:
        inside_o |= (ts >= w["start_s"]) & (ts <= w["end_s"])
    out["horizontal_outside_outages"] = _stats(h[~inside_o])
    drifts = [o["drift_pct"] for o in o_list if o["drift_pct"] is not None]
    out["outage"] = {"count": len(o_list), "list": o_list}
    if drifts:
        out["outage"]["drift_pct"] = {
            "max": float(max(drifts)),
            "median": float(np.median(drifts)),
            "mean": float(np.mean(drifts)),
        }
        out["outage"]["max_error_m"] = {"max": float(max(o["max_error_m"] for o in o_list))}
    if sol.pos_cov_m2 is not None:
        C = np.array(sol.pos_cov_m2)[inside][:, :2, :2]
        ok = np.linalg.det(C) > 0
        if ok.any():
            nees = np.einsum("ni,nij,nj->n", err[ok, :2], np.linalg.inv(C[ok]), err[ok, :2])
            sd = np.sqrt(np.diagonal(C[ok], axis1=1, axis2=2))
            z = np.abs(err[ok, :2]) / sd
            band = band_test(nees, 2)
            out["consistency"] = {
                "nees_pos_mean": float(np.mean(nees)),
                "nees_dof": 2,
                "nees_expected_mean": 2.0,
                "nees_band_95": band["band_95"],
                "nees_in_band_fraction": band["in_band_fraction"],
                "nees_verdict": band["verdict"],
                "within_1sigma": float(np.mean(z < 1)),
                "within_2sigma": float(np.mean(z < 2)),
                "within_3sigma": float(np.mean(z < 3)),
            }
    return out


def segment_error(pos: np.ndarray, ref: np.ndarray) -> dict:
    """Segment error in the navigation frame over distance windows of the reference's 2-D
    path (KITTI-style, Geiger et al. 2012, without rotating into the segment's start frame):
    e = |(p_j − p_i) − (q_j − q_i)| for every start i (≤ 200 starts) and the first j at least
    L farther along. ``drift_pct`` = 100 · mean(e) / L; ``mean_pct`` over the windows. Not
    evo's RPE (that is :func:`rpe`)."""
    d = np.r_[0, np.cumsum(np.linalg.norm(np.diff(ref[:, :2], axis=0), axis=1))]
    out = {}
    drift = []
    for L in RPE_WINDOWS_M:
        if d[-1] < L:
            continue
        i = np.arange(0, len(d), max(len(d) // 200, 1))
        j = np.searchsorted(d, d[i] + L)
        ok = j < len(d)
        i, j = i[ok], j[ok]
        if len(i) == 0:
            continue
        e = np.linalg.norm((pos[j] - pos[i]) - (ref[j] - ref[i]), axis=1)
        out[f"{int(L)}m"] = {
            "rmse_m": float(np.sqrt(np.mean(e**2))),
            "drift_pct": float(100 * np.mean(e) / L),
        }
        drift.append(100 * np.mean(e) / L)
    if drift:
        out["mean_pct"] = float(np.mean(drift))
    return out


def rpe(p_est, r_est: Rotation, p_ref, r_ref: Rotation) -> dict:
    """Relative pose error as evo defines it (``evo_rpe --delta L --delta_unit m``,
    translation part, consecutive pairs; evo ``core/metrics.py`` RPE and
    ``core/filters.py`` filter_pairs_by_path): pairs (i, j) where the estimate's 3-D path
    from i first reaches L, then j starts the next; E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j) and the
    error is |translation(E)|. Per L: ``rmse_m``, ``mean_m``, ``max_m``, ``pairs``."""
    p_est, p_ref = np.asarray(p_est, float), np.asarray(p_ref, float)
    steps = np.linalg.norm(np.diff(p_est, axis=0), axis=1)
    out = {}
    for L in RPE_WINDOWS_M:
        ids = _pair_starts(steps, L)
        if len(ids) < 2:
            continue
        i, j = np.array(ids[:-1]), np.array(ids[1:])
        rq_i = r_ref[i]
        rq_rel = rq_i.inv() * r_ref[j]
        t_q = rq_i.inv().apply(p_ref[j] - p_ref[i])
        t_p = r_est[i].inv().apply(p_est[j] - p_est[i])
        e = np.linalg.norm(rq_rel.inv().apply(t_p - t_q), axis=1)
        out[f"{int(L)}m"] = {
            "rmse_m": float(np.sqrt(np.mean(e**2))),
            "mean_m": float(np.mean(e)),
            "max_m": float(np.max(e)),
            "pairs": len(e),
        }
    return out


def _pair_starts(steps: np.ndarray, L: float) -> list[int]:
    """evo's pair indices for a path length ``L``: a running sum of ``steps`` from the last
    pair's index, reset whenever it reaches ``L``. Per pair a cumulative sum over a window of
    the steps ahead (np.cumsum adds in order, from 0.0: the same sums, bit for bit, as a
    Python loop adding one step at a time, which took 36 000 iterations per solution and L)."""
    ids = [0]
    if not np.all(np.isfinite(steps)):  # a NaN step ends the pairs there, as in the loop
        acc = 0.0
        for k, st in enumerate(steps.tolist(), start=1):
            acc += st
            if acc >= L:
                ids.append(k)
                acc = 0.0
        return ids
    n, s, w = len(steps), 0, 64
    while s < n:
        c = np.cumsum(steps[s : s + w])
        m = int(np.searchsorted(c, L, side="left"))  # the first sum ≥ L (sums never fall)
        if m < len(c):
            s += m + 1
            ids.append(s)
            w = max(64, 2 * (m + 1))
        elif s + w >= n:
            break
        else:
            w *= 4
    return ids


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a ⊗ b of (n, 4) xyzw quaternions (the rotation a · b)."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def slerp(t_ref: np.ndarray, q_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation (Shoemake 1985) of the unit xyzw quaternions ``q_ref``
    at increasing times ``t_ref`` to ``t`` (within [t_ref[0], t_ref[-1]]), as scipy's ``Slerp``
    defines it: q_k ⊗ exp(α log(q_k⁻¹ q_{k+1})), the shorter arc. In numpy: scipy 1.17's
    ``Rotation.__mul__`` takes ~1.4 µs per rotation, 0.1 s for an hour at 10 Hz."""
    t_ref, q_ref, t = (np.asarray(a, float) for a in (t_ref, q_ref, t))
    if len(t_ref) < 2:
        return np.repeat(q_ref[:1], len(t), axis=0)
    k = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 2)
    dt = t_ref[k + 1] - t_ref[k]
    alpha = np.where(dt > 0, (t - t_ref[k]) / np.where(dt > 0, dt, 1.0), 0.0)
    q0 = q_ref[k]
    d = _qmul(q0 * [-1.0, -1.0, -1.0, 1.0], q_ref[k + 1])  # q_k⁻¹ q_{k+1}
    d *= np.where(d[:, 3:] < 0, -1.0, 1.0)  # the shorter arc: angle in [0, π]
    s = np.linalg.norm(d[:, :3], axis=1)
    half = np.arctan2(s, d[:, 3])  # half the relative angle
    # sin(α·half)/sin(half) → α as the angle vanishes
    ratio = np.where(s > 1e-12, np.sin(alpha * half) / np.where(s > 1e-12, s, 1.0), alpha)
    e = np.concatenate([d[:, :3] * ratio[:, None], np.cos(alpha * half)[:, None]], axis=1)
    return _qmul(q0, e)


def _ref_rotation(ref: Trajectory, t_ns: np.ndarray, cache: dict | None = None) -> Rotation:
    """The reference's attitude at ``t_ns`` (slerp; clipped to its span), kept in ``cache``
    by the stamps' bytes."""
    t_ns = np.ascontiguousarray(t_ns)
    key = (len(t_ns), hash(t_ns.tobytes()))
    if cache is not None and key in cache:
        return cache[key]
    tr = np.asarray(ref.t_ns, float)
    q = Rotation.from_quat(np.asarray(ref.quat_nb_xyzw)).as_quat()  # unit, xyzw
    r = Rotation.from_quat(slerp(tr, q, np.clip(np.asarray(t_ns, float), tr[0], tr[-1])))
    if cache is not None:
        cache[key] = r
    return r


def _antenna_lever(log, which: str = "gnss") -> tuple[np.ndarray, np.ndarray | None, str] | None:
    """The GNSS antenna (``which`` "gnss") or the IMU ("imu") in the vehicle frame (m), its
    1σ and where it comes from: the filter's final estimate from ``/navtool/states``, else
    the configured one."""
    from navtool.io.codecs.ros_msgs import STATE_LABELS

    st = log.states
    if st and len(st.get("values", [])):
        i = STATE_LABELS.index(f"{which}_lever_x_m")
        v = np.asarray(st["values"])[-1]
        if len(v) >= i + 3:
            sig = None
            j = STATE_LABELS.index(f"sigma_{which}_lever_x_m")
            if len(v) >= j + 3:
                sig = v[j : j + 3].astype(float)
            return v[i : i + 3].astype(float), sig, "the filter's estimate"
    import json

    try:
        cfg = json.loads(log.meta["navtool.fuse"].get("config", "{}"))
        return np.asarray(cfg["vehicle"][f"{which}_lever_m"], float), None, "configured"
    except (KeyError, TypeError, ValueError):
        return None


def _reference_at_imu(log) -> bool:
    """The reference is in the IMU's own frame (the input's frame ids: a reader's ground
    truth of the device that holds the IMU, comma2k19's phone, KITTI's OXTS unit), so it
    measures the IMU's point, not the rear axle's."""
    import json

    try:
        frames = json.loads(log.meta["navtool.fuse"].get("frames", "{}"))
    except (KeyError, TypeError, ValueError):
        return False
    ref, imu = frames.get("reference"), frames.get("imu")
    return bool(ref) and ref == imu and log.reference_name.startswith("/ground_truth")


def _output_point(log) -> np.ndarray:
    """The vehicle-frame point the solutions carry (``fuse --output-point``), m."""
    import json

    try:
        init = json.loads(log.meta["navtool.fuse"].get("init", "{}"))
        return np.asarray(init.get("output_point_m", (0.0, 0.0, 0.0)), float)
    except (KeyError, TypeError, ValueError):
        return np.zeros(3)


def _at_antenna(sol: Trajectory, l_ant: np.ndarray) -> Trajectory:
    """The solution's base_link positions moved to the antenna: p + R_nv l_ant."""
    from dataclasses import replace

    p = np.asarray(sol.pos_n_m) + Rotation.from_quat(sol.quat_nb_xyzw).apply(l_ant)
    return replace(sol, pos_n_m=p)


def at_reference_point(log, metrics: dict):
    """``log`` with its solutions moved to the point the reference measures, as
    ``all_metrics`` compared them (its ``reference_point``): the error figures then show the
    errors the metrics are of (they showed the rear axle's against fixes at the antenna)."""
    from dataclasses import replace

    rp = metrics.get("reference_point")
    if not rp or log.reference is None:
        return log
    lever = np.asarray(rp["point_m"], float) - _output_point(log)
    if not np.any(lever):
        return log
    sols = {k: v if k == "thesis" else _at_antenna(v, lever) for k, v in log.solutions.items()}
    return replace(log, solutions=sols)


def all_metrics(log, alignment: str = "none", reference_point=None) -> dict:
    """Every solution's metrics against ``log.reference``. The reference measures one point
    of the vehicle: ``reference_point`` (vehicle frame FLU, m) when given; else the GNSS
    antenna for GNSS fixes (the filter's lever estimate, with its σ, said in ``reference``
    and ``reference_point``); else the point the solutions carry (``fuse --output-point``)."""
    ref = log.reference
    m: dict = {
        "metrics_version": METRICS_VERSION,
        "input": str(log.path),
        "fused_by": f"navtool {log.meta.get('navtool.fuse', {}).get('navtool_version', '?')}",
        "reference": log.reference_name,
        "alignment": alignment,
        "solutions": [],
    }
    import json

    # every solution's verdict against the inputs' own evidence (navtool.nav.selfcheck)
    m["self_checks"] = json.loads(log.meta.get("navtool.fuse", {}).get("checks", "{}"))
    # the clock the solutions are stamped on (fuse --time-base): the IMU's, or the receiver's
    try:
        init = json.loads(log.meta.get("navtool.fuse", {}).get("init", "{}"))
    except ValueError:
        init = {}
    m["time_base"] = init.get("time_base", "imu")
    # what the fusion said about this log (an IMU-only solution "for inspection only", a
    # time offset found, fixes refused): a report read in CI without the fuse's stderr
    # showed every self-check passing and nothing else
    try:
        m["fusion_warnings"] = json.loads(log.meta.get("navtool.fuse", {}).get("warnings", "[]"))
    except ValueError:
        m["fusion_warnings"] = []
    if ref is None:
        m["note"] = "no reference (no ground truth, no GNSS): only sensor figures"
        return m
    att = log.reference_has_attitude
    if att is None:
        att = log.reference_name.startswith("/ground_truth") or "GNSS" not in log.reference_name
    here = _output_point(log)
    l_ant = None
    fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
    if reference_point is not None:
        rp = np.asarray(reference_point, float)
        l_ant = rp - here
        m["reference_point"] = {"point_m": rp.tolist(), "source": "--reference-point"}
        m["reference"] += f"; solutions moved to the reference point ({fmt(rp)}) m, vehicle frame"
    elif "GNSS fixes" in log.reference_name and (ant := _antenna_lever(log)) is not None:
        lever, sig, src = ant
        l_ant = lever - here  # from the point the solutions carry to the antenna
        m["reference_point"] = {
            "point_m": lever.tolist(),
            "sigma_m": None if sig is None else sig.tolist(),
            "source": f"GNSS antenna, {src}",
        }
        sig_txt = f" ± ({fmt(sig)})" if sig is not None else ""
        m["reference"] += (
            f"; solutions moved to the GNSS antenna at ({fmt(lever)}){sig_txt} m, vehicle "
            f"frame, {src} (give --reference-point to use a measured one; not the thesis "
            "method, which passes the GPS position through)"
        )
    elif _reference_at_imu(log) and (imu := _antenna_lever(log, "imu")) is not None:
        lever, sig, src = imu
        l_ant = lever - here
        m["reference_point"] = {
            "point_m": lever.tolist(),
            "sigma_m": None if sig is None else sig.tolist(),
            "source": f"the IMU (the reference's frame is the IMU's), {src}",
        }
        m["reference"] += (
            f"; solutions moved to the IMU at ({fmt(lever)}) m, vehicle frame, {src}: the "
            "reference is in the IMU's frame (give --reference-point to use another point)"
        )
    else:
        m["reference_point"] = {"point_m": here.tolist(), "source": "the solutions' own point"}
    cache: dict = {}
    for name, sol in log.solutions.items():
        if l_ant is not None and name != "thesis":
            sol = _at_antenna(sol, l_ant)
        key = (
            "smoothed"
            if name == "fused" and log.meta["navtool.fuse"].get("smoothed", "True") == "True"
            else name
        )
        r = solution_metrics(sol, ref, log.outages, log.t0_ns, att, alignment, cache)
        m["solutions"].append(name)
        m[name] = r
        if key != name:
            m[key] = r
    fm = log.meta["navtool.fuse"]
    import json

    m["counts"] = json.loads(fm.get("counts", "{}"))
    m["nis"] = {
        k: {kk: vv for kk, vv in v.items() if kk not in ("hist", "bins")}
        for k, v in json.loads(fm.get("nis", "{}")).items()
    }
    m["nis_consistency"] = json.loads(fm.get("consistency", "{}"))
    m["outages"] = log.outages
    return m


def sensor_health(rec) -> dict:
    """Per input stream: count, rate, gaps over 3 periods, clean-up counts (late, duplicate,
    invalid), saturated samples (runs at the stream's extreme value)."""
    from navtool.calib.static import ACCEL_MIN_RANGE_MPS2, GYRO_MIN_RANGE_RPS, saturated_mask

    out = {}
    clean = {c["topic"]: c for c in rec.provenance.get("cleanup", [])}
    for name, s in rec.streams().items():
        d = {"count": len(s), "rate_hz": s.rate_hz, "duration_s": s.duration_s}
        dt = np.diff(s.t_ns) * 1e-9
        if len(dt):
            per = float(np.median(dt))
            gaps = dt[dt > 3 * per]
            d["gaps"] = int(len(gaps))
            d["longest_gap_s"] = float(gaps.max()) if len(gaps) else 0.0
            d["dropout_fraction"] = float(max(0.0, 1 - len(s) / (s.duration_s / per + 1)))
        c = clean.get(s.topic, {})
        for k in ("out_of_order", "duplicates_exact", "duplicate_stamps", "dropped_invalid"):
            d[k] = int(c.get(k, 0))
        if name == "imu":
            a_sat = saturated_mask(np.array(s.accel_b_mps2), ACCEL_MIN_RANGE_MPS2)
            d["saturated_accel"] = int(a_sat.sum())
            g_sat = saturated_mask(np.array(s.gyro_b_rps), GYRO_MIN_RANGE_RPS)
            d["saturated_gyro"] = int(g_sat.sum())
        out[name] = d
    return out


def calibration_figures(meta: dict) -> dict:
    """Quality figures of the calibration the fused MCAP carries (``navtool.calibration``)."""
    import json

    raw = meta.get("navtool.calibration", {}).get("json")
    if not raw:
        return {}
    d = json.loads(raw)
    keys = {
        "accel": ("residual_rms_mps2", "poses"),
        "gyro": ("residual_rms_deg",),
        "mag": ("norm_spread_raw_pct", "norm_spread_after_pct", "outliers", "mode"),
        "odometer": ("scale", "sigma_scale", "steering_offset_rad"),
    }
    return {s: {k: d[s][k] for k in ks if k in d[s]} for s, ks in keys.items() if s in d}
