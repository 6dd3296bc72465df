"""Error-state extended Kalman filter on a strapdown mechanization, and its RTS smoother.

Mechanization in the Earth-fixed ENU tangent frame at the origin (an e-frame mechanization
rotated to ENU; Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., §5.3):  ṗ = v,  v̇ = R(f − b_a) + g(p) − 2Ω×v,  Ṙ = R[ω − b_g]× − [Ω]×R.
IMU samples are preintegrated between epochs (``navtool.nav.preint``); the covariance is
propagated once per epoch (Groves §14.2.4 for the error-state form; Solà, "Quaternion
kinematics for the error-state Kalman filter", 2017, §7 for the reset).

Error state (20): δp 0:3, δv 3:6, δθ 6:9 (global: R = Exp(δθ) R̂), δb_a 9:12, δb_g 12:15,
δk 15 (odometer scale, measured = k · true), δs 16 (steering offset, rad), δm 17:20 (IMU→
vehicle mounting, R_vb = Exp(δm) R̂_vb).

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
from scipy.stats import chi2

from navtool.geodesy import GravityField, earth_rate_n
from navtool.nav.config import FuseConfig
from navtool.nav.inputs import NavInputs
from navtool.nav.preint import Preintegrated
from navtool.nav.so3 import cross3, exp3, log, skew3, wrap

NX = 20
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
KINDS = ("gnss", "wheel", "yaw_rate", "mag", "orientation", "zupt")


@dataclass
class State:
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    ba: np.ndarray
    bg: np.ndarray
    k: float
    s: float
    Rvb: np.ndarray

    def copy(self) -> State:
        return State(
            self.p.copy(),
            self.v.copy(),
            self.R.copy(),
            self.ba.copy(),
            self.bg.copy(),
            self.k,
            self.s,
            self.Rvb.copy(),
        )

    def inject(self, dx: np.ndarray) -> None:
        self.p += dx[P_]
        self.v += dx[V_]
        self.R = exp3(dx[TH]) @ self.R
        self.ba += dx[BA]
        self.bg += dx[BG]
        self.k += dx[K_]
        self.s += dx[S_]
        self.Rvb = exp3(dx[M_]) @ self.Rvb

    def pack(self) -> np.ndarray:
        return np.concatenate(
            (self.p, self.v, self.R.ravel(), self.ba, self.bg, (self.k, self.s), self.Rvb.ravel())
        )

    @staticmethod
    def unpack(a: np.ndarray) -> State:
        return State(
            a[0:3].copy(),
            a[3:6].copy(),
            a[6:15].reshape(3, 3).copy(),
            a[15:18].copy(),
            a[18:21].copy(),
            float(a[21]),
            float(a[22]),
            a[23:32].reshape(3, 3).copy(),
        )


def boxminus(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Error state taking packed state b to packed state a (a ⊖ b)."""
    d = np.zeros(NX)
    d[0:6] = a[0:6] - b[0:6]
    d[TH] = log(a[6:15].reshape(3, 3) @ b[6:15].reshape(3, 3).T)
    d[9:17] = a[15:23] - b[15:23]
    d[M_] = log(a[23:32].reshape(3, 3) @ b[23:32].reshape(3, 3).T)
    return d


@dataclass
class FilterRun:
    """Everything the smoother and the report need from the forward pass."""

    x_pred: np.ndarray  # (M+1, 32) packed nominal before the epoch's updates
    x_post: np.ndarray  # (M+1, 32) after
    P_pred: np.ndarray  # (M+1, 20, 20)
    P_post: np.ndarray
    F: np.ndarray  # (M, 20, 20) transition of interval j → j+1
    omega_b: np.ndarray  # (M+1, 3) body rate at each epoch (bias-corrected at the time)
    nis: dict[str, list[tuple[float, float, bool]]] = field(default_factory=dict)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    rejected_gnss_t: list[float] = field(default_factory=list)


class Ekf:
    def __init__(
        self,
        cfg: FuseConfig,
        inp: NavInputs,
        pre: Preintegrated,
        ba_lin: np.ndarray,
        bg_lin: np.ndarray,
    ):
        self.cfg, self.inp, self.pre = cfg, inp, pre
        self.ba_lin, self.bg_lin = ba_lin, bg_lin
        self.grav = GravityField(inp.origin)
        self.Om = earth_rate_n(inp.origin)
        self.Om_sk = skew3(self.Om)
        n = cfg.noise
        self.q_a = n.accel_nd_mps2_rthz**2
        self.q_g = n.gyro_nd_rps_rthz**2
        self.q_ba = n.accel_bias_rw_mps2_rts**2
        self.q_bg = n.gyro_bias_rw_rps_rts**2
        v = cfg.vehicle
        self.l_imu = np.asarray(v.imu_lever_m, float)
        self.L_ant = np.asarray(v.gnss_lever_m, float) - self.l_imu  # IMU→antenna, vehicle fr.
        self.wheelbase = v.wheelbase_m
        self.gate = {d: chi2.ppf(cfg.filter.gate_chi2_prob, d) for d in (1, 2, 3, 4, 6)}
        self.gyro_sigma = n.gyro_nd_rps_rthz * np.sqrt(
            1.0 / max(np.median(np.diff(inp.t_imu)), 1e-4)
        )
        self.decl = np.radians(cfg.filter.magnetic_declination_deg)
        mags = inp.mag[np.isfinite(inp.mag[:, 0])]
        self.mag_norm = float(np.median(np.linalg.norm(mags, axis=1))) if len(mags) else 0.0
        self.mag_incl: float | None = None
        self._q1, self._q2, self._q3 = self._q_templates()
        self._streak = {k: 0 for k in KINDS}
        self._I = np.eye(NX)
        self._I3 = np.eye(3)

    # ------------------------------------------------------------------ propagation
    def propagate(self, x: State, j: int) -> np.ndarray:
        """Advance x over interval j in place; returns F (20×20)."""
        pre = self.pre
        T = pre.T[j]
        dba = x.ba - self.ba_lin[j]
        dbg = x.bg - self.bg_lin[j]
        JRg = pre.JR_g[j]
        dR = pre.dR[j] @ exp3(JRg @ dbg)
        dv = pre.dv[j] + pre.Jv_a[j] @ dba + pre.Jv_g[j] @ dbg
        dp = pre.dp[j] + pre.Jp_a[j] @ dba + pre.Jp_g[j] @ dbg
        Ri = x.R
        g = self.grav.at(x.p)
        acc = g - 2.0 * cross3(self.Om, x.v)
        Rdv = Ri @ dv
        Rdp = Ri @ dp
        x.p = x.p + x.v * T + Rdp + 0.5 * acc * T * T
        x.v = x.v + Rdv + acc * T
        x.R = exp3(-self.Om * T) @ Ri @ dR
        F = self._I.copy()
        F[P_, V_] = self._I3 * T
        F[P_, TH] = -skew3(Rdp)
        F[P_, BA] = Ri @ pre.Jp_a[j]
        F[P_, BG] = Ri @ pre.Jp_g[j]
        F[V_, TH] = -skew3(Rdv)
        F[V_, BA] = Ri @ pre.Jv_a[j]
        F[V_, BG] = Ri @ pre.Jv_g[j]
        F[TH, BG] = x.R @ JRg
        F[V_, V_] -= 2.0 * self.Om_sk * T
        return F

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
        q1[np.diag_indices(NX)] += d
        return q1, q2, q3

    def process_noise(self, j: int) -> np.ndarray:
        T = float(self.pre.T[j])
        return self._q1 * T + self._q2 * (T * T) + self._q3 * (T * T * T)

    # ------------------------------------------------------------------ updates
    def update(
        self,
        x: State,
        P: np.ndarray,
        r: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
        kind: str,
        t: float,
        run: FilterRun,
        force: bool = False,
    ) -> tuple[np.ndarray, bool]:
        PHt = P @ H.T
        S = H @ PHt + R
        Si = np.linalg.inv(S)
        nis = float(r @ Si @ r)
        # a long run of rejections means the filter, not the sensor, is wrong: accept again
        ok = force or nis <= self.gate[len(r)] or self._streak[kind] >= 10
        run.nis[kind].append((t, nis / len(r), ok))
        c = run.counts[kind]
        if not ok:
            c["rejected"] += 1
            self._streak[kind] += 1
            return P, False
        self._streak[kind] = 0
        c["used"] += 1
        K = PHt @ Si
        x.inject(K @ r)
        P = P - K @ PHt.T
        P = 0.5 * (P + P.T)
        return P, True

    def lever_b(self, x: State) -> np.ndarray:
        """IMU → rear-axle centre lever arm in the body frame."""
        return x.Rvb.T @ (-self.l_imu)

    def wheel_update(self, x, P, j, omega_b, run, force=False):
        inp, n = self.inp, self.cfg.noise
        t = inp.t_ep[j]
        lb = self.lever_b(x)
        Rbn = x.R.T
        v_rear = x.v + x.R @ cross3(omega_b, lb)
        u_b = Rbn @ v_rear
        vv = x.Rvb @ u_b
        H = np.zeros((3, NX))
        A = x.Rvb @ Rbn
        H[:, V_] = A
        H[:, TH] = A @ skew3(v_rear)
        H[:, BG] = x.Rvb @ skew3(lb)
        H[:, M_] = -skew3(vv)
        H[0, :] *= x.k
        H[0, K_] = vv[0]
        h = np.array([x.k * vv[0], vv[1], vv[2]])
        z = np.array([inp.speed[j], 0.0, 0.0])
        R = np.diag([n.wheel_speed_sigma_mps**2, n.nhc_sigma_mps**2, n.nhc_sigma_mps**2])
        return self.update(x, P, z - h, H, R, "wheel", t, run, force)

    def yaw_rate_update(self, x, P, j, omega_b, run):
        inp, n = self.inp, self.cfg.noise
        w_v = x.Rvb @ omega_b
        H = np.zeros((1, NX))
        H[0, BG] = -x.Rvb[2]
        H[0, M_] = -skew3(w_v)[2]
        if self.inp.has_steering and np.isfinite(inp.steer[j]):
            d = inp.steer[j] - x.s
            v = inp.speed[j] / x.k
            pred = v / self.wheelbase * np.tan(d)
            H[0, K_] = inp.speed[j] / (x.k**2 * self.wheelbase) * np.tan(d)
            H[0, S_] = v / self.wheelbase / np.cos(d) ** 2
            sig2 = (
                self.gyro_sigma**2
                + (v / self.wheelbase / np.cos(d) ** 2 * n.steering_sigma_rad) ** 2
                + (n.yaw_rate_model_sigma_rps + 0.02 * abs(pred)) ** 2
            )
        else:
            pred = inp.yaw_rate[j]
            # a skid-steer or differential-drive rate is a poor gyro: wide noise
            sig2 = self.gyro_sigma**2 + (0.02 + 0.1 * abs(pred)) ** 2
        r = np.array([pred - w_v[2]])
        return self.update(x, P, r, H, np.array([[sig2]]), "yaw_rate", inp.t_ep[j], run)[0]

    def gnss_update(self, x, P, j, omega_b, run, force=False):
        inp = self.inp
        Lb = x.Rvb.T @ self.L_ant
        RL = x.R @ Lb
        v_ant = x.v + x.R @ cross3(omega_b, Lb)
        h = x.p + RL + v_ant * inp.gnss_dt[j]
        H = np.zeros((3, NX))
        H[:, P_] = np.eye(3)
        H[:, TH] = -skew3(RL)
        H[:, V_] = np.eye(3) * inp.gnss_dt[j]
        H[:, M_] = x.R @ x.Rvb.T @ skew3(self.L_ant)
        R = inp.gnss_cov[j]
        P2, ok = self.update(x, P, inp.gnss_z[j] - h, H, R, "gnss", inp.t_ep[j], run, force)
        if not ok:
            run.rejected_gnss_t.append(float(inp.t_ep[j] + inp.gnss_dt[j]))
        return P2, ok

    def mag_update(self, x, P, j, run):
        m_b = self.inp.mag[j]
        norm = np.linalg.norm(m_b)
        m_n = x.R @ m_b
        incl = np.arctan2(-m_n[2], np.hypot(m_n[0], m_n[1]))
        c = run.counts["mag"]
        if self.mag_norm and abs(norm / self.mag_norm - 1) > 0.1:
            c["disturbed"] += 1
            return P
        if self.mag_incl is None:
            self.mag_incl = incl
        elif abs(incl - self.mag_incl) > np.radians(5):
            c["disturbed"] += 1
            return P
        self.mag_incl = 0.99 * self.mag_incl + 0.01 * incl
        alpha = np.arctan2(m_n[0], m_n[1])
        H = np.zeros((1, NX))
        H[0, 8] = -1.0
        r = np.array([wrap(self.decl - alpha)])
        s2 = np.radians(self.cfg.noise.mag_heading_sigma_deg) ** 2
        return self.update(x, P, r, H, np.array([[s2]]), "mag", self.inp.t_ep[j], run)[0]

    def orientation_update(self, x, P, j, run):
        """Yaw of the IMU's own orientation output (REP-103: ENU)."""
        yaw = float(np.arctan2(x.R[1, 0], x.R[0, 0]))
        H = np.zeros((1, NX))
        H[0, 8] = 1.0
        r = np.array([wrap(self.inp.imu_yaw[j] - yaw)])
        s2 = np.radians(self.cfg.filter.imu_orientation_sigma_deg) ** 2
        return self.update(x, P, r, H, np.array([[s2]]), "orientation", self.inp.t_ep[j], run)[0]

    def zupt_update(self, x, P, j, run):
        """Standstill: rear axle at rest and no rotation (the interval's mean rate)."""
        n = self.cfg.noise
        t = self.inp.t_ep[j]
        H = np.zeros((6, NX))
        H[0:3, V_] = np.eye(3)
        H[3:6, BG] = -np.eye(3)
        w = self.pre.gyro_mean[j - 1] - x.bg - x.R.T @ self.Om
        r = -np.r_[x.v, w]
        cnt = max(self.inp.bounds[j] - self.inp.bounds[j - 1], 1)
        sg = max(self.gyro_sigma / np.sqrt(cnt), 1e-5)
        R = np.diag([n.zupt_sigma_mps**2] * 3 + [sg**2] * 3)
        return self.update(x, P, r, H, R, "zupt", t, run)[0]

    # ------------------------------------------------------------------ forward pass
    def run(self, x0: State, P0: np.ndarray, static: np.ndarray, progress=None) -> FilterRun:
        inp = self.inp
        m = len(inp.bounds) - 1
        run = FilterRun(
            np.zeros((m + 1, 32)),
            np.zeros((m + 1, 32)),
            np.zeros((m + 1, NX, NX)),
            np.zeros((m + 1, NX, NX)),
            np.zeros((m, NX, NX)),
            np.zeros((m + 1, 3)),
        )
        run.nis = {k: [] for k in KINDS}
        run.counts = {k: {"used": 0, "rejected": 0} for k in KINDS}
        run.counts["mag"]["disturbed"] = 0
        x = x0.copy()
        P = P0.copy()
        run.x_pred[0] = run.x_post[0] = x.pack()
        run.P_pred[0] = run.P_post[0] = P
        gyro = inp.gyro
        use_yaw = self.cfg.filter.use_wheel_yaw_rate
        use_orient = not inp.has_mag
        for j in range(1, m + 1):
            F = self.propagate(x, j - 1)
            P = F @ P @ F.T + self.process_noise(j - 1)
            run.F[j - 1] = F
            run.x_pred[j] = x.pack()
            run.P_pred[j] = P
            b = inp.bounds[j]
            omega_b = 0.5 * (gyro[b] + gyro[max(b - 1, 0)]) - x.bg - x.R.T @ self.Om
            run.omega_b[j] = omega_b
            if static[j - 1]:
                P = self.zupt_update(x, P, j, run)
            if np.isfinite(inp.gnss_z[j, 0]):
                P, _ = self.gnss_update(x, P, j, omega_b, run)
            if np.isfinite(inp.speed[j]) and not static[j - 1]:
                P, _ = self.wheel_update(x, P, j, omega_b, run)
                if (self.inp.has_steering and np.isfinite(inp.steer[j])) or (
                    use_yaw and np.isfinite(inp.yaw_rate[j])
                ):
                    P = self.yaw_rate_update(x, P, j, omega_b, run)
            if np.isfinite(inp.mag[j, 0]):
                P = self.mag_update(x, P, j, run)
            elif use_orient and np.isfinite(inp.imu_yaw[j]):
                P = self.orientation_update(x, P, j, run)
            run.x_post[j] = x.pack()
            run.P_post[j] = P
            if progress and j % 2000 == 0:
                progress(j)
        return run


def rts_smooth(run: FilterRun) -> tuple[np.ndarray, np.ndarray]:
    """RTS smoother over the forward pass: (x_smooth (M+1, 32), P_smooth (M+1, 20, 20))."""
    m = len(run.F)
    # gains for all epochs at once: C_j = P⁺_j Fᵀ (P⁻_{j+1})⁻¹  →  C_jᵀ = solve(P⁻_{j+1}, F P⁺_j)
    Ct = np.linalg.solve(run.P_pred[1:], run.F @ run.P_post[:-1])
    C = np.swapaxes(Ct, 1, 2)
    xs = run.x_post.copy()
    Ps = run.P_post.copy()
    for j in range(m - 1, -1, -1):
        d = boxminus(xs[j + 1], run.x_pred[j + 1])
        st = State.unpack(run.x_post[j])
        st.inject(C[j] @ d)
        xs[j] = st.pack()
        Ps[j] = run.P_post[j] + C[j] @ (Ps[j + 1] - run.P_pred[j + 1]) @ C[j].T
    return xs, Ps
