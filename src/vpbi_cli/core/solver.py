"""Scenarios in, responses out: builds the batched arrays and calls the Newmark kernel.

Kinematics (docs/theory.md "Start and end"): at t = 0 the front of the leading patch is at
x = -approach_length, so the leading contact point is at x0 = -approach - a0/2; contact i is
``offset_i`` behind it, x_i(t) = x0 + v t - offset_i (v > 0, travel in +x). The run ends
when the rear of the last patch has left the deck, plus ``free_vibration`` seconds. The
vehicle starts in (quasi-)static equilibrium on the approach; the bridge at rest, unloaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import newmark as nm
from .modes import SimplySupportedBeam
from .roughness import Profile
from .vehicles import RIGID, SPRING, Vehicle


@dataclass(frozen=True)
class Scenario:
    """One grid point. Units SI: speed [m/s], dt [s], lengths [m]."""

    bridge: object
    vehicle: Vehicle
    speed: float
    profile: Profile | None = None
    dt: float = 1e-3
    gamma: float = 0.5
    beta: float = 0.25
    alpha_m: float = 0.0  # generalized-α weights (newmark.generalized_alpha); 0, 0: Newmark
    alpha_f: float = 0.0
    approach_length: float = 0.0
    free_vibration: float = 0.0
    output_points: tuple | None = None
    output_labels: tuple | None = None
    record_history: bool = True
    decimate: int = 1
    contact_x0: tuple | None = None  # m, per-contact centre at t = 0 (traffic); else derived
    contact_speed: tuple | None = None  # m/s, per-contact signed speed (traffic)
    static_correction: bool = True  # add the quasi-static share of the modes left out to
    # deflection and moment (docs/theory.md "Static correction"); False: the modal sum alone
    unilateral: bool = False  # tyres push and never pull: one leaves the road at zero force
    # and lands again (docs/theory.md "One-way contact"); False: the linear (bilateral) model

    def __post_init__(self):
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed must be positive, got {self.speed}")
        if not (self.dt > 0):
            raise ValueError("dt must be positive")
        if self.approach_length < 0 or self.free_vibration < 0:
            raise ValueError("approach_length and free_vibration must be >= 0")
        if self.decimate < 1:
            raise ValueError("decimate must be >= 1")

    @property
    def x0(self) -> float:
        a0 = self.vehicle.contacts[0].length
        return -self.approach_length - 0.5 * a0

    @property
    def x0s(self) -> np.ndarray:
        """(nc,) patch centres at t = 0 [m]."""
        if self.contact_x0 is not None:
            return np.asarray(self.contact_x0, dtype=float)
        return np.array([self.x0 - c.offset for c in self.vehicle.contacts])

    @property
    def speeds(self) -> np.ndarray:
        """(nc,) signed contact speeds [m/s] (+ along +x)."""
        if self.contact_speed is not None:
            return np.asarray(self.contact_speed, dtype=float)
        return np.full(self.vehicle.n_contacts, float(self.speed))

    @property
    def exit_time(self) -> float:
        """Time at which the last patch has wholly left the deck [s]."""
        L = self.bridge.length
        t = 0.0
        for c, x0, v in zip(self.vehicle.contacts, self.x0s, self.speeds):
            t = max(t, (L + 0.5 * c.length - x0) / v if v > 0 else (x0 + 0.5 * c.length) / -v)
        return t

    @property
    def n_steps(self) -> int:
        return int(math.ceil(self.exit_time / self.dt - 1e-9)) + int(
            math.ceil(self.free_vibration / self.dt - 1e-9))

    def contact_positions(self, t) -> np.ndarray:
        """(T, nc) centre of each contact patch at times t [m]."""
        return self.x0s[None, :] + np.asarray(t, dtype=float)[:, None] * self.speeds[None, :]

    def x_range(self) -> tuple[float, float]:
        """Span of x that any patch touches during the run (for generating profiles)."""
        t_end = self.n_steps * self.dt
        ends = self.contact_positions(np.array([0.0, t_end]))
        half = np.array([0.5 * c.length for c in self.vehicle.contacts])
        return float((ends - half).min()), float((ends + half).max())

    def points(self):
        pts = self.output_points
        if pts is None:
            pts = tuple(float(p) for p in self.bridge.default_output_points())
        labels = self.output_labels
        if labels is None and self.output_points is None and hasattr(self.bridge,
                                                                      "output_labels"):
            labels = tuple(self.bridge.output_labels())
        if labels is None:
            L = self.bridge.length
            labels = tuple("midspan" if abs(p - 0.5 * L) < 1e-9 * L else f"x{p:g}" for p in pts)
        return np.asarray(pts, dtype=float), labels


@dataclass
class ScenarioResult:
    status: int
    message: str
    channels: list
    stats: np.ndarray  # (n_channels, 4): max, min, t_max, t_min
    steps: int
    history: dict | None = None  # name -> array; includes 't' and 'x'
    peaks: dict = field(default_factory=dict)
    airborne: np.ndarray | None = None  # (nc,) s each tyre was off the road on the deck

    @property
    def ok(self) -> bool:
        return self.status == nm.STATUS_OK

    def stat(self, name):
        return self.stats[self.channels.index(name)]


def acceleration_cutoff(omega: np.ndarray) -> float:
    """Highest frequency [Hz] in the deck accelerations: max(30 Hz, 1.5 f₁, f₃) (EN 1990
    A2.4.4.2.1, the frequency range for deck accelerations of railway bridges; under moving
    loads the unfiltered modal acceleration does not converge as modes are added). With
    fewer than three modes, the highest one stands in for f₃."""
    f = np.sort(np.asarray(omega, dtype=float)) / (2 * np.pi)
    return float(max(30.0, 1.5 * f[0], f[min(2, f.size - 1)]))


def tyre_elements(veh: Vehicle) -> list:
    """Per contact, the element that may leave the road: (axle DOF, k_t [N/m], c_t [N s/m])
    of the tyre between the axle and the contact plate on a spring-damper pavement; (−1, 0,
    0) where the contact spring itself is the tyre (rigid pavement); (−2, 0, 0) where no
    element can (a moving mass or force, or a plate held by other than one tyre). The
    pavement under the plate stays bilateral: it is the road itself."""
    out = []
    for c in veh.contacts:
        if c.kind != SPRING:
            out.append((-2, 0.0, 0.0))
        elif veh.pavement != "spring_damper":
            out.append((-1, 0.0, 0.0))
        else:
            above = np.flatnonzero(veh.stiffness[c.dof] != 0.0)
            above = above[above != c.dof]
            if above.size != 1:
                out.append((-2, 0.0, 0.0))
            else:
                a = int(above[0])
                out.append((a, float(-veh.stiffness[c.dof, a]), float(-veh.damping[c.dof, a])))
    return out


def _initial_state(veh: Vehicle, rb0, drb0, unilateral: bool = False):
    """(u0, u̇0, ü0): the vehicle moving on its road at t = 0 (docs/theory.md "Start and
    end"), the bridge at rest and unloaded.

    Displacements: springs at their static compression including the profile r̄_i under
    each contact, (K + Σ k_i e eᵀ) u0 = f − Σ e k_i r̄_i. Velocities: what stands on the
    road follows it, u̇0 = −v r̄′_i: the DOF on each contact spring (so the contact damper,
    the pavement's c_p or a tyre on a rigid deck, is not stretched: no start kick) and, on a
    spring-damper pavement, the DOF its plate hangs from (the axle), so that a stiff
    pavement starts as the rigid one does; bodies start at rest. Accelerations from the
    equation of motion,
    M ü0 = −C u̇0 (the springs are in balance; what is left is the other dampers' small
    share); massless DOFs get ü0 = 0 and are balanced at the first step. With one-way
    contact the static state is found with an active set too: an axle group on one body
    over an uneven road may hold a tyre in tension, which then starts off the road (the
    returned flags, True = on the road).
    """
    nv = veh.n_dof
    act = np.ones(veh.n_contacts, dtype=np.bool_)
    if nv == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0), act
    tyres = tyre_elements(veh)
    for _ in range(veh.n_contacts + 1):
        K = veh.stiffness.copy()
        f = veh.gravity_load.copy()
        v0 = np.zeros(nv)
        for i, c in enumerate(veh.contacts):
            if c.kind != SPRING:
                continue
            ja, kt, _ = tyres[i]
            if act[i] or ja != -1:  # a rigid-pavement tyre off the road: no contact spring
                K[c.dof, c.dof] += c.stiffness
                f[c.dof] -= c.stiffness * rb0[i]
            if not act[i] and ja >= 0:  # an internal tyre off the road: out of K
                jp = c.dof
                K[ja, ja] -= kt
                K[jp, jp] -= kt
                K[ja, jp] += kt
                K[jp, ja] += kt
            v0[c.dof] = -drb0[i]
            if veh.pavement == "spring_damper" and act[i]:  # the plate's own support
                above = np.flatnonzero(veh.stiffness[c.dof] != 0.0)
                v0[above[above != c.dof]] = -drb0[i]
        u0 = np.linalg.solve(K, f)
        if not unilateral:
            break
        forces = [(k_ * (u0[ja] - u0[c.dof]) if ja >= 0 else
                   c.stiffness * (u0[c.dof] + rb0[i]) if ja == -1 else 1.0)
                  for i, (c, (ja, k_, _)) in enumerate(zip(veh.contacts, tyres))]
        tensile = [i for i, fi in enumerate(forces) if act[i] and fi < 0.0]
        if not tensile or len(tensile) == int(act.sum()):
            break  # all in balance (or nothing would be left to stand on)
        act[tensile] = False
    resid = -veh.damping @ v0
    live = np.diag(veh.mass) > 0
    a0 = np.zeros(nv)
    if live.any():
        a0[live] = np.linalg.solve(veh.mass[np.ix_(live, live)], resid[live])
    return u0, v0, a0, act


def solve(scenarios):
    """Solve a batch of scenarios; returns one ScenarioResult per scenario (same order)."""
    scenarios = list(scenarios)
    S = len(scenarios)
    if S == 0:
        return []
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
    decim = np.array([sc.decimate for sc in scenarios], dtype=np.int64)
    record = np.array([sc.record_history for sc in scenarios], dtype=np.bool_)
    nrec = np.where(record, steps // decim + 1, 0)
    hist_off = np.zeros(S + 1, dtype=np.int64)
    hist_off[1:] = np.cumsum(nrec)

    dt = np.array([sc.dt for sc in scenarios])
    gamma = np.array([sc.gamma for sc in scenarios])
    beta = np.array([sc.beta for sc in scenarios])
    acoef = np.array([nm.alpha_coefficients(sc.alpha_m, sc.alpha_f) for sc in scenarios])
    Mv = np.zeros((S, NV, NV))
    Cv = np.zeros((S, NV, NV))
    Kv = np.zeros((S, NV, NV))
    Svv = np.zeros((S, NV, NV))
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
    shape_kind = np.array([0 if isinstance(sc.bridge, SimplySupportedBeam) else 1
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
    flex = np.array([getattr(sc.bridge, "flexural_rigidity", 0.0) if not tabled[s] else 0.0
                     for s, sc in enumerate(scenarios)])
    obs_x = np.zeros((S, NO))
    scorr = np.array([sc.static_correction for sc in scenarios], dtype=np.bool_)
    clen = np.zeros((S, NC))
    rlen = np.zeros((S, NC))  # length each contact averages the road over (roughness.py)
    cx0 = np.zeros((S, NC))
    cvel = np.zeros((S, NC))
    # road profiles: each distinct Profile object is stored once
    prof_start = np.full(S, -1, dtype=np.int64)
    prof_end = np.full(S, -1, dtype=np.int64)
    prof_parts, prof_pos, n_prof = [], {}, 0
    for s, sc in enumerate(scenarios):
        if sc.profile is None:
            continue
        key = id(sc.profile)
        if key not in prof_pos:
            prof_pos[key] = n_prof
            prof_parts.append(sc.profile)
            n_prof += sc.profile.x.size
        prof_start[s] = prof_pos[key]
        prof_end[s] = prof_pos[key] + sc.profile.x.size
    if prof_parts:
        pxs = np.concatenate([p.x for p in prof_parts])
        pr = np.concatenate([p.r for p in prof_parts])
        pslope = np.concatenate([np.append(p._slope, 0.0) for p in prof_parts])
        pcum = np.concatenate([p._cum for p in prof_parts])
    else:
        pxs = pr = pslope = pcum = np.zeros(1)
    obs_w = np.zeros((S, NO, NB))
    obs_a = np.zeros((S, NO, NB))  # deck acceleration: the modes up to the cut-off only
    obs_m = np.zeros((S, NO, NB))
    Lout = np.zeros((S, NL, 3 * NV + 3 * NC))

    for s, sc in enumerate(scenarios):
        veh, br = sc.vehicle, sc.bridge
        v_, b_, c_ = nv[s], nb[s], nc[s]
        h, g, be = sc.dt, sc.gamma, sc.beta
        Mv[s, :v_, :v_] = veh.mass
        Cv[s, :v_, :v_] = veh.damping
        Kv[s, :v_, :v_] = veh.stiffness
        fv[s, :v_] = veh.gravity_load
        mu = nm.alpha_coefficients(sc.alpha_m, sc.alpha_f)[0]
        S_vv = mu * veh.mass + g * h * veh.damping + be * h * h * veh.stiffness
        mn = br.modal_mass
        om = br.omega
        Mb[s, :b_] = mn
        Cb[s, :b_] = 2.0 * br.damping_ratios * om * mn
        Kb[s, :b_] = om**2 * mn
        sl = slice(tab_off[s], tab_off[s] + steps[s] + 1)
        fill = tab_owner[s] == s  # this scenario evaluates its group's table rows
        xs = sc.contact_positions(np.arange(steps[s] + 1) * h) if fill else None
        cx0[s, :c_] = sc.x0s
        cvel[s, :c_] = sc.speeds
        for i, con in enumerate(veh.contacts):
            clen[s, i] = con.length
            rlen[s, i] = sc.profile.road_length(con.length) if sc.profile is not None else 0.0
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
            if fill:
                d2_view = D2PHI[sl, i, :b_] if any_rigid else np.empty((xs.shape[0], b_))
                vi = sc.speeds[i]
                br.patch_average_into(xs[:, i], con.length, PHI[sl, i, :b_],
                                      DPHI[sl, i, :b_], d2_view, vi, vi * vi)
                if sc.static_correction:
                    br.static_patch_into(xs[:, i], con.length, pts[s][0],
                                         WS[sl, i, :no[s]], MS[sl, i, :no[s]])
        Svv[s, :v_, :v_] = S_vv
        rb0 = np.zeros(c_)
        drb0 = np.zeros(c_)
        if sc.profile is not None:
            xs0 = sc.contact_positions(np.array([0.0]))[0]
            for i, con in enumerate(veh.contacts):
                r_, d_, _ = sc.profile.patch_average(xs0[i:i + 1], con.length)
                rb0[i], drb0[i] = r_[0], sc.speeds[i] * d_[0]
        u0[s, :v_], v0[s, :v_], a0[s, :v_], act0[s, :c_] = _initial_state(
            veh, rb0, drb0, sc.unilateral)
        xp, _ = pts[s]
        obs_x[s, :no[s]] = xp
        obs_w[s, :no[s], :b_] = br.shape(xp)
        obs_a[s, :no[s], :b_] = obs_w[s, :no[s], :b_] * (
            br.omega <= 2 * np.pi * acceleration_cutoff(br.omega) * (1 + 1e-12))
        obs_m[s, :no[s], :b_] = br.moment_shape(xp)
        for r, row in enumerate(veh.outputs.values()):
            # re-pack the row from (3 nv + 3 nc) into the padded (3 NV + 3 NC) layout
            for blk in range(3):
                Lout[s, r, blk * v_:(blk + 1) * v_] = row[blk * v_:(blk + 1) * v_]
            base = 3 * v_
            for blk in range(3):
                Lout[s, r, 3 * v_ + blk * c_:3 * v_ + (blk + 1) * c_] = \
                    row[base + blk * c_: base + (blk + 1) * c_]
    uni = np.array([sc.unilateral for sc in scenarios], dtype=np.bool_)
    tyre_a = np.full((S, NC), -2, dtype=np.int64)
    tyre_k = np.zeros((S, NC))
    tyre_c = np.zeros((S, NC))
    tout = np.full((S, NL), -1, dtype=np.int64)
    for s, sc in enumerate(scenarios):
        for i, (a_, k_, c_) in enumerate(tyre_elements(sc.vehicle)):
            tyre_a[s, i], tyre_k[s, i], tyre_c[s, i] = a_, k_, c_
        for r, name in enumerate(sc.vehicle.outputs):
            if name.startswith("tire_force_"):
                tout[s, r] = int(name.rsplit("_", 1)[1])
    airborne = np.zeros((S, NC))
    n_ch = 3 * NO + NL + 2 * NC
    stats = np.full((S, n_ch, 4), np.nan)
    hist = np.zeros((max(int(hist_off[-1]), 1), n_ch))
    status = np.zeros(S, dtype=np.int64)
    last = np.zeros(S, dtype=np.int64)
    nm.newmark_kernel(step_off, hist_off, dt, gamma, beta, acoef, decim, nv, nb, nc, no, nl,
                      Mv, Cv, Kv, fv, Svv, Mb, Cb, Kb, ckind, cdof, ck, cc, cm, cw,
                      clen, rlen, cx0, cvel, shape_kind, span, tab_off, PHI, DPHI, D2PHI,
                      prof_start, prof_end, pxs, pr, pslope, pcum,
                      u0, v0, a0, obs_w, obs_a, obs_m, scorr, flex, obs_x, WS, MS, Lout,
                      uni, tyre_a, tyre_k, tyre_c, tout, act0, airborne, record, stats,
                      hist, status, last)
    del PHI, DPHI, D2PHI, WS, MS
    results = []
    for s, sc in enumerate(scenarios):
        xp, labels = pts[s]
        names, idx = [], []
        for blk, q in enumerate(("displacement", "acceleration", "moment")):
            for p, lab in enumerate(labels):
                names.append(f"{lab}_{q}")
                idx.append(blk * NO + p)
        for r, name in enumerate(sc.vehicle.outputs):
            names.append(name)
            idx.append(3 * NO + r)
        for i in range(nc[s]):
            names.append(f"contact_force_{i}")
            idx.append(3 * NO + NL + i)
            names.append(f"contact_deflection_{i}")
            idx.append(3 * NO + NL + NC + i)
        st = int(status[s])
        res = ScenarioResult(st, nm.STATUS_MESSAGES[st], names, stats[s, idx, :].copy(),
                             int(steps[s]), airborne=airborne[s, :nc[s]].copy())
        if st != nm.STATUS_OK:
            res.stats[:] = np.nan
        if sc.record_history and st == nm.STATUS_OK:
            rows = hist[hist_off[s]:hist_off[s + 1]][:, idx]
            k = np.arange(rows.shape[0]) * sc.decimate
            tt = k * sc.dt
            hd = {"t": tt, "x": sc.x0s[0] + sc.speeds[0] * tt}
            for j, name in enumerate(names):
                hd[name] = rows[:, j].copy()
            res.history = hd
        results.append(res)
    from .responses import add_peaks

    for sc, res in zip(scenarios, results):
        add_peaks(sc, res)
    return results
