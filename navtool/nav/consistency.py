"""Is the filter's covariance honest? χ² tests of the innovations (NIS) and, with a reference,
of the errors (NEES).

For a consistent filter the normalized innovation squared of an m-dimensional measurement is
χ²(m): 95 % of the values fall inside the two-sided band [χ²_m(0.025), χ²_m(0.975)] and 2.5 %
on either side (Bar-Shalom, Li & Kirubarajan 2001, *Estimation with Applications to Tracking
and Navigation*, §5.4). More than ``TAIL_LIMIT`` of the values above the band: the filter is
overconfident (the measurement or the state is worse than its σ says); more than that below
it: pessimistic (σ too loose: information thrown away). The band is applied per epoch, not to
the time average, whose band (χ²(Nm)/N) is so narrow over a long log that any real sensor
fails it.
"""

from __future__ import annotations

import numpy as np

from navtool.model import seconds
from navtool.nav.chi2 import band_test
from navtool.nav.config import FuseConfig
from navtool.nav.ekf import LA, LI

MIN_SAMPLES = 30
DOF = {
    "gnss": 3, "wheel": 1, "nhc": 2, "yaw_rate": 1, "mag": 1, "zupt": 6, "gnss_vel": 3,
    "height": 1,
}  # fmt: skip
# what to change when a measurement's NIS is out of its band (the [noise] key that sets its σ)
FIX = {
    "gnss": (
        "the fixes' covariance is smaller than their error (correlated over seconds, "
        "multipath): raise [noise] gnss_sigma_floor_m, or try gnss_error_sigma_h_m = "
        '"auto"',
        "consecutive fixes agree better than their covariance says (their error is slow, "
        'correlated); [noise] gnss_error_sigma_h_m = "auto" models that, but measured it '
        "can cost accuracy (an uncalibrated IMU's errors go into it): compare both on your "
        "log with masked outages (--gnss-outage) before adopting it",
    ),
    "wheel": (
        "raise [noise] wheel_speed_sigma_mps (slip, quantized or delayed speed)",
        "lower [noise] wheel_speed_sigma_mps",
    ),
    # constraints, not sensors: their σ is loose on purpose, only overconfidence is reported
    "nhc": ("raise [noise] nhc_sigma_mps (skid steer, sideslip, a lever arm off?)", None),
    "zupt": (
        "the IMU is noisier at standstill than its noise profile (or the vehicle was not at "
        "rest): run 'navtool calibrate noise' and fuse with --calib",
        None,
    ),
    "gnss_vel": (
        "raise [noise] gnss_vel_sigma_floor_mps",
        "lower [noise] gnss_vel_sigma_floor_mps",
    ),
    "height": (
        "raise [noise] odometry_height_sigma_m (or baro_sigma_m: an altimeter's noise, a "
        "sonar over rough ground, a barometer in the rotors' wash)",
        # (loose on purpose: a barometer's slow drift is no white noise, its σ covers it)
        None,
    ),
}


def nis_consistency(nis: dict[str, np.ndarray]) -> dict[str, dict]:
    """Band test per measurement kind; ``nis[k]`` rows are (t s, NIS per dof, accepted)."""
    out = {}
    for k, a in nis.items():
        m = DOF.get(k)
        if m is None or len(a) < MIN_SAMPLES:
            continue
        out[k] = band_test(np.asarray(a)[:, 1] * m, m)
    return out


def consistency_warnings(cons: dict[str, dict]) -> list[str]:
    """One line per measurement whose innovations are outside their χ² band, with the fix."""
    out = []
    for k, d in cons.items():
        if d["verdict"] == "consistent" or k not in FIX:
            continue
        over = d["verdict"] == "overconfident"
        if FIX[k][0 if over else 1] is None:
            continue
        side = d["above_fraction"] if over else d["below_fraction"]
        out.append(
            f"{k}: the filter is {d['verdict']} about it: {100 * side:.0f} % of its normalized "
            f"innovations (NIS, {d['dof']} dof) are {'above' if over else 'below'} the χ² 95 % "
            f"band (2.5 % expected; mean {d['mean']:.2f}, expected {d['dof']}): the solution's "
            f"σ is {'too small' if over else 'too large'}; {FIX[k][0 if over else 1]}"
        )
    return out


def lever_warnings(cfg: FuseConfig, x_end, P_end, has_gnss: bool, warnings: list[str]):
    """Lever arms the log does not observe stay at their prior (fine, but say so), and an
    estimate far beyond its prior has absorbed another error (say that louder)."""
    n, v = cfg.noise, cfg.vehicle
    items = [("IMU", "imu_lever_m", v.imu_lever_m, n.imu_lever_sigma_m, x_end[32:35], LI)]
    if has_gnss:
        items.append(
            ("GNSS antenna", "gnss_lever_m", v.gnss_lever_m, n.gnss_lever_sigma_m, x_end[35:38], LA)
        )
    for what, key, prior, sd0, est, sl in items:
        if sd0 < 1e-3:  # held (a drone's IMU at its centre): nothing to observe
            continue
        d = np.asarray(est, float) - np.asarray(prior, float)
        sd = np.sqrt(np.diag(P_end[sl, sl]))
        far = np.abs(d) > 3.0 * sd0
        blind = [a for a, ok in zip("xyz", (sd > 0.8 * sd0) & ~far) if ok]
        unseen = (
            f"not observable in this log along {', '.join(blind)} (σ stays "
            f"{max(sd[i] for i in range(3) if 'xyz'[i] in blind):.2f} m of its {sd0:g} m "
            "prior): the configured value is used there"
            if blind
            else ""
        )
        if far.any():
            # (the axes it could not see said too: a truck's antenna 1.3 m higher than the
            # configured one is 1.3 m of height in the output, its x moving told nothing)
            warnings.append(
                f"the {what} lever arm moved ({', '.join(f'{x:+.2f}' for x in d)}) m from the "
                f"configured one, beyond 3× its prior σ {sd0:g} m: it absorbs another error "
                f"(time offset, mounting, GNSS error)"
                + (f"; it is {unseen}" if blind else "")
                + f"; measure it and set [vehicle] {key}"
            )
        elif blind:
            warnings.append(
                f"the {what} lever arm is {unseen}; measure it ([vehicle] {key}) if it matters"
            )


def mounting_warnings(Rvb0: np.ndarray, x_end, sd0: float, warnings: list[str]) -> None:
    """Say when the mounting estimate moved beyond 3× its prior σ from where it started (the
    screen's measurement from gravity at rest and the forward acceleration, a calibration's
    or the configured one): either the IMU sits so (then configure it) or the estimate has
    absorbed another error — bad GNSS heights pulling the no-sideslip constraint's vertical,
    a lever arm, a time offset — and the vehicle's attitude moved with it. The Husky: 9.8°
    about its forward axis from its mounting measured by gravity at rest, said nowhere."""
    from scipy.spatial.transform import Rotation

    Rvb = np.asarray(x_end[23:32], float).reshape(3, 3)
    d = np.degrees((Rotation.from_matrix(Rvb) * Rotation.from_matrix(Rvb0).inv()).as_rotvec())
    lim = 3.0 * np.degrees(sd0)
    far = [f"{a} {x:+.1f}°" for a, x in zip(("roll", "pitch", "yaw"), d) if abs(x) > lim]
    if far and sd0 > 1e-4:
        warnings.append(
            f"the IMU mounting came out {', '.join(far)} (vehicle axes) from its starting "
            f"value, beyond 3× its prior σ {np.degrees(sd0):.1f}°: if the IMU sits so, set "
            "[vehicle] imu_mounting_rpy_deg or run 'navtool calibrate mounting' (a drive with a "
            "stop and a straight acceleration) and fuse with --calib; if not, the estimate "
            "absorbs another error (GNSS heights, a lever arm, a time offset) and the vehicle's "
            "attitude moved with it"
        )


def odometer_warnings(cfg: FuseConfig, x_end, has_gnss: bool, warnings: list[str]):
    """An odometer scale far off 1 (beyond 3× its prior σ) found without GNSS: then only the
    accelerometer (speed changes, the centripetal acceleration in turns against the gyro)
    speaks to it, so it says as much about the IMU's errors and the wheels' slip as about
    the wheels' radius."""
    k, sd0 = float(x_end[21]), cfg.noise.odo_scale_sigma
    if not has_gnss and abs(k - 1.0) > 3.0 * sd0:
        warnings.append(
            f"the odometer scale came out {k:.3f} without GNSS (from the accelerometer in turns "
            "and speed changes): the wheels overstate the speed by that much (slip, skid "
            "steer, worn tyres) or the IMU is uncalibrated; measure it on a drive with GNSS "
            "('navtool calibrate odometer') and fuse with --calib"
        )


def scale_warnings(cfg: FuseConfig, x_end, warnings: list[str], scaled: bool = False):
    """The gyro's yaw-rate scale error (error state ``SG``) far beyond its prior: an
    uncalibrated gyro, or a turn model the vehicle does not follow (skid steer: the
    no-sideslip constraint fails in turns) whose error the scale has absorbed."""
    sd0 = cfg.noise.gyro_scale_prior(scaled)
    s = float(x_end[39])
    if abs(s) > 3.0 * sd0:
        warnings.append(
            f"the gyro's rate about the vertical came out {100 * s:+.1f} % off its nominal scale "
            f"(prior σ {100 * sd0:g} %): calibrate the gyro ('navtool calibrate gyro') if it is "
            "uncalibrated; on a skid-steer or slipping vehicle the turn models are wrong and "
            "the heading between fixes is less certain than its σ"
        )


EXIT_SPAN_S = 3.0  # the re-acquisition's corrections after an outage's end, s
EXIT_SIGMAS = 4.0  # a correction beyond this many of the filter's own σ: optimistic


def outage_exits(sol, outages: list[dict], t0_ns: int) -> list[tuple[float, float, float, float]]:
    """(start s, end s, correction m, σ m) of the GNSS outages a causal solution came out of
    with a correction beyond ``EXIT_SIGMAS`` × (and 1 m over) its own horizontal σ at the
    outage's end: its position steps by more than its velocity explains within
    ``EXIT_SPAN_S`` of the end (the first fixes re-anchoring it), summed as a vector. A
    consistent filter's σ covers what it drifted; the RTK car started in a turn came out of
    its first outage 51 m off with σ 6.9 m (7.4σ) and nothing said so without a smoother."""
    if sol.pos_cov_m2 is None or len(sol.t_ns) < 3:
        return []
    t = seconds(sol.t_ns, t0_ns)
    p = np.asarray(sol.pos_n_m, float)[:, :2]
    v = np.asarray(sol.vel_n_mps, float)[:, :2]
    c = np.asarray(sol.pos_cov_m2, float)
    excess = np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None]
    out = []
    for w in outages:
        a, b = np.searchsorted(t, [w["end_s"], w["end_s"] + EXIT_SPAN_S])
        if a < 1 or b <= a:
            continue
        jump = float(np.linalg.norm(excess[a - 1 : b - 1].sum(axis=0)))
        sig = float(np.sqrt(max(c[a - 1, 0, 0] + c[a - 1, 1, 1], 0.0)))
        if jump > max(1.0 + sig, EXIT_SIGMAS * sig):
            out.append((float(w["start_s"]), float(w["end_s"]), jump, sig))
    return out


def outage_exit_warning(bad: list[tuple], n_outages: int) -> str:
    """The one line for ``outage_exits``' findings."""
    a, b, jump, sig = max(bad, key=lambda x: x[2] / max(x[3], 1e-3))
    return (
        f"the causal filter came out of {len(bad)} of {n_outages} GNSS outage(s) with a "
        f"correction beyond {EXIT_SIGMAS:g}× its own σ (worst: {a:.0f}–{b:.0f} s, {jump:.1f} m "
        f"where its σ said {sig:.1f} m): its covariance through an outage is optimistic there "
        "(early in a log: the gyro bias, mounting and GNSS latency not yet converged after a "
        "moving start; later: more drift than the noise model allows, or a lever arm or "
        "mounting off); for bridging outages use the smoothed solution"
    )
