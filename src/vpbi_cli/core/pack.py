"""One packed batch structure for the Newmark kernel (core/newmark.py).

``pack(scenarios, ...)`` turns a list of Scenarios into a ``Batch``: per-scenario arrays padded
to the batch's largest vehicle (NV DOFs), bridge (NB modes), contact count (NC), output-point
count (NO) and vehicle-output count (NL); ragged per-step tables and road samples are
concatenated with offsets. SI units; vertical quantities positive downward. Fields:

- step_off (S+1,): scenario s runs steps 0..step_off[s+1]-step_off[s]-1; dt, gamma, beta (S,);
  acoef (S, 4): generalized-α step coefficients (newmark.alpha_coefficients);
- hist_off (S+1,), decim (S,), record (S,), hcol (n_channels,): history rows of scenario s
  start at hist_off[s], one every decim[s] steps when record[s]; channel c goes to column
  hcol[c] (-1: not kept);
- nv, nb, nc, no, nl (S,): the true sizes; Mv, Cv, Kv (S, NV, NV), fv (S, NV) gravity load,
  Svv (S, NV, NV) the constant vehicle block of the step matrix; vblk (S, NV, 2): the
  range [lo, hi) of DOFs DOF j is coupled with (its vehicle's, in traffic: the matrices are
  block-diagonal, zero outside it), cblk (S, NC, 2) likewise the contacts that share
  vehicle DOFs with contact i (dof_blocks, contact_blocks); Mb, Cb, Kb (S, NB) modal
  mass, damping, stiffness;
- per contact (S, NC): ckind (0 spring, 1 rigid), cdof (vehicle DOF on the spring), ck [N/m],
  cc [N s/m], cm [kg], cw [N] (a rigid contact's weight), clen [m] patch length, rlen [m]
  the length it averages the road over (Profile.road_length: the patch, or at a point the
  road's own window or the contact's travel in one step at its top speed), cx0 [m] centre
  at t = 0, cvel [m/s] signed speed at t = 0, cacc [m/s²] signed acceleration from cta [s]
  until it stops at cts [s] (inf: never; core/kinematics.py);
- shape_kind (S,): 0 closed-form simply supported beam of span[s] [m], evaluated in the
  kernel; 1 tables PHI, DPHI, D2PHI (rows from tab_off[s], (T, NC, NB): patch-averaged shape
  and its first and second time derivatives along the moving patch), WS, MS (T, NC, NO):
  static deflection and moment at the output points per unit patch load;
- prof_start, prof_end (S,): scenario s's road samples in pxs, pr, pslope, pcum (-1: smooth);
- u0, v0, a0 (S, NV): start state; act0 (S, NC): tyres on the road at t = 0;
- obs (S, 3, NO, NB): deflection, acceleration, moment rows at the output points obs_x
  (S, NO) [m]; scorr (S,) static correction on; flex (S,) EI [N m²] of closed-form beams;
- Lout (S, NL, 3 NV + 3 NC): vehicle output rows over [u, u̇, ü, F, d, d̈];
- uni (S,) one-way contact; tyre_a (S, NC) the axle DOF of the tyre that may leave the road
  (-1 the contact spring itself, -2 none), tyre_k, tyre_c its k [N/m] and c [N s/m];
  tout (S, NL): the contact a vehicle output row is the tyre force of (-1 none).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from . import newmark as nm
from .vehicles import RIGID, SPRING


def _start_roads(pxs, pr, pslope, pcum, prof_start, prof_end, x0, rlen, vel, nc):
    """(S, NC) r̄ and v dr̄/dx under each patch at t = 0: the kernels' patch average
    (newmark._profile_at), the same arithmetic in the same order, in numpy over every
    contact on a road at once (compiled, it took 1.2 s of a first run's compile; per
    scenario in Python, more than a short crossing's solve)."""
    S, NC = x0.shape
    rb0 = np.zeros((S, NC))
    drb0 = np.zeros((S, NC))
    m = (np.arange(NC)[None, :] < nc[:, None]) & (prof_start >= 0)[:, None]
    p0 = np.broadcast_to(prof_start[:, None], (S, NC))[m]
    p1 = np.broadcast_to(prof_end[:, None], (S, NC))[m]
    x, a, v = x0[m], rlen[m], vel[m]
    va, ia = _pl_value_integral(pxs, pr, pslope, pcum, p0, p1, x - 0.5 * a)
    vb, ib = _pl_value_integral(pxs, pr, pslope, pcum, p0, p1, x + 0.5 * a)
    rb0[m] = (ib - ia) / a
    drb0[m] = v * (vb - va) / a
    return rb0, drb0


def _pl_value_integral(xs, r, slope, cum, p0, p1, x):
    """(value, integral) at the points x of the piecewise-linear profiles xs[p0:p1] (p0, p1
    per point), with held ends: newmark._pl_at's arithmetic, its segment by its bisection,
    run on every point at once (about 17 rounds for a 10⁵-sample road, whatever the number
    of profiles)."""
    lo, hi = p0.copy(), p1 - 2
    while True:
        searching = lo < hi
        if not searching.any():
            break
        mid = (lo + hi + 1) // 2
        right = xs[mid] <= x
        lo = np.where(searching & right, mid, lo)
        hi = np.where(searching & ~right, mid - 1, hi)
    j = lo
    sx = x - xs[j]
    value = r[j] + slope[j] * sx
    integral = cum[j] + r[j] * sx + 0.5 * slope[j] * sx * sx
    # held ends (the kernel's first two branches, below first)
    above = x >= xs[p1 - 1]
    value = np.where(above, r[p1 - 1], value)
    integral = np.where(above, cum[p1 - 1] + (x - xs[p1 - 1]) * r[p1 - 1], integral)
    below = x <= xs[p0]
    value = np.where(below, r[p0], value)
    integral = np.where(below, (x - xs[p0]) * r[p0], integral)
    return value, integral


def _road_arrays(scenarios):
    """((pxs, pr, pslope, pcum), {id(profile): first sample}): the batch's distinct road
    profiles one after another. The last batch's arrays are kept and reused when the next
    batch has the same profiles (the realisations of a grid of equal road windows come back
    in every batch; each holds about 10^5 samples a realisation); the kernels only read them."""
    profiles = {}
    for sc in scenarios:
        if sc.profile is not None:
            profiles.setdefault(id(sc.profile), sc.profile)
    if not profiles:
        return (np.zeros(1),) * 4, {}
    key = frozenset(profiles)
    hit = _LAST_ROADS.get("key")
    if hit is not None and hit[0] == key:
        return hit[2], hit[3]
    pos, n = {}, 0
    for k, prof in profiles.items():
        pos[k] = n
        n += prof.x.size
    arrays = tuple(np.concatenate(a) for a in
                   zip(*(p.kernel_arrays() for p in profiles.values())))
    # (not flagged read-only: numba would compile the kernels again for read-only arrays)
    # the profiles are kept with their arrays, so their ids stay theirs while the key lives
    _LAST_ROADS["key"] = (key, list(profiles.values()), arrays, pos)
    return arrays, pos


_LAST_ROADS: dict = {}


def _vehicle_key(sc):
    """What a scenario's packed vehicle matrices, contacts and output rows depend on: the
    vehicle, the step and the scheme (not the speed, the road or the bridge)."""
    return (id(sc.vehicle), sc.dt, sc.gamma, sc.beta, sc.alpha_m, sc.alpha_f)


def _bridge_key(sc):
    """What a scenario's packed modal terms and output-point rows depend on."""
    return (id(sc.bridge), sc.points()[0].tobytes())


def _owners(scenarios, key) -> tuple:
    """(owner (S,): the first scenario with the same key, the owners in order)."""
    owner = np.arange(len(scenarios))
    first: dict = {}
    for s, sc in enumerate(scenarios):
        owner[s] = first.setdefault(key(sc), s)
    return owner, list(first.values())


Batch = namedtuple("Batch", 'step_off hist_off dt gamma beta acoef decim nv nb nc no nl Mv Cv Kv fv Svv vblk cblk Mb Cb Kb ckind cdof ck cc cm cw clen rlen cx0 cvel cacc cta cts shape_kind span tab_off PHI DPHI D2PHI prof_start prof_end pxs pr pslope pcum u0 v0 a0 obs scorr flex obs_x WS MS Lout uni tyre_a tyre_k tyre_c tout act0 record hcol')
Outputs = namedtuple("Outputs", "airborne stats hist status")


def pack(scenarios, record, decim, hcol) -> Batch:
    """The kernel's input for these scenarios; record, decim (S,) and hcol (n_channels,)
    say which history rows and channels to keep."""
    from .solver import _start_states, acceleration_cutoff, tyre_elements

    S = len(scenarios)
    nv = np.array([sc.vehicle.n_dof for sc in scenarios], dtype=np.int64)
    nb = np.array([sc.bridge.omega.size for sc in scenarios], dtype=np.int64)
    nc = np.array([sc.vehicle.n_contacts for sc in scenarios], dtype=np.int64)
    pts = [sc.points() for sc in scenarios]
    no = np.array([p[0].size for p in pts], dtype=np.int64)
    nl = np.array([len(sc.vehicle.outputs) for sc in scenarios], dtype=np.int64)
    NV, NB, NC, NO, NL = (max(int(a.max()), 1) for a in (nv, nb, nc, no, nl))
    steps = np.array([sc.n_steps for sc in scenarios], dtype=np.int64)
    step_off = np.zeros(S + 1, dtype=np.int64)
    step_off[1:] = np.cumsum(steps + 1)
    decim = np.asarray(decim, dtype=np.int64)
    record = np.asarray(record, dtype=np.bool_)
    nrec = np.where(record, steps // decim + 1, 0)
    hist_off = np.zeros(S + 1, dtype=np.int64)
    hist_off[1:] = np.cumsum(nrec)

    dt = np.array([sc.dt for sc in scenarios])
    gamma = np.array([sc.gamma for sc in scenarios])
    beta = np.array([sc.beta for sc in scenarios])
    coefs = {}
    for sc in scenarios:
        if (sc.alpha_m, sc.alpha_f) not in coefs:
            coefs[sc.alpha_m, sc.alpha_f] = nm.alpha_coefficients(sc.alpha_m, sc.alpha_f)
    acoef = np.array([coefs[sc.alpha_m, sc.alpha_f] for sc in scenarios])
    Mv = np.zeros((S, NV, NV))
    Cv = np.zeros((S, NV, NV))
    Kv = np.zeros((S, NV, NV))
    Svv = np.zeros((S, NV, NV))
    vblk = np.zeros((S, NV, 2), dtype=np.int64)
    cblk = np.zeros((S, NC, 2), dtype=np.int64)
    fv = np.zeros((S, NV))
    u0 = np.zeros((S, NV))
    v0 = np.zeros((S, NV))
    a0 = np.zeros((S, NV))
    act0 = np.ones((S, NC), dtype=np.bool_)  # tyres on the road at t = 0
    Mb = np.ones((S, NB))
    Cb = np.zeros((S, NB))
    Kb = np.zeros((S, NB))
    ckind = np.zeros((S, NC), dtype=np.int64)
    cdof = np.zeros((S, NC), dtype=np.int64)
    ck = np.zeros((S, NC))
    cc = np.zeros((S, NC))
    cm = np.zeros((S, NC))
    cw = np.zeros((S, NC))
    # mode shapes: closed-form sine beams are evaluated inside the kernel; other modal models
    # provide per-step tables (only rows of such scenarios are filled, others stay empty)
    shape_kind = np.array([0 if sc.bridge.closed_form else 1
                           for sc in scenarios], dtype=np.int64)
    span = np.array([sc.bridge.length for sc in scenarios])
    tabled = shape_kind == 1
    any_rigid = any(c.kind == RIGID for sc in scenarios for c in sc.vehicle.contacts)
    # table rows: scenarios with the same bridge and kinematics (roughness realisations of
    # one grid point) share theirs, so the shape functions are evaluated once per group
    tab_off = np.zeros(S, dtype=np.int64)
    tab_owner = np.full(S, -1, dtype=np.int64)
    groups, T_tab = {}, 0
    for s, sc in enumerate(scenarios):
        if not tabled[s]:
            continue
        key = (id(sc.bridge), steps[s], sc.dt, tuple(sc.x0s), tuple(sc.speeds),
               tuple(sc.accels), tuple(sc.accel_times),
               tuple(c.length for c in sc.vehicle.contacts), tuple(pts[s][0]),
               sc.static_correction)
        if key in groups:
            tab_off[s] = tab_off[groups[key]]
        else:
            groups[key] = s
            tab_owner[s] = s
            tab_off[s] = T_tab
            T_tab += int(steps[s]) + 1
    T_tab = max(T_tab, 1)
    PHI = np.zeros((T_tab, NC, NB))
    DPHI = np.zeros((T_tab, NC, NB))
    D2PHI = np.zeros((T_tab if any_rigid else 1, NC, NB))
    # exact static influence per unit patch load at the output points (static correction);
    # closed-form beams are evaluated in the kernel, other models fill these rows
    WS = np.zeros((T_tab, NC, NO))
    MS = np.zeros((T_tab, NC, NO))
    flex = np.array([sc.bridge.flexural_rigidity if not tabled[s] else 0.0
                     for s, sc in enumerate(scenarios)])
    obs_x = np.zeros((S, NO))
    scorr = np.array([sc.static_correction for sc in scenarios], dtype=np.bool_)
    clen = np.zeros((S, NC))
    rlen = np.zeros((S, NC))  # length each contact averages the road over (roughness.py)
    cx0 = np.zeros((S, NC))
    cvel = np.zeros((S, NC))
    cacc = np.zeros((S, NC))
    cta = np.zeros((S, NC))
    cts = np.full((S, NC), np.inf)
    # road profiles: each distinct Profile object is stored once
    prof_start = np.full(S, -1, dtype=np.int64)
    prof_end = np.full(S, -1, dtype=np.int64)
    (pxs, pr, pslope, pcum), prof_pos = _road_arrays(scenarios)
    for s, sc in enumerate(scenarios):
        if sc.profile is not None:
            prof_start[s] = prof_pos[id(sc.profile)]
            prof_end[s] = prof_start[s] + sc.profile.x.size
    # rows at the output points: deflection, acceleration (the modes up to the cut-off
    # only), moment
    obs = np.zeros((S, 3, NO, NB))
    Lout = np.zeros((S, NL, 3 * NV + 3 * NC))
    for s, sc in enumerate(scenarios):
        cx0[s, :nc[s]] = sc.x0s
        cvel[s, :nc[s]] = sc.speeds
        if sc.accelerating:
            cacc[s, :nc[s]] = sc.accels
            cta[s, :nc[s]] = sc.accel_times
            cts[s, :nc[s]] = sc.stop_times
    # the road under each patch at t = 0, for the start states
    for s, sc in enumerate(scenarios):
        if sc.profile is not None:
            rlen[s, :nc[s]] = [sc.profile.road_length(c.length, abs(v) * sc.dt)
                               for c, v in zip(sc.vehicle.contacts, (
                                   sc.top_speeds if sc.accelerating else sc.speeds).tolist())]
    RB0, DRB0 = _start_roads(pxs, pr, pslope, pcum, prof_start, prof_end, cx0, rlen, cvel, nc)
    u0[:], v0[:], a0[:], act0[:] = _start_states(scenarios, RB0, DRB0, NV, NC)

    # the matrices and rows depend on less than the kinematics: the vehicle's on the
    # vehicle, the step and the scheme (_vehicle_key), the bridge's on the bridge and the
    # output points (_bridge_key); each is packed once per distinct key and copied to the
    # scenarios that share it (a K_p x span grid has few of either, and many pairs)
    vowner, vfirst = _owners(scenarios, _vehicle_key)
    bowner, bfirst = _owners(scenarios, _bridge_key)
    for s in vfirst:
        sc = scenarios[s]
        veh = sc.vehicle
        v_, c_ = nv[s], nc[s]
        h, g, be = sc.dt, sc.gamma, sc.beta
        Mv[s, :v_, :v_] = veh.mass
        Cv[s, :v_, :v_] = veh.damping
        Kv[s, :v_, :v_] = veh.stiffness
        fv[s, :v_] = veh.gravity_load
        mu = nm.alpha_coefficients(sc.alpha_m, sc.alpha_f)[0]
        S_vv = mu * veh.mass + g * h * veh.damping + be * h * h * veh.stiffness
        for i, con in enumerate(veh.contacts):
            clen[s, i] = con.length
            ckind[s, i] = con.kind
            cdof[s, i] = max(con.dof, 0)
            ck[s, i] = con.stiffness
            cc[s, i] = con.damping
            cm[s, i] = con.mass
            cw[s, i] = con.weight
            if con.kind == SPRING:
                alpha = g * h * con.damping + be * h * h * con.stiffness
                S_vv = S_vv.copy()
                S_vv[con.dof, con.dof] += alpha
        Svv[s, :v_, :v_] = S_vv
        if veh.groups:  # traffic: one block per vehicle
            vblk[s, :v_] = dof_blocks(veh.mass, veh.damping, veh.stiffness)
            cblk[s, :c_] = contact_blocks(veh, vblk[s, :v_])
        else:  # one vehicle: its whole range (right whatever its structure)
            vblk[s, :v_] = (0, v_)
            cblk[s, :c_] = (0, c_)
        for r, row in enumerate(veh.outputs.values()):
            # re-pack the row from (3 nv + 3 nc) into the padded (3 NV + 3 NC) layout
            for blk in range(3):
                Lout[s, r, blk * v_:(blk + 1) * v_] = row[blk * v_:(blk + 1) * v_]
            base = 3 * v_
            for blk in range(3):
                Lout[s, r, 3 * v_ + blk * c_:3 * v_ + (blk + 1) * c_] = \
                    row[base + blk * c_: base + (blk + 1) * c_]
    for s in bfirst:
        sc = scenarios[s]
        br, b_ = sc.bridge, nb[s]
        mn = br.modal_mass
        om = br.omega
        Mb[s, :b_] = mn
        Cb[s, :b_] = 2.0 * br.damping_ratios * om * mn
        Kb[s, :b_] = om**2 * mn
        xp, _ = pts[s]
        obs_x[s, :no[s]] = xp
        obs[s, 0, :no[s], :b_] = br.shape(xp)
        obs[s, 1, :no[s], :b_] = obs[s, 0, :no[s], :b_] * (
            br.omega <= 2 * np.pi * acceleration_cutoff(br.omega) * (1 + 1e-12))
        obs[s, 2, :no[s], :b_] = br.moment_shape(xp)
    # tabled shapes: each table group's rows, evaluated by its first scenario
    for s in np.flatnonzero(tab_owner == np.arange(S)):
        sc = scenarios[s]
        br, b_ = sc.bridge, nb[s]
        sl = slice(tab_off[s], tab_off[s] + steps[s] + 1)
        t = np.arange(steps[s] + 1) * sc.dt
        xs = sc.contact_positions(t)
        for i, con in enumerate(sc.vehicle.contacts):
            d2_view = D2PHI[sl, i, :b_] if any_rigid else np.empty((xs.shape[0], b_))
            vi = sc.speeds[i]
            if sc.accelerating:
                _variable_speed_shapes(br, sc, t, xs, i, PHI[sl, i, :b_], DPHI[sl, i, :b_],
                                       d2_view)
            else:
                br.patch_average_into(xs[:, i], con.length, PHI[sl, i, :b_],
                                      DPHI[sl, i, :b_], d2_view, vi, vi * vi)
            if sc.static_correction:
                br.static_patch_into(xs[:, i], con.length, pts[s][0], WS[sl, i, :no[s]],
                                     MS[sl, i, :no[s]])
    uni = np.array([sc.unilateral for sc in scenarios], dtype=np.bool_)
    tyre_a = np.full((S, NC), -2, dtype=np.int64)
    tyre_k = np.zeros((S, NC))
    tyre_c = np.zeros((S, NC))
    tout = np.full((S, NL), -1, dtype=np.int64)
    for s in vfirst:
        sc = scenarios[s]
        for i, (a_, k_, c_) in enumerate(tyre_elements(sc.vehicle)):
            tyre_a[s, i], tyre_k[s, i], tyre_c[s, i] = a_, k_, c_
        for r, name in enumerate(sc.vehicle.outputs):
            if name.startswith("tire_force_"):
                tout[s, r] = int(name.rsplit("_", 1)[1])
    for owner, arrays in ((vowner, (Mv, Cv, Kv, fv, Svv, vblk, cblk, clen, ckind, cdof, ck, cc, cm, cw,
                                    Lout, tyre_a, tyre_k, tyre_c, tout)),
                          (bowner, (Mb, Cb, Kb, obs_x, obs))):
        copies = np.flatnonzero(owner != np.arange(S))
        for arr in arrays:
            arr[copies] = arr[owner[copies]]
    return Batch(**{name: np.ascontiguousarray(val) for name, val in locals().items()
                    if name in Batch._fields})


def dof_blocks(*mats) -> np.ndarray:
    """(n, 2): for each DOF the range [lo, hi) of the contiguous block of DOFs it is coupled
    with through any of the (n, n) matrices (nonzero entries, directly or through others):
    the vehicles of a traffic scenario, whose matrices are block-diagonal. The kernels sum
    a DOF's row over its block only: the terms left out are exact zeros (the inverse of a
    block-diagonal matrix is zero outside its blocks too), so the sums keep their bits."""
    n = mats[0].shape[0]
    out = np.zeros((n, 2), dtype=np.int64)
    if n == 0:
        return out
    nz = np.zeros((n, n), dtype=bool)
    for m in mats:
        nz |= m != 0
    nz |= nz.T
    # the last DOF each row reaches (the structure is symmetric, so no later row reaches
    # back before the block a sweep has closed)
    hi = np.where(nz.any(axis=1), n - 1 - np.argmax(nz[:, ::-1], axis=1), np.arange(n))
    start, reach = 0, -1
    for j in range(n):
        reach = max(reach, int(hi[j]), j)
        if reach == j:  # nothing at or before j reaches past it: a block ends here
            out[start:j + 1] = (start, j + 1)
            start = j + 1
    return out


def contact_blocks(veh, vblk) -> np.ndarray:
    """(nc, 2): for each contact the range [lo, hi) of the contacts on DOFs of its block
    (the vehicle's own contacts in traffic, contiguous there); a contact without a DOF (a
    moving force or mass) is a block of its own; all contacts where those of one block do
    not stand together."""
    nc = len(veh.contacts)
    block = np.array([vblk[c.dof, 0] if c.dof >= 0 else -1 - i
                      for i, c in enumerate(veh.contacts)], dtype=np.int64)
    out = np.zeros((nc, 2), dtype=np.int64)
    for i in range(nc):
        same = np.flatnonzero(block == block[i])
        if same[-1] - same[0] + 1 != same.size:
            out[:] = (0, nc)
            return out
        out[i] = (same[0], same[-1] + 1)
    return out


def _variable_speed_shapes(br, sc, t, xs, i, phi, dphi, d2phi) -> None:
    """Tabled shapes of contact i whose speed changes: φ̄, v φ̄' and v² φ̄'' + ẍ φ̄' at each
    step (the derivatives along x first, then the chain rule with the step's v and ẍ)."""
    br.patch_average_into(xs[:, i], sc.vehicle.contacts[i].length, phi, dphi, d2phi, 1.0, 1.0)
    v = sc.contact_velocities(t)[:, i][:, None]
    acc = sc.contact_accelerations(t)[:, i][:, None]
    d2phi[:] = v * v * d2phi + acc * dphi
    dphi *= v


def vehicle_inverse(B, which) -> tuple[np.ndarray, np.ndarray]:
    """(inv (S, NV, NV), ok (S,)): S_vv⁻¹ of the scenarios ``which`` of batch B (the vehicle
    block with every tyre on the road, as packed), each inverted at its own size nv (so a
    scenario's numbers do not depend on the batch around it). ok is False where S_vv is
    singular or not finite, or the vehicle has no DOFs: the lane kernel leaves such a
    scenario to the general kernel, which then eliminates its whole small system every step
    (and reports the failure)."""
    inv = np.zeros_like(B.Svv)
    ok = np.zeros(B.nv.size, dtype=np.bool_)
    for n in np.unique(B.nv[which]):
        if n == 0:
            continue
        idx = np.flatnonzero(which & (B.nv == n))
        try:
            inv[idx, :n, :n] = np.linalg.inv(B.Svv[idx, :n, :n])
            ok[idx] = True
        except np.linalg.LinAlgError:  # one singular among them: one at a time
            for s in idx:
                try:
                    inv[s, :n, :n] = np.linalg.inv(B.Svv[s, :n, :n])
                    ok[s] = True
                except np.linalg.LinAlgError:
                    pass
    ok &= np.isfinite(inv).all(axis=(1, 2))
    return inv, ok
