"""The Newmark step of core/newmark.py specialised for the commonest scenarios, with LANES
scenarios side by side and the lanes as the innermost loop, so that the compiler does a
vector register's worth of scenarios (four doubles with AVX2) in one instruction.

Family (``eligible``): every contact a spring on a vehicle DOF (quarter cars, sprung or
moving masses on a pavement spring, tyres on a rigid deck, planar trucks, several vehicles
of a traffic scenario) on the closed-form simply supported beam, every tyre on the road at
t = 0; peaks and history rows as the general kernel keeps them. While every tyre stays on
the road the vehicle block S_vv of the small system of newmark.py (module docstring) is
constant, so its inverse is formed once (``pack.vehicle_inverse``) and a step solves, with
z = Vᵀq̈ the nc coupling unknowns,

    ü_v = y + S_vv⁻¹ E z,   y = S_vv⁻¹ (r̃_v − E F̃),
    (I + G − G α W) z = h + G F̃ + G α Eᵀ y,   W = Eᵀ S_vv⁻¹ E

(newmark._solve_fixed_set: one contact in closed form, z = (h + G F̃ + G α y_j) / (1 + G −
G α W); two by a branch-free copy of its elimination, every lane at once (_solve_two);
more by that elimination lane by lane) in place of the Gaussian elimination of
the general kernel's whole small system; everything else is the same arithmetic in the same
order, and the results are the general kernel's bit for bit (tests/test_lanes.py). A lane
whose tyre would leave the road (the one-way contact's active set changes), whose response
breaks down or blows up is handed back (STATUS_FALLBACK) and integrated again by the
general kernel, which reports what happened. The road under each contact, step by step,
is read from tables made before the time loop (core/lane_roads.py: why).

The contact count is part of the compiled code: integrate_group gets it as the length of a
tuple (a type to numba), so each count is compiled on its first use and its loops over the
contacts have a constant trip count. With the count a run-time number the one-contact
kernel ran 5 % slower (its contact loops kept; benchmarks/README.md).

How the lanes become vector code: ``_steps`` (the time loop) and ``_record_lanes`` get every
array they touch as an argument and are compiled with ``noalias`` (core/jit.py), so LLVM may
take it that no two of them overlap. Before (arrays allocated in the loop's own function, a
run-time lane count), LLVM guarded each loop over the lanes with run-time overlap checks
beside a scalar copy: 342 against 201 ns of CPU per scenario-step on the benchmark grid
(benchmarks/README.md), the same numbers bit for bit. The loops run over range(LANES), a
constant: LLVM unrolls some of them completely, and those stay scalar (numba runs LLVM
without its SLP vectoriser), the others become vector loops; a run-time lane count, with
which every loop stays a vector loop, measured the same. The loops over the lanes, the
modes and the output points are swapped against the general kernel, not the sums: each
lane adds its terms in the order the general kernel does. (A vehicle output row skips the
terms that are zero in every lane of its group, so a peak of exactly zero may take the other
sign of zero with other group-mates; nothing else depends on them.) The three compiled
functions are optimised at LLVM's level 2, not numba's 3: 10-12 % faster, the same bits
(core/jit.py: why). Why 32 lanes (eight vectors of four doubles per loop): at level 2 they
ran 108-114 ns per scenario-step on the benchmark grid against 117-123 with 16, 130-135
with 8 and 127-129 with 64 (`benchmarks/bench_kernels.py`, 1 thread, alternately), the
same bits and the same compile time; 16 was the best at level 3.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit

from .jit import kernel_jit, map_threads
from .lane_roads import lane_road_tables
from .modes import _ends_trig, _ss_static_patch_at
from .newmark import BLOWUP_LIMIT, _row_terms, _solve_small

LANES = 32  # scenarios per group (module docstring: why 32)
STATUS_FALLBACK = -1  # lane handed back to the general kernel


def eligible(B) -> np.ndarray:
    """(S,) True where scenario s of the packed batch B belongs to the lane family: every
    contact a spring on a vehicle DOF, on the road at t = 0, on the closed-form simply
    supported beam, at constant speed (a vehicle that brakes or speeds up is the general
    kernel's)."""
    S, NC = B.ckind.shape
    real = np.arange(NC)[None, :] < B.nc[:, None]  # the padded contacts aside
    springs = ((B.ckind == 0) | ~real).all(axis=1)
    on_road = (B.act0 | ~real).all(axis=1)
    steady = (B.cacc == 0.0).all(axis=1)
    return (B.nc >= 1) & springs & on_road & (B.shape_kind == 0) & (B.nv >= 1) & steady


def lane_groups(B, which) -> np.ndarray:
    """(G, LANES) scenario indices: scenarios of equal sizes and contact layout side by
    side, ordered by step count so that the lanes of a group end together; a short last
    group is padded with -1 (lanes computed, never written). Layouts in the order of their
    first scenario, a layout's scenarios by steps (ties in batch order), the groups longest
    first; in numpy (a loop over the scenarios cost 2 ms a 256-scenario batch)."""
    steps = B.step_off[1:] - B.step_off[:-1]
    s = np.flatnonzero(which)
    if s.size == 0:
        return np.zeros((0, LANES), dtype=np.int64)
    # the layout of each scenario as one row of integers (a padded contact's entries -2,
    # a value no real contact has in these columns)
    pad = np.arange(B.ckind.shape[1])[None, :] >= B.nc[s][:, None]
    layout = np.column_stack([
        B.nv[s], B.nb[s], B.no[s], B.nl[s], B.nc[s], B.uni[s], B.scorr[s],
        np.where(pad, -2, B.cdof[s]), np.where(pad, -2, B.tyre_a[s]),
        np.where(pad, -2, B.clen[s] > 0.0)]).astype(np.int64)
    if (layout == layout[0]).all():  # the common case: one layout (np.unique is slower)
        lay = np.zeros(s.size, dtype=np.int64)
    else:
        _, first, inv = np.unique(layout, axis=0, return_index=True, return_inverse=True)
        rank = np.empty(first.size, dtype=np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(first.size)
        lay = rank[inv.reshape(-1)]  # a layout's place by its first scenario
    order = np.lexsort((steps[s], lay))  # stable: ties keep the batch order
    s, lay = s[order], lay[order]
    # each layout's run cut into rows of LANES
    run_start = np.flatnonzero(np.r_[True, lay[1:] != lay[:-1]])
    pos = np.arange(s.size) - np.repeat(run_start, np.diff(np.r_[run_start, s.size]))
    new_row = pos % LANES == 0
    row = np.cumsum(new_row) - 1
    groups = np.full((int(row[-1]) + 1, LANES), -1, dtype=np.int64)
    groups[row, pos % LANES] = s
    # longest first (a row's last scenario is its longest): the thread pool hands the
    # groups out in this order as threads come free, so the short ones fill in at the end
    last = np.flatnonzero(np.r_[new_row[1:], True])
    return groups[np.argsort(-steps[s[last]], kind="stable")]


def lane_kernel(B, groups, Sinv, stats, hist, status, on_done=None):
    """Integrate the scenarios of ``groups`` (lane_groups) of batch B into stats and status
    (the general kernel's output arrays, core/pack.Outputs); Sinv (S, NV, NV) holds each
    scenario's S_vv⁻¹. Lanes run to their group's longest scenario; a lane's peaks stop at
    its own last step. The groups run on a pool of numba.get_num_threads() threads
    (core/jit.map_threads; on_done(k, n) as k of the n groups are done)."""
    NO = B.obs.shape[2]
    NL = B.Lout.shape[1]
    NC = B.ckind.shape[1]
    nch = stats.shape[1]
    rtab, roff = lane_road_tables(B, groups)
    map_threads(lambda grp: integrate_group(B, grp, Sinv, stats, hist, status, NO, NL, NC, nch,
                                            rtab, roff, _contacts(B, grp)),
                list(groups), on_done)


def _contacts(B, grp) -> tuple:
    """The contact count of group grp as integrate_group gets it: a tuple that long (its
    length is a type to numba, module docstring)."""
    return (0,) * int(B.nc[grp[0]])


def compiled_for(B, groups) -> set:
    """The numba types of integrate_group's last argument (the contact count, last so that
    solver._uncompiled finds it) that the groups need, one per contact count (which is
    compiled on its first use)."""
    return {numba.typeof(_contacts(B, grp)) for grp in groups}


@kernel_jit(opt=2)
def integrate_group(B, grp, Sinv, stats, hist, status, NO, NL, NC, nch, rtab, roff, ncs):
    """One group of lane_kernel: the scenarios grp (row of lane_groups) side by side.
    Per-contact arrays are (nc, LANES); the patch-end recurrences and trig
    of contact c in lane l are slot c·LANES + l of their arrays. The road under contact c
    of scenario s at step k is rtab[roff[s, c] + 2k] (r̄) and the next (v dr̄/dx); roff -1:
    a smooth road (core/lane_roads.py)."""
    # the lane count as a run-time number here (grp has LANES entries): LLVM then leaves
    # the set-up's loops as loops, where with the constant it unrolled and vectorised them
    # for 1.1 s of a first run's compile; the set-up runs once per group
    L = grp.shape[0]
    s0 = grp[0]
    lane_s = np.empty(L, dtype=np.int64)
    for l in range(L):
        lane_s[l] = grp[l] if grp[l] >= 0 else s0
    nv = B.nv[s0]
    nb = B.nb[s0]
    no = B.no[s0]
    nl = B.nl[s0]
    nc = len(ncs)
    uni = B.uni[s0]
    scorr = B.scorr[s0]
    # the contact layout, the same in every lane (lane_groups)
    jc = np.empty(nc, dtype=np.int64)  # the vehicle DOF each contact spring is on
    jac = np.empty(nc, dtype=np.int64)  # its tyre's axle DOF (-1 the spring, -2 none)
    patchc = np.empty(nc, dtype=np.bool_)  # a patch (else a point contact)
    for c in range(nc):
        jc[c] = B.cdof[s0, c]
        jac[c] = B.tyre_a[s0, c]
        patchc[c] = B.clen[s0, c] > 0.0
    # per-lane constants
    h = np.empty(L)
    g = np.empty(L)
    b = np.empty(L)
    mu = np.empty(L)
    ca = np.empty(L)
    cb = np.empty(L)
    c1 = np.empty(L)
    c2 = np.empty(L)
    bh2 = np.empty(L)
    gh = np.empty(L)
    span = np.empty(L)
    flex = np.empty(L)
    nst = np.empty(L, dtype=np.int64)
    # per contact and lane
    kk = np.empty((nc, L))
    cd = np.empty((nc, L))
    alpha = np.empty((nc, L))
    bhc = np.empty((nc, L))
    tk_ = np.empty((nc, L))
    tc_ = np.empty((nc, L))
    at_ = np.empty((nc, L))
    clen = np.empty((nc, L))
    x0 = np.empty((nc, L))
    vel = np.empty((nc, L))
    Mv = np.empty((nv, nv, L))
    Cv = np.empty((nv, nv, L))
    Kv = np.empty((nv, nv, L))
    Si = np.empty((nv, nv, L))
    fv = np.empty((nv, L))
    Cb = np.empty((nb, L))
    Kb = np.empty((nb, L))
    MbA = np.empty((nb, L))
    Dinv = np.empty((nb, L))
    obs = np.empty((3, no, nb, L))
    obs_x = np.empty((no, L))
    nlo = 3 * nv + 3 * nc
    Lo = np.empty((nl, nlo, L))
    for l in range(L):
        s = lane_s[l]
        h[l] = B.dt[s]
        g[l] = B.gamma[s]
        b[l] = B.beta[s]
        mu[l] = B.acoef[s, 0]
        ca[l] = B.acoef[s, 1]
        cb[l] = B.acoef[s, 2]
        c1[l] = (0.5 - b[l]) * h[l] * h[l]
        c2[l] = (1.0 - g[l]) * h[l]
        bh2[l] = b[l] * h[l] * h[l]
        gh[l] = g[l] * h[l]
        for c in range(nc):
            kk[c, l] = B.ck[s, c]
            cd[c, l] = B.cc[s, c]
            alpha[c, l] = g[l] * h[l] * cd[c, l] + b[l] * h[l] * h[l] * kk[c, l]
            bhc[c, l] = b[l] * h[l] * h[l] * cd[c, l]
            tk_[c, l] = B.tyre_k[s, c]
            tc_[c, l] = B.tyre_c[s, c]
            at_[c, l] = g[l] * h[l] * tc_[c, l] + b[l] * h[l] * h[l] * tk_[c, l]
            clen[c, l] = B.clen[s, c]
            x0[c, l] = B.cx0[s, c]
            vel[c, l] = B.cvel[s, c]
        span[l] = B.span[s]
        flex[l] = B.flex[s]
        nst[l] = B.step_off[s + 1] - B.step_off[s] - 1
        for r in range(nv):
            fv[r, l] = B.fv[s, r]
            for m in range(nv):
                Mv[r, m, l] = B.Mv[s, r, m]
                Cv[r, m, l] = B.Cv[s, r, m]
                Kv[r, m, l] = B.Kv[s, r, m]
                Si[r, m, l] = Sinv[s, r, m]
        for n in range(nb):
            Cb[n, l] = B.Cb[s, n]
            Kb[n, l] = B.Kb[s, n]
            MbA[n, l] = B.Mb[s, n]
            Dinv[n, l] = 1.0 / (mu[l] * B.Mb[s, n] + g[l] * h[l] * B.Cb[s, n]
                                + b[l] * h[l] * h[l] * B.Kb[s, n])
        for p in range(no):
            obs_x[p, l] = B.obs_x[s, p]
            for q_ in range(3):
                for n in range(nb):
                    obs[q_, p, n, l] = B.obs[s, q_, p, n]
        for r in range(nl):
            for m in range(nlo):
                Lo[r, m, l] = B.Lout[s, r, m]
    # state
    u = np.empty((nv, L))
    v = np.empty((nv, L))
    a = np.empty((nv, L))
    Bv = np.zeros((nv, L))
    ro = np.empty(nc * L, dtype=np.int64)  # each slot's road table in rtab (-1: smooth)
    st = np.empty((5, nch, L))  # max, min, t_max, t_min, value now
    d = np.empty((nc, L))
    dd = np.empty((nc, L))
    F = np.empty((nc, L))
    on = np.empty(L, dtype=np.bool_)
    for l in range(L):
        s = lane_s[l]
        b0 = B.acoef[s, 3]
        for r in range(nv):
            u[r, l] = B.u0[s, r]
            v[r, l] = B.v0[s, r]
            a[r, l] = B.a0[s, r]
        for r in range(nv):
            acc = 0.0
            for m in range(nv):
                acc += Mv[r, m, l] * a[m, l]
            Bv[r, l] = b0 * acc
        on[l] = False
        for c in range(nc):
            i = c * L + l
            o = roff[s, c]
            ro[i] = o
            rr = rtab[o] if o >= 0 else 0.0
            dr = rtab[o + 1] if o >= 0 else 0.0
            j = jc[c]
            d[c, l] = u[j, l] + rr
            dd[c, l] = a[j, l]
            F[c, l] = kk[c, l] * d[c, l] + cd[c, l] * (v[j, l] + dr)
            if x0[c, l] + 0.5 * clen[c, l] >= 0.0 and x0[c, l] - 0.5 * clen[c, l] <= span[l]:
                on[l] = True
        for m in range(nch):
            st[0, m, l] = -np.inf
            st[1, m, l] = np.inf
            st[2, m, l] = np.nan
            st[3, m, l] = np.nan
            st[4, m, l] = 0.0  # a channel this scenario lacks: 0 in its history rows
    # vehicle output rows: only the terms nonzero in some lane (newmark._row_terms)
    used = np.zeros((nl, nlo))
    for r in range(nl):
        for m in range(nlo):
            for l in range(L):
                if Lo[r, m, l] != 0.0:
                    used[r, m] = 1.0
    terms = _row_terms(used, nv, nc, nl)
    # history rows: from hist_off[s], every decim[s]-th step, where the scenario records
    # them (a padded lane never does)
    hbase = np.empty(L, dtype=np.int64)
    dec = np.empty(L, dtype=np.int64)
    recd = np.empty(L, dtype=np.bool_)
    for l in range(L):
        s = lane_s[l]
        hbase[l] = B.hist_off[s]
        dec[l] = B.decim[s]
        recd[l] = B.record[s] and grp[l] >= 0
    act = np.empty(L, dtype=np.bool_)  # the lane has not ended
    onl = np.empty(L, dtype=np.bool_)  # ... and a patch is on the deck
    for l in range(L):
        act[l] = True
        onl[l] = on[l]
    tk = np.zeros(L)  # the step's time per lane [s]
    val = np.empty(L)
    RW = np.zeros((nc, no, L))
    RM = np.zeros((nc, no, L))
    # step 0: the start state (the deck at rest)
    _record_lanes(nv, ncs, no, nl, u, v, a, F, d, dd, np.zeros((no, L)), np.zeros((no, L)),
                  np.zeros((no, L)), np.zeros((no, L)), RW, RM, Lo, terms, NO, NL, NC,
                  st[0], st[1], st[2], st[3], st[4], tk, act, onl, val)
    for l in range(L):
        if recd[l]:
            _history_row(st[4], l, hist, B.hcol, hbase[l])
    ns = nc * L
    rec = np.empty((10, ns))  # Chebyshev recurrence state of the patch ends (_sine_seed)
    tr = np.empty((4, ns))  # sin, cos of k₁x at the patch ends (modes._ends_trig)
    dlt = np.empty((2, ns))  # cos, sin of the angle k₁ v Δt a step moves them by
    k1s = np.empty(L)  # π/L [1/m]
    inv_a = np.empty((nc, L))
    sL = np.empty(L)
    cL = np.empty(L)
    for l in range(L):
        k1 = np.pi / span[l]
        k1s[l] = k1
        sL[l] = np.sin(k1 * span[l])
        cL[l] = np.cos(k1 * span[l])
        for c in range(nc):
            i = c * L + l
            inv_a[c, l] = 1.0 / clen[c, l] if clen[c, l] > 0.0 else 0.0
            dlt[0, i] = np.cos(k1 * vel[c, l] * h[l])
            dlt[1, i] = np.sin(k1 * vel[c, l] * h[l])
    bad = np.zeros(L, dtype=np.bool_)
    # the step's work arrays, allocated here: _steps is told no two of them overlap
    ut = np.empty((nv, L))
    vt = np.empty((nv, L))
    rv = np.empty((nv, L))
    xr = np.empty((nv, L))
    y = np.empty((nv, L))
    q = np.zeros((nb, L))
    qd = np.zeros((nb, L))
    qdd = np.zeros((nb, L))
    qt = np.empty((nb, L))
    qdt = np.empty((nb, L))
    rb = np.empty((nb, L))
    Bb = np.zeros((nb, L))
    PH = np.zeros((nc, nb, L))
    DPH = np.zeros((nc, nb, L))
    RB = np.zeros((nc, L))
    DRB = np.zeros((nc, L))
    Ft = np.empty((nc, L))
    hk = np.empty((nc, L))
    VN = np.empty((nc, L))
    Gs = np.empty((nc, nc, L))
    live = np.empty((nc, L))  # 1: the patch touches the deck (else its shapes are 0)
    w = np.empty((nc, L))
    wd = np.empty((nc, L))
    wc = np.empty((nc, L))
    z = np.empty((nc, L))
    Mz = np.empty((nc, nc, L))  # the nc × nc system's matrix (nc > 1)
    Az = np.empty((nc, nc))  # ... of one lane
    bz = np.empty(nc)
    big = np.empty(L)
    fin = np.empty(L)
    acc_ = np.empty(L)
    bw = np.empty((no, L))
    bacc = np.empty((no, L))
    bmom = np.empty((no, L))
    bvel = np.empty((no, L))
    mva = np.empty(L)  # (M ü) of a vehicle row, per lane
    # the longest lane's steps (started from the array: a kmax started at the constant 0
    # would be typed as a literal first and _steps compiled twice; loops here and below,
    # not nst.max() and recd.any(), which numba compiles for 0.5 s on a first run)
    kmax = nst[0]
    for l in range(1, L):
        kmax = max(kmax, nst[l])
    _steps(kmax, nv, nb, no, nl, ncs, jc, jac, patchc, uni, scorr, NO, NL, NC,
           h, c1, c2, bh2, gh, kk, cd, alpha, bhc, tk_, tc_, at_, clen, x0, vel, span,
           flex, ca, cb, nst, k1s, inv_a, dlt, sL, cL, obs_x,
           fv, Mv, Cv, Kv, Si, Cb, Kb, MbA, Dinv, obs, Lo, terms,
           rtab, ro, tr,
           u, v, a, Bv, F, d, dd, on, act, onl, tk, bad,
           rec[0], rec[1], rec[2], rec[3], rec[4], rec[5], rec[6], rec[7], rec[8], rec[9],
           st[0], st[1], st[2], st[3], st[4],
           ut, vt, rv, xr, y, q, qd, qdd, qt, qdt, rb, Bb, PH, DPH, RW, RM, RB, DRB, Ft, hk,
           VN, Gs, live, w, wd, wc, z, Mz, Az, bz, big, fin, acc_, bw, bacc, bmom, bvel, mva,
           val, recd, dec, hbase, B.hcol, hist)
    for l in range(L):
        s = grp[l]
        if s < 0:
            continue
        if bad[l]:
            status[s] = STATUS_FALLBACK
            continue
        status[s] = 0
        for m in range(nch):
            for e in range(4):
                stats[s, m, e] = st[e, m, l]


# The time loop apart from the set-up, compiled with noalias (core/jit.py: every array it
# gets is its own memory, so LLVM needs no overlap checks around its loops over the lanes),
# and without the wrappers that would let Python call it (internal: 1 s less compile).
# integrate_group calls it (LLVM does not inline it; numba still links a copy of its code
# into integrate_group's and compiles that again). Tried and not kept: the set-up done in
# numpy with only this compiled (16 against 22 s of compile, but 10 % slower to run: 246
# against 222 ns per scenario-step); the set-up's arrays made in numpy and the loop in the
# same compiled function (more compile, not less: 19.5 s, the wrapper unboxing 150 arrays).
@kernel_jit(noalias=True, internal=True, opt=2)
def _steps(kmax, nv, nb, no, nl, ncs, jc, jac, patchc, uni, scorr, NO, NL, NC,
           h, c1, c2, bh2, gh, kk, cd, alpha, bhc, tk_, tc_, at_, clen, x0, vel, span,
           flex, ca, cb, nst, k1s, inv_a, dlt, sL, cL, obs_x,
           fv, Mv, Cv, Kv, Si, Cb, Kb, MbA, Dinv, obs, Lo, terms,
           rtab, ro, tr,
           u, v, a, Bv, F, d, dd, on, act, onl, tk, bad,
           sA, cA, spA, cpA, c1A, sB, cB, spB, cpB, c1B,
           smax, smin, stmax, stmin, snow,
           ut, vt, rv, xr, y, q, qd, qdd, qt, qdt, rb, Bb, PH, DPH, RW, RM, RB, DRB, Ft, hk,
           VN, Gs, live, w, wd, wc, z, Mz, Az, bz, big, fin, acc_, bw, bacc, bmom, bvel, mva,
           val, recd, dec, hbase, hcol, hist):
    """integrate_group's steps 1..kmax: the scenarios of one group side by side."""
    L = LANES
    nc = len(ncs)
    anyrec = False
    for l in range(L):
        anyrec = anyrec or recd[l]
    for k in range(1, kmax + 1):
        # vehicle predictors and residual r̃_v
        for r in range(nv):
            for l in range(L):
                ut[r, l] = u[r, l] + h[l] * v[r, l] + c1[l] * a[r, l]
                vt[r, l] = v[r, l] + c2[l] * a[r, l]
        for r in range(nv):
            for l in range(L):
                rv[r, l] = fv[r, l] - Bv[r, l]
            for m in range(nv):
                for l in range(L):
                    rv[r, l] -= Cv[r, m, l] * vt[m, l] + Kv[r, m, l] * ut[m, l]
        # each patch and the road under it (its table); the exact static part of the
        # static residual (branches: lane by lane)
        for c in range(nc):
            for l in range(L):
                i = c * L + l
                xi = x0[c, l] + vel[c, l] * (k * h[l])
                onc = xi + 0.5 * clen[c, l] >= 0.0 and xi - 0.5 * clen[c, l] <= span[l]
                on[l] = onc or (c > 0 and on[l])
                tr[0, i], tr[1, i], tr[2, i], tr[3, i] = _ends_trig(
                    k, xi, clen[c, l], k1s[l], dlt[0, i], dlt[1, i], tr[0, i], tr[1, i],
                    tr[2, i], tr[3, i])
                live[c, l], s_lo, c_lo, s_hi, c_hi = _sine_seed(
                    xi, clen[c, l], span[l], tr[0, i], tr[1, i], tr[2, i], tr[3, i], sL[l],
                    cL[l])
                sA[i], cA[i], spA[i], cpA[i], c1A[i] = s_lo, c_lo, 0.0, 1.0, c_lo
                sB[i], cB[i], spB[i], cpB[i], c1B[i] = s_hi, c_hi, 0.0, 1.0, c_hi
                o = ro[i]
                if o >= 0:  # the road under the patch, from its table (core/lane_roads.py)
                    RB[c, l] = rtab[o + 2 * k]
                    DRB[c, l] = rtab[o + 2 * k + 1]
                else:
                    RB[c, l] = 0.0
                    DRB[c, l] = 0.0
                if scorr:
                    for p in range(no):
                        RW[c, p, l], RM[c, p, l] = _ss_static_patch_at(
                            xi, clen[c, l], span[l], flex[l], obs_x[p, l])
        # first pass over the modes, the lanes innermost (one SIMD loop each): predictors,
        # shapes (modes._sine_patch_at by its Chebyshev recurrences), each contact's deck
        # motion w = φ̄·q̃, ẇ = φ̄·q̇̃ + φ̄′·q̃, h = Vᵀ D⁻¹ r̃_b and G_ci = V_cᵀ D⁻¹ φ̄_i with
        # V = α φ̄ + βΔt² c φ̄′, the static residual R
        for c in range(nc):
            for l in range(L):
                w[c, l] = 0.0
                wd[c, l] = 0.0
                hk[c, l] = 0.0
            for i2 in range(nc):
                for l in range(L):
                    Gs[c, i2, l] = 0.0
        for n in range(nb):
            for l in range(L):
                qt_ = q[n, l] + h[l] * qd[n, l] + c1[l] * qdd[n, l]
                qdt_ = qd[n, l] + c2[l] * qdd[n, l]
                rb_ = -Cb[n, l] * qdt_ - Kb[n, l] * qt_ - Bb[n, l]
                qt[n, l] = qt_
                qdt[n, l] = qdt_
                rb[n, l] = rb_
            for c in range(nc):
                o = c * L
                if patchc[c]:
                    for l in range(L):
                        kn = k1s[l] * (n + 1)
                        ph = (cA[o + l] - cB[o + l]) * inv_a[c, l] / kn * live[c, l]
                        PH[c, n, l] = ph
                        DPH[c, n, l] = vel[c, l] * (sB[o + l] - sA[o + l]) * inv_a[c, l] * live[c, l]
                        j = o + l  # the upper end
                        sB[j], cB[j], spB[j], cpB[j] = _next_mode(sB[j], cB[j], spB[j],
                                                                  cpB[j], c1B[j])
                else:
                    for l in range(L):
                        kn = k1s[l] * (n + 1)
                        PH[c, n, l] = sA[o + l] * live[c, l]
                        DPH[c, n, l] = vel[c, l] * kn * cA[o + l] * live[c, l]
                for l in range(L):
                    j = o + l  # the lower end (or the point)
                    sA[j], cA[j], spA[j], cpA[j] = _next_mode(sA[j], cA[j], spA[j],
                                                              cpA[j], c1A[j])
                    ph = PH[c, n, l]
                    dph = DPH[c, n, l]
                    w[c, l] += ph * qt[n, l]
                    wd[c, l] += ph * qdt[n, l] + dph * qt[n, l]
                    vn = alpha[c, l] * ph + bhc[c, l] * dph
                    if nc > 1:  # (one contact: no such code, numba prunes it)
                        VN[c, l] = vn
                    hk[c, l] += vn * Dinv[n, l] * rb[n, l]
                    Gs[c, c, l] += vn * Dinv[n, l] * ph
                # the couplings with the contacts before this one (their φ̄ and V are this
                # mode's already): each G_ci still sums over the modes in order
                if nc > 1:
                    for i2 in range(c):
                        for l in range(L):
                            Gs[c, i2, l] += VN[c, l] * Dinv[n, l] * PH[i2, n, l]
                            Gs[i2, c, l] += VN[i2, l] * Dinv[n, l] * PH[c, n, l]
            if scorr:
                for c in range(nc):
                    for p in range(no):
                        for l in range(L):
                            f = PH[c, n, l] / Kb[n, l]
                            RW[c, p, l] -= obs[0, p, n, l] * f
                            RM[c, p, l] -= obs[2, p, n, l] * f
        # the step's accelerations: the small system by the constant inverse
        # (newmark._solve_fixed_set, in its order): y = S_vv⁻¹ (r̃_v − E F̃), then
        # (I + G − G α W) z = h + G F̃ + G α Eᵀ y with W = Eᵀ S_vv⁻¹ E, ü_v = y + S_vv⁻¹ E z
        for c in range(nc):
            j = jc[c]
            for l in range(L):
                Ft[c, l] = (kk[c, l] * (ut[j, l] - w[c, l] + RB[c, l])
                            + cd[c, l] * (vt[j, l] - wd[c, l] + DRB[c, l]))
        if nc == 1:
            _solve_one(nv, jc[0], rv, Ft, hk, Gs, alpha, Si, y, z, a)
        else:
            _solve_many(nv, nc, jc, rv, Ft, hk, Gs, alpha, Si, xr, y, z, a, Mz, Az, bz, bad,
                        nst, k)
        for c in range(nc):
            j = jc[c]
            for l in range(L):
                F[c, l] = Ft[c, l] - z[c, l] + alpha[c, l] * a[j, l]
        if uni:
            # a tyre would leave the road: the general kernel takes the lane
            for c in range(nc):
                ja = jac[c]
                if ja == -2:  # nothing can leave the road (a mass on the pavement)
                    continue
                j = jc[c]
                for l in range(L):
                    if ja == -1:
                        f = F[c, l]
                    else:
                        f = (tk_[c, l] * (ut[ja, l] - ut[j, l])
                             + tc_[c, l] * (vt[ja, l] - vt[j, l])
                             + at_[c, l] * (a[ja, l] - a[j, l]))
                    if f < 0.0 and k <= nst[l]:
                        bad[l] = True
        # generalized-α carried load on the vehicle (Newmark: c_a = c_b = 0) and correctors
        for r in range(nv):
            for l in range(L):
                mva[l] = 0.0
            for m in range(nv):
                for l in range(L):
                    mva[l] += Mv[r, m, l] * a[m, l]
            for l in range(L):
                Bv[r, l] = ca[l] * mva[l] + cb[l] * Bv[r, l]
        for r in range(nv):
            for l in range(L):
                u[r, l] = ut[r, l] + bh2[l] * a[r, l]
                v[r, l] = vt[r, l] + gh[l] * a[r, l]
        # second pass over the modes, the lanes innermost: q̈ = D⁻¹ (r̃_b + Σ φ̄ F), the
        # carried load, correctors, Σ|q| and Σq̈ (breakdown checks), φ̄·q, the deck outputs'
        # sums
        for l in range(L):
            big[l] = 0.0
            fin[l] = 0.0
        for c in range(nc):
            for l in range(L):
                wc[c, l] = 0.0
        for p in range(no):
            for l in range(L):
                bw[p, l] = 0.0
                bacc[p, l] = 0.0
                bmom[p, l] = 0.0
                bvel[p, l] = 0.0
        for n in range(nb):
            # r̃_b + Σ_c φ̄_c F_c, summed in the contacts' order (one contact: in the
            # loop below)
            if nc > 1:
                for l in range(L):
                    acc_[l] = rb[n, l] + PH[0, n, l] * F[0, l]
                for c in range(1, nc):
                    for l in range(L):
                        acc_[l] += PH[c, n, l] * F[c, l]
            for l in range(L):
                qdd_ = Dinv[n, l] * (acc_[l] if nc > 1 else rb[n, l] + PH[0, n, l] * F[0, l])
                Bb[n, l] = cb[l] * Bb[n, l] + ca[l] * MbA[n, l] * qdd_
                q_ = qt[n, l] + bh2[l] * qdd_
                qdd[n, l] = qdd_
                q[n, l] = q_
                qd[n, l] = qdt[n, l] + gh[l] * qdd_
                big[l] += abs(q_)
                fin[l] += qdd_
                wc[0, l] += PH[0, n, l] * q_
            if nc > 1:
                for c in range(1, nc):
                    for l in range(L):
                        wc[c, l] += PH[c, n, l] * q[n, l]
            for p in range(no):
                for l in range(L):
                    bw[p, l] += obs[0, p, n, l] * q[n, l]
                    bacc[p, l] += obs[1, p, n, l] * qdd[n, l]
                    bmom[p, l] += obs[2, p, n, l] * q[n, l]
                    bvel[p, l] += obs[0, p, n, l] * qd[n, l]
        for r in range(nv):
            for l in range(L):
                big[l] += abs(u[r, l])
                fin[l] += a[r, l]
        for c in range(nc):
            j = jc[c]
            for l in range(L):
                fin[l] += F[c, l]
                d[c, l] = u[j, l] - wc[c, l] + RB[c, l]
                dd[c, l] = a[j, l]
        for l in range(L):
            act[l] = k <= nst[l]  # an ended lane's peaks stay
            onl[l] = act[l] and on[l]
            tk[l] = k * h[l]
            ok = np.isfinite(big[l]) and np.isfinite(fin[l]) and big[l] <= BLOWUP_LIMIT
            bad[l] = bad[l] or (act[l] and not ok)
        _record_lanes(nv, ncs, no, nl, u, v, a, F, d, dd, bw, bacc, bmom, bvel, RW, RM, Lo,
                      terms, NO, NL, NC, smax, smin, stmax, stmin, snow, tk, act, onl, val)
        if anyrec:
            for l in range(L):
                if recd[l] and act[l] and k % dec[l] == 0:
                    _history_row(snow, l, hist, hcol, hbase[l] + k // dec[l])


@njit(cache=True, inline="always")
def _solve_one(nv, j, rv, Ft, hk, Gs, alpha, Si, y, z, a):
    """_steps' small system with one contact (on DOF j), in closed form, every lane:
    z = (h + G F̃ + G α y_j) / (1 + G − G α (S_vv⁻¹)_jj), ü_v = y + S_vv⁻¹ e_j z."""
    L = LANES
    for r in range(nv):
        for l in range(L):
            y[r, l] = 0.0
        for m in range(nv):
            if m == j:
                for l in range(L):
                    y[r, l] += Si[r, m, l] * (rv[m, l] - Ft[0, l])
            else:
                for l in range(L):
                    y[r, l] += Si[r, m, l] * rv[m, l]
    for l in range(L):
        z[0, l] = ((hk[0, l] + Gs[0, 0, l] * Ft[0, l] + Gs[0, 0, l] * alpha[0, l] * y[j, l])
                   / (Gs[0, 0, l] + 1.0 - Gs[0, 0, l] * alpha[0, l] * Si[j, j, l]))
    for r in range(nv):
        for l in range(L):
            a[r, l] = y[r, l] + Si[r, j, l] * z[0, l]


@njit(cache=True, inline="always")
def _solve_many(nv, nc, jc, rv, Ft, hk, Gs, alpha, Si, xr, y, z, a, Mz, Az, bz, bad, nst,
                k):
    """_steps' small system with nc > 1 contacts (on DOFs jc), every lane: the right-hand
    sides, y and the system's matrix lanes innermost, then each lane's nc × nc system as
    newmark._solve_small solves it (two contacts: _solve_two, every lane at once; more: lane
    by lane, its pivots differ by lane); a lane whose system is singular is handed back
    (bad)."""
    L = LANES
    for r in range(nv):
        for l in range(L):
            xr[r, l] = rv[r, l]
    for c in range(nc):
        j = jc[c]
        for l in range(L):
            xr[j, l] -= Ft[c, l]
    for r in range(nv):
        for l in range(L):
            y[r, l] = 0.0
        for m in range(nv):
            for l in range(L):
                y[r, l] += Si[r, m, l] * xr[m, l]
    for c in range(nc):
        for l in range(L):
            z[c, l] = hk[c, l]
        for i2 in range(nc):
            j = jc[i2]
            for l in range(L):
                z[c, l] += Gs[c, i2, l] * Ft[i2, l]
                z[c, l] += Gs[c, i2, l] * alpha[i2, l] * y[j, l]
    # the system's matrix, lanes innermost
    for c in range(nc):
        for m in range(nc):
            for l in range(L):
                Mz[c, m, l] = Gs[c, m, l] + (1.0 if c == m else 0.0)
            for i2 in range(nc):
                j = jc[i2]
                jm = jc[m]
                for l in range(L):
                    Mz[c, m, l] -= Gs[c, i2, l] * alpha[i2, l] * Si[j, jm, l]
    if nc == 2:
        _solve_two(Mz, z, bad, nst, k)
    else:
        for l in range(L):
            for c in range(nc):
                for m in range(nc):
                    Az[c, m] = Mz[c, m, l]
                bz[c] = z[c, l]
            if not _solve_small(Az, bz, nc) and k <= nst[l]:
                bad[l] = True  # singular: the general kernel reports it
            for c in range(nc):
                z[c, l] = bz[c]
    for r in range(nv):
        for l in range(L):
            a[r, l] = y[r, l]
        for m in range(nc):
            j = jc[m]
            for l in range(L):
                a[r, l] += Si[r, j, l] * z[m, l]


@njit(cache=True, inline="always")
def _solve_two(Mz, z, bad, nst, k):
    """newmark._solve_small on each lane's 2 × 2 system Mz[:, :, l] z = z[:, l] (z in place),
    written without branches so that the lanes share vector instructions: the same pivot
    (the second row where its first entry is larger in magnitude), the same operations in
    the same order, the same skipped update where the multiplier is 0, so the same bits; a
    lane with a zero or non-finite pivot is bad (singular) before its last step."""
    for l in range(LANES):
        sw = abs(Mz[1, 0, l]) > abs(Mz[0, 0, l])
        p00 = Mz[1, 0, l] if sw else Mz[0, 0, l]
        p01 = Mz[1, 1, l] if sw else Mz[0, 1, l]
        p10 = Mz[0, 0, l] if sw else Mz[1, 0, l]
        p11 = Mz[0, 1, l] if sw else Mz[1, 1, l]
        b0 = z[1, l] if sw else z[0, l]
        b1 = z[0, l] if sw else z[1, l]
        fac = p10 * (1.0 / p00)
        keep = fac == 0.0
        p11 = p11 if keep else p11 - fac * p01
        b1 = b1 if keep else b1 - fac * b0
        z1 = b1 / p11
        z[1, l] = z1
        z[0, l] = (b0 - p01 * z1) / p00
        a0 = abs(p00)
        a1 = abs(p11)
        sing = a0 == 0.0 or not np.isfinite(a0) or a1 == 0.0 or not np.isfinite(a1)
        bad[l] = bad[l] or (sing and k <= nst[l])


@njit(cache=True, inline="always")
def _sine_seed(x, a, Lb, s1, c1, s2, c2, sL, cL):
    """The start of the Chebyshev recurrences of modes._sine_patch_at at the patch ends
    (s1, c1, s2, c2: sin and cos of k₁ times the lower and the upper end, modes._ends_trig):
    (live, sA, cA, sB, cB), live 1.0 where the patch touches the deck, else 0.0 (its shapes
    are then 0, as there), and the sin and cos each end's recurrence starts from, at the
    lower end (A; x itself for a point, a = 0, and B the same) and at the upper (B); an end
    clipped by the deck takes the support's (0 or L: sL, cL)."""
    if a <= 0.0:
        return (1.0 if 0.0 <= x <= Lb else 0.0), s1, c1, s1, c1
    x1 = x - 0.5 * a
    x2 = x + 0.5 * a
    sa, ca = (s1, c1) if x1 > 0.0 else (0.0, 1.0)
    sb, cb = (s2, c2) if x2 < Lb else (sL, cL)
    return (1.0 if max(x1, 0.0) < min(x2, Lb) else 0.0), sa, ca, sb, cb


@njit(cache=True, inline="always")
def _next_mode(s, c, sp, cp, c1):
    """One end's recurrences (_sine_seed) advanced by one mode: (s, c, sp, cp) of mode
    n + 1 from those of mode n (sin, cos of n t and of (n − 1) t) and c1 = cos t, by
    sin((n+1)t) = 2 cos t sin(n t) − sin((n−1)t) and the same for cos."""
    return 2.0 * c1 * s - sp, 2.0 * c1 * c - cp, s, c


@njit(cache=True, inline="always")
def _stat_lanes(smax, smin, stmax, stmin, snow, c, val, t, use):
    """newmark._stat for every lane at once, branch-free (one SIMD loop): the peaks of
    channel c (smax, smin and their times stmax, stmin) move where use[l] and the value
    passes them; snow[c] keeps the value for the history row (written after the step's
    record: a store into the history inside it cost the loop a third)."""
    for l in range(LANES):
        x = val[l]
        snow[c, l] = x
        up = use[l] and x > smax[c, l]
        dn = use[l] and x < smin[c, l]
        smax[c, l] = x if up else smax[c, l]
        stmax[c, l] = t[l] if up else stmax[c, l]
        smin[c, l] = x if dn else smin[c, l]
        stmin[c, l] = t[l] if dn else stmin[c, l]


# compiled on its own, not inlined: it is called at step 0 and in the step loop, and two
# inlined copies took the lane kernel's compile from 19 to 31 s of CPU; one call per group
# and step (LANES scenarios) costs 1-3 % (benchmarks/README.md). The general kernel keeps its
# _record inlined: called per scenario and step, the call cost it 8 %.
@kernel_jit(noalias=True, internal=True, opt=2)
def _record_lanes(nv, ncs, no, nl, u, v, a, F, d, dd, bw, bacc, bmom, bvel, RW, RM, Lo, terms,
                  NO, NL, NC, smax, smin, stmax, stmin, snow, t, act, onl, val):
    """newmark's _record for every lane at once, channel by channel, from the modal sums bw,
    bacc, bmom, bvel at the output points: peaks of the bridge channels where the lane runs
    (act), of the vehicle and contact channels where a patch is also on the deck (onl);
    vehicle rows use only their nonzero terms (_row_terms). History rows are written after
    (_history_row). Every array argument is its own memory (noalias, core/jit.py)."""
    L = LANES
    nc = len(ncs)
    for p in range(no):
        for l in range(L):
            val[l] = bw[p, l] + RW[0, p, l] * F[0, l]
        if nc > 1:
            for c in range(1, nc):
                for l in range(L):
                    val[l] += RW[c, p, l] * F[c, l]
        _stat_lanes(smax, smin, stmax, stmin, snow, p, val, t, act)
        _stat_lanes(smax, smin, stmax, stmin, snow, NO + p, bacc[p], t, act)
        for l in range(L):
            val[l] = bmom[p, l] + RM[0, p, l] * F[0, l]
        if nc > 1:
            for c in range(1, nc):
                for l in range(L):
                    val[l] += RM[c, p, l] * F[c, l]
        _stat_lanes(smax, smin, stmax, stmin, snow, 2 * NO + p, val, t, act)
        _stat_lanes(smax, smin, stmax, stmin, snow, 3 * NO + p, bvel[p], t, act)
    base = 4 * NO
    for r in range(nl):
        for l in range(L):
            val[l] = 0.0
        for e in range(terms[r], terms[r + 1]):
            m = terms[e]
            if m < nv:
                for l in range(L):
                    val[l] += Lo[r, m, l] * u[m, l]
            elif m < 2 * nv:
                for l in range(L):
                    val[l] += Lo[r, m, l] * v[m - nv, l]
            elif m < 3 * nv:
                for l in range(L):
                    val[l] += Lo[r, m, l] * a[m - 2 * nv, l]
            elif m < 3 * nv + nc:
                for l in range(L):
                    val[l] += Lo[r, m, l] * F[m - 3 * nv, l]
            elif m < 3 * nv + 2 * nc:
                for l in range(L):
                    val[l] += Lo[r, m, l] * d[m - 3 * nv - nc, l]
            else:
                for l in range(L):
                    val[l] += Lo[r, m, l] * dd[m - 3 * nv - 2 * nc, l]
        _stat_lanes(smax, smin, stmax, stmin, snow, base + r, val, t, onl)
    base += NL
    for c in range(nc):
        _stat_lanes(smax, smin, stmax, stmin, snow, base + c, F[c], t, onl)
        _stat_lanes(smax, smin, stmax, stmin, snow, base + NC + c, d[c], t, onl)


@njit(cache=True, inline="always")
def _history_row(snow, l, hist, hcol, hrow):
    """Lane l's kept channel values (snow[:, l]) into history row hrow."""
    for c in range(hcol.size):
        if hcol[c] >= 0:
            hist[hrow, hcol[c]] = snow[c, l]
