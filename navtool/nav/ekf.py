"""Error-state extended Kalman filter on a strapdown mechanization, and its RTS smoother.

Mechanization in the Earth-fixed ENU tangent frame at the origin (an e-frame mechanization
rotated to ENU; Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., §5.3):  ṗ = v,  v̇ = R(f − b_a) + g(p) − 2Ω×v,  Ṙ = R[ω − b_g]× − [Ω]×R.
IMU samples are preintegrated between epochs (``navtool.nav.preint``); the covariance is
propagated once per epoch (Groves §14.2.4 for the error-state form; Solà, "Quaternion
kinematics for the error-state Kalman filter", 2017, §7 for the reset).

Error state (27): δp 0:3, δv 3:6, δθ 6:9 (global: R = Exp(δθ) R̂), δb_a 9:12, δb_g 12:15,
δk 15 (odometer scale, measured = k · true), δs 16 (steering offset, rad), δm 17:20 (IMU→
vehicle mounting, R_vb = Exp(δm) R̂_vb), δl_imu 20:23 and δl_ant 23:26 (lever arms of the IMU
and the GNSS antenna from the rear-axle centre, vehicle frame: observable in turns, so a
vehicle whose geometry is only roughly known still fuses well), δτ 26 (GNSS time offset, s:
a fix stamped τ late measures the antenna τ earlier; observable from speed changes and turns,
as in tightly calibrated INS/GNSS, Li & Mourikis 2014's online temporal calibration), δs_g 27
(the gyro's scale error about the vehicle's vertical axis: ``kernels.gyro_error``) and, when
modelled, the receiver's correlated position error 28:31.

Measurements: GNSS antenna position with lever arm; wheel speed as forward velocity of the
rear axle with the non-holonomic constraint (no lateral/vertical velocity; Dissanayake et al.
2001); bicycle-model yaw rate v/L·tan(δ) (thesis eq. 4.3) or the source's yaw rate;
magnetometer heading; zero velocity and zero angular rate at standstill. Every update is
χ²-gated (innovation NIS against the chi-square quantile).

Smoother: Rauch–Tung–Striebel on the error state about the filter's nominal trajectory
(Rauch, Tung & Striebel, AIAA J. 1965; Särkkä, *Bayesian Filtering and Smoothing*, §8.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navtool.errors import NavtoolError
from navtool.geodesy import GravityField, earth_rate_n
from navtool.nav import chi2, kernels, smoother
from navtool.nav.config import FuseConfig
from navtool.nav.inputs import NavInputs
from navtool.nav.preint import Preintegrated

NX = kernels.NX
LI, LA = slice(20, 23), slice(23, 26)  # IMU and antenna positions in the vehicle frame
TAU = kernels.TAU  # GNSS time offset
SG = kernels.SG  # gyro scale error about the vehicle's vertical axis (relative)
GM = slice(kernels.GM, kernels.GM + 3)  # GNSS receiver's correlated position error, ENU m
P_, V_, TH, BA, BG, K_, S_, M_ = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 15),
    15,
    16,
    slice(17, 20),
)
# Huber distances (Mahalanobis) of the 1-, 2- and 3-D updates (wheel speed, no-sideslip,
# GNSS): χ²'s 99 % points; measurements further off are down-weighted instead of refused
# (refused only beyond 5× the gate's distance)
HUBER_K = tuple(float(np.sqrt(chi2.ppf(0.99, m))) for m in (1, 2, 3))
KINDS = ("gnss", "wheel", "yaw_rate", "mag", "orientation", "zupt", "nhc", "gnss_vel", "height")


@dataclass
class State:
    """Nominal state. l_imu / l_ant: IMU and GNSS antenna positions in the vehicle frame (FLU
    at the rear-axle centre), m — estimated, starting from the configured lever arms."""

    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    ba: np.ndarray
    bg: np.ndarray
    k: float
    s: float
    Rvb: np.ndarray
    l_imu: np.ndarray
    l_ant: np.ndarray
    tau: float = 0.0
    sg: float = 0.0  # gyro scale error about the vehicle's vertical axis (relative)
    gm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def copy(self) -> State:
        return State.unpack(self.pack())

    def pack(self) -> np.ndarray:
        return np.concatenate(
            (
                self.p,
                self.v,
                self.R.ravel(),
                self.ba,
                self.bg,
                (self.k, self.s),
                self.Rvb.ravel(),
                self.l_imu,
                self.l_ant,
                (self.tau, self.sg),
                self.gm,
            )
        )

    @staticmethod
    def unpack(a: np.ndarray) -> State:
        a = np.array(a, dtype=float)
        return State(
            a[0:3],
            a[3:6],
            a[6:15].reshape(3, 3),
            a[15:18],
            a[18:21],
            float(a[21]),
            float(a[22]),
            a[23:32].reshape(3, 3),
            a[32:35],
            a[35:38],
            float(a[38]),
            float(a[39]),
            a[40:43] if len(a) > kernels.NS0 else np.zeros(3),
        )


@dataclass
class FilterRun:
    """Everything the smoother and the report need from the forward pass."""

    x_post: np.ndarray  # (M+1, 40 or 43) packed nominal after the epoch's updates
    Qadd: np.ndarray  # (M+1, 9) diagonal process noise (p, v, θ) added when the GNSS re-anchors
    P_post: np.ndarray | None  # (M+1, n (n + 1) / 2): packed lower triangles (nav.packed);
    # None once the smoother has overwritten it
    omega_b: np.ndarray  # (M+1, 3) body rate at each epoch (bias-corrected at the time)
    nis: dict[str, list[tuple[float, float, bool]]] = field(default_factory=dict)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    rejected_gnss_t: list[float] = field(default_factory=list)
    # what the smoother rebuilds x⁻, F and P⁻ from: the preintegrated intervals, the
    # linearization, gravity, Earth rate and the Q templates (``smoother.rts``' arguments)
    prop: tuple = ()
    gm_tau: float = 0.0  # correlation time of the GNSS error states (0: none)


def gm_sigmas(n) -> tuple[float, float]:
    """The Gauss–Markov GNSS error σ (horizontal, vertical) m of a noise config; "auto" is 0
    until ``navtool.nav.pipeline`` has measured it."""
    return tuple(
        0.0 if v == "auto" else float(v) for v in (n.gnss_error_sigma_h_m, n.gnss_error_sigma_v_m)
    )


class Ekf:
    """Filter set-up: noise, geometry and gates from the configuration; the loops themselves
    are compiled (``navtool.nav.kernels``)."""

    def __init__(
        self,
        cfg: FuseConfig,
        inp: NavInputs,
        pre: Preintegrated,
        ba_lin: np.ndarray,
        bg_lin: np.ndarray,
    ):
        self.cfg, self.inp, self.pre = cfg, inp, pre
        mode = cfg.filter.imu_orientation
        if mode == "auto":  # the heading of last resort (its yaw is often magnetic, uncalibrated)
            mode = "yaw" if not inp.has_mag and not inp.has_gnss else "off"
        self.orientation_mode = mode
        self.ba_lin = np.ascontiguousarray(ba_lin, dtype=float)
        self.bg_lin = np.ascontiguousarray(bg_lin, dtype=float)
        g = GravityField(inp.origin)
        self.gp = np.array([g.g0, g._dg_dh, g._dg_dn, g._rn, g._rm])
        self.Om = earth_rate_n(inp.origin)
        n = cfg.noise
        self.q_a = n.accel_nd_mps2_rthz**2
        self.q_g = n.gyro_nd_rps_rthz**2
        self.q_ba = n.accel_bias_rw_mps2_rts**2
        self.q_bg = n.gyro_bias_rw_rps_rts**2
        self.q_tau = n.gnss_time_offset_rw_s_rts**2
        v = cfg.vehicle
        self.l_imu = np.asarray(v.imu_lever_m, float)
        self.L_ant = np.asarray(v.gnss_lever_m, float) - self.l_imu  # IMU→antenna, vehicle
        self.wheelbase = float(v.wheelbase_m)
        # gate[m]: the hard gate of an m-D update; gate[m + 6] (m ≤ 3): the refusal limit of
        # the Huber-weighted updates
        self.gate = np.array(
            [np.inf]
            + [chi2.ppf(cfg.filter.gate_chi2_prob, d) for d in range(1, 7)]
            + [chi2.ppf(1 - 1e-6, d) for d in range(1, 4)]
        )
        dt = max(float(np.median(np.diff(inp.t_imu))), 1e-4)
        self.gyro_sigma = n.gyro_nd_rps_rthz * np.sqrt(1.0 / dt)
        self.decl = np.radians(cfg.filter.magnetic_declination_deg)
        mags = inp.mag[np.isfinite(inp.mag[:, 0])]
        self.mag_norm = float(np.median(np.linalg.norm(mags, axis=1))) if len(mags) else 0.0
        # the receiver's wandering error (multipath, atmosphere, orbit): modelled where there
        # are fixes, so 5–10 Hz fixes are not taken as independent (Groves 2013, §9.4.2.4)
        sh, sv = gm_sigmas(n)
        tau = n.gnss_error_tau_s
        on = inp.has_gnss and tau > 0 and max(sh, sv) > 0
        self.gm_tau = float(tau) if on else 0.0
        self.gm_sigma = np.array([sh, sh, sv], float) if on else np.zeros(3)
        # the filter's size: the GNSS error states only when they are modelled
        self.nx = NX if self.gm_tau > 0 else kernels.NX0
        self.ns = kernels.NS if self.gm_tau > 0 else kernels.NS0
        n_ = self.nx
        self.q1, self.q2, self.q3 = (q[:n_, :n_].copy() for q in self._q_templates())

    def _q_templates(self):
        """Q(T) = Q1·T + Q2·T² + Q3·T³ (white accel/gyro noise, bias random walks)."""
        q1, q2, q3 = np.zeros((NX, NX)), np.zeros((NX, NX)), np.zeros((NX, NX))
        i3 = np.eye(3)
        q3[P_, P_] = i3 * self.q_a / 3
        q2[P_, V_] = q2[V_, P_] = i3 * self.q_a / 2
        q1[V_, V_] = i3 * self.q_a
        q1[TH, TH] = i3 * self.q_g
        d = np.zeros(NX)
        d[BA] = self.q_ba
        d[BG] = self.q_bg
        d[K_] = d[S_] = (1e-5) ** 2  # scale and offsets drift very slowly (tyre wear, load)
        d[M_] = (1e-5) ** 2
        d[LI] = d[LA] = (1e-5) ** 2
        d[TAU] = self.q_tau  # a receiver's latency is constant (a drifting clock: re-stamped)
        d[SG] = (1e-5) ** 2  # a scale factor drifts with temperature, slowly
        if self.gm_tau > 0:  # first-order Gauss–Markov: q = 2σ²/τ keeps the variance at σ²
            d[GM] = 2.0 * self.gm_sigma**2 / self.gm_tau
        q1[np.diag_indices(NX)] += d
        return q1, q2, q3

    def _pre_args(self, pre: Preintegrated):
        return (
            pre.T, pre.dR, pre.dv, pre.dp, pre.JR_g, pre.Jv_a, pre.Jv_g, pre.Jp_a, pre.Jp_g,
            pre.gyro_mean,
        )  # fmt: skip

    def free_run(self, x0: State) -> np.ndarray:
        """Unaided strapdown from x0: packed states at every epoch (biases held at x0's)."""
        return kernels.free_run(
            x0.pack()[: self.ns],
            *self._pre_args(self.pre),
            self.ba_lin,
            self.bg_lin,
            self.gp,
            self.Om,
        )

    def run(
        self,
        x0: State,
        P0: np.ndarray,
        static: np.ndarray,
        reanchor: bool = True,
        robust: bool = False,
        full_cov: bool = True,
    ) -> FilterRun:
        """One forward pass. ``reanchor``: re-open position/velocity/heading after ten refused
        fixes (first pass only); ``robust``: Huber-weighted GNSS instead of the hard gate."""
        inp, n, f = self.inp, self.cfg.noise, self.cfg.filter
        sig = np.array(
            [
                n.wheel_speed_sigma_mps,
                n.nhc_sigma_mps,
                n.steering_sigma_rad,
                n.yaw_rate_model_sigma_rps,
                np.radians(n.mag_heading_sigma_deg) ** 2,
                n.zupt_sigma_mps,
                np.radians(f.imu_orientation_sigma_deg) ** 2,
                *(HUBER_K if robust else (0.0, 0.0, 0.0)),
                n.baro_sigma_m if inp.alt_baro else n.odometry_height_sigma_m,
            ]
        )
        mode = {"off": 0, "yaw": 1, "full": 2}[self.orientation_mode]
        nhc_always = self.cfg.vehicle.ground and not inp.has_wheel
        self._alt = altimeter_on_fixes(inp) if not self.cfg.vehicle.ground else None
        flags = np.array(
            [
                inp.has_steering, f.use_wheel_yaw_rate, mode, reanchor, nhc_always,
                self.cfg.vehicle.ground, self._alt is not None, inp.has_wheel,
            ],
            np.int64,
        )  # fmt: skip
        blown = NavtoolError(
            "filter: its state became non-finite (an input sample far off: check the "
            "log with 'navtool info', fuse with --drop-invalid, or raise the [noise] "
            "values if they were set to 0)"
        )
        try:
            out = self._forward(x0, P0, static, sig, flags, full_cov)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as e:
            # the state overflowed: an input the cleanup's range checks let through (a
            # damaged sample of plausible size) or a noise model that cannot hold it
            raise blown from e
        x_post, Qadd, P_post, omega, nis, counts, rej = out
        # or it stayed finite, re-anchored by the fixes, while the INS between them left
        # the planet (10⁹ m: the smoother then failed on its covariance, blaming the noise)
        if not np.isfinite(x_post[:, :3]).all() or np.abs(x_post[:, :3]).max() > 1e7:
            raise blown
        run = FilterRun(x_post, Qadd, P_post, omega)
        run.prop = (
            *self._pre_args(self.pre), self.ba_lin, self.bg_lin, self.gp, self.Om,
            self.q1, self.q2, self.q3,
        )  # fmt: skip
        run.gm_tau = self.gm_tau
        for i, k in enumerate(KINDS):
            rows = np.isfinite(nis[:, i, 0])
            run.nis[k] = np.c_[inp.t_ep[rows], nis[rows, i, 0], nis[rows, i, 1]]
            run.counts[k] = {"used": int(counts[i, 0]), "rejected": int(counts[i, 1])}
        for k in ("gnss", "wheel", "nhc"):
            run.counts[k]["downweighted"] = int(counts[KINDS.index(k), 2])
        run.counts["mag"]["disturbed"] = int(counts[kernels.MAG, 2])
        run.rejected_gnss_t = list(inp.t_ep[rej] + inp.gnss_dt[rej])
        return run

    def _forward(self, x0, P0, static, sig, flags, full_cov: bool):
        inp = self.inp
        return kernels.forward(
            x0.pack()[: self.ns],
            np.ascontiguousarray(P0[: self.nx, : self.nx]),
            static,
            *self._pre_args(self.pre),
            self.ba_lin,
            self.bg_lin,
            inp.t_ep,
            inp.bounds.astype(np.int64),
            inp.gyro,
            inp.speed,
            inp.steer,
            inp.yaw_rate,
            inp.body_v if inp.body_v is not None else np.full((len(inp.t_ep), 2), np.nan),
            # an aircraft's altimeter; a ground vehicle's height is the road's (its
            # odometry's drifts: a VIO's)
            self._alt
            if self._alt is not None
            else inp.alt_h
            if inp.alt_h is not None and not self.cfg.vehicle.ground
            else np.full(len(inp.t_ep), np.nan),
            inp.gnss_z,
            inp.gnss_cov,
            inp.gnss_dt,
            inp.gnss_v,
            inp.gnss_vcov,
            inp.mag,
            inp.imu_yaw,
            inp.imu_R,
            self.gp,
            self.Om,
            self.q1,
            self.q2,
            self.q3,
            self.wheelbase,
            self.gate,
            self.gyro_sigma,
            self.decl,
            self.mag_norm,
            sig,
            flags,
            self.gm_tau,
            self.nx if full_cov else 9,
            inp.q_gap if inp.q_gap is not None else np.zeros((len(inp.t_ep), 9)),
        )


def altimeter_on_fixes(inp) -> np.ndarray | None:
    """An altimeter's heights on the fixes' vertical (ENU up, m), or None without 20 epochs
    of both: its own origin is unknown, and tied at its first sample to the start's height
    (itself one fix's, metres off vertically) it held the whole flight there — a simulated
    flight 1.5 m RMS in height with an altimeter of 5 cm. The median over the fixes of the
    difference sets it (σ_v/√n: 0.4 m from 120 fixes of 4 m)."""
    if inp.alt_h is None or not inp.has_gnss:
        return None
    both = np.isfinite(inp.alt_h) & np.isfinite(inp.gnss_z[:, 2])
    if both.sum() < 20:
        return None
    return inp.alt_h + float(np.median(inp.gnss_z[both, 2] - inp.alt_h[both]))


def rts_smooth(run: FilterRun, with_cov: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """RTS smoother over the forward pass: (x_smooth (M+1, ns), P_smooth packed (M+1, 406)
    (``navtool.nav.packed``))."""
    try:
        out = smoother.rts(run.x_post, run.P_post, run.prop, run.Qadd, run.gm_tau, with_cov)
        # both now hold the smoothed estimates (overwritten in place), or are not needed
        run.x_post = run.P_post = None
        return out
    except np.linalg.LinAlgError as e:  # a noise model with zero process noise somewhere
        raise NavtoolError(
            "smoother: a predicted covariance is not positive definite (process noise set to "
            "zero in the config?); raise the [noise] values or run with --no-smooth"
        ) from e
