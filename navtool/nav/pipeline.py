"""The fusion pipeline: checks and screens of the log, initialization, the iterated
filter + smoother, adaptation of the noise model, and the solutions. ``fuse(rec, cfg)``.

Iterated smoothing (Bell, "The iterated Kalman smoother as a Gauss–Newton method", SIAM J.
Optim. 1994): an EKF linearizes about its own running estimate, so a bad start (a heading
90° off, a gyro bias of several °/s, roll/pitch from an accelerating first second) leaves
errors the RTS pass cannot undo. Each iteration restarts the filter from the smoothed
initial state — the whole log's estimate of where the run began — with the prior's
covariance, and smooths again, until the start no longer moves. Only the first pass may
re-open the state after refused fixes; the later ones use a Huber-weighted GNSS update
instead of refusals, so the final smoothed path has no steps. The noise model is adapted
(wheel speed and no-sideslip σ, an IMU worse than its profile) from the converged run's
innovations, not from the first pass.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navtool._memory import trim
from navtool.errors import DataError
from navtool.model import Origin, Recording, Trajectory, clock_rate_ns
from navtool.nav import kernels, packed
from navtool.nav.axes_check import (
    check_axes,
    check_gnss_velocity,
    check_gyro_scale,
    check_mag_sense,
    check_track,
    check_track_scale,
)
from navtool.nav.clockrate import clock_rate
from navtool.nav.config import FuseConfig, NoiseConfig
from navtool.nav.consistency import (
    consistency_warnings,
    lever_warnings,
    mounting_warnings,
    nis_consistency,
    odometer_warnings,
    outage_exit_warning,
    outage_exits,
    scale_warnings,
)
from navtool.nav.course import HEADING_SEARCH_SIGMA_DEG, searched_heading
from navtool.nav.ekf import BA, BG, GM, LA, LI, NX, SG, TAU, TH, Ekf, State, rts_smooth
from navtool.nav.gnss_error import (
    gm_keys,
    gnss_error_model,
    measured_unknown_sigma,
    unmodelled_gnss_error,
    with_slow_error,
)
from navtool.nav.init import initialize
from navtool.nav.inputs import gap_noise, prepare
from navtool.nav.kind import aircraft_levers, kind_from_log, vehicle_kind
from navtool.nav.logcheck import (
    check_clocks,
    check_units,
    clock_ppm,
    declination,
    frozen_fixes,
    gnss_clock,
    hide_masked,
    null_island_fixes,
    quantization,
    start_at_first_fix,
    thin_fast_fixes,
    wheel_clock,
)
from navtool.nav.noise_adapt import (
    BIAS_WANDER_T_S,
    bias_rw_step,
    gnss_nis_median,
    loosened,
    odometry_sigmas,
    odometry_warnings,
    vibration_noise,
    with_odometry_sigma,
)
from navtool.nav.preint import preintegrate
from navtool.nav.samplecheck import (
    bridge_imu_gaps,
    frozen_sensors,
    frozen_wheel,
    imu_spikes,
    wheel_dropouts,
    wheel_spikes,
)
from navtool.nav.screen import (
    check_wheel_speed_scale,
    heading_references,
    screen_magnetometer,
    screen_mounting,
    screen_orientation,
    screen_steering,
    screen_wheel_sign,
    screen_wheel_yaw_rate,
    sign_wheel_speed,
    vertical_rate,
)
from navtool.nav.selfcheck import check_all, evidence
from navtool.nav.solutions import (
    at_point,
    dead_reckoning,
    ins_only,
    outage_windows,
    output_point_m,
    to_ns,
    vehicle_trajectory,
    wheel_at_epochs,
)
from navtool.nav.standstill import (
    hold_still,
    measured_noise,
    static_intervals,
    still_log,
    without_false_wheels,
)

__all__ = ["FuseResult", "fuse"]

MAX_ITERATIONS = 8
# the start's attitude moved less than this between iterations: the linear regime, from
# which on the accelerometer bias and the gyro's vertical scale stay at their priors
SETTLED_RAD = np.radians(3.0)


@dataclass
class FuseResult:
    """Solutions keyed by name (``fused`` = smoothed unless ``--no-smooth``, ``filter``,
    ``dead_reckoning``, ``ins``, ``thesis``), estimated sensor states over time, GNSS outage
    windows (s from ``t0_ns``), measurement statistics and the initialization."""

    origin: Origin
    t0_ns: int
    method: str
    solutions: dict[str, Trajectory]
    states: dict[str, np.ndarray]
    outages: list[dict]
    counts: dict[str, dict[str, int]]
    nis: dict[str, np.ndarray]
    init: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    consistency: dict[str, dict] = field(default_factory=dict)  # NIS χ² band per measurement
    # per solution: {"verdict": pass|fail|n/a, "checks": [...]} (``navtool.nav.selfcheck``)
    checks: dict[str, dict] = field(default_factory=dict)
    # what ``write`` needs beyond the result (``navtool.api.fuse`` binds them)
    _bound: tuple | None = field(default=None, repr=False)

    def bind(self, rec: Recording, meta: dict, calib=None) -> FuseResult:
        """Attach the recording, the run's metadata and calibration ``write`` stores."""
        self._bound = (rec, meta, calib)
        return self

    def write(self, path, copy_inputs: bool = True):
        """The fused MCAP (as ``navtool fuse -o path``): the input's topics (unless
        ``copy_inputs`` is False), the solutions, states and metadata. Written atomically."""
        from navtool.errors import NavtoolError
        from navtool.io.writers.fused_out import write_fused

        if self._bound is None:
            raise NavtoolError("FuseResult.write: made by navtool.fuse(rec) to know its recording")
        rec, meta, cal = self._bound
        return write_fused(path, rec, self, meta, cal.to_json() if cal else None, copy_inputs)

    def frame(self, name: str = "fused"):
        """One solution as a pandas DataFrame (pandas needed): time, ENU position/velocity
        and roll/pitch/yaw, units in the column names."""
        import pandas as pd

        s = self.solutions[name]
        rpy = Rotation.from_quat(s.quat_nb_xyzw).as_euler("xyz", degrees=True)
        p, v = np.asarray(s.pos_n_m), np.asarray(s.vel_n_mps)
        return pd.DataFrame(
            {
                "t_s": (np.asarray(s.t_ns) - self.t0_ns) * 1e-9,
                "east_m": p[:, 0], "north_m": p[:, 1], "up_m": p[:, 2],
                "vel_east_mps": v[:, 0], "vel_north_mps": v[:, 1], "vel_up_mps": v[:, 2],
                "roll_deg": rpy[:, 0], "pitch_deg": rpy[:, 1], "yaw_deg": rpy[:, 2],
            }
        )  # fmt: skip


def fuse(
    rec: Recording,
    cfg: FuseConfig | None = None,
    calib=None,
    method: str = "ekf",
    smooth: bool = True,
) -> FuseResult:
    """Fuse one recording. ``calib`` is a ``navtool.calib.Calibration`` (or None).

    When the fixes disagree with the solution in height far more than horizontally (in units
    of their own σ: a receiver whose heights wander ±20 m), the refused fixes are the
    height's fault, not the IMU's: the log is fused again with the fixes' vertical σ raised
    to their measured vertical scatter, and that run is kept when it refuses fewer fixes
    (said in a warning, with the key that sets it)."""
    cfg = outages_on_imu_clock(rec, cfg or FuseConfig())
    res = _fuse(rec, cfg, calib, method, smooth)
    res = _gnss_covariance_unit(rec, cfg, calib, method, smooth, res)
    res = clock_rate(rec, cfg, res, lambda c: _fuse(rec, c, calib, method, smooth))
    if cfg.noise.gnss_vertical_sigma_m > 0 or rec.gnss is None:
        return res
    v = vertical_disagreement(res, rec.gnss)
    if v is None:
        return res
    sig_v, h_n, v_n = v
    cfg2 = replace(cfg, noise=replace(cfg.noise, gnss_vertical_sigma_m=sig_v))
    res2 = _fuse(rec, cfg2, calib, method, smooth)
    c1, c2 = res.counts["gnss"], res2.counts["gnss"]
    bad1 = c1["rejected"] + c1.get("downweighted", 0)
    bad2 = c2["rejected"] + c2.get("downweighted", 0)
    what = (
        f"{rec.gnss.topic or 'gnss'}: the fixes disagree with the solution in height "
        f"{v_n:.1f}× their vertical σ but horizontally {h_n:.1f}× theirs: the receiver's "
        f"heights are worse than it says (not the IMU)"
    )
    if bad2 < 0.8 * bad1:
        res2.warnings.insert(
            0,
            f"{what}; fused with their vertical σ raised to {sig_v:.1f} m ({bad1} → {bad2} "
            "fixes refused or down-weighted); set [noise] gnss_vertical_sigma_m (1000: leave "
            "GNSS heights out) to choose",
        )
        return res2
    res.warnings.append(
        f"{what}; raising their vertical σ to {sig_v:.1f} m did not help ({bad1} → {bad2} "
        "fixes refused or down-weighted): kept as reported"
    )
    return res


# the fixes' median NIS/3 below this: their σ is ≥ 20× what they scatter about the solution
# (χ²₃'s median 0.79 / 400), no receiver's pessimism — a unit mistake (cm² or mm² read as m²)
OVERSIZED_NIS = 0.79 / 400


# ... above this, with most fixes refused: their σ is ≥ 3× smaller than their error (σ 2.5 m
# said as 2.5 cm: 99 of 120 fixes refused, "the IMU is probably uncalibrated"); an IMU worse
# than its profile does not do it (its noise is measured from the innovations: a profile
# 30× optimistic kept the median at 0.94)
UNDERSIZED_NIS = 0.79 * 9


def _gnss_covariance_unit(rec, cfg, calib, method, smooth, res):
    """Fixes whose covariance is far from their scatter about the solution, either way: 20×
    or more above it (``OVERSIZED_NIS``: a unit mistake) or 3× or more below it with most
    fixes refused (``UNDERSIZED_NIS``): fused again with the covariance taken as unknown —
    measured from the fixes' scatter — and said (an undersized one only when that run
    refuses fewer than half as many fixes)."""
    n = res.nis.get("gnss")
    g = rec.gnss
    if n is None or len(n) < 20 or g is None or g.pos_cov_m2 is None:
        return res
    med = float(np.median(np.asarray(n)[:, 1]))
    c = res.counts["gnss"]
    refused = c["rejected"] > 0.5 * max(c["used"] + c["rejected"], 1)
    if med < OVERSIZED_NIS:
        return _oversized_gnss_covariance(rec, cfg, calib, method, smooth, med)
    if not (med > UNDERSIZED_NIS and refused):
        return res
    cov = np.asarray(g.pos_cov_m2)
    said = float(np.sqrt(np.nanmedian(cov[:, 0, 0])))
    rec2 = replace(rec, gnss=replace(g, pos_cov_m2=np.full_like(cov, np.nan)))
    res2 = _fuse(rec2, cfg, calib, method, smooth)
    if res2.counts["gnss"]["rejected"] >= 0.5 * c["rejected"]:
        return res
    res2.warnings.insert(
        0,
        f"{g.topic or 'gnss'}: the fixes' covariance says σ {said:.3g} m, "
        f"≳ {np.sqrt(med / 0.79):.0f}× less than they scatter about the solution "
        f"({c['rejected']} of {c['used'] + c['rejected']} fixes refused with it, "
        f"{res2.counts['gnss']['rejected']} without): an optimistic receiver or a unit "
        "mistake (m read as cm?): their σ measured from their scatter instead; fix the "
        "covariance, or set [noise] gnss_sigma_floor_m",
    )
    return res2


def _oversized_gnss_covariance(rec, cfg, calib, method, smooth, med):
    """Fixes whose covariance is 20× or more their scatter about the solution (σ 200 m said
    for 2 m fixes: 10.6 m RMS, 'the filter is pessimistic' the only word): fused again with
    their covariance taken as unknown — measured from their scatter — and said."""
    g = rec.gnss
    cov = np.asarray(g.pos_cov_m2)
    said = float(np.sqrt(np.nanmedian(cov[:, 0, 0])))
    rec2 = replace(rec, gnss=replace(g, pos_cov_m2=np.full_like(cov, np.nan)))
    res2 = _fuse(rec2, cfg, calib, method, smooth)
    res2.warnings.insert(
        0,
        f"{g.topic or 'gnss'}: the fixes' covariance says σ {said:.3g} m, "
        f"{np.sqrt(0.79 / med):.0f}× what they scatter about the solution (median NIS "
        f"{med:.2g} where χ² expects 0.79): a unit mistake (cm² or mm² read as m²?): their σ "
        "measured from their scatter instead; fix the covariance's unit",
    )
    return res2


ABSOLUTE_OUTAGE_S = 1e8  # a START beyond this (3 years) is a stamp, not seconds into the log


def outages_on_imu_clock(rec: Recording, cfg: FuseConfig) -> FuseConfig:
    """``cfg`` with its GNSS outage windows in s from the first IMU sample (the solutions'
    t = 0, the report's time axis). A window may be given as the log's own stamps (UNIX or
    GPS seconds, as an RTK reference's epochs are): START > 1e8 s is taken as one."""
    if rec.imu is None or not any(a > ABSOLUTE_OUTAGE_S for a, _ in cfg.outages_s):
        return cfg
    t0 = int(rec.imu.t_ns[0]) * 1e-9
    wins = tuple((a - t0 if a > ABSOLUTE_OUTAGE_S else a, d) for a, d in cfg.outages_s)
    return replace(cfg, outages_s=wins)


def _clock_shift(t_state_ns, tau_s: np.ndarray, off_ns: int, smooth: bool, rate=(0.0, 0)):
    """IMU stamps → the receiver's clock. Smoothed: by the one offset every epoch has. A causal
    filter: each epoch by its own estimate at that time (what a real-time filter would stamp;
    by its last one the RTK car's path cut to a moving start sat 0.7 m from its fixes, the
    clock still converging: 0 → 0.10 s), kept increasing. ``rate``: (ppm, t0 ns) of a GNSS
    clock re-stamped for its rate (``logcheck.gnss_rate``), in ``tau_s`` already."""
    ppm, t0 = rate

    def constant(t):  # the one offset (and the clock's rate, re-stamped for)
        t = np.asarray(t)
        return t - off_ns - clock_rate_ns(t, ppm, t0)

    if smooth:
        return constant
    ts = np.asarray(t_state_ns).astype(float)
    tau = np.asarray(tau_s, float)

    def shift(t):
        t = np.asarray(t)
        d = np.round(np.interp(t.astype(float), ts, tau) * 1e9).astype(np.int64)
        out = t - d
        if len(out) > 1 and np.any(np.diff(out) <= 0):  # the estimate ran faster than time
            return constant(t)
        return out

    return shift


def vertical_disagreement(res: FuseResult, gnss) -> tuple[float, float, float] | None:
    """(vertical σ the fixes need, m; horizontal and vertical residual RMS in units of the
    fixes' own σ) when the fused solution's antenna track leaves the fixes in height far
    more than horizontally (vertical > 3 σ and > 2× the horizontal, > 1 m), else None.
    Constant offsets (a lever arm, the geoid) are removed first."""
    from navtool.geodesy import geodetic_to_enu

    sol = res.solutions.get("fused")
    ok = np.asarray(gnss.has_fix)
    if sol is None or ok.sum() < 20:
        return None
    t = np.asarray(gnss.t_ns)[ok]
    inside = (t >= sol.t_ns[0]) & (t <= sol.t_ns[-1])
    if inside.sum() < 20:
        return None
    idx = np.nonzero(ok)[0][inside]
    z = geodetic_to_enu(gnss.lat_deg[idx], gnss.lon_deg[idx], gnss.alt_m[idx], res.origin)
    lever = res.states.get("gnss_lever_m")
    lever = np.zeros(3) if lever is None else np.asarray(lever)[-1]
    p = np.c_[[np.interp(t[inside], sol.t_ns, np.asarray(sol.pos_n_m)[:, i]) for i in range(3)]].T
    k = np.clip(np.searchsorted(sol.t_ns, t[inside]), 0, len(sol.t_ns) - 1)
    p = p + Rotation.from_quat(np.asarray(sol.quat_nb_xyzw)[k]).apply(lever)
    d = z - p
    d -= np.median(d, axis=0)
    cov = np.asarray(gnss.pos_cov_m2)[idx]
    sh = np.sqrt(np.median(0.5 * (cov[:, 0, 0] + cov[:, 1, 1])))
    sv = np.sqrt(np.median(cov[:, 2, 2]))
    rh = float(np.sqrt(np.mean(np.sum(d[:, :2] ** 2, axis=1)) / 2))
    rv = float(1.4826 * np.median(np.abs(d[:, 2])))
    h_n, v_n = rh / max(sh, 1e-3), rv / max(sv, 1e-3)
    if v_n > 3.0 and v_n > 2.0 * h_n and rv > 1.0:
        return rv, h_n, v_n
    return None


def _no_usable_fix(g) -> str:
    """Why no fix is usable, and when every one says "no fix" while its positions travel (a
    driver that never sets NavSatStatus: a car's 120 s drive read as dead reckoning only)
    how to take them anyway."""
    what = f"{g.topic or 'gnss'}: GNSS never has a usable fix (no fix, or < 4 satellites): "
    what += "dead-reckoning only; position is relative to the start"
    ok = np.isfinite(g.lat_deg) & np.isfinite(g.lon_deg)
    if ok.sum() < 10 or not np.all(np.asarray(g.status)[ok] < 0):
        return what
    from navtool.geodesy import geodetic_to_enu
    from navtool.model import Origin

    i = int(np.nonzero(ok)[0][0])
    o = Origin(float(g.lat_deg[i]), float(g.lon_deg[i]), 0.0)
    enu = geodetic_to_enu(g.lat_deg[ok], g.lon_deg[ok], np.zeros(int(ok.sum())), o)
    extent = float(np.ptp(enu[:, 0]) + np.ptp(enu[:, 1]))
    if extent < 20.0:
        return what
    return (
        f"{what}. Yet all {int(ok.sum())} fixes say status NO_FIX while their positions "
        f"travel {extent:.0f} m: a driver that never sets the status? To use them: "
        '[fields.gnss] lat = "latitude", lon = "longitude", alt = "altitude", cov = '
        '"position_covariance", status = 0 in a mapping file'
    )


def _fuse(
    rec: Recording,
    cfg: FuseConfig,
    calib=None,
    method: str = "ekf",
    smooth: bool = True,
) -> FuseResult:
    """One fusion with ``cfg`` as it is (``fuse`` may run it twice)."""
    warnings: list[str] = []
    check_clocks(rec)  # (a wrong time unit or clock first: every later step depends on it)
    rec = null_island_fixes(rec, warnings)
    rec = imu_spikes(rec, warnings)
    rec = frozen_sensors(rec, warnings)
    rec, imu_gaps = bridge_imu_gaps(rec, warnings)
    check_units(rec, cfg, calib, warnings)
    rec, n_masked = hide_masked(rec, cfg)
    rec = wheel_spikes(rec, warnings)
    rec = wheel_dropouts(rec, warnings)
    rec = frozen_wheel(rec, warnings)
    t_rate0 = int(rec.imu.t_ns[0]) if rec.imu is not None else 0  # (``gnss_rate``'s t0)
    rec, offset, clock_fine = gnss_clock(rec, cfg, warnings)
    auto_kind = cfg.vehicle.kind == "auto"
    cfg = aircraft_levers(kind_from_log(rec, cfg, warnings), warnings)
    rec, wheel_offset = wheel_clock(rec, cfg, warnings)
    rec = frozen_fixes(rec, warnings)
    rec = thin_fast_fixes(rec, cfg, warnings)
    rec, cfg = start_at_first_fix(rec, cfg, warnings)
    # an autopilot's IMU stream is in its airframe's body axes (PX4 and ArduPilot rotate the
    # board into them), as an aircraft's driver's (said by kind_from_log): nothing to screen
    # (the screen's forward axis is a ground vehicle's acceleration)
    autopilot = "navtool.vehicle" in (rec.metadata or {}) or (
        auto_kind and cfg.vehicle.kind == "drone"
    )
    forward_known = True  # the mounting's forward axis measured or given, not assumed
    configured_mount = cfg.vehicle.imu_mounting_rpy_deg
    n_warn = len(warnings)
    if rec.imu is not None and len(rec.imu) >= 100 and not autopilot:
        cfg, forward_known = screen_mounting(rec, cfg, calib, warnings)
    screen_said = warnings[n_warn:]
    rec = without_false_wheels(rec, warnings)
    rec = sign_wheel_speed(rec, cfg, warnings)
    inp = prepare(rec, cfg, calib)
    inp.q_gap = gap_noise(inp.t_ep, imu_gaps)
    inp.gnss_masked, inp.gnss_nofix = n_masked, inp.gnss_nofix - n_masked
    cfg = vehicle_kind(inp, cfg, warnings)
    screen_magnetometer(inp, calib, warnings)
    if not (calib is not None and "odometer" in calib.sections):
        check_wheel_speed_scale(inp, (rec.wheel.topic if rec.wheel is not None else "") or "wheel")
    cfg = declination(cfg, inp, warnings)
    if rec.gnss is not None and not inp.has_gnss:
        warnings.append(_no_usable_fix(rec.gnss))
    aids = " and the magnetometer" if inp.has_mag else ""
    if not inp.has_wheel and cfg.vehicle.ground:
        warnings.append(
            "no wheel odometry: "
            + ("between fixes " if inp.has_gnss else "")
            + "the INS is held by the no-sideslip constraint of a ground vehicle ([vehicle] "
            f"kind = {cfg.vehicle.kind}){aids}; the speed along track drifts"
        )
    elif not inp.has_wheel and inp.has_gnss:
        warnings.append(
            f"no wheel odometry: the INS is aided by GNSS{aids} only, so GNSS outages are "
            "bridged by the IMU alone (drift grows fast)"
        )
    if (
        not cfg.vehicle.ground
        and inp.has_wheel
        and not inp.has_gnss
        and (inp.body_v is None or not np.isfinite(inp.body_v[:, 1]).any())
        and inp.alt_h is None
    ):
        # an aircraft's odometry without a vertical velocity and no fixes: nothing holds
        # the height (a simulated flight's landing 4.2 m below its take-off after 100 s)
        warnings.append(
            f"{rec.wheel.topic or 'the odometry'}: no vertical velocity and no GNSS: the "
            f"height of the {cfg.vehicle.kind} is the IMU's alone and drifts (metres within "
            "a minute); its horizontal path is the odometry's — give the odometry's vertical "
            "velocity (its twist's z), its pose's height (an altimeter's) or fixes"
        )
    if not inp.has_gnss and not inp.has_wheel:
        warnings.append(
            "neither GNSS nor wheel speed: an IMU-only solution"
            + (" (the magnetometer holds its heading)" if inp.has_mag else "")
            + " drifts within seconds; the result is for inspection only"
        )
    zero = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, zero, zero)
    static = static_intervals(inp, pre, cfg)
    for a, b in imu_gaps:  # interpolated samples are smooth: no evidence of rest
        static[(inp.t_ep[1:] > a) & (inp.t_ep[:-1] < b)] = False
    still = still_log(inp, pre, cfg)
    if still is not None:
        if cfg.vehicle.imu_mounting_rpy_deg != configured_mount:
            # at rest throughout there is no vehicle to level: its tilt against the IMU's is
            # unobservable (the mounting screen took a tilted sensor's own 30° for a mounting
            # beyond 30° and kept it as the attitude below): the attitude is the IMU's own
            cfg = cfg.with_vehicle(imu_mounting_rpy_deg=configured_mount)
            for w in screen_said:
                if w in warnings:
                    warnings.remove(w)
        still += (
            "; the attitude is the IMU's own through the configured mounting (at rest a "
            "vehicle's level is not observable: set [vehicle] imu_mounting_rpy_deg for it)"
        )
        warnings.append(still)
        static = np.ones_like(static)
        inp, cfg = hold_still(inp, cfg)
    w_vert = vertical_rate(inp, pre, static)
    from_imu = auto_kind and "navtool.vehicle" not in (rec.metadata or {})
    if still is None and (cfg.vehicle.ground or from_imu):
        # (before the kind is trusted: a gyro in deg/s spins the attitude, and the kind
        # detector took its "turning specific force" for a drone's thrust)
        check_gyro_scale(inp, w_vert, rec.imu.topic or "imu")
    g_topic = (rec.gnss.topic if rec.gnss is not None else "") or "gnss"
    if still is None and not cfg.vehicle.ground:
        check_gnss_velocity(inp, g_topic)
    if cfg.vehicle.ground and still is None:
        r_vb = Rotation.from_euler("xyz", cfg.vehicle.imu_mounting_rpy_deg, degrees=True)
        topic = rec.imu.topic or "imu"
        accel_v = r_vb.apply(pre.accel_mean)
        check_track(inp, g_topic)
        check_gnss_velocity(inp, g_topic)  # (after the mirror: a mirrored track is no scale)
        check_track_scale(inp, w_vert, accel_v, g_topic)
        yaw = check_axes(inp, w_vert, accel_v, topic, forward_known)
        if yaw is not None:
            rpy = (Rotation.from_euler("z", -yaw) * r_vb).as_euler("xyz", True)
            warnings.append(
                f"{topic}: the IMU's forward axis is {abs(np.degrees(yaw)):.0f}° from the one "
                "assumed (the turns' centripetal acceleration, with nothing else in the log "
                "to say which way is forward): using roll/pitch/yaw "
                f"({rpy[0]:.1f}, {rpy[1]:.1f}, {rpy[2]:.1f})°; set [vehicle] "
                "imu_mounting_rpy_deg (if the IMU does face forward, an axis is mirrored: "
                "check the mapping)"
            )
            cfg = cfg.with_vehicle(imu_mounting_rpy_deg=tuple(float(x) for x in rpy))
    wheel_topic = (rec.wheel.topic if rec.wheel is not None else "") or "wheel"
    screen_wheel_sign(inp, cfg, warnings, wheel_topic)
    accel_left = None
    if cfg.vehicle.ground and still is None:
        r_vb = Rotation.from_euler("xyz", cfg.vehicle.imu_mounting_rpy_deg, degrees=True)
        accel_left = r_vb.apply(pre.accel_mean)[:, 1]
    screen_steering(
        inp, cfg, w_vert, warnings, wheel_topic, bias_removed=bool(static.any()),
        accel_left=accel_left, imu_topic=rec.imu.topic or "imu",
    )  # fmt: skip
    screen_wheel_yaw_rate(inp, cfg, w_vert, warnings, wheel_topic)
    if still is None and cfg.vehicle.ground and rec.mag is not None:
        # (after the gyro's own checks against the GNSS course and the steering: a mirrored
        # gyro they can tell is named as such)
        check_mag_sense(inp, w_vert, rec.mag.topic or "mag")
    quat = rec.imu.quat_nb_xyzw
    cfg = screen_orientation(
        inp,
        cfg,
        static,
        None if quat is None else np.asarray(quat),
        warnings,
        rec.imu.topic or "imu",
        still=still is not None,
    )
    meas = measured_noise(inp, static)
    has_noise_cal = calib is not None and "noise" in calib.sections
    if meas is not None and not has_noise_cal:
        na, ng = meas
        n0 = cfg.noise
        if na > 2 * n0.accel_nd_mps2_rthz or ng > 2 * n0.gyro_nd_rps_rthz:
            warnings.append(
                f"the IMU is noisier at standstill than the noise profile (accel {na:.2e} "
                f"m/s²/√Hz, gyro {ng:.2e} rad/s/√Hz measured): using the measured densities; "
                "run 'navtool calibrate noise' for a full model"
            )
            cfg = replace(
                cfg,
                noise=replace(
                    n0,
                    accel_nd_mps2_rthz=max(na, n0.accel_nd_mps2_rthz),
                    gyro_nd_rps_rthz=max(ng, n0.gyro_nd_rps_rthz),
                ),
            )
    if cfg.vehicle.kind == "drone" and not has_noise_cal:
        vib = vibration_noise(inp, static)
        n0 = cfg.noise
        if vib is not None and (
            vib[0] > 2 * n0.accel_nd_mps2_rthz or vib[1] > 2 * n0.gyro_nd_rps_rthz
        ):
            rate = 1.0 / max(float(np.median(np.diff(inp.t_imu))), 1e-4)
            warnings.append(
                f"the IMU shakes in flight (rotor vibration: accel {vib[0] * np.sqrt(rate):.2f} "
                f"m/s², gyro {vib[1] * np.sqrt(rate):.3f} rad/s RMS per sample beyond the "
                "motion): the noise model raised to it; damp the IMU's mount, or set [noise] "
                "accel_nd_mps2_rthz / gyro_nd_rps_rthz"
            )
            cfg = replace(
                cfg,
                noise=replace(
                    n0,
                    accel_nd_mps2_rthz=max(vib[0], n0.accel_nd_mps2_rthz),
                    gyro_nd_rps_rthz=max(vib[1], n0.gyro_nd_rps_rthz),
                ),
            )
    cfg = quantization(rec, cfg, warnings)
    cstate = calib.filter_prior() if calib is not None else None
    x0, P0, info = initialize(inp, pre, static, cfg, cstate)
    heading_references(info, rec.imu.topic or "imu", warnings)
    if not cfg.vehicle.ground and inp.has_gnss and info.heading_source.startswith("none"):
        # (a ground vehicle's heading is its track's; an aircraft's is not, and nothing
        # else in the log says it: the start's yaw is a guess the fixes correct only as the
        # vehicle accelerates)
        warnings.append(
            f"the {cfg.vehicle.kind}'s heading at the start is unknown (no magnetometer or "
            "device orientation, and an aircraft's or a hand's track is not its heading): "
            "taken as 0 (east) until its accelerations against the fixes correct it — check "
            "the heading, or give a magnetometer or [filter] initial_heading_deg"
        )
    search_heading = (
        cfg.vehicle.ground
        and inp.has_gnss
        and info.heading_source.startswith("none")
        and not static.all()
        and still is None
    )
    if search_heading:
        # a ground vehicle whose track gave no course (its chords scatter beyond 10°: fixes
        # too noisy for its speed, a robot turning on the spot between short legs) started
        # facing east, sure of it (an omni base 166° off, 44 m RMS): the heading is searched
        # below, from eight starts, and left open (σ 30°) for the fixes to refine
        P0[TH.stop - 1, :] = P0[:, TH.stop - 1] = 0.0
        P0[TH.stop - 1, TH.stop - 1] = np.radians(HEADING_SEARCH_SIGMA_DEG) ** 2
    if (
        still is not None
        and cfg.filter.imu_orientation == "off"
        and not (inp.has_mag and not inp.has_gnss)
    ):
        # nothing at rest observes the heading: held where it starts (a σ of 30° from the
        # device's yaw walked 11° in 18 s on the static Xsens bag, an EKF's spurious
        # information along the tilt/accelerometer-bias direction it cannot separate)
        P0[TH.stop - 1, :] = P0[:, TH.stop - 1] = 0.0
        P0[TH.stop - 1, TH.stop - 1] = np.radians(0.01) ** 2
    # relinearize only for large biases: the first-order bias correction is exact to ~1e-6
    if np.linalg.norm(x0.bg) > 0.05 or np.linalg.norm(x0.ba) > 0.5:
        pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, x0.ba, x0.bg)
        lin_a, lin_g = (
            np.broadcast_to(x0.ba, (len(pre.T), 3)),
            np.broadcast_to(x0.bg, (len(pre.T), 3)),
        )
    else:
        lin_a = lin_g = np.zeros((len(pre.T), 3))
    if info.moving_start:
        warnings.append(
            "the log starts moving: roll/pitch from the first second of "
            "accelerometer data"
            + (
                " (less the vehicle's own acceleration: the speed's change and the turn's "
                "centripetal part)"
                if inp.has_wheel or inp.has_gnss
                else ""
            )
            + " and gyro bias unknown at first (converges later)"
        )

    # the causal filter's start: what a real-time filter could know. After a moving start
    # the gyro bias is unknown beyond a consumer part's few °/s (its datasheet's range; the
    # smoother's 1°/s prior is re-centred by its iterations, the causal filter has none):
    # a 4 °/s bias on a 60 s consumer minute took 14 % drift at 1°/s, 5-7 % at 4°/s
    P0c = P0.copy()
    if info.moving_start and not (cstate and cstate.get("gyro_bias") is not None):
        i = np.arange(BG.start, BG.stop)
        P0c[i, i] = np.maximum(P0c[i, i], CAUSAL_GYRO_BIAS_SIGMA_RPS**2)

    def make(c: FuseConfig) -> Ekf:
        return Ekf(c, inp, pre, lin_a, lin_g)  # the current ``inp`` (its GNSS σ may change)

    # pass 1, causal: from the initial state, re-opening after refused fixes if it must, with
    # a cold-start odometry model (wheel speed and no-sideslip σ ≥ 0.5 m/s: a filter still
    # finding its heading and gyro bias sees metres per second of odometry "error", and a
    # tight σ would refuse the wheels exactly when they are needed). The GNSS time offset is
    # held: its measurement column is the velocity, where such a filter's errors would go.
    base = cfg
    trim()  # before the passes allocate their arrays (navtool._memory)
    P0_held = P0.copy()
    P0_held[TAU, :] = P0_held[:, TAU] = 0.0
    P0_held[TAU, TAU] = 1e-12
    cfg = with_odometry_sigma(
        base,
        max(base.noise.wheel_speed_sigma_mps, COLD_ODO_SIGMA),
        max(base.noise.nhc_sigma_mps, COLD_ODO_SIGMA),
    )
    ekf = make(cfg)
    if search_heading:
        x0, info = searched_heading(ekf, x0, P0_held, static, info, warnings)
    # the causal filter's GNSS latency: the correlation's where it is good to hundredths (the
    # wheel speed or an RTK track's speed change against the accelerometer: ``gnss_clock``),
    # held. Its own time-offset state, free from a moving start, locked
    # at 0.07–0.09 s (σ 3 ms) where the RTK car's whole log says 0.144 s (the correlation on
    # those cuts: 0.13–0.18 s): moving-start cuts' mean drift 3.1 → 2.4 %, max 10 → 6.4 %
    x0c = x0
    if clock_fine is not None and inp.has_gnss:
        x0c = x0.copy()
        x0c.tau = float(clock_fine)
        P0c[TAU, :] = P0c[:, TAU] = 0.0
        P0c[TAU, TAU] = CAUSAL_CLOCK_HELD_S**2
    # (when smoothing this pass is never the last: its smoothed covariance is not needed)
    run, filt, xs, Ps = _pass(ekf, x0, P0_held, static, True, True, smooth, with_cov=False)
    unk = measured_unknown_sigma(
        inp, xs, run.omega_b, base.noise.gnss_sigma_floor_m, base.noise.gnss_vertical_sigma_m
    )
    if unk is not None:  # fixes without a covariance: their σ measured, pass 1 again with it
        inp, sh, sv, stand_in = unk
        warnings.append(
            f"{rec.gnss.topic or 'gnss'}: the fixes carry no covariance: σ {sh:.2f} m "
            f"horizontal, {sv:.2f} m vertical measured from their scatter about a first pass "
            f"(not the {stand_in:g} m assumed until then); a log with the receiver's "
            "covariance (NavSatFix position_covariance, NMEA GST) needs no such guess"
        )
        ekf = make(cfg)
        run, filt, xs, Ps = _pass(ekf, x0, P0_held, static, True, True, smooth, with_cov=False)
    if (
        smooth
        and inp.has_gnss
        and "auto"
        in (
            base.noise.gnss_error_sigma_h_m,
            base.noise.gnss_error_sigma_v_m,
        )
    ):
        inp, base, P0, P0_held = gnss_error_model(inp, base, xs, run, P0, P0_held, warnings)
        cfg = replace(cfg, noise=replace(cfg.noise, **gm_keys(base)))
        ekf = make(cfg)
    start, iterations = x0, 0
    # the causal filter of the final model runs beside the smoother's passes (a second core;
    # the kernels release the GIL): started with each pass's model, kept if that model is
    # the final one
    pool = ThreadPoolExecutor(max_workers=1) if smooth else None
    # the self-checks' evidence needs the inputs alone (final from here on): beside the passes
    ev_job = (
        pool.submit(evidence, inp, static, rec.wheel, cfg.vehicle.ground)
        if pool is not None
        else None
    )
    causal: tuple | None = None
    ins_job: tuple | None = None  # the INS-only solution from a pass's start, alike
    # the gyro bias may wander beyond its random walk (a consumer gyro warming up): raised
    # from the estimated bias itself (``noise_adapt.bias_wander``), unless the user or a
    # calibration set it
    adapt_q = (
        not has_noise_cal and base.noise.gyro_bias_rw_rps_rts == NoiseConfig.gyro_bias_rw_rps_rts
    )
    q_steps: list[tuple[float, float]] = []  # (ratio seen, q used after it)
    settled = False
    while iterations < (MAX_ITERATIONS if smooth else 1 + len(q_steps)):
        nxt = _recentered(x0, xs[0], settled) if smooth else x0
        if smooth and not settled and _turned(start, nxt) < SETTLED_RAD:
            settled = True
            nxt = _recentered(x0, xs[0], settled)
        sig = odometry_sigmas(base, cfg, run)
        # (measured once the iterations have converged, not before: a filter still finding
        # a heading 180° off moves its bias by 60× the model's σ)
        conv = bool(iterations) and _converged(start, nxt, P0) and sig is None
        q_new = (
            bias_rw_step(cfg, inp, xs, q_steps, smooth)
            if adapt_q and (conv or not smooth)
            else None
        )
        if conv and q_new is None:
            break
        if sig is not None or q_new is not None:
            q = cfg.noise.gyro_bias_rw_rps_rts if q_new is None else q_new
            cfg = with_odometry_sigma(base, *(sig or (cfg.noise.wheel_speed_sigma_mps,
                                                      cfg.noise.nhc_sigma_mps)))  # fmt: skip
            cfg = replace(cfg, noise=replace(cfg.noise, gyro_bias_rw_rps_rts=q))
            ekf = make(cfg)
        start = nxt
        if smooth:
            if causal is None or causal[0] is not ekf:
                causal = (ekf, pool.submit(_causal, ekf, x0c, P0c, static))
            ins_job = (ekf, start, pool.submit(ins_only, ekf, start))
            # the last pass's covariances are not needed any more: freed before the next
            # pass allocates its own (peak memory: one set, ~150 MB per hour of log)
            run = xs = Ps = None
            run, _, xs, Ps = _pass(ekf, start, P0, static, False, True, True)
        else:
            run, filt, xs, Ps = _pass(ekf, x0c, P0c, static, True, True, False)
        iterations += 1
    if not smooth and adapt_q:  # the last causal pass's own wander: one more if it asks
        q_new = bias_rw_step(cfg, inp, xs, q_steps, False)
        if q_new is not None:
            cfg = replace(cfg, noise=replace(cfg.noise, gyro_bias_rw_rps_rts=q_new))
            ekf = make(cfg)
            run, filt, xs, Ps = _pass(ekf, x0c, P0c, static, True, True, False)
    if q_steps:
        seen = ", ".join(f"{r:.1f}" for r, _ in q_steps)
        warnings.append(
            f"the gyro bias wanders more than the noise model's random walk "
            f"{base.noise.gyro_bias_rw_rps_rts:.1e} rad/s/√s allows (its estimate moved "
            f"{seen}× the model's σ over {BIAS_WANDER_T_S:.0f} s about the vehicle's "
            f"roll/pitch axes: a consumer MEMS gyro warming up?): fused with "
            f"{cfg.noise.gyro_bias_rw_rps_rts:.1e}; set [noise] gyro_bias_rw_rps_rts (or run "
            "'navtool calibrate noise' on a long rest) to fix it"
        )
    odometry_warnings(base, cfg, run, warnings)
    g_used, g_rej = run.counts["gnss"]["used"], run.counts["gnss"]["rejected"]
    g_dw = run.counts["gnss"].get("downweighted", 0)
    med = gnss_nis_median(run)
    n_g = max(g_used + g_rej, 1)
    if (g_rej > 0.2 * n_g and g_rej > 10) or (g_dw > 0.2 * n_g and g_dw > 10) or med > 1.6:
        # the fixes disagree with the filter far beyond their covariance (median NIS/3 over
        # twice χ²₃'s 0.79), or the gate refuses them: the IMU is worse than its noise model
        # says (typically an uncalibrated device: scale and cross-axis errors the states do
        # not model). Rerun with a loose model and keep it if the fixes are then consistent.
        loose = replace(cfg, noise=loosened(cfg.noise))
        ekf2 = make(loose)
        out2 = _pass(
            ekf2, start if smooth else x0c, P0 if smooth else P0c, static, not smooth, True, smooth
        )
        run2 = out2[0]
        c2 = run2.counts["gnss"]
        r2, dw2, med2 = c2["rejected"], c2.get("downweighted", 0), gnss_nis_median(run2)
        if r2 + dw2 < 0.5 * (g_rej + g_dw) or (med2 < 0.7 * med and r2 <= g_rej):
            warnings.append(
                f"{g_rej + g_dw} of {n_g} GNSS fixes were refused or down-weighted and their "
                f"median normalized innovation was {med:.1f} (χ² expects 0.8) with the "
                f"{'calibration' if has_noise_cal else 'default'} noise model: the IMU is "
                f"worse than it says (uncalibrated?); fused with a 5–20× looser model "
                f"({r2 + dw2} refused or down-weighted, {med2:.1f})"
            )
            cfg, ekf = loose, ekf2
            run, f2, xs, Ps = out2
            filt = f2 if not smooth else filt
    if smooth:
        # the causal filter of the final model, from the causal initial state
        if causal is not None and causal[0] is ekf:
            filt, filt_mount, cc = causal[1].result()
        else:
            filt, filt_mount, cc = _causal(ekf, x0c, P0c, static)
        pool.shutdown(wait=True)
        bad, n_c = cc["rejected"] + cc.get("downweighted", 0), cc["used"] + cc["rejected"]
        if bad > 0.2 * n_c and bad > 10:
            # the causal filter, from its wide start, refuses the fixes the smoother took
            # (an uncalibrated gyro's bias it has not found yet: a consumer drive's causal
            # path 730 m RMS, half its fixes refused): the looser model its own no-smooth
            # run would fall back to
            loose_c = make(replace(cfg, noise=loosened(cfg.noise)))
            f2, m2, c2 = _causal(loose_c, x0c, P0c, static)
            bad2 = c2["rejected"] + c2.get("downweighted", 0)
            if bad2 < 0.5 * bad:
                warnings.append(
                    f"the causal filter refused or down-weighted {bad} of {n_c} GNSS fixes "
                    "with the smoother's noise model (from its uncertain start): its "
                    f"solution is from a 5–20× looser IMU model ({bad2})"
                )
                filt, filt_mount = f2, m2
    l_imu = ekf.l_imu
    sols: dict[str, Trajectory] = {"filter": filt}
    if smooth:
        sols["smoothed"] = vehicle_trajectory(inp, xs, Ps, run.omega_b, l_imu, "smoothed")
    # what the results need of the covariances: σ of every state, the last matrix; the packed
    # matrices themselves (an 8 h log: 1.1 GB) go before the remaining work
    sd = np.sqrt(packed.diag(Ps, slice(None)))
    P_end = packed.full(Ps[-1])
    Ps = None
    trim()
    final = sols["smoothed"] if smooth else filt
    sols["fused"] = replace(final, name="fused")
    # dead reckoning with the odometer scale and steering offset this drive calibrated
    # (from the smoothed start: the heading the whole log supports)
    x_dr = start.copy()
    x_dr.k, x_dr.s = float(xs[-1, 21]), float(xs[-1, 22])
    R_s = xs[:, 6:15].reshape(-1, 3, 3)
    # (R ω)_z, the yaw rate about the ENU vertical, with the smoothed gyro bias: the forward
    # run's ``omega_b`` carries its own bias estimate at the time, unconverged after a moving
    # start (the Husky's dead reckoning turned 30° off its gyro in the first minute)
    w_b = np.r_[pre.gyro_mean, pre.gyro_mean[-1:]] - xs[:, 18:21]
    gyro_up = np.einsum("nj,nj->n", R_s[:, 2, :], w_b)
    sp_ep, st_ep = wheel_at_epochs(inp, rec.wheel, cfg.vehicle.steering_ratio)
    dr = dead_reckoning(inp, x_dr, l_imu, cfg.vehicle.wheelbase_m, gyro_up, sp_ep, st_ep)
    if dr is not None:
        sols["dead_reckoning"] = dr
    else:
        warnings.append(
            "no dead-reckoning solution (/navtool/dead_reckoning/odom): the log has no wheel "
            "speed; map one with --topic wheel=TOPIC"
        )
    if ins_job is not None and ins_job[0] is ekf and ins_job[1] is start:
        idx, xi = ins_job[2].result()
    else:
        idx, xi = ins_only(ekf, start)
    sols["ins"] = vehicle_trajectory(inp, xi, None, run.omega_b[idx], l_imu, "ins", idx)
    if method == "thesis":
        from navtool.nav.thesis import thesis_solution

        sols["thesis"] = thesis_solution(rec, inp, x0, cfg)
    elif method != "ekf":
        raise DataError(f"unknown method '{method}': use ekf or thesis")

    if still is None:  # a standstill held them at their priors: nothing to say
        lever_warnings(cfg, xs[-1], P_end, inp.has_gnss, warnings)
        mounting_warnings(x0.Rvb, xs[-1], cfg.noise.mounting_sigma_rad, warnings)
    scale_warnings(cfg, xs[-1], warnings, bool(cstate and cstate.get("gyro_scaled")))
    if inp.has_wheel and not (calib is not None and "odometer" in calib.sections):
        odometer_warnings(cfg, xs[-1], inp.has_gnss, warnings)
    slow = unmodelled_gnss_error(inp, cfg, xs, run)
    if slow is not None:
        sols = {k: with_slow_error(v, slow) for k, v in sols.items()}
    point = output_point_m(cfg.vehicle.output_point_m, xs[-1])
    sols = {k: at_point(v, point) for k, v in sols.items()}
    g = rec.gnss
    outages = []
    if g is not None and len(g):
        outages = outage_windows(
            inp, np.asarray(g.t_ns), g.has_fix, run.rejected_gnss_t, cfg.outages_s
        )
    mount = _mounting_rpy(xs)
    levers = {"imu_lever_m": xs[:, 32:35], "gnss_lever_m": xs[:, 35:38]}
    states = {
        "t_ns": to_ns(inp, inp.t_ep),
        "accel_bias_mps2": xs[:, 15:18],
        "gyro_bias_rps": xs[:, 18:21],
        "odo_scale": xs[:, 21],
        "steering_offset_rad": xs[:, 22],
        "mounting_rpy_rad": mount,
        "sigma_accel_bias_mps2": sd[:, 9:12],
        "sigma_gyro_bias_rps": sd[:, 12:15],
        "sigma_odo_scale": sd[:, 15],
        "sigma_steering_offset_rad": sd[:, 16],
        "sigma_mounting_rad": sd[:, 17:20],
        "sigma_imu_lever_m": sd[:, LI],
        "sigma_gnss_lever_m": sd[:, LA],
        "gnss_time_offset_s": offset + xs[:, 38],
        "sigma_gnss_time_offset_s": sd[:, TAU],
        "gyro_scale_error": xs[:, 39],
        "sigma_gyro_scale_error": sd[:, SG],
        **levers,
    }
    if xs.shape[1] > kernels.NS0:  # the GNSS error states were modelled
        states["gnss_error_m"] = xs[:, 40:43]
        states["sigma_gnss_error_m"] = sd[:, GM]
    bad = outage_exits(sols["filter"], outages, inp.t0_ns)
    if bad:
        warnings.append(outage_exit_warning(bad, len(outages)))
    ev = (
        ev_job.result()
        if ev_job is not None
        else evidence(inp, static, rec.wheel, cfg.vehicle.ground)
    )
    if still is not None:  # a sensor at rest may sit at any tilt: no vehicle's level to keep
        ev = replace(ev, ground=False)
    # each solution's own mounting (a causal filter's converges from its prior)
    mounts = {"smoothed": mount, "filter": filt_mount if smooth else mount}
    checks, check_warns = check_all(ev, sols, inp.t0_ns, mounts)
    warnings += check_warns
    counts = dict(run.counts)
    g_used, g_rej = counts["gnss"]["used"], counts["gnss"]["rejected"]
    if g_rej > 0.2 * max(g_used + g_rej, 1) and g_rej > 10:  # even the loose model failed
        warnings.append(
            f"{g_rej} of {g_used + g_rej} GNSS fixes were rejected by the innovation gate: the "
            "IMU is probably uncalibrated or noisier than its profile (run 'navtool calibrate' "
            "and fuse with --calib), or the GNSS is far worse than its covariance says"
            + (
                "; or the fixes are stamped on another clock than the IMU (GPS time against "
                "UTC: 18 s since 2017) — try --gnss-time-offset"
                if offset == 0.0
                else ""
            )
        )
    counts["gnss"]["masked"] = inp.gnss_masked
    counts["gnss"]["no_fix"] = inp.gnss_nofix
    nis = {k: np.asarray(v, float).reshape(-1, 3) for k, v in run.nis.items()}
    if still is not None:  # the fixes were replaced by their median (``still_fixes``)
        nis.pop("gnss", None)
    cons = nis_consistency(nis)
    warnings += consistency_warnings(cons)
    # the offset is one constant: smoothed, every epoch has it; a causal filter knows it best
    # at its last epoch (its first is the prior: stamping the causal path on the receiver's
    # clock by it left the RTK car 1.6 m behind its own fixes)
    k_tau = 0 if smooth else -1
    tau, s_tau = float(offset + xs[k_tau, 38]), float(sd[k_tau, TAU])
    _refined_clock_warning(warnings, offset, tau, s_tau)
    init = {
        "gnss_time_offset_s": tau,
        "gnss_time_offset_prefilter_s": offset,
        # the fixes re-stamped for a clock rate first (``logcheck.gnss_rate``): t + ppm·1e-6·
        # (t − t0), then the offset — a report puts its GNSS reference on the IMU clock so
        "gnss_clock_ppm": clock_ppm(cfg),
        "gnss_clock_t0_ns": t_rate0,
        "wheel_time_offset_s": wheel_offset,
        "sigma_gnss_time_offset_s": s_tau,
        "iterations": iterations,
        "magnetic_declination_deg": float(cfg.filter.magnetic_declination_deg),
        "heading_source": info.heading_source,
        "static_s": info.static_s,
        "roll_deg": info.roll_deg,
        "pitch_deg": info.pitch_deg,
        "yaw_deg": info.yaw_deg,
        "moving_start": info.moving_start,
        "output_point_m": point.tolist(),
        "gnss_slow_error_sigma_m": None if slow is None else list(slow),
        "output_point": (
            cfg.vehicle.output_point_m if isinstance(cfg.vehicle.output_point_m, str) else "x,y,z"
        ),
    }
    t0_out = inp.t0_ns
    init["time_base"] = "imu"
    if cfg.filter.time_base == "gnss" and inp.has_gnss:
        # the receiver's clock: IMU stamp − offset (the offset is what was added to the GNSS
        # stamps to put them on the IMU clock)
        off_ns = int(round(init["gnss_time_offset_s"] * 1e9))
        ppm = clock_ppm(cfg)
        drift = ppm * 1e-6 * (inp.t_ep + (inp.t0_ns - t_rate0) * 1e-9)
        shift = _clock_shift(
            states["t_ns"], offset + xs[:, 38] + drift, off_ns, smooth, (ppm, t_rate0)
        )
        sols = {k: replace(v, t_ns=shift(v.t_ns)) for k, v in sols.items()}
        states = {**states, "t_ns": shift(states["t_ns"])}
        t0_out = inp.t0_ns - off_ns
        init["time_base"] = (
            f"gnss (IMU stamps {-init['gnss_time_offset_s']:+.3f} s"
            + (f", {-ppm:+.0f} ppm from the first)" if ppm else ")")
            + ("" if smooth else ", each epoch by the filter's estimate at the time")
        )
    elif cfg.filter.time_base == "gnss":
        warnings.append("--time-base gnss: the log has no usable GNSS: stamped on the IMU clock")
    return FuseResult(
        inp.origin,
        t0_out,
        method,
        sols,
        states,
        outages,
        counts,
        nis,
        init,
        warnings,
        cons,
        checks,
    )


def _causal(ekf: Ekf, x0: State, P0, static) -> tuple[Trajectory, np.ndarray, dict]:
    """The causal filter's trajectory (with re-anchoring, robust updates), its mounting
    per epoch (``_mounting_rpy``: the self-checks' body axes) and GNSS counts, storing only the
    position/velocity/attitude block of P⁺. Its GNSS time offset is a free state from the
    coarse estimate (its prior σ), as a real-time filter would run it: held at a coarse
    estimate 0.17 s off (the RTK car: 0.35 s where the data say 0.18), centimetre fixes
    pulled the biases and the mounting instead (median outage drift 13.9 % → 10.7 %)."""
    run = ekf.run(x0, P0, static, reanchor=True, robust=True, full_cov=False)
    traj = vehicle_trajectory(ekf.inp, run.x_post, run.P_post, run.omega_b, ekf.l_imu, "filter")
    return traj, _mounting_rpy(run.x_post), run.counts["gnss"]


def _mounting_rpy(xs: np.ndarray) -> np.ndarray:
    """(N, 3) xyz Euler angles of the IMU→vehicle rotation per epoch of packed states."""
    return Rotation.from_matrix(xs[:, 23:32].reshape(-1, 3, 3)).as_euler("xyz")


def _pass(
    ekf: Ekf,
    start: State,
    P0,
    static,
    reanchor: bool,
    robust: bool,
    smooth: bool,
    with_cov: bool = True,
):
    """One forward pass and its RTS pass: (run, None, x, P) (P None without ``with_cov``);
    without ``smooth`` the forward pass only: (run, filter trajectory, x⁺, P⁺). With the
    smoother the causal trajectory comes from ``_causal``."""
    run = ekf.run(start, P0, static, reanchor=reanchor, robust=robust)
    if not smooth:
        filt = vehicle_trajectory(ekf.inp, run.x_post, run.P_post, run.omega_b, ekf.l_imu, "filter")
        return run, filt, run.x_post, run.P_post
    xs, Ps = rts_smooth(run, with_cov)
    trim()  # the pass's spent arrays are freed (navtool._memory)
    return run, None, xs, Ps


def _refined_clock_warning(warnings: list[str], coarse: float, total: float, sd: float):
    """The coarse GNSS clock shift (``logcheck.gnss_clock``, a correlation at the fixes' rate:
    at 1 Hz it can be a quarter second off) was refined by the filter's time-offset state;
    where the two disagree the warning says what was finally used, not the first guess."""
    if not coarse or abs(total - coarse) < max(3.0 * sd, 0.05):
        return
    for i, w in enumerate(warnings):
        if "the GNSS stamps are" in w and "shifted;" in w:
            topic = w.split(": the GNSS stamps are")[0]
            why = (
                " — the GPS − UTC leap seconds: one of the two is GPS time, the other UTC"
                if "leap seconds" in w
                else ""
            )
            warnings[i] = (
                f"{topic}: the GNSS stamps are {total:+.2f} ± {sd:.2f} s off the IMU clock"
                f"{why} (the filter's time-offset state, from a first estimate of "
                f"{coarse:+.2f} s by correlation); set [filter] gnss_time_offset (or "
                "--gnss-time-offset 0) to override"
            )


def _turned(a: State, b: State) -> float:
    """The angle between two states' attitudes, rad."""
    c = (np.trace(a.R.T @ b.R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _recentered(x0: State, xs0: np.ndarray, settled: bool = True) -> State:
    """The next iteration's initial state: the smoothed start for the states whose
    linearization matters (position, velocity, attitude, gyro bias); the vehicle
    parameters (odometer scale, steering offset, mounting, lever arms, GNSS time offset) and
    the GNSS error states stay at their priors: they enter nearly linearly, and where a log
    observes them only weakly, re-centring them every iteration would let them walk away
    from the prior (a Jackal's odometer scale went 1.0 → 1.77 in four iterations without GNSS)."""
    s = State.unpack(xs0)
    s.k, s.s, s.tau = x0.k, x0.s, x0.tau
    s.gm = x0.gm.copy()  # a Gauss–Markov state's prior mean is zero, not the last estimate
    s.Rvb, s.l_imu, s.l_ant = x0.Rvb.copy(), x0.l_imu.copy(), x0.l_ant.copy()
    # once ``settled`` the accelerometer bias and the gyro's vertical scale error stay at
    # their priors too: a bias is told from a tilt only by turns, and on a straight road each
    # iteration's prior, re-centred on the last estimate, let the pair walk (a real car minute:
    # roll 5° → 22° against a lateral bias of −3.6 m/s² in eight iterations, drift 0.68 %
    # where held 0.08 %). Not before: a start 180° off converges only with the bias that
    # matches its attitude (held from the first pass, the iterations wandered off)
    if settled:
        s.ba, s.sg = x0.ba.copy(), x0.sg
    return s


def _converged(a: State, b: State, P0: np.ndarray) -> bool:
    """The start moved by less than a tenth of its prior σ in every state (and < 0.2 m,
    0.2°): the pass was linearized about the right trajectory."""
    from navtool.nav.kernels import boxminus

    d = np.abs(boxminus(b.pack(), a.pack()))
    sd = np.sqrt(np.diag(P0))
    keep = np.zeros(NX, bool)
    keep[0:15] = True  # the re-centred states
    small = d[keep] <= np.maximum(0.1 * sd[keep], 1e-9)
    return bool(
        small.all()
        or (
            np.linalg.norm(d[0:3]) < 0.2
            and np.linalg.norm(d[TH]) < np.radians(0.2)
            and np.linalg.norm(d[BG]) < np.radians(0.02)
            and np.linalg.norm(d[BA]) < 0.02
        )
    )


COLD_ODO_SIGMA = 0.5  # m/s, the first pass's wheel speed and no-sideslip σ
CAUSAL_GYRO_BIAS_SIGMA_RPS = np.radians(4.0)  # the causal filter's prior after a moving start
CAUSAL_CLOCK_HELD_S = 0.001  # σ of the correlation's GNSS latency the causal filter holds
