"""The Newmark step of core/newmark.py specialised for spring contacts that stay on the
road: several of them (multi-axle trucks, rows of vehicles, vehicles meeting) and any
bridge (the closed-form simple span or the per-step shape tables of FE and modal bridges).
The single-contact simple span has its own faster kernel (core/lanes.py); this one takes
the rest of the spring family, one scenario per thread.

Family (``eligible``): every contact a spring (ckind 0) whose tyre starts on the road.
While every tyre stays on the road the vehicle block S_vv of the step matrix is constant,
so its inverse is formed once per scenario (lanes.lane_inverse) and a step solves, with
E the contact DOF columns, A = diag(α_i), W = S_vv⁻¹ E and y = S_vv⁻¹ (r̃_v − E F̃),

    (I + G − G A Eᵀ W) z = h + G F̃ + G A Eᵀ y,      ü_v = y + W z,
    F = F̃ − z + A Eᵀ ü_v,                              q̈ = D⁻¹ (r̃_b + Φ F)

(nc unknowns, G_ki = V_kᵀ D⁻¹ Φ_i, h_k = V_kᵀ D⁻¹ r̃_b as in newmark.py's module docstring)
in place of the (nv + nc) elimination and its active-set sweeps. A scenario whose tyre
would leave the road, whose response breaks down or blows up, or whose small system is
singular is handed back (lanes.STATUS_FALLBACK) and integrated again by the general kernel,
which reports what happened. Results agree with the general kernel to rounding
(tests/test_lanes.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .lanes import STATUS_FALLBACK, _ends_lane, _sine_seed
from .modes import _ss_static_patch_at
from .newmark import BLOWUP_LIMIT, _profile_at, _solve_small


def eligible(B, single) -> np.ndarray:
    """(S,) True where scenario s of the packed batch B has only spring contacts, every
    tyre on the road at the start, and is not in the single-contact lane family
    ``single`` (lanes.eligible)."""
    NC = B.ckind.shape[1]
    real = np.arange(NC)[None, :] < B.nc[:, None]
    springs = np.all((B.ckind == 0) | ~real, axis=1)
    on_road = np.all(B.act0 | ~real, axis=1)
    return (B.nc >= 1) & springs & on_road & (B.nv >= 1) & ~single


@njit(cache=True, parallel=True)
def multi_kernel(B, todo, Sinv, stats, hist, status):
    """Integrate the scenarios ``todo`` of batch B into stats, hist and status (the general
    kernel's output arrays, core/pack.Outputs); Sinv (S, NV, NV) holds each scenario's
    S_vv⁻¹. Status: 0, or STATUS_FALLBACK (the general kernel takes the scenario again)."""
    for si in prange(todo.shape[0]):
        _multi_scenario(B, todo[si], Sinv, stats, hist, status)


@njit(cache=True)
def _multi_scenario(B, s, Sinv, stats, hist, status):
    nv = B.nv[s]
    nb = B.nb[s]
    nc = B.nc[s]
    no = B.no[s]
    nl = B.nl[s]
    NO = B.obs.shape[2]
    NL = B.Lout.shape[1]
    NC = B.ckind.shape[1]
    h = B.dt[s]
    g = B.gamma[s]
    b = B.beta[s]
    mu = B.acoef[s, 0]
    ca = B.acoef[s, 1]
    cb = B.acoef[s, 2]
    b0 = B.acoef[s, 3]
    c1 = (0.5 - b) * h * h
    c2 = (1.0 - g) * h
    bh2 = b * h * h
    gh = g * h
    nsteps = B.step_off[s + 1] - B.step_off[s] - 1
    tabled = B.shape_kind[s] == 1
    scorr = B.scorr[s]
    span = B.span[s]
    pa = B.prof_start[s]
    pb = B.prof_end[s]
    uni = B.uni[s]
    jc = B.cdof[s, :nc]
    ja = B.tyre_a[s, :nc]
    kk = B.ck[s, :nc]
    cd = B.cc[s, :nc]
    clen = B.clen[s, :nc]
    rlen = B.rlen[s, :nc]
    x0 = B.cx0[s, :nc]
    vel = B.cvel[s, :nc]
    tk_ = B.tyre_k[s, :nc]
    tc_ = B.tyre_c[s, :nc]
    alpha = np.empty(nc)
    at_ = np.empty(nc)
    for i in range(nc):
        alpha[i] = g * h * cd[i] + bh2 * kk[i]
        at_[i] = g * h * tc_[i] + bh2 * tk_[i]
    Dinv = np.empty(nb)
    for n in range(nb):
        Dinv[n] = 1.0 / (mu * B.Mb[s, n] + g * h * B.Cb[s, n] + bh2 * B.Kb[s, n])
    Si = Sinv[s, :nv, :nv]
    # closed-form shapes: the patch ends' sin and cos rotated step by step (lanes.py)
    k1 = np.pi / span
    sL = np.sin(k1 * span)
    cL = np.cos(k1 * span)
    inv_a = np.empty(nc)
    dlt = np.empty((2, nc))
    for i in range(nc):
        inv_a[i] = 1.0 / clen[i] if clen[i] > 0.0 else 0.0
        dlt[0, i] = np.cos(k1 * vel[i] * h)
        dlt[1, i] = np.sin(k1 * vel[i] * h)
    tr = np.empty((4, nc))
    rec = np.empty((10, nc))
    live = np.empty(nc)
    # state
    u = B.u0[s, :nv].copy()
    v = B.v0[s, :nv].copy()
    a = B.a0[s, :nv].copy()
    ut = np.empty(nv)
    vt = np.empty(nv)
    rv = np.empty(nv)
    y = np.empty(nv)
    Bv = np.zeros(nv)
    for r in range(nv):
        acc = 0.0
        for m in range(nv):
            acc += B.Mv[s, r, m] * a[m]
        Bv[r] = b0 * acc
    q = np.zeros(nb)
    qd = np.zeros(nb)
    qdd = np.zeros(nb)
    qt = np.empty(nb)
    qdt = np.empty(nb)
    rb = np.empty(nb)
    Bb = np.zeros(nb)
    PH = np.zeros((nc, nb))
    DPH = np.zeros((nc, nb))
    V = np.zeros((nc, nb))
    RW = np.zeros((nc, no))
    RM = np.zeros((nc, no))
    RB = np.zeros(nc)
    DRB = np.zeros(nc)
    F = np.empty(nc)
    Ft = np.empty(nc)
    d = np.empty(nc)
    dd = np.empty(nc)
    hk = np.empty(nc)
    w = np.empty(nc)
    wd = np.empty(nc)
    G = np.empty((nc, nc))
    Am = np.empty((nc, nc))
    z = np.empty(nc)
    jj = np.full((nc, 2), -1, dtype=np.int64)
    bw = np.zeros(no)
    bacc = np.zeros(no)
    bmom = np.zeros(no)
    bvel = np.zeros(no)
    for i in range(nc):
        rr, dr, _ = _profile_at(B.pxs, B.pr, B.pslope, B.pcum, pa, pb, x0[i], rlen[i],
                                vel[i], jj, i)
        d[i] = u[jc[i]] + rr
        dd[i] = a[jc[i]]
        F[i] = kk[i] * d[i] + cd[i] * (v[jc[i]] + dr)
    for c in range(stats.shape[1]):
        stats[s, c, 0] = -np.inf
        stats[s, c, 1] = np.inf
    hbase = B.hist_off[s]
    rec_s = B.record[s]
    dec = B.decim[s]
    on_deck = _any_on(x0, clen, span, 0.0, vel, nc)
    toff, tcol = _row_terms(B.Lout, s, nl, nv, nc)
    _record_multi(0.0, s, nv, nc, no, nl, u, v, a, F, d, dd, bw, bacc, bmom, bvel, RW, RM,
                  B.Lout, toff, tcol, NO, NL, NC, stats, hist, B.hcol, hbase, rec_s, on_deck)
    ok = True
    for k in range(1, nsteps + 1):
        for r in range(nv):
            ut[r] = u[r] + h * v[r] + c1 * a[r]
            vt[r] = v[r] + c2 * a[r]
        for r in range(nv):
            acc = B.fv[s, r] - Bv[r]
            for m in range(nv):
                acc -= B.Cv[s, r, m] * vt[m] + B.Kv[s, r, m] * ut[m]
            rv[r] = acc
        for n in range(nb):
            qt[n] = q[n] + h * qd[n] + c1 * qdd[n]
            qdt[n] = qd[n] + c2 * qdd[n]
            rb[n] = -B.Cb[s, n] * qdt[n] - B.Kb[s, n] * qt[n] - Bb[n]
        # shapes and road under each patch at t_k; the static residual R_ip
        tk = k * h
        on_deck = _any_on(x0, clen, span, tk, vel, nc)
        row = B.tab_off[s] + k
        for i in range(nc):
            xi = x0[i] + vel[i] * tk
            if tabled:
                for n in range(nb):
                    PH[i, n] = B.PHI[row, i, n]
                    DPH[i, n] = B.DPHI[row, i, n]
            else:
                _ends_lane(k, xi, clen[i], k1, dlt, tr, i)
                live[i] = _sine_seed(xi, clen[i], span, tr, sL, cL, rec, i)
                _sine_shapes(i, nb, k1, vel[i], clen[i] > 0.0, inv_a[i], live[i], rec, PH,
                             DPH)
            RB[i], DRB[i], _ = _profile_at(B.pxs, B.pr, B.pslope, B.pcum, pa, pb, xi,
                                           rlen[i], vel[i], jj, i)
            if scorr:
                for p in range(no):
                    if tabled:
                        ws = B.WS[row, i, p]
                        ms = B.MS[row, i, p]
                    else:
                        ws, ms = _ss_static_patch_at(xi, clen[i], span, B.flex[s],
                                                     B.obs_x[s, p])
                    for n in range(nb):
                        f = PH[i, n] / B.Kb[s, n]
                        ws -= B.obs[s, 0, p, n] * f
                        ms -= B.obs[s, 2, p, n] * f
                    RW[i, p] = ws
                    RM[i, p] = ms
        # predictor forces F̃, coupling rows V, h = Vᵀ D⁻¹ r̃_b, G = Vᵀ D⁻¹ Φ
        for i in range(nc):
            ww = 0.0
            wwd = 0.0
            hh = 0.0
            for n in range(nb):
                ww += PH[i, n] * qt[n]
                wwd += PH[i, n] * qdt[n] + DPH[i, n] * qt[n]
                vn = alpha[i] * PH[i, n] + bh2 * cd[i] * DPH[i, n]
                V[i, n] = vn
                hh += vn * Dinv[n] * rb[n]
            w[i] = ww
            wd[i] = wwd
            hk[i] = hh
            Ft[i] = kk[i] * (ut[jc[i]] - ww + RB[i]) + cd[i] * (vt[jc[i]] - wwd + DRB[i])
        for i in range(nc):
            for m in range(nc):
                acc = 0.0
                for n in range(nb):
                    acc += V[i, n] * Dinv[n] * PH[m, n]
                G[i, m] = acc
        # y = S_vv⁻¹ (r̃_v − E F̃)
        for r in range(nv):
            acc = 0.0
            for m in range(nv):
                acc += Si[r, m] * rv[m]
            for i in range(nc):
                acc -= Si[r, jc[i]] * Ft[i]
            y[r] = acc
        # (I + G − G A Eᵀ W) z = h + G F̃ + G A Eᵀ y
        for i in range(nc):
            acc = hk[i]
            for m in range(nc):
                acc += G[i, m] * (Ft[m] + alpha[m] * y[jc[m]])
                gw = 0.0
                for e in range(nc):
                    gw += G[i, e] * alpha[e] * Si[jc[e], jc[m]]
                Am[i, m] = (1.0 if i == m else 0.0) + G[i, m] - gw
            z[i] = acc
        if not _solve_small(Am, z, nc):
            ok = False
            break
        for r in range(nv):
            acc = y[r]
            for i in range(nc):
                acc += Si[r, jc[i]] * z[i]
            a[r] = acc
        for i in range(nc):
            F[i] = Ft[i] - z[i] + alpha[i] * a[jc[i]]
        if uni and _leaves(nc, ja, jc, F, ut, vt, a, tk_, tc_, at_):
            ok = False  # a tyre would leave the road: the general kernel's active set
            break
        # generalized-α carried load (Newmark: c_a = c_b = 0) and correctors
        for r in range(nv):
            acc = 0.0
            for m in range(nv):
                acc += B.Mv[s, r, m] * a[m]
            Bv[r] = ca * acc + cb * Bv[r]
        big = 0.0
        fin = 0.0
        for n in range(nb):
            acc = rb[n]
            for i in range(nc):
                acc += PH[i, n] * F[i]
            qdd_ = Dinv[n] * acc
            Bb[n] = cb * Bb[n] + ca * B.Mb[s, n] * qdd_
            qdd[n] = qdd_
            q[n] = qt[n] + bh2 * qdd_
            qd[n] = qdt[n] + gh * qdd_
            big += abs(q[n])
            fin += qdd_
        for r in range(nv):
            u[r] = ut[r] + bh2 * a[r]
            v[r] = vt[r] + gh * a[r]
            big += abs(u[r])
            fin += a[r]
        for i in range(nc):
            wc = 0.0
            for n in range(nb):
                wc += PH[i, n] * q[n]
            d[i] = u[jc[i]] - wc + RB[i]
            dd[i] = a[jc[i]]
            fin += F[i]
        if not (np.isfinite(big) and np.isfinite(fin) and big <= BLOWUP_LIMIT):
            ok = False
            break
        for p in range(no):
            sw = 0.0
            sa = 0.0
            sm = 0.0
            sv = 0.0
            for n in range(nb):
                sw += B.obs[s, 0, p, n] * q[n]
                sa += B.obs[s, 1, p, n] * qdd[n]
                sm += B.obs[s, 2, p, n] * q[n]
                sv += B.obs[s, 0, p, n] * qd[n]
            bw[p] = sw
            bacc[p] = sa
            bmom[p] = sm
            bvel[p] = sv
        write = rec_s and k % dec == 0
        _record_multi(tk, s, nv, nc, no, nl, u, v, a, F, d, dd, bw, bacc, bmom, bvel, RW, RM,
                      B.Lout, toff, tcol, NO, NL, NC, stats, hist, B.hcol, hbase + k // dec,
                      write, on_deck)
    status[s] = 0 if ok else STATUS_FALLBACK


@njit(cache=True, inline="always")
def _any_on(x0, clen, span, t, vel, nc):
    """True where any patch touches the deck [0, span] at time t."""
    for i in range(nc):
        xi = x0[i] + vel[i] * t
        if xi + 0.5 * clen[i] >= 0.0 and xi - 0.5 * clen[i] <= span:
            return True
    return False


@njit(cache=True, inline="always")
def _sine_shapes(i, nb, k1, v, patch, inv_a, live, rec, PH, DPH):
    """PH[i, :nb], DPH[i, :nb]: modes._sine_patch_at of contact i by the Chebyshev
    recurrences started by lanes._sine_seed (rec[:, i])."""
    sl, cl, slp, clp, cl1 = rec[0, i], rec[1, i], rec[2, i], rec[3, i], rec[4, i]
    sh, ch, shp, chp, ch1 = rec[5, i], rec[6, i], rec[7, i], rec[8, i], rec[9, i]
    for n in range(nb):
        kn = k1 * (n + 1)
        if patch:
            PH[i, n] = (cl - ch) * inv_a / kn * live
            DPH[i, n] = v * (sh - sl) * inv_a * live
            sh, shp = 2.0 * ch1 * sh - shp, sh
            ch, chp = 2.0 * ch1 * ch - chp, ch
        else:
            PH[i, n] = sl * live
            DPH[i, n] = v * kn * cl * live
        sl, slp = 2.0 * cl1 * sl - slp, sl
        cl, clp = 2.0 * cl1 * cl - clp, cl


@njit(cache=True, inline="always")
def _leaves(nc, ja, jc, F, ut, vt, a, tk_, tc_, at_):
    """True where a tyre's force comes out tensile: the contact spring's own force
    (tyre_a −1) or the internal tyre's between axle ja and plate jc (−2: none to check)."""
    for i in range(nc):
        if ja[i] == -2:
            continue
        if ja[i] == -1:
            f = F[i]
        else:
            f = (tk_[i] * (ut[ja[i]] - ut[jc[i]]) + tc_[i] * (vt[ja[i]] - vt[jc[i]])
                 + at_[i] * (a[ja[i]] - a[jc[i]]))
        if f < 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def _stat_multi(stats, s, c, val, t, hist, hcol, hrow, write, use):
    if use:
        if val > stats[s, c, 0]:
            stats[s, c, 0] = val
            stats[s, c, 2] = t
        if val < stats[s, c, 1]:
            stats[s, c, 1] = val
            stats[s, c, 3] = t
    if write and hcol[c] >= 0:
        hist[hrow, hcol[c]] = val


@njit(cache=True)
def _row_terms(Lout, s, nl, nv, nc):
    """(toff (nl+1,), tcol): the columns of scenario s's vehicle output row r with a nonzero
    coefficient are tcol[toff[r]:toff[r+1]], in the order the general kernel sums them
    (u, u̇, ü of each DOF in turn, then F, d, d̈ of each contact): skipping zero terms
    leaves the sums as they are (a row holds a few of its 3 nv + 3 nc terms)."""
    order = np.empty(3 * (nv + nc), dtype=np.int64)
    for m in range(nv):
        order[3 * m] = m
        order[3 * m + 1] = nv + m
        order[3 * m + 2] = 2 * nv + m
    for i in range(nc):
        order[3 * nv + 3 * i] = 3 * nv + i
        order[3 * nv + 3 * i + 1] = 3 * nv + nc + i
        order[3 * nv + 3 * i + 2] = 3 * nv + 2 * nc + i
    toff = np.zeros(nl + 1, dtype=np.int64)
    cols = np.empty(max(nl * order.size, 1), dtype=np.int64)
    k = 0
    for r in range(nl):
        for c in order:
            if Lout[s, r, c] != 0.0:
                cols[k] = c
                k += 1
        toff[r + 1] = k
    return toff, cols[:k]


@njit(cache=True, inline="always")
def _record_multi(t, s, nv, nc, no, nl, u, v, a, F, d, dd, bw, bacc, bmom, bvel, RW, RM, Lout,
                  toff, tcol, NO, NL, NC, stats, hist, hcol, hrow, write, on_deck):
    """newmark._record from the modal sums at the output points (every tyre on the road:
    no output row is zeroed; vehicle rows by their nonzero terms, _row_terms)."""
    for p in range(no):
        wv = bw[p]
        mv = bmom[p]
        for i in range(nc):
            wv += RW[i, p] * F[i]
            mv += RM[i, p] * F[i]
        _stat_multi(stats, s, p, wv, t, hist, hcol, hrow, write, True)
        _stat_multi(stats, s, NO + p, bacc[p], t, hist, hcol, hrow, write, True)
        _stat_multi(stats, s, 2 * NO + p, mv, t, hist, hcol, hrow, write, True)
        _stat_multi(stats, s, 3 * NO + p, bvel[p], t, hist, hcol, hrow, write, True)
    base = 4 * NO
    for r in range(nl):
        val = 0.0
        for e in range(toff[r], toff[r + 1]):
            c = tcol[e]
            if c < nv:
                x = u[c]
            elif c < 2 * nv:
                x = v[c - nv]
            elif c < 3 * nv:
                x = a[c - 2 * nv]
            elif c < 3 * nv + nc:
                x = F[c - 3 * nv]
            elif c < 3 * nv + 2 * nc:
                x = d[c - 3 * nv - nc]
            else:
                x = dd[c - 3 * nv - 2 * nc]
            val += Lout[s, r, c] * x
        _stat_multi(stats, s, base + r, val, t, hist, hcol, hrow, write, on_deck)
    base += NL
    for i in range(nc):
        _stat_multi(stats, s, base + i, F[i], t, hist, hcol, hrow, write, on_deck)
        _stat_multi(stats, s, base + NC + i, d[i], t, hist, hcol, hrow, write, on_deck)
