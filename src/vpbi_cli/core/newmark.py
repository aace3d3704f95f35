"""Batched Newmark-β integration of coupled vehicle-pavement-bridge systems.

State per scenario: vehicle DOFs u_v (nv, downward, absolute) and modal coordinates q (nb).
The coupled effective matrix of each step, S = M + γΔt C + βΔt² K, is a constant vehicle
block S_vv, a constant diagonal modal block D, and one low-rank term per contact (docs/theory.md
"Coupled equations"). Writing the contact force of contact i as

    F_i = F̃_i + α_i ü_{j(i)} - V_iᵀ q̈          (F̃_i from the Newmark predictors)

and z_i = V_iᵀ q̈, the bridge block is eliminated exactly (a Schur complement on the few
vehicle/contact unknowns):

    S_vv ü_v - E z              = r̃_v - E F̃
    (I + G) z - G A Eᵀ ü_v      = h + G F̃,   G_ki = V_kᵀ D⁻¹ Φ_i,  h_k = V_kᵀ D⁻¹ r̃_b
    q̈ = D⁻¹ (r̃_b + Σ_i Φ_i F_i)

so a step costs O(nc·nb + (nv+nc)³) instead of a dense (nv+nb)³ factorisation. While every
tyre is on the road S_vv is constant: its inverse is formed once per scenario and the step
eliminates ü_v too, leaving an nc × nc system (_solve_fixed_set: O(nc·nb + nv² + nc³));
a step whose active set differs assembles and eliminates the whole small system.

Spring contact (pavement k_p, c_p on DOF j):  F̃ = k(ũ_j - Φ·q̃ + r̄) + c(u̇̃_j - Φ·q̇̃ - Φ'·q̃ + v r̄'),
   α = γΔt c + βΔt² k,  V = α Φ + βΔt² c Φ'.
Rigid contact (mass m on the deck, constant force W):
   F̃ = W + m(v² r̄'' - 2 Φ'·q̇̃ - Φ''·q̃),  α = 0,  V = m(Φ + 2γΔt Φ' + βΔt² Φ'').
Here Φ' = v dφ̄/dx_c and Φ'' = v² d²φ̄/dx_c² (time derivatives along the moving patch);
a contact whose speed changes (cacc ≠ 0: braking, speeding up) adds ẍ dφ̄/dx_c to Φ'' and
ẍ dr̄/dx_c to the road's r̄'' term, with v its speed at the step (docs/theory.md
"Variable speed").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .jit import chunks, kernel_jit, map_threads
from .modes import _ends_trig, _sine_patch_ends, _ss_static_patch_at
# (its home is core/scenario.py: validating a case's solver settings loads no kernel)
from .scenario import generalized_alpha  # noqa: F401

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_SINGULAR = 2
STATUS_BLOWUP = 3
STATUS_MESSAGES = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "non-finite response (NaN/inf): the integration broke down; "
                      "reduce dt or check the parameters",
    STATUS_SINGULAR: "singular coupled system matrix: check masses and stiffnesses",
    STATUS_BLOWUP: "response blew up (displacements > 1 km): the integration is unstable; "
                   "reduce dt or use gamma = 0.5, beta = 0.25",
}
BLOWUP_LIMIT = 1e3  # m: a displacement sum beyond this is an unstable integration


@njit(cache=True)
def _solve_small(A, b, n):
    """Gaussian elimination with partial pivoting on the leading n×n block (in place)."""
    for col in range(n):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > best:
                best = abs(A[r, col])
                piv = r
        if best == 0.0 or not np.isfinite(best):
            return False
        if piv != col:
            for c in range(n):
                tmp = A[col, c]
                A[col, c] = A[piv, c]
                A[piv, c] = tmp
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        inv = 1.0 / A[col, col]
        for r in range(col + 1, n):
            fac = A[r, col] * inv
            if fac != 0.0:
                for c in range(col + 1, n):
                    A[r, c] -= fac * A[col, c]
                b[r] -= fac * b[col]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for c in range(r + 1, n):
            acc -= A[r, c] * b[c]
        b[r] = acc / A[r, r]
    return True


@njit(cache=True, inline="always")
def _pl_at(xs, r, slope, cum, p0, p1, x, j):
    """(value, slope, integral, segment) of the piecewise-linear profile xs[p0:p1] at x, with
    held ends; j is the previous query's segment (queries move along the road, so jump and
    walk from it; -1: none). Any start gives the same segment, the one the walk ends on, so
    the same numbers."""
    if x <= xs[p0]:
        return r[p0], 0.0, (x - xs[p0]) * r[p0], p0
    if x >= xs[p1 - 1]:
        return r[p1 - 1], 0.0, cum[p1 - 1] + (x - xs[p1 - 1]) * r[p1 - 1], p1 - 2
    if j < p0 or j > p1 - 2:
        # first query of a walk: bisect (a fine road window holds ~10⁵ samples)
        lo = p0
        hi = p1 - 2
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if xs[mid] <= x:
                lo = mid
            else:
                hi = mid - 1
        j = lo
    else:
        # jump by the local spacing (on a uniform road this lands on the segment, ±1), then
        # walk: a step at highway speed passes ~20 samples of a fine road
        jf = j + (x - xs[j]) / (xs[j + 1] - xs[j])
        jf = min(max(jf, float(p0)), float(p1 - 2))
        j = int(jf)
    while j < p1 - 2 and xs[j + 1] <= x:
        j += 1
    while j > p0 and xs[j] > x:
        j -= 1
    sx = x - xs[j]
    return r[j] + slope[j] * sx, slope[j], cum[j] + r[j] * sx + 0.5 * slope[j] * sx * sx, j


@njit(cache=True, inline="always")
def _profile_at(xs, r, slope, cum, p0, p1, x, a, v, jj, i):
    """(r̄, v dr̄/dx, v² d²r̄/dx²) of the road under a patch at x averaged over a > 0 (a point
    contact too, over the length Profile.road_length gives it); jj[i, 0:2] hold the patch
    ends' segments of the last query (_pl_at; -1: none)."""
    if p0 < 0:
        return 0.0, 0.0, 0.0
    va, sa, ia, jj[i, 0] = _pl_at(xs, r, slope, cum, p0, p1, x - 0.5 * a, jj[i, 0])
    vb, sb, ib, jj[i, 1] = _pl_at(xs, r, slope, cum, p0, p1, x + 0.5 * a, jj[i, 1])
    return (ib - ia) / a, v * (vb - va) / a, v * v * (sb - sa) / a


@njit(cache=True, inline="always")
def _moving(x0, v0, a, t_a, t_s, t):
    """(x [m], v [m/s], ẍ [m/s²]) at time t of a contact that starts at x0 with speed v0 and
    from t_a changes speed at the rate a until it stops at t_s (core/kinematics.py: the
    same law; it stays where it stopped)."""
    te = min(t, t_s)
    tau = max(te - t_a, 0.0)
    x = x0 + v0 * te + 0.5 * a * tau * tau
    if t >= t_s:
        return x, 0.0, 0.0
    if t < t_a:
        return x, v0, 0.0
    return x, v0 + a * tau, a


@njit(cache=True, inline="always")
def _road_moving(xs, r, slope, cum, p0, p1, x, a, v, acc, jj, i):
    """_profile_at for a contact whose speed changes: (r̄, v r̄', v² r̄'' + ẍ r̄')."""
    rr, d1, d2 = _profile_at(xs, r, slope, cum, p0, p1, x, a, 1.0, jj, i)
    return rr, v * d1, v * v * d2 + acc * d1


@njit(cache=True, inline="always")
def _record(t, s, nv, nb, nc, no, nl, u_v, v_v, a_v, q, qd, qdd, F, d, dd, obs, RW, RM, Lout,
            rowon, NO, NL, NC, stats, hist, hcol, hrow, on_deck, terms):
    """Update peaks (bridge channels always; vehicle and contact channels only while a patch
    is on the deck, so the run-up on the approach does not enter them) and the history.
    Deflection and moment carry the static correction Σ_i R_ip F_i of the modes left out.
    obs[s, 0/1/2] are the deflection, acceleration (modes to the cut-off) and moment rows;
    the deck velocity is the modal sum of the deflection row. hcol[c] is channel c's
    column in hist (-1: not recorded); hrow the history row (-1: none this step). Vehicle
    rows sum their nonzero terms only (_row_terms). (At most 30 arguments: CPython passes
    more as one tuple, which numba cannot inline.)"""
    # bridge: deflection, acceleration, moment, velocity at the output points
    for p in range(no):
        w = 0.0
        acc = 0.0
        mom = 0.0
        vel = 0.0
        for n in range(nb):
            w += obs[s, 0, p, n] * q[n]
            acc += obs[s, 1, p, n] * qdd[n]
            mom += obs[s, 2, p, n] * q[n]
            vel += obs[s, 0, p, n] * qd[n]
        for i in range(nc):
            w += RW[i, p] * F[i]
            mom += RM[i, p] * F[i]
        _stat(stats, s, p, w, t, hist, hcol, hrow, True)
        _stat(stats, s, NO + p, acc, t, hist, hcol, hrow, True)
        _stat(stats, s, 2 * NO + p, mom, t, hist, hcol, hrow, True)
        _stat(stats, s, 3 * NO + p, vel, t, hist, hcol, hrow, True)
    # vehicle outputs: rows over [u, u̇, ü, F, d, d̈]
    base = 4 * NO
    for r in range(nl):
        val = 0.0
        for e in range(terms[r], terms[r + 1]):
            c = terms[e]
            if c < nv:
                val += Lout[s, r, c] * u_v[c]
            elif c < 2 * nv:
                val += Lout[s, r, c] * v_v[c - nv]
            elif c < 3 * nv:
                val += Lout[s, r, c] * a_v[c - 2 * nv]
            elif c < 3 * nv + nc:
                val += Lout[s, r, c] * F[c - 3 * nv]
            elif c < 3 * nv + 2 * nc:
                val += Lout[s, r, c] * d[c - 3 * nv - nc]
            else:
                val += Lout[s, r, c] * dd[c - 3 * nv - 2 * nc]
        if not rowon[r]:
            val = 0.0  # a tyre off the road carries nothing
        _stat(stats, s, base + r, val, t, hist, hcol, hrow, on_deck)
    base += NL
    for i in range(nc):
        _stat(stats, s, base + i, F[i], t, hist, hcol, hrow, on_deck)
        _stat(stats, s, base + NC + i, d[i], t, hist, hcol, hrow, on_deck)


@njit(cache=True, inline="always")
def _row_terms(coef, nv, nc, nl):
    """The columns of the vehicle output rows coef (nl, 3 nv + 3 nc: a scenario's Lout
    rows, or for the lane kernel a 1 wherever any lane's is nonzero) with a nonzero
    coefficient, in the order _record sums them (u, u̇, ü of each DOF in turn, then F, d,
    d̈ of each contact): row r's are terms[terms[r]:terms[r + 1]], after the nl + 1
    offsets. A zero term adds ±0 to the sum and changes no bit of it (the states are
    finite where _record runs), and most are zero: a row reads one or two columns."""
    terms = np.empty(nl + 1 + nl * (3 * nv + 3 * nc), dtype=np.int64)
    ne = nl + 1
    terms[0] = ne
    for r in range(nl):
        for j in range(nv):
            for blk in range(3):
                if coef[r, blk * nv + j] != 0.0:
                    terms[ne] = blk * nv + j
                    ne += 1
        for i in range(nc):
            for blk in range(3):
                if coef[r, 3 * nv + blk * nc + i] != 0.0:
                    terms[ne] = 3 * nv + blk * nc + i
                    ne += 1
        terms[r + 1] = ne
    return terms


@njit(cache=True, inline="always")
def _carry(s, nv, nb, nc, mu, ca, cb, Mv, vblk, Mb, ckind, cm, PH, a_v, qdd, F, Bv, Bb):
    """After a generalized-α step: B_{n+1} = c_a (M a)_{n+1} + c_b B_n. A moving mass (rigid
    contact) is mass too: its inertia m φ̄ φ̄ᵀ q̈ is scaled by μ in the step (V), so its part
    of (M a) is added here and the contact force is restored to the physical one."""
    for j in range(nv):
        acc = 0.0
        for m in range(vblk[s, j, 0], vblk[s, j, 1]):
            acc += Mv[s, j, m] * a_v[m]
        Bv[j] = ca * acc + cb * Bv[j]
    for n in range(nb):
        Bb[n] = cb * Bb[n] + ca * Mb[s, n] * qdd[n]
    for i in range(nc):
        if ckind[s, i] == 1:
            wdd = 0.0
            for n in range(nb):
                wdd += PH[i, n] * qdd[n]
            inert = cm[s, i] * wdd
            F[i] += (mu - 1.0) * inert  # the step used μ m φ̄·q̈; the deck feels m φ̄·q̈
            for n in range(nb):
                Bb[n] += ca * PH[i, n] * inert


@njit(cache=True, inline="always")
def _assemble(s, nv, nb, nc, A, x, Svv, rv, hk, V, Dinv, PH, Ft, alpha, ckind, cdof, act,
              tyre_a, ft_pred, at_):
    """The small (nv + nc) system of one step (module docstring) with the tyres of the
    active set act. A contact spring that is the tyre (tyre_a = −1) and is off the road
    carries nothing: its F̃, α and coupling V drop out (V rows scaled by 0). An internal tyre
    (tyre_a = axle DOF, between it and the plate cdof) that is off the road has its
    predicted force and step stiffness α_t removed from the vehicle block."""
    n_small = nv + nc
    for r in range(n_small):
        for c in range(n_small):
            A[r, c] = 0.0
    for r in range(nv):
        for c in range(nv):
            A[r, c] = Svv[s, r, c]
        x[r] = rv[r]
    for i in range(nc):
        on = 1.0 if (act[i] or tyre_a[s, i] != -1) else 0.0
        x[nv + i] = hk[i] * on
        A[nv + i, nv + i] = 1.0
    for kc in range(nc):
        on_k = 1.0 if (act[kc] or tyre_a[s, kc] != -1) else 0.0
        if on_k == 0.0:
            continue
        for i in range(nc):
            on_i = 1.0 if (act[i] or tyre_a[s, i] != -1) else 0.0
            gki = 0.0
            for n in range(nb):
                gki += V[kc, n] * Dinv[n] * PH[i, n]
            A[nv + kc, nv + i] += gki
            x[nv + kc] += gki * Ft[i] * on_i
            if ckind[s, i] == 0:
                A[nv + kc, cdof[s, i]] -= gki * alpha[i] * on_i
    for i in range(nc):
        if ckind[s, i] == 0:
            j = cdof[s, i]
            A[j, nv + i] -= 1.0
            if act[i] or tyre_a[s, i] != -1:
                x[j] -= Ft[i]
            else:
                A[j, j] -= alpha[i]  # S_vv holds the contact's α: take it out
        ja = tyre_a[s, i]
        if ja >= 0 and not act[i]:
            jp = cdof[s, i]
            x[ja] += ft_pred[i]
            x[jp] -= ft_pred[i]
            A[ja, ja] -= at_[i]
            A[jp, jp] -= at_[i]
            A[ja, jp] += at_[i]
            A[jp, ja] += at_[i]


@njit(cache=True, inline="always")
def _all_on(s, nc, act, tyre_a):
    """True where every tyre that can leave the road is on it: the small system's vehicle
    block is then B.Svv[s] as packed (every contact spring and tyre in it)."""
    for i in range(nc):
        if not act[i] and tyre_a[s, i] != -2:
            return False
    return True


@njit(cache=True, inline="always")
def _contact_block(s, nc, Sinv, ckind, cdof, W):
    """W[i, m] = (S_vv⁻¹)[j_i, j_m] for spring contacts i, m on DOFs j of scenario s (0 for
    rigid contacts, which couple to no vehicle DOF); Sinv (NV, NV): S_vv⁻¹ with every tyre
    on the road (pack.vehicle_inverse)."""
    for i in range(nc):
        for m in range(nc):
            W[i, m] = (Sinv[cdof[s, i], cdof[s, m]]
                       if ckind[s, i] == 0 and ckind[s, m] == 0 else 0.0)


@njit(cache=True, inline="always")
def _solve_fixed_set(s, nv, nb, nc, x, rv, hk, V, Dinv, PH, Ft, alpha, ckind, cdof, Sinv, W,
                     Gm, Mz, y, vblk, cblk, on_i):
    """The small system of _assemble with every tyre on the road, by its vehicle block's
    constant inverse Sinv (pack.vehicle_inverse; W from _contact_block): ü_v = y + S_vv⁻¹ E z with y = S_vv⁻¹ (r̃_v − E F̃)
    (E: the spring contacts' DOF columns), and the nc × nc system
    (I + G − G α W) z = h + G F̃ + G α Eᵀ y for z = Vᵀ q̈. Solution into x as _solve_small
    leaves it; False where that system is singular. A 12-unknown elimination a step
    (a truck with contact plates) cost half of the step; this costs a fifth of it.
    Sums run over what can be nonzero: a DOF's row over its block (vblk), W over a
    contact's block (cblk), G only between patches on the deck (on_i; off it φ̄ = 0): in
    traffic, the vehicles on the approach cost their own DOFs only."""
    for i in range(nv):
        x[i] = rv[i]
    for i in range(nc):
        if ckind[s, i] == 0:
            x[cdof[s, i]] -= Ft[i]
    for r in range(nv):
        acc = 0.0
        for c in range(vblk[s, r, 0], vblk[s, r, 1]):
            acc += Sinv[r, c] * x[c]
        y[r] = acc
    for k in range(nc):
        rhs = hk[k]
        for i in range(nc):
            if not (on_i[k] and on_i[i]):
                Gm[k, i] = 0.0
                continue
            gki = 0.0
            for n in range(nb):
                gki += V[k, n] * Dinv[n] * PH[i, n]
            Gm[k, i] = gki
            rhs += gki * Ft[i]
            if ckind[s, i] == 0:
                rhs += gki * alpha[i] * y[cdof[s, i]]
        x[nv + k] = rhs
    for k in range(nc):
        for m in range(nc):
            acc = Gm[k, m] + (1.0 if k == m else 0.0)
            for i in range(cblk[s, m, 0], cblk[s, m, 1]):
                acc -= Gm[k, i] * alpha[i] * W[i, m]
            Mz[k, m] = acc
    # z into x[nv:], solved in place on its own rows
    if not _solve_small(Mz, x[nv:], nc):  # z in place
        return False
    for r in range(nv):
        acc = y[r]
        for m in range(nc):
            if ckind[s, m] == 0:
                acc += Sinv[r, cdof[s, m]] * x[nv + m]
        x[r] = acc
    return True


@njit(cache=True, inline="always")
def _static_residual(s, i, nb, no, k, xi, a, shape_kind, span, flex, obs_x, tab_off, WS, MS,
                     obs, Kb, PH, RW, RM):
    """R_ip: the exact static deflection (moment) at output point p per unit load on patch i
    minus what the kept modes give statically, Σ_n φ_n(x_p) φ̄_n(x_i) / K_n (docs/theory.md
    "Static correction"): the quasi-static share of the modes left out."""
    for p in range(no):
        if shape_kind[s] == 0:
            ws, ms = _ss_static_patch_at(xi, a, span[s], flex[s], obs_x[s, p])
        else:
            ws = WS[tab_off[s] + k, i, p]
            ms = MS[tab_off[s] + k, i, p]
        for n in range(nb):
            f = PH[i, n] / Kb[s, n]
            ws -= obs[s, 0, p, n] * f
            ms -= obs[s, 2, p, n] * f
        RW[i, p] = ws
        RM[i, p] = ms


@njit(cache=True, inline="always")
def _stat(stats, s, c, val, t, hist, hcol, hrow, use):
    if use:
        if val > stats[s, c, 0]:
            stats[s, c, 0] = val
            stats[s, c, 2] = t
        if val < stats[s, c, 1]:
            stats[s, c, 1] = val
            stats[s, c, 3] = t
    if hrow >= 0 and hcol[c] >= 0:
        hist[hrow, hcol[c]] = val


def alpha_coefficients(am: float, af: float) -> tuple[float, float, float, float]:
    """(μ, c_a, c_b, b_0) of the step form used by the kernel.

    Generalized-α balances (1 − α_m) M a_{n+1} + α_m M a_n + (1 − α_f) R_{n+1} + α_f R_n = 0,
    R = C v + K u − f with every time-varying term (moving contacts) at its own step. Divided
    by 1 − α_f this is a Newmark step with the mass scaled by μ = (1 − α_m)/(1 − α_f) and a
    load −B_n carried from the last step, B_n = (α_m M a_n + α_f R_n)/(1 − α_f). The step
    equation gives R_{n+1}, so B_{n+1} = c_a (M a)_{n+1} + c_b B_n with
    c_a = (α_m − α_f μ)/(1 − α_f), c_b = −α_f/(1 − α_f); a start in equilibrium
    (R_0 = −M a_0) gives B_0 = b_0 (M a)_0, b_0 = (α_m − α_f)/(1 − α_f). Newmark is α_m = α_f
    = 0: μ = 1 and B ≡ 0 (the same arithmetic as without the α terms)."""
    mu = (1.0 - am) / (1.0 - af)
    return mu, (am - af * mu) / (1.0 - af), -af / (1.0 - af), (am - af) / (1.0 - af)


def newmark_kernel(B, todo, Sinv, Sok, airborne, stats, hist, status, on_done=None):
    """Integrate the scenarios ``todo`` (indices) of the batch B (a core.pack.Batch: its
    fields are documented there) into the output arrays (core.pack.Outputs; separate arguments: numba dropped
    writes to an output array reached through a tuple after an early loop exit); see the
    module docstring for the algebra.

    Mode shapes under contact i: shape_kind[s] = 0 evaluates the closed-form sine beam of
    span[s] in the kernel; shape_kind[s] = 1 reads the ragged per-step tables PHI, DPHI,
    D2PHI (n_steps+1 rows per scenario from tab_off[s]; already scaled by v and v²; scenarios
    with the same bridge and kinematics share rows), the route for other modal models. The
    static correction of deflection and moment (_static_residual) likewise evaluates the
    closed form (EI flex[s], output points obs_x[s]) or reads the tables WS, MS; it is skipped
    where scorr[s] is False (the plain modal response, for comparisons).
    Road profile: samples pxs/pr[prof_start[s]:prof_end[s]]
    (prof_start < 0: smooth). Contact i is at cx0[s, i] + cvel[s, i]·t (cvel signed:
    vehicles may travel in -x) until cta[s, i]; from then its signed acceleration cacc[s, i]
    acts until it stops at cts[s, i] (_moving).
    Per-scenario padded inputs are sliced to that scenario's sizes.
    Outputs: stats[s, ch] = (max, min, t_max, t_min) over every step (vehicle and contact
    channels: over the steps with a patch on the deck [0, span[s]]), hist rows at every
    ``decim``-th step from hist_off[s] (when record[s]; the channels hcol maps), status[s].
    Sinv, Sok: S_vv⁻¹ of every scenario and where it is usable (pack.vehicle_inverse), for
    the steps with every tyre on the road. on_done(k, n): as k of the n parts of todo are
    done (core/jit.map_threads).
    """
    map_threads(lambda part: integrate_scenarios(B, part, Sinv, Sok, airborne, stats, hist,
                                                 status),
                chunks(todo, 4), on_done)


@kernel_jit
def integrate_scenarios(B, todo, Sinv_all, Sok, airborne, stats, hist, status):
    """The scenarios ``todo`` of newmark_kernel, one after the other on this thread."""
    (step_off, hist_off, dt, gamma, beta, acoef, decim, nv_arr, nb_arr, nc_arr, no_arr,
     nl_arr) = (B.step_off, B.hist_off, B.dt, B.gamma, B.beta, B.acoef, B.decim, B.nv, B.nb,
                B.nc, B.no, B.nl)
    Mv, Cv, Kv, fv, Svv, Mb, Cb, Kb = B.Mv, B.Cv, B.Kv, B.fv, B.Svv, B.Mb, B.Cb, B.Kb
    vblk, cblk = B.vblk, B.cblk
    ckind, cdof, ck, cc, cm, cw = B.ckind, B.cdof, B.ck, B.cc, B.cm, B.cw
    clen, rlen, cx0, cvel = B.clen, B.rlen, B.cx0, B.cvel
    cacc, cta, cts = B.cacc, B.cta, B.cts
    shape_kind, span, tab_off, PHI, DPHI, D2PHI = (B.shape_kind, B.span, B.tab_off, B.PHI,
                                                   B.DPHI, B.D2PHI)
    prof_start, prof_end, pxs, pr, pslope, pcum = (B.prof_start, B.prof_end, B.pxs, B.pr,
                                                   B.pslope, B.pcum)
    u0, v0, a0, obs, scorr, flex, obs_x, WS, MS, Lout = (B.u0, B.v0, B.a0, B.obs, B.scorr,
                                                         B.flex, B.obs_x, B.WS, B.MS, B.Lout)
    uni, tyre_a, tyre_k, tyre_c, tout, act0, record, hcol = (B.uni, B.tyre_a, B.tyre_k,
                                                             B.tyre_c, B.tout, B.act0,
                                                             B.record, B.hcol)
    NO = obs.shape[2]
    NL = Lout.shape[1]
    NC = ckind.shape[1]
    for si in range(todo.shape[0]):
        s = todo[si]
        nv = nv_arr[s]
        nb = nb_arr[s]
        nc = nc_arr[s]
        no = no_arr[s]
        nl = nl_arr[s]
        h = dt[s]
        g = gamma[s]
        b = beta[s]
        # generalized-α in step form: acoef[s] = alpha_coefficients(α_m, α_f)
        mu = acoef[s, 0]
        ca = acoef[s, 1]
        cb = acoef[s, 2]
        b0 = acoef[s, 3]
        galpha = ca != 0.0 or cb != 0.0 or b0 != 0.0
        k0 = step_off[s]
        nsteps = step_off[s + 1] - k0 - 1
        n_small = nv + nc
        u_v = u0[s, :nv].copy()
        v_v = v0[s, :nv].copy()
        a_v = a0[s, :nv].copy()
        ut_v = np.zeros(nv)
        vt_v = np.zeros(nv)
        rv = np.zeros(nv)
        q = np.zeros(nb)
        qd = np.zeros(nb)
        qdd = np.zeros(nb)
        qt = np.zeros(nb)
        qdt = np.zeros(nb)
        rb = np.zeros(nb)
        Dinv = np.empty(nb)
        for n in range(nb):
            Dinv[n] = 1.0 / (mu * Mb[s, n] + g * h * Cb[s, n] + b * h * h * Kb[s, n])
        Bv = np.zeros(nv)  # carried load B_n on the vehicle DOFs and the modes
        Bb = np.zeros(nb)
        if galpha:
            for j in range(nv):
                acc = 0.0
                for m in range(nv):
                    acc += Mv[s, j, m] * a_v[m]
                Bv[j] = b0 * acc  # the bridge starts at rest: its B_0 = 0
        PH = np.zeros((nc, nb))
        DPH = np.zeros((nc, nb))
        D2PH = np.zeros((nc, nb))
        RBi = np.zeros(nc)
        DRBi = np.zeros(nc)
        D2RBi = np.zeros(nc)
        jj = np.full((nc, 2), -1, dtype=np.int64)
        pa = prof_start[s]
        pb = prof_end[s]
        V = np.zeros((nc, nb))
        Ft = np.zeros(nc)
        alpha = np.zeros(nc)
        hk = np.zeros(nc)
        F = np.zeros(nc)
        d = np.zeros(nc)
        dd = np.zeros(nc)
        A = np.zeros((n_small, n_small))
        x = np.zeros(n_small)
        # the vehicle block's inverse for the steps with every tyre on the road
        Sinv = Sinv_all[s]
        Wf = np.zeros((nc, nc))
        Gm = np.zeros((nc, nc))
        Mz = np.zeros((nc, nc))
        yf = np.zeros(nv)  # y = S_vv⁻¹ (r̃_v − E F̃) (_solve_fixed_set)
        fixed = nv > 0 and nc > 0 and Sok[s]
        if fixed:
            _contact_block(s, nc, Sinv, ckind, cdof, Wf)
        act = act0[s, :nc].copy()  # tyres on the road (from the start state)
        was_on = act.copy()  # ... at the last step
        fcur = np.zeros(nc)  # tyre force, or the force it would carry off the road
        fprev = np.zeros(nc)
        on_i = np.zeros(nc, dtype=np.bool_)  # patch i on the deck at this step
        rowon = np.ones(nl, dtype=np.bool_)  # vehicle output rows not zeroed (a flying tyre)
        ft_pred = np.zeros(nc)
        at_ = np.zeros(nc)
        RW = np.zeros((nc, no))  # static correction per unit contact force (0 at t = 0:
        RM = np.zeros((nc, no))  # the bridge starts unloaded)
        # contact forces and kinematics at t = 0 (bridge at rest and unloaded)
        for i in range(nc):
            if cacc[s, i] == 0.0:
                rr, dr, d2r = _profile_at(pxs, pr, pslope, pcum, pa, pb, cx0[s, i],
                                          rlen[s, i], cvel[s, i], jj, i)
            else:
                _, vel, acc = _moving(cx0[s, i], cvel[s, i], cacc[s, i], cta[s, i],
                                      cts[s, i], 0.0)
                rr, dr, d2r = _road_moving(pxs, pr, pslope, pcum, pa, pb, cx0[s, i],
                                           rlen[s, i], vel, acc, jj, i)
            if ckind[s, i] == 0:
                j = cdof[s, i]
                d[i] = u_v[j] + rr
                dd[i] = a_v[j]
                F[i] = ck[s, i] * d[i] + cc[s, i] * (v_v[j] + dr)
                if tyre_a[s, i] == -1 and not act[i]:
                    F[i] = 0.0
            else:
                d[i] = -rr
                dd[i] = -d2r
                F[i] = cw[s, i] - cm[s, i] * dd[i]
        for c in range(stats.shape[1]):
            stats[s, c, 0] = -np.inf
            stats[s, c, 1] = np.inf
        hbase = hist_off[s]
        on0 = False
        for i in range(nc):
            xi = cx0[s, i]
            if xi + 0.5 * clen[s, i] >= 0.0 and xi - 0.5 * clen[s, i] <= span[s]:
                on0 = True
        for r in range(nl):
            rowon[r] = tout[s, r] < 0 or act[tout[s, r]]
        on_deck = on0
        st = 0
        # closed-form shapes: sin, cos of k₁x at the patch ends, rotated a step at a time
        # (modes._ends_trig) and evaluated directly every REANCHOR steps
        k1 = np.pi / span[s]
        sL = np.sin(k1 * span[s])
        cL = np.cos(k1 * span[s])
        tr = np.zeros((4, nc))
        dlt = np.empty((2, nc))
        for i in range(nc):
            dlt[0, i] = np.cos(k1 * cvel[s, i] * h)
            dlt[1, i] = np.sin(k1 * cvel[s, i] * h)
        terms = _row_terms(Lout[s], nv, nc, nl)
        for k in range(nsteps + 1):
            if k > 0:  # step k; at k = 0 the start state is recorded as it is
                c1 = (0.5 - b) * h * h
                c2 = (1.0 - g) * h
                for j in range(nv):
                    ut_v[j] = u_v[j] + h * v_v[j] + c1 * a_v[j]
                    vt_v[j] = v_v[j] + c2 * a_v[j]
                for n in range(nb):
                    qt[n] = q[n] + h * qd[n] + c1 * qdd[n]
                    qdt[n] = qd[n] + c2 * qdd[n]
                    rb[n] = -Cb[s, n] * qdt[n] - Kb[s, n] * qt[n] - Bb[n]
                for j in range(nv):
                    acc = fv[s, j] - Bv[j]
                    for m in range(vblk[s, j, 0], vblk[s, j, 1]):  # (zero outside)
                        acc -= Cv[s, j, m] * vt_v[m] + Kv[s, j, m] * ut_v[m]
                    rv[j] = acc
                # mode shapes and profile under each patch at t_k
                tk = k * h
                on_deck = False
                for i in range(nc):
                    need2 = ckind[s, i] == 1
                    vel = cvel[s, i]
                    var = cacc[s, i] != 0.0  # its speed changes (the tables hold it too)
                    acc = 0.0
                    if var:
                        xi, vel, acc = _moving(cx0[s, i], vel, cacc[s, i], cta[s, i],
                                               cts[s, i], tk)
                    else:
                        xi = cx0[s, i] + vel * tk
                    on_i[i] = xi + 0.5 * clen[s, i] >= 0.0 and xi - 0.5 * clen[s, i] <= span[s]
                    if on_i[i]:
                        on_deck = True
                    if shape_kind[s] == 0 and var:
                        # the angle a step moves the ends by changes: evaluated directly
                        tr[0, i], tr[1, i], tr[2, i], tr[3, i] = _ends_trig(
                            1, xi, clen[s, i], k1, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
                        _sine_patch_ends(xi, clen[s, i], span[s], nb, PH[i], DPH[i], D2PH[i],
                                         1.0, 1.0, need2, tr, i, sL, cL)
                        for n in range(nb):
                            d1 = DPH[i, n]
                            DPH[i, n] = vel * d1
                            D2PH[i, n] = vel * vel * D2PH[i, n] + acc * d1
                    elif shape_kind[s] == 0:
                        tr[0, i], tr[1, i], tr[2, i], tr[3, i] = _ends_trig(
                            k, xi, clen[s, i], k1, dlt[0, i], dlt[1, i], tr[0, i], tr[1, i],
                            tr[2, i], tr[3, i])
                        _sine_patch_ends(xi, clen[s, i], span[s], nb, PH[i], DPH[i], D2PH[i],
                                         vel, vel * vel, need2, tr, i, sL, cL)
                    else:
                        row = tab_off[s] + k
                        for n in range(nb):
                            PH[i, n] = PHI[row, i, n]
                            DPH[i, n] = DPHI[row, i, n]
                            D2PH[i, n] = D2PHI[row, i, n] if need2 else 0.0
                    if var:
                        RBi[i], DRBi[i], D2RBi[i] = _road_moving(
                            pxs, pr, pslope, pcum, pa, pb, xi, rlen[s, i], vel, acc, jj, i)
                    else:
                        RBi[i], DRBi[i], D2RBi[i] = _profile_at(
                            pxs, pr, pslope, pcum, pa, pb, xi, rlen[s, i], vel, jj, i)
                    if scorr[s]:
                        _static_residual(s, i, nb, no, k, xi, clen[s, i], shape_kind, span, flex,
                                         obs_x, tab_off, WS, MS, obs, Kb, PH, RW, RM)
                # per-contact predictor force, coupling vector V and h = Vᵀ D⁻¹ r̃_b
                for i in range(nc):
                    if ckind[s, i] == 0:
                        w = 0.0
                        wd = 0.0
                        for n in range(nb):
                            w += PH[i, n] * qt[n]
                            wd += PH[i, n] * qdt[n] + DPH[i, n] * qt[n]
                        j = cdof[s, i]
                        kk = ck[s, i]
                        cd = cc[s, i]
                        Ft[i] = kk * (ut_v[j] - w + RBi[i]) + cd * (vt_v[j] - wd + DRBi[i])
                        alpha[i] = g * h * cd + b * h * h * kk
                        for n in range(nb):
                            V[i, n] = alpha[i] * PH[i, n] + b * h * h * cd * DPH[i, n]
                    else:
                        p1 = 0.0
                        p2 = 0.0
                        for n in range(nb):
                            p1 += DPH[i, n] * qdt[n]
                            p2 += D2PH[i, n] * qt[n]
                        mm = cm[s, i]
                        Ft[i] = cw[s, i] + mm * (D2RBi[i] - 2.0 * p1 - p2)
                        alpha[i] = 0.0
                        for n in range(nb):
                            V[i, n] = mm * (mu * PH[i, n] + 2.0 * g * h * DPH[i, n]
                                            + b * h * h * D2PH[i, n])
                    acc = 0.0
                    for n in range(nb):
                        acc += V[i, n] * Dinv[n] * rb[n]
                    hk[i] = acc
                # tyre elements' predicted forces (unilateral contact, internal tyres)
                for i in range(nc):
                    ja = tyre_a[s, i]
                    if ja >= 0:
                        jp = cdof[s, i]
                        ft_pred[i] = (tyre_k[s, i] * (ut_v[ja] - ut_v[jp])
                                      + tyre_c[s, i] * (vt_v[ja] - vt_v[jp]))
                        at_[i] = g * h * tyre_c[s, i] + b * h * h * tyre_k[s, i]
                # solve with the active set of the last step; a tyre whose force comes out
                # negative leaves the road (force 0), one whose would-be force is compressive
                # lands again; repeat until the set holds (docs/theory.md "One-way contact")
                for sweep in range(nc + 2):
                    if fixed and _all_on(s, nc, act, tyre_a):
                        if not _solve_fixed_set(s, nv, nb, nc, x, rv, hk, V, Dinv, PH, Ft,
                                                alpha, ckind, cdof, Sinv, Wf, Gm, Mz, yf,
                                                vblk, cblk, on_i):
                            st = 2
                            break
                    else:
                        _assemble(s, nv, nb, nc, A, x, Svv, rv, hk, V, Dinv, PH, Ft, alpha,
                                  ckind, cdof, act, tyre_a, ft_pred, at_)
                        if n_small > 0:
                            if not _solve_small(A, x, n_small):
                                st = 2
                                break
                    for j in range(nv):
                        a_v[j] = x[j]
                    for i in range(nc):
                        F[i] = Ft[i] - x[nv + i]
                        if ckind[s, i] == 0:
                            F[i] += alpha[i] * a_v[cdof[s, i]]
                        if tyre_a[s, i] == -1 and not act[i]:
                            F[i] = 0.0
                    for n in range(nb):
                        acc = rb[n]
                        for i in range(nc):
                            acc += PH[i, n] * F[i]
                        qdd[n] = Dinv[n] * acc
                    if not uni[s]:
                        break
                    changed = False
                    for i in range(nc):
                        ja = tyre_a[s, i]
                        if ja == -2:
                            continue
                        if ja == -1:  # the contact spring is the tyre: its would-be force
                            f = Ft[i] + alpha[i] * a_v[cdof[s, i]]
                            for n in range(nb):
                                f -= V[i, n] * qdd[n]
                        else:
                            f = ft_pred[i] + at_[i] * (a_v[ja] - a_v[cdof[s, i]])
                        fcur[i] = f
                        if act[i] and f < 0.0:
                            act[i] = False
                            changed = True
                        elif not act[i] and f > 0.0:
                            act[i] = True
                            changed = True
                    if not changed:
                        break
                if st != 0:
                    break
                if galpha:
                    _carry(s, nv, nb, nc, mu, ca, cb, Mv, vblk, Mb, ckind, cm, PH, a_v, qdd, F,
                           Bv, Bb)
                # Newmark correctors
                bh2 = b * h * h
                gh = g * h
                for j in range(nv):
                    u_v[j] = ut_v[j] + bh2 * a_v[j]
                    v_v[j] = vt_v[j] + gh * a_v[j]
                big = 0.0
                fin = 0.0
                for n in range(nb):
                    q[n] = qt[n] + bh2 * qdd[n]
                    qd[n] = qdt[n] + gh * qdd[n]
                    big += abs(q[n])
                    fin += qdd[n]
                for j in range(nv):
                    big += abs(u_v[j])
                    fin += a_v[j]
                # contact kinematics at the new step
                for i in range(nc):
                    w = 0.0
                    for n in range(nb):
                        w += PH[i, n] * q[n]
                    if ckind[s, i] == 0:
                        j = cdof[s, i]
                        d[i] = u_v[j] - w + RBi[i]
                        dd[i] = a_v[j]
                    else:
                        wdd = 0.0
                        for n in range(nb):
                            wdd += (PH[i, n] * qdd[n] + 2.0 * DPH[i, n] * qd[n]
                                    + D2PH[i, n] * q[n])
                        d[i] = w - RBi[i]
                        dd[i] = wdd - D2RBi[i]
                    fin += F[i]
                if not (np.isfinite(big) and np.isfinite(fin)):
                    st = 1
                    break
                if big > BLOWUP_LIMIT:
                    st = 3
                    break
                for i in range(nc):
                    # time off the road, the switches placed inside the step where the tyre
                    # force (or the force it would carry) crosses zero, linearly
                    if on_i[i] and not act[i]:
                        if was_on[i] and fprev[i] > fcur[i]:
                            airborne[s, i] += h * fcur[i] / (fcur[i] - fprev[i])  # left
                        else:
                            airborne[s, i] += h
                    elif on_i[i] and not was_on[i] and fcur[i] > fprev[i]:
                        airborne[s, i] += h * -fprev[i] / (fcur[i] - fprev[i])  # landed
                    was_on[i] = act[i]
                    fprev[i] = fcur[i]
                for r in range(nl):
                    rowon[r] = tout[s, r] < 0 or act[tout[s, r]]
            write = record[s] and (k % decim[s] == 0)
            _record(k * h, s, nv, nb, nc, no, nl, u_v, v_v, a_v, q, qd, qdd, F, d, dd, obs,
                    RW, RM, Lout, rowon, NO, NL, NC, stats, hist, hcol,
                    hbase + k // decim[s] if write else -1, on_deck, terms)
        status[s] = st
