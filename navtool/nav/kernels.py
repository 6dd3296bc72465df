"""Compiled forward pass of the error-state EKF and the RTS backward pass (numba).

The same equations as ``navtool.nav.ekf`` (its docstring has the model and the sources),
written on flat arrays so numba can compile them: the packed state ``x`` (38) is
p 0:3, v 3:6, R_nb 6:15 (row-major), b_a 15:18, b_g 18:21, k 21, s 22, R_vb 23:32,
l_imu 32:35 and l_ant 35:38 (IMU and antenna positions in the vehicle frame, m), the
GNSS time offset 38 (s added to the fix stamps, on top of the one applied before the filter),
the yaw-rate scale error of the gyro 39 (relative: the rate measured about the vehicle's
vertical axis is (1 + s_g) × the true one) and the receiver's time-correlated position error
40:43 (ENU, m; first-order Gauss–Markov).
Why numba: the filter is sequential (one 20-state update per epoch, 36 000 epochs per hour);
in plain numpy each epoch costs ~170 µs of interpreter overhead, compiled ~10 µs.
Without numba (``NAVTOOL_NO_JIT=1`` or not installed) the same functions run as Python.
One file on purpose, although long: numba's cache keys a compiled kernel by its own file's
source only, so a kernel calling into another file would keep stale machine code after that
file changed (and the shipped archive's staleness check, ``navtool.jit.stale_entries``, is per
file); the RTS pass must also run the forward pass's own prediction code to give its bits.
"""

from __future__ import annotations

import math

import numpy as np

from navtool.jit import njit

NX = 31  # error states with the GNSS error states; without them (their default) 28
NS = 43  # packed state length (40 without the GNSS error states)
NX0, NS0 = 28, 40
TAU = 26  # error-state index of the GNSS time offset (packed: 38)
SG = 27  # error-state index of the gyro's yaw-rate scale error (packed: 39)
GM = 28  # error-state index of the GNSS receiver's correlated position error (packed: 40:43)
# the kernels take their sizes from the arrays they are given: a filter without the GNSS error
# states runs on 27 × 27 covariances (20 % less work than carrying three idle states)
# measurement kinds, in FilterRun order
# KINDS in navtool.nav.ekf: gnss, wheel, yaw_rate, mag, orientation, zupt, nhc, gnss_vel,
# height
GNSS, WHEEL, YAW, MAG, ORIENT, ZUPT, NHC, GVEL, HGT = 0, 1, 2, 3, 4, 5, 6, 7, 8
PITCH_HOLD_S = 0.25  # s: a suspension settles after a bump in about this
NK = 9
# with GNSS fixes in the last minute the heading is observable from the track, and a
# magnetometer's error is a bias of degrees (the car's own iron, local disturbances) that its
# 1 Hz updates, treated as white, would average into the heading: it aids only beyond that
MAG_HOLDOFF_S = 60.0
REACQUIRE_S = 3.0  # s without an accepted fix after which the next one re-anchors (no Huber)
REFUSED_RUN = 3  # fixes refused in a row after which a causal pass re-anchors on the next


@njit(cache=True)
def _mm_to(a, b, o):
    """o = a @ b by loops, into ``o`` (an array or a view of one: no allocation): for the
    3×3 and n×3 products of the filter, numba's BLAS call costs more than the arithmetic
    (170 ns against 70 ns for 3×3). Every product of the filter sums in this order."""
    n, k = a.shape
    m = b.shape[1]
    for i in range(n):
        for c in range(m):
            acc = 0.0
            for q in range(k):
                acc += a[i, q] * b[q, c]
            o[i, c] = acc


@njit(cache=True)
def _mm(a, b):
    """a @ b (``_mm_to`` into a new array)."""
    o = np.empty((a.shape[0], b.shape[1]))
    _mm_to(a, b, o)
    return o


@njit(cache=True)
def _mv_to(a, v, o):
    """o = a @ v by loops (see ``_mm_to``)."""
    n, k = a.shape
    for i in range(n):
        acc = 0.0
        for q in range(k):
            acc += a[i, q] * v[q]
        o[i] = acc


@njit(cache=True)
def _mv(a, v):
    """a @ v (``_mv_to`` into a new array)."""
    o = np.empty(a.shape[0])
    _mv_to(a, v, o)
    return o


@njit(cache=True)
def _skew_to(v, s):
    """[v]× into the 3×3 ``s`` (the same entries as ``skew``)."""
    s[0, 0] = s[1, 1] = s[2, 2] = 0.0
    s[0, 1], s[0, 2] = -v[2], v[1]
    s[1, 0], s[1, 2] = v[2], -v[0]
    s[2, 0], s[2, 1] = -v[1], v[0]


@njit(cache=True)
def _imu_to_origin_to(x, Rvb, o):
    """o ← R_vbᵀ (−l_imu): the IMU → vehicle-origin (rear axle) lever in the body frame."""
    for i in range(3):
        acc = 0.0
        for q in range(3):
            acc += Rvb[q, i] * -x[32 + q]
        o[i] = acc


@njit(cache=True)
def _cross_to(a, b, o):
    """o = a × b (the same operations as ``cross``)."""
    o[0] = a[1] * b[2] - a[2] * b[1]
    o[1] = a[2] * b[0] - a[0] * b[2]
    o[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _mat3_to(x, o, m):
    """The row-major 3×3 matrix x[o : o + 9] copied into ``m``."""
    for i in range(3):
        for c in range(3):
            m[i, c] = x[o + 3 * i + c]


@njit(cache=True)
def skew(v):
    s = np.zeros((3, 3))
    s[0, 1], s[0, 2] = -v[2], v[1]
    s[1, 0], s[1, 2] = v[2], -v[0]
    s[2, 0], s[2, 1] = -v[1], v[0]
    return s


@njit(cache=True)
def _rodrigues9(x, y, z):
    """exp([φ]×) for φ = (x, y, z): its nine entries row by row, as a tuple (no allocation:
    the preintegration calls it once per IMU sample, the filter's state update twice)."""
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return (
        1.0 - b * (y * y + z * z),
        -a * z + b * x * y,
        a * y + b * x * z,
        a * z + b * x * y,
        1.0 - b * (x * x + z * z),
        -a * x + b * y * z,
        -a * y + b * x * z,
        a * x + b * y * z,
        1.0 - b * (x * x + y * y),
    )


@njit(cache=True)
def _rodrigues(x, y, z, r):
    """exp([φ]×) into the 3×3 ``r``."""
    e = _rodrigues9(x, y, z)
    r[0, 0], r[0, 1], r[0, 2] = e[0], e[1], e[2]
    r[1, 0], r[1, 1], r[1, 2] = e[3], e[4], e[5]
    r[2, 0], r[2, 1], r[2, 2] = e[6], e[7], e[8]


@njit(cache=True)
def exp3(phi):
    r = np.empty((3, 3))
    _rodrigues(phi[0], phi[1], phi[2], r)
    return r


@njit(cache=True)
def log3(r):
    c = min(max((r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    th = math.acos(c)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if th < 1e-8:
        return 0.5 * w
    return th / (2.0 * math.sin(th)) * w


@njit(cache=True)
def cross(a, b):
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@njit(cache=True)
def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def inject(x, dx):
    """x ⊞ dx in place: vectors added, the attitude and mounting rotated on the left by
    exp(δθ) (``boxminus`` is its inverse). Element loops: numba's slice expressions
    (``x[0:3] += dx[0:3]``) and small temporaries cost ~1 µs a call, as much as the rest of
    a scalar update (the same operations, the same bits)."""
    for i in range(6):
        x[i] += dx[i]
    _rotate_left(_rodrigues9(dx[6], dx[7], dx[8]), x, 6)
    for i in range(6):
        x[15 + i] += dx[9 + i]
    x[21] += dx[15]
    x[22] += dx[16]
    _rotate_left(_rodrigues9(dx[17], dx[18], dx[19]), x, 23)
    for i in range(6):
        x[32 + i] += dx[20 + i]
    x[38] += dx[26]
    x[39] += dx[SG]
    if dx.shape[0] > NX0:
        for i in range(3):
            x[40 + i] += dx[28 + i]


@njit(cache=True)
def _rotate_left(e, x, o):
    """The row-major 3×3 matrix M = x[o : o + 9] ← r M, r given by its nine entries ``e``
    (``_rodrigues9``), summed in ``_mm_to``'s order; column by column, so in place."""
    for c in range(3):
        a0, a1, a2 = x[o + c], x[o + 3 + c], x[o + 6 + c]
        for i in range(3):
            acc = 0.0
            acc += e[3 * i] * a0
            acc += e[3 * i + 1] * a1
            acc += e[3 * i + 2] * a2
            x[o + 3 * i + c] = acc


@njit(cache=True)
def boxminus(a, b):
    d = np.zeros(NX if a.shape[0] > NS0 else NX0)
    d[0:6] = a[0:6] - b[0:6]
    d[6:9] = log3(_mm(a[6:15].reshape(3, 3), b[6:15].reshape(3, 3).T))
    d[9:17] = a[15:23] - b[15:23]
    d[17:20] = log3(_mm(a[23:32].reshape(3, 3), b[23:32].reshape(3, 3).T))
    d[20:26] = a[32:38] - b[32:38]
    d[26] = a[38] - b[38]
    d[SG] = a[39] - b[39]
    if a.shape[0] > NS0:
        d[28:31] = a[40:43] - b[40:43]
    return d


@njit(cache=True)
def gravity(p, gp, o):
    """Normal gravity in the origin's ENU frame at the position ``p``, into ``o``;
    gp = (g0, dg/dh, dg/dn, R_N, R_M)."""
    e, n, u = p[0], p[1], p[2]
    h = u + 0.5 * (e * e / gp[3] + n * n / gp[4])
    g = gp[0] + gp[1] * h + gp[2] * n
    o[0], o[1], o[2] = -g * e / gp[3], -g * n / gp[4], -g


@njit(cache=True)
def gyro_error(x, w, bg, du):
    """What the gyro adds to the true body rate at the measured rate ``w`` (rad/s), into
    ``bg``: the bias plus the yaw-rate scale error, s_g (u·w) u with u the vehicle's vertical
    axis in the body frame (row 2 of R_vb). A scale error acts on the rate about that axis
    only: a ground vehicle's large rates are its turns, where 0.3 % is a degree per full turn
    (the scale factor states of GNSS/INS filters, e.g. Shin 2005, "Estimation techniques for
    low-cost inertial navigation", §5.2, of which a car observes this one). ``du`` gets
    u (u·w), the error's derivative with respect to s_g."""
    s = x[29] * w[0] + x[30] * w[1] + x[31] * w[2]
    for i in range(3):
        du[i] = s * x[29 + i]
        bg[i] = x[18 + i] + x[39] * du[i]


# scratch of ``propagate``: 3×3 matrices and 3-vectors, allocated once per pass
W3, V3 = 5, 12


@njit(cache=True)
def propagate(x, j, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, Wm, lin_a, lin_g, gp, Om, F, M, V):
    """Advance the packed state over interval j in place, and fill ``F`` (15 × 16) with F's
    first 15 rows and columns (position, velocity, attitude, biases: the rest of F is the
    identity, apart from the Gauss–Markov decay applied by the caller) and, as column 15, the
    column of the gyro scale error (the bias columns times u (u·ω̄), ω̄ = ``Wm[j]`` the
    interval's mean measured rate: the scale error is a bias of s_g u (u·ω̄) over the
    interval). ``M`` (``W3`` × 3 × 3) and ``V`` (``V3`` × 3): scratch. Element loops into
    scratch instead of numpy expressions (each a temporary: ~45 allocations per call, a
    third of its time), the same operations in the same order: the same bits."""
    bg, dsg, dba, dbg, phi, dv, dp, g, c, Rdv, Rdp, w = (
        V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7], V[8], V[9], V[10], V[11]
    )  # fmt: skip
    E, dR, Ri, Rm, Rj = M[0], M[1], M[2], M[3], M[4]
    gyro_error(x, Wm[j], bg, dsg)
    for i in range(3):
        dba[i] = x[15 + i] - lin_a[j, i]
        dbg[i] = bg[i] - lin_g[j, i]
    _mv_to(JR[j], dbg, phi)
    _rodrigues(phi[0], phi[1], phi[2], E)
    _mm_to(dR0[j], E, dR)
    _mv_to(Jva[j], dba, c)
    _mv_to(Jvg[j], dbg, w)
    for i in range(3):
        dv[i] = dv0[j, i] + c[i] + w[i]
    _mv_to(Jpa[j], dba, c)
    _mv_to(Jpg[j], dbg, w)
    for i in range(3):
        dp[i] = dp0[j, i] + c[i] + w[i]
    _mat3_to(x, 6, Ri)
    Tj = T[j]
    gravity(x[0:3], gp, g)
    _cross_to(Om, x[3:6], c)
    _mv_to(Ri, dv, Rdv)
    _mv_to(Ri, dp, Rdp)
    for i in range(3):
        a = g[i] - 2.0 * c[i]
        p, v = x[i], x[3 + i]
        x[i] = p + v * Tj + Rdp[i] + 0.5 * a * Tj * Tj
        x[3 + i] = v + Rdv[i] + a * Tj
        w[i] = -Om[i] * Tj
    _rodrigues(w[0], w[1], w[2], E)
    _mm_to(E, Ri, Rm)
    _mm_to(Rm, dR, Rj)
    for i in range(3):
        for k in range(3):
            x[6 + 3 * i + k] = Rj[i, k]
    F[:, :] = 0.0
    for i in range(15):
        F[i, i] = 1.0
    for i in range(3):
        F[i, 3 + i] = Tj
    _skew_to(Rdp, E)
    for i in range(3):
        for k in range(3):
            F[i, 6 + k] = -E[i, k]
    _mm_to(Ri, Jpa[j], F[0:3, 9:12])
    _mm_to(Ri, Jpg[j], F[0:3, 12:15])
    _skew_to(Rdv, E)
    for i in range(3):
        for k in range(3):
            F[3 + i, 6 + k] = -E[i, k]
    _mm_to(Ri, Jva[j], F[3:6, 9:12])
    _mm_to(Ri, Jvg[j], F[3:6, 12:15])
    _mm_to(Rj, JR[j], F[6:9, 12:15])
    _skew_to(Om, E)
    for i in range(3):
        for k in range(3):
            F[3 + i, 3 + k] -= 2.0 * E[i, k] * Tj
    for i in range(9):
        F[i, 15] = F[i, 12] * dsg[0] + F[i, 13] * dsg[1] + F[i, 14] * dsg[2]


@njit(cache=True)
def _inv_small(S, m, out):
    """Inverse of the leading m × m block of a small symmetric positive definite matrix S,
    into ``out``'s leading block: closed form up to 3×3 (the LAPACK call costs more than the
    arithmetic at this size), LAPACK beyond."""
    if m == 1:
        out[0, 0] = 1.0 / S[0, 0]
        return
    if m == 2:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        if det > 0.0:
            out[0, 0] = S[1, 1] / det
            out[1, 1] = S[0, 0] / det
            out[0, 1] = out[1, 0] = -S[0, 1] / det
            return
    if m == 3:
        a, b, c = S[0, 0], S[0, 1], S[0, 2]
        d, e, f = S[1, 1], S[1, 2], S[2, 2]
        A0, B0, C0 = d * f - e * e, c * e - b * f, b * e - c * d
        det = a * A0 + b * B0 + c * C0
        if det > 0.0:
            out[0, 0] = A0 / det
            out[0, 1] = out[1, 0] = B0 / det
            out[0, 2] = out[2, 0] = C0 / det
            out[1, 1] = (a * f - c * c) / det
            out[1, 2] = out[2, 1] = (b * c - a * e) / det
            out[2, 2] = (a * d - b * b) / det
            return
    Sm = np.empty((m, m))
    for i in range(m):
        for c in range(m):
            Sm[i, c] = S[i, c]
    Si = np.linalg.inv(Sm)
    for i in range(m):
        for c in range(m):
            out[i, c] = Si[i, c]


MMAX = 6  # the largest measurement (ZUPT: velocity and rate)
LEVER_HOLD_GAP_S = 2.0  # a GNSS gap this long holds the IMU lever arm (``forward``)


@njit(cache=True)
def _workspace(n):
    """``update``'s scratch for an n-state filter: (non-zero columns, H P, H P Hᵀ, S, S⁻¹,
    the gain transposed, δx, the states held as "consider" states), allocated once per
    pass."""
    return (
        np.empty(n, np.int64),
        np.empty((MMAX, n)),
        np.empty((MMAX, MMAX)),
        np.empty((MMAX, MMAX)),
        np.empty((MMAX, MMAX)),
        np.empty((MMAX, n)),
        np.empty(n),
        np.zeros(n, np.bool_),
    )


@njit(cache=True)
def update(x, P, r, H, R, gate, streak, kind, nis_out, j, counts, force, huber, ws):
    """Gated Kalman update of x and P in place; returns (P, accepted).

    ``huber`` > 0: a robust (Huber) update instead of a hard gate up to 5× the gate's
    Mahalanobis distance: beyond the distance ``huber`` the measurement covariance is inflated
    by d/huber, so its influence is bounded (Karlgaard & Schaub, "Huber-based divided
    difference filtering", JGCD 2007; the IRLS weight of Huber's M-estimator). Refused
    beyond ``gate[m + 6]`` (χ²'s 1 − 10⁻⁶ point: a gross outlier, multipath).
    Written as loops over H's non-zero columns (an update touches 3–12 of the ~28 states)
    and P's rows: no temporaries of P's size, a third of the dense products' operations;
    its small matrices in ``ws`` (``_workspace``), not allocated per call.
    P stays symmetric to rounding; ``forward`` symmetrizes it once per epoch."""
    nz, U, HPHt, S, Si, Kt, dx, cons = ws
    n = P.shape[0]
    m = r.shape[0]
    nnz = 0
    for c in range(n):
        for i in range(m):
            if H[i, c] != 0.0:
                nz[nnz] = c
                nnz += 1
                break
    # U = H P (m × n), from P's rows (P is symmetric): contiguous, so the loops vectorize
    for i in range(m):
        for a in range(n):
            U[i, a] = 0.0
    for i in range(m):
        for q in range(nnz):
            c = nz[q]
            h = H[i, c]
            for a in range(n):
                U[i, a] += h * P[c, a]
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for q in range(nnz):
                c = nz[q]
                acc += H[a, c] * U[b, c]
            HPHt[a, b] = acc
            S[a, b] = acc + R[a, b]
    _inv_small(S, m, Si)
    nis = 0.0
    for a in range(m):
        for b in range(m):
            nis += r[a] * Si[a, b] * r[b]
    # huber < 0: the robust gate without the down-weighting (a fix re-acquired after an
    # outage, see ``forward``)
    lim = gate[m + 6] if huber != 0.0 else gate[m]
    ok = force or nis <= lim or streak[kind] >= 10
    nis_out[j, kind, 0] = nis / m
    nis_out[j, kind, 1] = 1.0 if ok else 0.0
    if not ok:
        counts[kind, 1] += 1
        streak[kind] += 1
        return P, False
    streak[kind] = 0
    counts[kind, 0] += 1
    d = math.sqrt(nis)
    if huber > 0.0 and d > huber and not force:
        counts[kind, 2] += 1  # down-weighted
        w = d / huber
        for a in range(m):
            for b in range(m):
                S[a, b] = HPHt[a, b] + R[a, b] * w
        _inv_small(S, m, Si)
    # the gain, transposed (m × n): S⁻¹ H P (summed as ``_mm_to``)
    for i in range(m):
        for a in range(n):
            acc = 0.0
            for q in range(m):
                acc += Si[i, q] * U[q, a]
            Kt[i, a] = 0.0 if cons[a] else acc
    for a in range(n):
        dx[a] = 0.0
    for i in range(m):
        ri = r[i]
        for a in range(n):
            dx[a] += Kt[i, a] * ri
    inject(x, dx)
    # P − Kᵀᵀ U over the whole square (contiguous rows; the caller symmetrizes once per
    # epoch, ``symmetrize_pack``, instead of every update reading P's columns)
    # ``cons``: states held (Schmidt 1966, the consider filter): no gain, their own block
    # unchanged, their cross-covariance updated as the estimated states' (Joseph-exact for
    # this gain)
    for a in range(n):
        if cons[a]:
            for b in range(n):
                if not cons[b]:
                    acc = 0.0
                    for i in range(m):
                        acc += U[i, a] * Kt[i, b]
                    P[a, b] -= acc
            continue
        for i in range(m):
            k = Kt[i, a]
            for b in range(n):
                P[a, b] -= k * U[i, b]
    return P, True


@njit(cache=True)
def add_q(P, q1, q2, q3, T):
    """P += Q1 T + Q2 T² + Q3 T³ in place (the process noise of an interval of T s)."""
    T2, T3 = T * T, T * T * T
    n = P.shape[0]
    for a in range(n):
        for b in range(n):
            P[a, b] += q1[a, b] * T + q2[a, b] * T2 + q3[a, b] * T3


@njit(cache=True)
def f_block(F, A):
    """A (9 × 13) = F - I restricted to rows 0:9, columns 3:15 and the gyro scale column
    (A's last column, error state ``SG``): the only non-zero part of F - I (``propagate``)."""
    for i in range(9):
        for c in range(13):
            A[i, c] = F[i, 3 + c]
    for i in range(3, 9):
        A[i, i - 3] -= 1.0  # F's own identity on the v and θ diagonal falls in this block


@njit(cache=True)
def a_times(A, P, B):
    """B (9 × n) = (F - I) P, rows 0:9, for A from ``f_block``: loops over P's rows 3:15
    and ``SG`` (contiguous, so they vectorize; no copies of P's slices for a BLAS call)."""
    n = P.shape[1]
    B[:, :] = 0.0
    for i in range(9):
        for q in range(13):
            a = A[i, q]
            if a != 0.0:
                row = 3 + q if q < 12 else SG
                for c in range(n):
                    B[i, c] += a * P[row, c]


@njit(cache=True)
def propagate_cov(P, A, Pn, B):
    """Pn = F P Fᵀ for F = I + A (A from ``f_block``): P + AP + (AP)ᵀ + APAᵀ, ~10× fewer
    operations than the dense product, and B = AP's rows 0:9 (F P = P + B there, which the
    smoother needs too)."""
    a_times(A, P, B)
    Pn[:, :] = P
    add_propagation(Pn, B, A)


@njit(cache=True)
def add_propagation(Pn, B, A):
    """Pn ← Pn + B + Bᵀ + B Aᵀ (rows and columns 0:9) for B = A P from ``a_times``: F P Fᵀ
    in place when Pn is P itself (the forward pass; B is computed before P changes). Element
    loops, not numba's slice expressions (``Pn[0:9, :] += B``: temporaries, half of the
    propagation's time); the same operations in the same order, so the same bits."""
    n = Pn.shape[0]
    for i in range(9):
        for c in range(n):
            Pn[i, c] += B[i, c]
    for r in range(n):
        for i in range(9):
            Pn[r, i] += B[i, r]
    for i in range(9):  # + (AP)Aᵀ over A's columns 3:15, summed as ``_mm`` does
        for c in range(9):
            acc = 0.0
            for q in range(12):
                acc += B[i, 3 + q] * A[c, q]
            Pn[i, c] += acc
    for i in range(9):
        for c in range(9):
            Pn[i, c] += B[i, SG] * A[c, 12]


@njit(cache=True)
def decay(P, phi):
    """Rows and columns of the Gauss–Markov GNSS error states scaled by φ = exp(−T/τ): with
    F = (I + D)(I + A), D = diag(φ − 1) on those states (A has no rows there), this turns
    (I + A) P (I + A)ᵀ into F P Fᵀ."""
    for i in range(GM, GM + 3):
        for c in range(P.shape[0]):
            P[i, c] *= phi
            P[c, i] *= phi


RUN_DRIFT_M, RUN_DRIFT_MPS = 1.0, 2.0  # how far a tracking filter drifts between fixes
FIX_JUMP_SIGMAS = 5.0  # a re-acquired fix this many σ off the one before it is an outlier
FIX_JUMP_FLOOR_M = 1.0  # … and at least this far (RTK σ of a centimetre: a car's jitter)


@njit(cache=True)
def _fix_jumps(gz, gcov, t_ep, j, k, v_ant, P) -> bool:
    """Whether fix ``j`` moved from fix ``k`` (an earlier epoch) by more than the vehicle
    did: their difference against the antenna's velocity × the time between them, beyond
    ``FIX_JUMP_SIGMAS`` σ of both fixes' covariance and the velocity's (at least
    ``FIX_JUMP_FLOOR_M``)."""
    dt = t_ep[j] - t_ep[k]
    e2 = 0.0
    var = 0.0
    for i in range(3):
        e = gz[j, i] - gz[k, i] - v_ant[i] * dt
        e2 += e * e
        var += gcov[j, i, i] + gcov[k, i, i] + P[3 + i, 3 + i] * dt * dt
    lim = max(FIX_JUMP_SIGMAS * math.sqrt(var), FIX_JUMP_FLOOR_M)
    return e2 > lim * lim


@njit(cache=True, nogil=True)
def forward(
    x0,
    P0,
    static,
    T,
    dR0,
    dv0,
    dp0,
    JR,
    Jva,
    Jvg,
    Jpa,
    Jpg,
    gyro_mean,
    lin_a,
    lin_g,
    t_ep,
    bounds,
    gyro,
    speed,
    steer,
    yaw_rate,
    body_v,
    alt_h,
    gz,
    gcov,
    gdt,
    gv,
    gvc,
    mag,
    imu_yaw,
    imu_R,
    gp,
    Om,
    q1,
    q2,
    q3,
    wheelbase,
    gate,
    gyro_sigma,
    decl,
    mag_norm,
    sig,
    flags,
    gm_tau,
    keep_cov,
    q_ext,
):
    """The forward pass. sig = (wheel σ, NHC σ, steering σ, yaw model σ, mag heading σ² ,
        ZUPT σ, orientation σ², Huber distances of the 1-, 2- and 3-D updates (wheel speed,
    no-sideslip, GNSS; 0: hard gate)); flags = (has_steering,
        use_wheel_yaw_rate, orientation mode: 0 off, 1 yaw, 2 full attitude, re-anchor after ten
        refused fixes, the no-sideslip constraint at every epoch (no wheel speed), a ground
        vehicle, alt_h on the fixes' vertical, wheel odometry in the log); body_v (M+1, 2):
        the odometry's measured left/up velocity (NaN: none);
        alt_h (M+1,): an aircraft's altimeter from its own origin (its odometry's or its
        barometer's height; NaN: none; sig[10] its σ);
        gm_tau: correlation time of the GNSS error states, s (0: none);
        keep_cov: the leading block of P⁺ stored per epoch (all of it for the smoother; 9 —
        position, velocity, attitude — for a causal pass, 30× less memory); q_ext (M+1, 9):
        process noise added to position, velocity and attitude at each epoch (an IMU gap
        bridged by interpolation: ``Ekf.run``), zeros otherwise."""
    m = len(T)
    nx, ns = P0.shape[0], x0.shape[0]
    x_post = np.zeros((m + 1, ns))
    kc = min(keep_cov, nx)
    # P⁺ as its lower triangle (``pack_tril``): half the memory of the square matrices, the
    # largest array of a long log (8 h: 1.1 GB instead of 2.1 GB). The predicted states and
    # F - I are not stored: the smoother recomputes them from x⁺ (``rts``), bit for bit
    P_post = np.zeros((m + 1, kc * (kc + 1) // 2))
    # the prediction covariance is not stored (it is 8 bytes × 26² per epoch): the smoother
    # recomputes it from P⁺, F - I and Q; only the diagonal re-opening below is kept (it
    # touches position, velocity and attitude: 9 columns)
    Qadd = q_ext.copy()
    omega = np.zeros((m + 1, 3))
    nis = np.full((m + 1, NK, 2), np.nan)
    counts = np.zeros((NK, 3), np.int64)  # used, rejected, disturbed
    streak = np.zeros(NK, np.int64)
    # the measurement kinds as run-time integers: passed as literals, each would compile its
    # own copy of ``update`` (eight copies: 20 s of the first run's compile time)
    kid = np.arange(NK)
    rej_gnss = np.zeros(m + 1, np.bool_)
    t_gnss = -1e18  # last accepted fix
    t_seen = -1e18  # last fix at all
    t_reacq = -1e18  # last re-acquisition after an outage
    j_ok = -1  # the last fix applied (accepted or forced): its epoch
    j_pend = -1  # the last fix refused, for the next refused one to agree with
    x = x0.copy()
    P = P0.copy()
    x_post[0] = x
    veh = kc < nx and nx >= 23  # a causal pass: store the vehicle's pose covariance
    Tv = np.zeros((9, 15))
    Uv = np.zeros((9, 15))
    if veh:
        vehicle_pack(P, x, P_post[0], Tv, Uv)
    else:
        pack_tril(P, kc, P_post[0])
    mag_incl = np.nan
    has_steer, use_yaw, orient = flags[0] != 0, flags[1] != 0, flags[2]
    # the first pass may re-open the state after ten refused fixes (a bad start); the
    # iterations, started from the smoothed initial state, never do: a re-opening is a step
    # the smoother keeps
    reanchor = flags[3] != 0
    # a ground vehicle without wheel speed: the no-sideslip constraint alone at every epoch
    # (lateral and vertical velocity ~0 in the vehicle frame: the main aid of a car between
    # fixes; Dissanayake et al., IEEE T-RA 17(5), 2001)
    nhc_always = flags[4] != 0
    # a ground vehicle: its odometry's sideways and vertical velocity are zero where not
    # measured (the constraint); an aircraft's or a hand's are unknown
    ground = flags[5] != 0
    # the standstills are the IMU's alone (no wheel odometry to read zero): flags[7]
    rest_from_imu = flags.shape[0] > 7 and flags[7] == 0
    huber = sig[9]  # 3-D (GNSS); sig[7], sig[8]: 1-D and 2-D (wheel speed, no-sideslip)
    # scratch, allocated once (numba allocates every temporary array on the heap: ~30 ns
    # each, and an epoch written with numpy expressions makes a few hundred)
    F, Mw, Vw = np.empty((15, 16)), np.empty((W3, 3, 3)), np.empty((V3, 3))
    A, B = np.empty((9, 13)), np.empty((9, nx))
    R, Rvb, Rbn, T3 = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    w_m, bg, dsg, om_b = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    lb, v_rear, vv, t3, u3 = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    H3 = np.empty((3, nx))
    H1, H2 = np.empty((1, nx)), np.empty((2, nx))
    r1, r2 = np.empty(1), np.empty(2)
    R1, R2 = np.empty((1, 1)), np.empty((2, 2))
    ws = _workspace(nx)
    cons = ws[7]
    gap_s, seen_fix = 0.0, False  # time since the last GNSS fix; one seen
    pitch_v = 0.0  # m/s: the rear axle's vertical speed of a pitching body, held (NHC)
    # the altimeter's origin in the state's height: 0 when alt_h is already on the fixes'
    # vertical (flags[6]), else its first sample's tie
    h_off = 0.0 if flags[6] != 0 else np.nan
    for j in range(1, m + 1):
        propagate(
            x, j - 1, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, gyro_mean, lin_a, lin_g, gp, Om,
            F, Mw, Vw,
        )  # fmt: skip
        Tj = T[j - 1]
        f_block(F, A)
        a_times(A, P, B)
        add_propagation(P, B, A)  # F P Fᵀ in place (``propagate_cov``)
        if gm_tau > 0.0:
            phi = math.exp(-Tj / gm_tau)
            decay(P, phi)
            x[40:43] *= phi
        add_q(P, q1, q2, q3, Tj)
        if q_ext[j, 0] > 0.0 or q_ext[j, 3] > 0.0 or q_ext[j, 8] > 0.0:
            for i in range(9):
                P[i, i] += q_ext[j, i]
        # in a GNSS gap the IMU's lever arm of a car with wheel speed is held (a consider
        # state): without fixes it and the heading form a nearly unobservable pair in turns,
        # and the wheel and no-sideslip updates walked it 0.4 m sideways while the heading
        # turned 16° in 1.5 s (a parking lot). Without wheels the no-sideslip constraint is
        # all that holds the INS and needs the lever free (the RTK car: causal 2.5 → 3.1 %)
        # (a gap after fixes only: a log without GNSS keeps it free, its lever found from
        # the wheels and the accelerometer alone — the Husky ended 36 m from its start held,
        # 14 m free, as its fixes say)
        gap_s = 0.0 if not math.isnan(gz[j, 0]) else gap_s + Tj
        seen_fix = seen_fix or not math.isnan(gz[j, 0])
        held = seen_fix and gap_s > LEVER_HOLD_GAP_S and not nhc_always
        for i in range(20, 23):
            cons[i] = held
        if reanchor and streak[GNSS] >= 10 and not math.isnan(gz[j, 0]):
            # ten fixes in a row refused: the filter, not the receiver, is wrong (a bad
            # initial heading, a long outage). Position, velocity and heading are re-opened
            # (as process noise of this interval, so the smoother stays consistent) and the
            # fix re-anchors them instead of being forced on an overconfident state.
            for i in range(3):
                Qadd[j, i] += gcov[j, i, i] + 25.0
                Qadd[j, 3 + i] += 4.0
                P[i, i] += gcov[j, i, i] + 25.0
                P[3 + i, 3 + i] += 4.0
            Qadd[j, 8] += math.radians(30.0) ** 2
            P[8, 8] += math.radians(30.0) ** 2
        b = bounds[j]
        _mat3_to(x, 6, R)
        b1 = max(b - 1, 0)
        for i in range(3):
            w_m[i] = 0.5 * (gyro[b, i] + gyro[b1, i])
        gyro_error(x, w_m, bg, dsg)  # ∂ω/∂s_g = -dsg, as ∂ω/∂b_g = -I
        _mv_to(R.T, Om, om_b)
        for i in range(3):
            om_b[i] = w_m[i] - bg[i] - om_b[i]
        omega[j] = om_b
        if static[j - 1]:  # standstill: rear axle at rest, no rotation
            H = np.zeros((6, nx))
            # the zero rate is the bias alone (no s_g column: at a true standstill its
            # factor, the measured rate, is noise, and a turn on the spot that passed for a
            # standstill would otherwise be taken for a scale error)
            for i in range(3):
                H[i, 3 + i] = 1.0
                H[3 + i, 12 + i] = -1.0
            w = gyro_mean[j - 1] - x[18:21] - _mv(R.T, Om)
            r = np.zeros(6)
            r[0:3] = -x[3:6]
            r[3:6] = -w
            cnt = max(bounds[j] - bounds[j - 1], 1)
            sg = max(gyro_sigma / math.sqrt(cnt), 1e-5)
            Rm = np.zeros((6, 6))
            for i in range(3):
                Rm[i, i] = sig[5] ** 2
                Rm[3 + i, 3 + i] = sg * sg
            if rest_from_imu and streak[kid[ZUPT]] > 9:
                # a rest found by the IMU alone (no wheels) refused for a speed the filter is
                # sure of (beyond 2 m/s and 3 σ) is a smooth cruise, not a stop: not forced
                # after ten refusals (forced, a 5 s cruise at 8.6 m/s in an outage, taken for a
                # stop, stood the car still while it drove 45 m, and the smoother bent the
                # whole drive to it: 116 m). A stop the filter's drift keeps refusing is still
                # forced (the RTK car's, in its masked windows)
                vn2 = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
                if vn2 > 4.0 and vn2 > 9.0 * (P[3, 3] + P[4, 4] + P[5, 5]):
                    streak[kid[ZUPT]] = 9
            P, _ = update(x, P, r, H, Rm, gate, streak, kid[ZUPT], nis, j, counts, False, 0.0, ws)
        if not math.isnan(gz[j, 0]):
            R = x[6:15].reshape(3, 3).copy()
            Rvb = x[23:32].reshape(3, 3).copy()
            L_ant = x[35:38] - x[32:35]  # IMU → antenna, vehicle frame
            Lb = _mv(Rvb.T, L_ant)
            RL = _mv(R, Lb)
            v_ant = x[3:6] + _mv(R, cross(om_b, Lb))
            dt_g = gdt[j] + x[38]
            h = x[0:3] + RL + v_ant * dt_g
            H = np.zeros((3, nx))
            for i in range(3):
                H[i, i] = 1.0
                if nx > NX0:
                    h[i] += x[40 + i]
                    H[i, GM + i] = 1.0
                H[i, 3 + i] = dt_g
                H[i, TAU] = v_ant[i]
            H[:, 6:9] = -skew(RL)
            RRvb = _mm(R, Rvb.T)
            H[:, 17:20] = _mm(RRvb, skew(L_ant))
            H[:, 20:23] = -RRvb
            H[:, 23:26] = RRvb
            # the first fix after a GNSS outage re-anchors: its large innovation is the drift
            # of the outage, not an outlier (a Huber weight, or refusals until ten in a row,
            # let the error linger for seconds after every outage)
            # an outage: no fix at all for a while (not a run of refused ones: a bad start is
            # the re-anchoring's business above), and not the log's first fix
            gap = t_ep[j] - t_seen
            reacq = huber > 0.0 and REACQUIRE_S < gap < 1e17 and t_seen == t_gnss
            if reacq:
                t_reacq = t_ep[j]
            # the fixes of the first seconds after it too: one forced update moves a state
            # whose covariance is far too small only part of the way
            reacq = reacq or (huber > 0.0 and t_ep[j] - t_reacq < REACQUIRE_S)
            t_seen = t_ep[j]
            r_g = gz[j] - h
            P, ok = update(
                x,
                P,
                r_g,
                H,
                gcov[j].copy(),
                gate,
                streak,
                kid[GNSS],
                nis,
                j,
                counts,
                False,
                -huber if reacq else huber,
                ws,
            )
            # a run of refusals in a causal pass: the covariance is too small for the error
            # it carries; re-anchored as after an outage (opened by the innovation)
            run_ = reanchor and not ok and not reacq and streak[kid[GNSS]] >= REFUSED_RUN
            if run_:
                # ... an error the filter can have come by since its last accepted fix: a
                # few metres per second at most, not a receiver's multipath burst (three
                # fixes 10 m off among good ones: the causal path jumped 10 m to them)
                e2 = r_g[0] ** 2 + r_g[1] ** 2 + r_g[2] ** 2
                lim = RUN_DRIFT_M + 3.0 * math.sqrt(gcov[j, 0, 0] + gcov[j, 1, 1] + gcov[j, 2, 2])
                lim += RUN_DRIFT_MPS * (t_ep[j] - t_gnss)
                run_ = e2 <= lim * lim
            if run_:
                gap = max(t_ep[j] - t_gnss, 1e-3)
            if not ok and reacq and j_ok >= 0 and t_ep[j_ok] >= t_reacq:
                # a fix of the re-acquisition that disagrees with the one applied before it
                # is an outlier, not the outage's drift: consecutive fixes after an outage
                # are offset from the prediction alike, and move apart as the vehicle does
                # (a 33 m outlier 2.6 s after an outage was forced in: the causal path
                # jumped 33 m and back, the smoother was pulled 11 m and then refused
                # every later fix)
                reacq = not _fix_jumps(gz, gcov, t_ep, j, j_ok, v_ant, P)
            elif not ok and (reacq or run_):
                # nothing applied since the outage (or since the refusals began): forced
                # only when the refused fix before it agrees, so that the one forced is not
                # an outlier (the first fix after an outage 25 m off: the smoother took it
                # and refused the next 90; a causal pass re-anchored on it). The re-anchoring
                # waits one fix.
                since = t_reacq if reacq else t_gnss
                agree = (
                    j_pend >= 0
                    and t_ep[j_pend] >= since
                    and not _fix_jumps(gz, gcov, t_ep, j, j_pend, v_ant, P)
                )
                if not agree:
                    reacq = run_ = False
                elif reacq and rej_gnss[j_pend]:
                    # the fix held back agreed with this one: not an outlier, only unused (not
                    # counted as refused: after every outage a "rejected" first fix, and the
                    # gap reported as rejections)
                    counts[kid[GNSS], 1] -= 1
                    rej_gnss[j_pend] = False
                    nis[j_pend, kid[GNSS], 0] = np.nan
                    nis[j_pend, kid[GNSS], 1] = np.nan
            if not ok and (reacq or run_):
                # refused against a covariance the outage left too small. A causal pass
                # (re-anchoring) opens it by the innovation itself, as process noise of this
                # interval, and applies the fix; a smoothing pass applies it as it is, so the
                # smoother carries the outage's drift back into the outage (opened, the
                # covariance would end the outage in a step instead)
                counts[kid[GNSS], 1] -= 1
                streak[kid[GNSS]] -= 1
                if reanchor:
                    dv2 = (r_g[0] ** 2 + r_g[1] ** 2 + r_g[2] ** 2) / max(gap, 1.0) ** 2
                    for i in range(3):
                        q = r_g[i] ** 2 + gcov[j, i, i]
                        Qadd[j, i] += q
                        P[i, i] += q
                        Qadd[j, 3 + i] += dv2
                        P[3 + i, 3 + i] += dv2
                P, ok = update(
                    x, P, r_g, H, gcov[j].copy(), gate, streak, kid[GNSS], nis, j, counts,
                    not reanchor, -huber, ws,
                )  # fmt: skip
            if not ok:
                rej_gnss[j] = True
                j_pend = j
            else:
                t_gnss = t_ep[j]
                j_ok = j
        if not math.isnan(gv[j, 0]):
            # receiver (Doppler) velocity of the antenna: v + R (ω × L_b)
            R = x[6:15].reshape(3, 3).copy()
            Rvb = x[23:32].reshape(3, 3).copy()
            L_ant = x[35:38] - x[32:35]
            Lb = _mv(Rvb.T, L_ant)
            wL = _mv(R, cross(om_b, Lb))
            H = np.zeros((3, nx))
            for i in range(3):
                H[i, 3 + i] = 1.0
            H[:, 6:9] = -skew(wL)
            H[:, 12:15] = _mm(R, skew(Lb))
            for i in range(3):
                H[i, SG] = H[i, 12] * dsg[0] + H[i, 13] * dsg[1] + H[i, 14] * dsg[2]
            RwRvb = _mm(_mm(R, skew(om_b)), Rvb.T)
            H[:, 17:20] = _mm(RwRvb, skew(L_ant))
            H[:, 20:23] = -RwRvb
            H[:, 23:26] = RwRvb
            r = gv[j] - (x[3:6] + wL)
            P, _ = update(
                x, P, r, H, gvc[j].copy(), gate, streak, kid[GVEL], nis, j, counts, False, 0.0, ws
            )
        if not math.isnan(alt_h[j]):
            # an aircraft's altimeter (its odometry's sonar or VIO height, its barometer's):
            # relative to its own origin, which its first sample ties to the state's height
            _mat3_to(x, 6, R)
            _mat3_to(x, 23, Rvb)
            _imu_to_origin_to(x, Rvb, lb)
            hz = x[2] + R[2, 0] * lb[0] + R[2, 1] * lb[1] + R[2, 2] * lb[2]
            if math.isnan(h_off) or streak[HGT] >= 9:
                # its first sample, or ten refused in a row: the altimeter's origin moved (a
                # VIO's reset, a sonar over a table), re-tied rather than forced
                h_off = alt_h[j] - hz
                streak[HGT] = 0
            else:
                H1[:, :] = 0.0
                H1[0, 2] = 1.0
                r1[0] = alt_h[j] - h_off - hz
                R1[0, 0] = sig[10] ** 2
                P, _ = update(x, P, r1, H1, R1, gate, streak, kid[HGT], nis, j, counts, False,
                              0.0, ws)  # fmt: skip
        has_speed = not math.isnan(speed[j])
        if (has_speed or nhc_always) and not static[j - 1]:
            # wheel speed (forward) and the non-holonomic constraint (no lateral/vertical
            # velocity at the rear axle) are gated apart: a skid-steer turn or a wrong lever arm
            # violates the constraint without making the speed wrong
            for part in range(0 if has_speed else 1, 2):
                # (into scratch: the same operations as the numpy expressions
                # R = x[6:15].reshape(3, 3), lb = R_vbᵀ (−l_imu), v_rear = v + R (ω × lb),
                # vv = R_vb Rᵀ v_rear and H's blocks A = R_vb Rᵀ, A [v_rear]×, R_vb [lb]×,
                # −[vv]×, −R_vb [ω]× R_vbᵀ, without their temporaries)
                _mat3_to(x, 6, R)
                _mat3_to(x, 23, Rvb)
                k = x[21]
                _imu_to_origin_to(x, Rvb, lb)  # IMU → rear axle, body frame
                _cross_to(om_b, lb, t3)
                _mv_to(R, t3, u3)
                for i in range(3):
                    v_rear[i] = x[3 + i] + u3[i]
                _mv_to(R.T, v_rear, t3)
                _mv_to(Rvb, t3, vv)
                H3[:, :] = 0.0
                _mm_to(Rvb, R.T, Rbn)  # A = R_vb R_nbᵀ
                for i in range(3):
                    for c in range(3):
                        H3[i, 3 + c] = Rbn[i, c]
                _skew_to(v_rear, T3)
                _mm_to(Rbn, T3, H3[:, 6:9])
                _skew_to(lb, T3)
                _mm_to(Rvb, T3, H3[:, 12:15])
                # (no s_g column: s_g ω × l is ~1 mm/s on a car, and on a skid-steer robot it
                # would let the scale absorb the no-sideslip model's error in turns)
                _skew_to(vv, T3)
                for i in range(3):
                    for c in range(3):
                        H3[i, 17 + c] = -T3[i, c]
                _skew_to(om_b, T3)
                _mm_to(Rvb, T3, Rbn)
                _mm_to(Rbn, Rvb.T, T3)
                for i in range(3):
                    for c in range(3):
                        H3[i, 20 + c] = -T3[i, c]
                if part == 0:
                    for c in range(nx):
                        H1[0, c] = H3[0, c] * k
                    H1[0, 15] = vv[0]
                    r1[0] = speed[j] - k * vv[0]
                    R1[0, 0] = sig[0] ** 2
                    P, _ = update(
                        x, P, r1, H1, R1, gate, streak, kid[WHEEL], nis, j, counts, False, sig[7],
                        ws,
                    )  # fmt: skip
                else:
                    # sideways and vertical: the odometry's measured velocity where it has
                    # one (an omnidirectional base, a drone: ``body_v``), else zero for a
                    # ground vehicle (the constraint), else nothing (a drone's forward-only
                    # odometry: it flies sideways and climbs)
                    ml, mu = body_v[j, 0], body_v[j, 1]
                    use_l = ground or not math.isnan(ml)
                    use_u = ground or not math.isnan(mu)
                    if not (use_l or use_u):
                        continue
                    if not (use_l and use_u):  # one row: a 1-D update
                        row = 1 if use_l else 2
                        meas = ml if use_l else mu
                        for c in range(nx):
                            H1[0, c] = H3[row, c]
                        r1[0] = (0.0 if math.isnan(meas) else meas) - vv[row]
                        R1[0, 0] = (sig[1] if math.isnan(meas) else sig[0]) ** 2
                        P, _ = update(
                            x, P, r1, H1, R1, gate, streak, kid[NHC], nis, j, counts, False,
                            sig[7], ws,
                        )  # fmt: skip
                        continue
                    for i in range(2):
                        for c in range(nx):
                            H2[i, c] = H3[1 + i, c]
                    r2[0] = (0.0 if math.isnan(ml) else ml) - vv[1]
                    r2[1] = (0.0 if math.isnan(mu) else mu) - vv[2]
                    R2[0, 1] = R2[1, 0] = 0.0
                    R2[0, 0] = (sig[1] if math.isnan(ml) else sig[0]) ** 2
                    R2[1, 1] = (sig[1] if math.isnan(mu) else sig[0]) ** 2
                    # a pitching body moves the rear axle's point of it up or down: the
                    # suspension, a driveway's lip (a car rolling off a kerb pivots about its
                    # front axle: at 0.17 rad/s, 0.5 m/s vertically at the rear); taken as
                    # 0.05 m/s, that drove the gyro's pitch bias 13 mdps off before an outage
                    # (the RTK car: 14 m along track over its 30 s)
                    # (at any rate: measured, a dead band of 0.03 rad/s lost on the RTK car.
                    # Without wheel speed only: with it the pitch matters less to the track,
                    # and a skid-steer robot's pitching over rough ground with a car's
                    # default wheelbase left its vertical constraint too weak: the Husky
                    # without GNSS ended 9 m further from its start)
                    # Held over a suspension's settling time (``PITCH_HOLD_S``): a bump's
                    # pitch leaves the body and the path apart for a few tenths of a second
                    # after its pitch rate is gone (the RTK car, 27 s into an outage: 0.39
                    # rad/s for 0.1 s, then 0.23 m/s vertically at 0.05 m/s of σ moved the
                    # causal position 6.6 m back along the track in one epoch)
                    if nhc_always and math.isnan(mu):
                        wy = Rvb[1, 0] * om_b[0] + Rvb[1, 1] * om_b[1] + Rvb[1, 2] * om_b[2]
                        pitch_v = max(abs(wy) * wheelbase, pitch_v * math.exp(-Tj / PITCH_HOLD_S))
                        R2[1, 1] += pitch_v * pitch_v
                    P, _ = update(
                        x, P, r2, H2, R2, gate, streak, kid[NHC], nis, j, counts, False, sig[8],
                        ws,
                    )  # fmt: skip
            steer_ok = has_steer and not math.isnan(steer[j])
            if steer_ok or (use_yaw and not math.isnan(yaw_rate[j])):
                _mat3_to(x, 23, Rvb)
                k = x[21]
                w_v = t3
                _mv_to(Rvb, om_b, w_v)
                H1[:, :] = 0.0
                _skew_to(w_v, T3)
                for i in range(3):
                    H1[0, 12 + i] = -Rvb[2, i]
                    H1[0, 17 + i] = -T3[2, i]
                H1[0, SG] = -(Rvb[2, 0] * dsg[0] + Rvb[2, 1] * dsg[1] + Rvb[2, 2] * dsg[2])
                if steer_ok:
                    d = steer[j] - x[22]
                    v = speed[j] / k
                    pred = v / wheelbase * math.tan(d)
                    H1[0, 15] = speed[j] / (k * k * wheelbase) * math.tan(d)
                    H1[0, 16] = v / wheelbase / math.cos(d) ** 2
                    s2 = (
                        gyro_sigma**2
                        + (v / wheelbase / math.cos(d) ** 2 * sig[2]) ** 2
                        + (sig[3] + 0.02 * abs(pred)) ** 2
                    )
                else:
                    pred = yaw_rate[j]
                    s2 = gyro_sigma**2 + (0.02 + 0.1 * abs(pred)) ** 2
                R1[0, 0] = s2
                r1[0] = pred - w_v[2]
                P, _ = update(
                    x, P, r1, H1, R1, gate, streak, kid[YAW], nis, j, counts, False, 0.0, ws
                )
        if not math.isnan(mag[j, 0]) and t_ep[j] - t_gnss > MAG_HOLDOFF_S:
            R = x[6:15].reshape(3, 3).copy()
            mb = mag[j]
            norm = math.sqrt(mb[0] ** 2 + mb[1] ** 2 + mb[2] ** 2)
            mn = _mv(R, mb)
            incl = math.atan2(-mn[2], math.hypot(mn[0], mn[1]))
            if mag_norm > 0 and abs(norm / mag_norm - 1.0) > 0.1:
                counts[MAG, 2] += 1
            elif not math.isnan(mag_incl) and abs(incl - mag_incl) > math.radians(5.0):
                counts[MAG, 2] += 1
            else:
                mag_incl = incl if math.isnan(mag_incl) else 0.99 * mag_incl + 0.01 * incl
                alpha = math.atan2(mn[0], mn[1])
                H = np.zeros((1, nx))
                H[0, 8] = -1.0
                r = np.array([wrap(decl - alpha)])
                P, _ = update(
                    x,
                    P,
                    r,
                    H,
                    np.full((1, 1), sig[4]),
                    gate,
                    streak,
                    kid[MAG],
                    nis,
                    j,
                    counts,
                    False,
                    0.0,
                    ws,
                )
        elif orient == 1 and not math.isnan(imu_yaw[j]):
            yaw = math.atan2(x[9], x[6])  # R[1,0], R[0,0]
            H = np.zeros((1, nx))
            H[0, 8] = 1.0
            r = np.array([wrap(imu_yaw[j] - yaw)])
            P, _ = update(
                x,
                P,
                r,
                H,
                np.full((1, 1), sig[6]),
                gate,
                streak,
                kid[ORIENT],
                nis,
                j,
                counts,
                False,
                0.0,
                ws,
            )
        elif orient == 2 and not math.isnan(imu_R[j, 0]):
            # R_meas = exp(δθ) R̂ (left perturbation, as ``inject``): r = log(R_meas R̂ᵀ)
            R = x[6:15].reshape(3, 3).copy()
            r = log3(_mm(imu_R[j].reshape(3, 3), R.T))
            H = np.zeros((3, nx))
            Rm = np.zeros((3, 3))
            for i in range(3):
                H[i, 6 + i] = 1.0
                Rm[i, i] = sig[6]
            P, _ = update(x, P, r, H, Rm, gate, streak, kid[ORIENT], nis, j, counts, False, 0.0, ws)
        x_post[j] = x
        if veh:
            symmetrize_pack(P, 0, P_post[j])
            vehicle_pack(P, x, P_post[j], Tv, Uv)
        else:
            symmetrize_pack(P, kc, P_post[j])
    return x_post, Qadd, P_post, omega, nis, counts, rej_gnss


@njit(cache=True, nogil=True)
def vehicle_pack(P, x, out, T, U):
    """The covariance of the vehicle's pose — rear-axle position, the IMU's velocity, the
    vehicle's attitude — packed (9 × 9 lower triangle) from the full P at state ``x``: the
    causal pass keeps only this per epoch. δp_v = δp − [R lb]× δθ + R R_vbᵀ ([u]× δm − δl),
    δθ_v = δθ − R R_vbᵀ δm (u = −l_imu, lb = R_vbᵀ u; see ``solutions._vehicle_covariances``,
    the same for the smoother's full covariances). T acts on the states 0:9 and 17:23; T and
    U (9 × 15) are scratch."""
    R = x[6:15].reshape(3, 3)
    Rvb = x[23:32].reshape(3, 3)
    u = np.empty(3)
    lb = np.empty(3)
    for i in range(3):
        u[i] = -x[32 + i]
    for i in range(3):
        lb[i] = Rvb[0, i] * u[0] + Rvb[1, i] * u[1] + Rvb[2, i] * u[2]
    a = np.empty(3)
    for i in range(3):
        a[i] = R[i, 0] * lb[0] + R[i, 1] * lb[1] + R[i, 2] * lb[2]
    M = np.empty((3, 3))  # R_nv = R R_vbᵀ
    for i in range(3):
        for c in range(3):
            M[i, c] = R[i, 0] * Rvb[c, 0] + R[i, 1] * Rvb[c, 1] + R[i, 2] * Rvb[c, 2]
    Su = skew(u)
    Sa = skew(a)
    T[:, :] = 0.0
    for i in range(3):
        T[i, i] = 1.0
        T[3 + i, 3 + i] = 1.0
        T[6 + i, 6 + i] = 1.0
        for c in range(3):
            T[i, 6 + c] = -Sa[i, c]
            T[i, 9 + c] = M[i, 0] * Su[0, c] + M[i, 1] * Su[1, c] + M[i, 2] * Su[2, c]
            T[i, 12 + c] = -M[i, c]
            T[6 + i, 9 + c] = -M[i, c]
    # U = T P_s, C = U Tᵀ over the states s = 0:9, 17:23
    for i in range(9):
        for b in range(15):
            sb = b if b < 9 else b + 8
            acc = 0.0
            for q in range(15):
                tq = T[i, q]
                if tq != 0.0:
                    acc += tq * P[q if q < 9 else q + 8, sb]
            U[i, b] = acc
    k = 0
    for i in range(9):
        for c in range(i + 1):
            acc = 0.0
            for b in range(15):
                acc += U[i, b] * T[c, b]
            out[k] = acc
            k += 1


@njit(cache=True, nogil=True)
def free_run(x0, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, Wm, lin_a, lin_g, gp, Om):
    """Unaided strapdown from x0 over every interval: packed states (M+1, ns)."""
    m = len(T)
    out = np.zeros((m + 1, x0.shape[0]))
    x = x0.copy()
    out[0] = x
    F, Mw, Vw = np.empty((15, 16)), np.empty((W3, 3, 3)), np.empty((V3, 3))
    for j in range(m):
        propagate(
            x, j, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, Wm, lin_a, lin_g, gp, Om, F, Mw, Vw
        )
        out[j + 1] = x
    return out


@njit(cache=True)
def _tri_inv(L, out):
    """Inverse of a lower-triangular matrix by forward substitution (n³/6 operations), row
    by row: row r of L⁻¹ is (e_r − Σ_k<r L[r, k] (row k of L⁻¹)) / L[r, r], contiguous
    row updates that vectorize (5× faster than walking the columns)."""
    n = L.shape[0]
    out[:, :] = 0.0
    for r in range(n):
        row = out[r]
        for k in range(r):
            lk = L[r, k]
            src = out[k]
            for c in range(k + 1):
                row[c] -= lk * src[c]
        d = 1.0 / L[r, r]
        for c in range(r):
            row[c] *= d
        row[r] = d


@njit(cache=True)
def symmetrize_pack(P, n, out):
    """P ← (P + Pᵀ)/2 in place (the rounding asymmetry of an epoch's updates removed) and
    ``pack_tril(P, n, out)``, in one pass over P."""
    N = P.shape[0]
    k = 0
    for a in range(N):
        for b in range(a):
            v = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = v
            P[b, a] = v
            if a < n:
                out[k] = v
                k += 1
        if a < n:
            out[k] = P[a, a]
            k += 1


@njit(cache=True)
def _cho_solve_vec(L, b):
    """(L Lᵀ)⁻¹ b for a lower-triangular L: forward then back substitution."""
    n = L.shape[0]
    z = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * z[k]
        z[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = z[i]
        for k in range(i + 1, n):
            s -= L[k, i] * z[k]
        z[i] = s / L[i, i]
    return z


@njit(cache=True)
def pack_tril(P, n, out):
    """The lower triangle of P's leading n × n block, row by row, into ``out``
    (n (n + 1) / 2): element (i, c), c ≤ i, at i (i + 1) / 2 + c."""
    k = 0
    for i in range(n):
        for c in range(i + 1):
            out[k] = P[i, c]
            k += 1


def warm_up() -> None:
    """Load one compiled kernel: numba sets up its target when the first one loads (~0.3 s,
    its typing and lowering registries), which a caller can have done on another thread
    while it reads the log."""
    try:
        unpack_tril(np.zeros(1), np.zeros((1, 1)))
    except Exception:  # noqa: BLE001, S110 - the first real kernel call reports any problem
        pass


@njit(cache=True)
def unpack_tril(v, out):
    """The symmetric matrix ``out`` (n × n) from its packed lower triangle ``v``."""
    n = out.shape[0]
    k = 0
    for i in range(n):
        for c in range(i + 1):
            out[i, c] = v[k]
            out[c, i] = v[k]
            k += 1


# The RTS backward pass (Rauch, Tung & Striebel 1965) in two halves that ``navtool.nav.smoother``
# runs on two cores: what step j needs of the filter alone (the prediction x⁻_{j+1}, P⁻_{j+1}
# and the gain), which every step has independently, and the recursion from step j + 1 to j.
# Both stay in this module: the prediction must be the forward pass's own compiled code (same
# functions, same operands: the same bits), and numba caches a kernel by its own file's source.


@njit(cache=True, nogil=True)
def rts_prepare(
    j0, j1, x_post, P_post, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, Wm, lin_a, lin_g, gp, Om,
    q1, q2, q3, Qadd, gm_tau, with_cov, XP, G, H, SL, PP,
):  # fmt: skip
    """The filter-only part of RTS steps j0 … j1 − 1, into row k = j − j0 of the buffers:
    XP[k] = x⁻_{j+1}, the prediction recomputed from x⁺_j, P⁺_j and the preintegrated
    interval exactly as the forward pass made it (so none of it is stored: an 8 h log, 350 MB
    less). With ``with_cov``: H[k] = C_jᵀ = (P⁻_{j+1})⁻¹ F_j P⁺_j (the gain, through the
    Cholesky factor of the symmetric positive definite prediction covariance, F_j = I + A_j
    applied sparsely), G[k] = C_j (contiguous), SL[k] = P⁻_{j+1} and PP[k] = P⁺_j unpacked:
    everything but the recursion's two products, which set the pace; without: G[k] = F_j P⁺_j
    and SL[k] = the Cholesky factor of P⁻_{j+1} (the states alone need only two triangular
    solves of a vector)."""
    nx = G.shape[1]
    Li = np.empty((nx, nx))
    Pp = np.empty((nx, nx))
    F, Mw, Vw = np.empty((15, 16)), np.empty((W3, 3, 3)), np.empty((V3, 3))
    A, B, S = np.empty((9, 13)), np.empty((9, nx)), np.empty((nx, nx))
    xp = np.empty(x_post.shape[1])
    FP = np.empty((nx, nx))
    for j in range(j0, j1):
        k = j - j0
        unpack_tril(P_post[j], Pp)
        Tj = T[j]
        xp[:] = x_post[j]  # → x⁻_{j+1}
        propagate(
            xp, j, T, dR0, dv0, dp0, JR, Jva, Jvg, Jpa, Jpg, Wm, lin_a, lin_g, gp, Om, F, Mw, Vw
        )
        f_block(F, A)
        propagate_cov(Pp, A, S, B)
        FP[:, :] = Pp
        for i in range(9):  # F P⁺ = P⁺ + B (element loops: see ``add_propagation``)
            for c in range(nx):
                FP[i, c] += B[i, c]
        if gm_tau > 0.0:
            phi = math.exp(-Tj / gm_tau)
            decay(S, phi)
            FP[GM : GM + 3, :] *= phi
            xp[40:43] *= phi
        add_q(S, q1, q2, q3, Tj)
        for i in range(9):
            S[i, i] += Qadd[j + 1, i]
        L = np.linalg.cholesky(S)
        XP[k] = xp
        if with_cov:
            _tri_inv(L, Li)
            Ct = Li.T @ (Li @ FP)
            H[k] = Ct
            G[k] = Ct.T
            SL[k] = S
            PP[k] = Pp
        else:
            G[k] = FP
            SL[k] = L


@njit(cache=True, nogil=True)
def rts_recurse(j0, j1, x_post, xs, P_post, XP, G, H, SL, PP, Pn, with_cov):
    """RTS steps j1 − 1 down to j0 from ``rts_prepare``'s buffers: x_j = x⁺_j ⊞ C_j (x_{j+1}
    ⊟ x⁻_{j+1}) into ``xs`` (which holds x_{j1} on entry); with ``with_cov`` also
    P_j = P⁺_j + C_j (P_{j+1} − P⁻_{j+1}) C_jᵀ, packed over P⁺_j in ``P_post`` (P⁺_j is last
    needed here), ``Pn`` carrying P_{j+1} in and P_{j0} out."""
    nx = Pn.shape[0]
    for j in range(j1 - 1, j0 - 1, -1):
        k = j - j0
        d = boxminus(xs[j + 1], XP[k])
        x = x_post[j].copy()
        if with_cov:
            C = G[k]
            inject(x, C @ d)
            np.add(PP[k], C @ (Pn - SL[k]) @ H[k], Pn)
            pack_tril(Pn, nx, P_post[j])
        else:
            # C d = (F P⁺)ᵀ S⁻¹ d by two triangular solves of a vector, O(n²) instead of the
            # gain's O(n³) (pass 1 smooths ~3× faster)
            inject(x, _mv(G[k].T, _cho_solve_vec(SL[k], d)))
        xs[j] = x


@njit(cache=True)
def preint(t, accel, gyro, bounds, ba, bg):
    """Preintegrated increments and bias Jacobians per interval (see ``navtool.nav.preint``).
    Written with explicit 3×3 loops: no temporary arrays per IMU sample."""
    m = len(bounds) - 1
    T = np.zeros(m)
    dR = np.zeros((m, 3, 3))
    dv = np.zeros((m, 3))
    dp = np.zeros((m, 3))
    JR = np.zeros((m, 3, 3))
    Jva = np.zeros((m, 3, 3))
    Jvg = np.zeros((m, 3, 3))
    Jpa = np.zeros((m, 3, 3))
    Jpg = np.zeros((m, 3, 3))
    n = len(t)
    R = np.empty((3, 3))
    E = np.empty((3, 3))
    tmp = np.empty((3, 3))
    RaskJ = np.empty((3, 3))
    Ra = np.empty(3)
    a = np.empty(3)
    w = np.empty(3)
    for s in range(m):
        R[:] = 0.0
        R[0, 0] = R[1, 1] = R[2, 2] = 1.0
        v = dv[s]
        p = dp[s]
        jr = JR[s]
        jva = Jva[s]
        jvg = Jvg[s]
        jpa = Jpa[s]
        jpg = Jpg[s]
        tt = 0.0
        for k in range(bounds[s], bounds[s + 1]):
            dt = t[k + 1] - t[k] if k + 1 < n else 0.0
            for i in range(3):
                a[i] = accel[k, i] - ba[s, i]
                w[i] = gyro[k, i] - bg[s, i]
            for i in range(3):
                Ra[i] = R[i, 0] * a[0] + R[i, 1] * a[1] + R[i, 2] * a[2]
            # R [a]× Jr  (row i of R times the cross-product matrix of a, times jr)
            for i in range(3):
                s0 = R[i, 1] * a[2] - R[i, 2] * a[1]
                s1 = R[i, 2] * a[0] - R[i, 0] * a[2]
                s2 = R[i, 0] * a[1] - R[i, 1] * a[0]
                for c in range(3):
                    RaskJ[i, c] = s0 * jr[0, c] + s1 * jr[1, c] + s2 * jr[2, c]
            h = 0.5 * dt * dt
            for i in range(3):
                p[i] += v[i] * dt + Ra[i] * h
                v[i] += Ra[i] * dt
                for c in range(3):
                    jpa[i, c] += jva[i, c] * dt - R[i, c] * h
                    jpg[i, c] += jvg[i, c] * dt - RaskJ[i, c] * h
                    jva[i, c] -= R[i, c] * dt
                    jvg[i, c] -= RaskJ[i, c] * dt
            # rotation increment and the right Jacobian Jr ≈ I − ½[φ]× + ⅙[φ]×²
            x, y, z = w[0] * dt, w[1] * dt, w[2] * dt
            th2 = x * x + y * y + z * z
            _rodrigues(x, y, z, E)
            # Jr: K = [φ]×, K² = φφᵀ − |φ|² I
            ph = (x, y, z)
            for i in range(3):
                for c in range(3):
                    kk = ph[i] * ph[c] - (th2 if i == c else 0.0)
                    ksk = 0.0
                    if i == 0 and c == 1:
                        ksk = -z
                    elif i == 0 and c == 2:
                        ksk = y
                    elif i == 1 and c == 0:
                        ksk = z
                    elif i == 1 and c == 2:
                        ksk = -x
                    elif i == 2 and c == 0:
                        ksk = -y
                    elif i == 2 and c == 1:
                        ksk = x
                    jrv = (1.0 if i == c else 0.0) - 0.5 * ksk + kk / 6.0
                    tmp[i, c] = jrv
            # jr ← Eᵀ jr − Jr dt
            for i in range(3):
                for c in range(3):
                    RaskJ[i, c] = (
                        E[0, i] * jr[0, c] + E[1, i] * jr[1, c] + E[2, i] * jr[2, c]
                    ) - tmp[i, c] * dt
            jr[:, :] = RaskJ
            # R ← R E
            for i in range(3):
                r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
                for c in range(3):
                    tmp[i, c] = r0 * E[0, c] + r1 * E[1, c] + r2 * E[2, c]
            R[:, :] = tmp
            tt += dt
        T[s] = tt
        dR[s] = R
    return T, dR, dv, dp, JR, Jva, Jvg, Jpa, Jpg


@njit(cache=True, nogil=True)
def interval_stats(accel, gyro, bounds):
    """Per interval ``bounds[s] ≤ k < bounds[s+1]``: mean gyro and accel (M, 3), the std of
    |accel| and the RMS of |gyro − its mean| (M,): the static detector's statistics. The same
    sums, in the same order, as the numpy bincounts this replaced (bit for bit; one pass
    over the samples instead of ten)."""
    m = len(bounds) - 1
    gm = np.zeros((m, 3))
    am = np.zeros((m, 3))
    a_std = np.zeros(m)
    g_std = np.zeros(m)
    sa = np.empty(3)
    sg = np.empty(3)
    for s in range(m):
        lo, hi = bounds[s], bounds[s + 1]
        cnt = max(hi - lo, 1)
        sa[:] = 0.0
        sg[:] = 0.0
        s1 = 0.0
        s2 = 0.0
        for k in range(lo, hi):
            for i in range(3):
                sg[i] += gyro[k, i]
                sa[i] += accel[k, i]
            an = np.sqrt(
                accel[k, 0] * accel[k, 0] + accel[k, 1] * accel[k, 1] + accel[k, 2] * accel[k, 2]
            )
            s1 += an
            s2 += an**2
        for i in range(3):
            gm[s, i] = sg[i] / cnt
            am[s, i] = sa[i] / cnt
        mean = s1 / cnt
        a_std[s] = np.sqrt(max(s2 / cnt - mean**2, 0.0))
        sd = 0.0
        for k in range(lo, hi):
            d0 = gyro[k, 0] - gm[s, 0]
            d1 = gyro[k, 1] - gm[s, 1]
            d2 = gyro[k, 2] - gm[s, 2]
            gd = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            sd += gd**2
        g_std[s] = np.sqrt(sd / cnt)
    return gm, am, a_std, g_std
