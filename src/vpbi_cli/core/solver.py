"""Scenarios in, responses out: builds the batched arrays and calls the kernels (the
Scenario itself, its kinematics and channels: core/scenario.py, which loads no kernel).
The vehicle starts in (quasi-)static equilibrium on the approach; the bridge at rest,
unloaded.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from . import lanes
from . import newmark as nm
from .pack import Outputs, pack, vehicle_inverse
# (Scenario and acceleration_cutoff are also imported from here, pack.py among others)
from .scenario import (LANE_MIN_FILL, Scenario, acceleration_cutoff,  # noqa: F401
                       channel_layout, layout_key)
from .vehicles import SPRING, Vehicle, vehicle_key

# called with a kernel's description before this process compiles it (numba's cache lacks
# it): the CLI prints a line, so a first use does not sit silent; the core does no I/O
compile_notice = None


# the compiled kernels a solve may call (lane, general): what "compiled yet?" asks about
KERNELS = (lanes.integrate_group, nm.integrate_scenarios)


def _uncompiled(kernel, last=None) -> bool:
    """True where this process has not loaded the numba kernel and its on-disk cache holds
    nothing for the current sources (none yet, or stamped with other sources: core/
    _cache_stamp.py), so the first call compiles; False where unsure. last: the numba type
    of the last argument the call needs (the lane kernel is compiled per contact count,
    core/lanes.py), None for any."""
    def fits(sig) -> bool:
        return last is None or (len(sig) > 0 and sig[-1] == last)

    if any(fits(sig) for sig in kernel.signatures):
        return False
    try:
        return not any(fits(key[0]) for key in kernel._cache._cache_file._load_index())
    except (AttributeError, IndexError, TypeError):  # a numba without this layout
        return False


def _share(on_progress, told: list, part: float):
    """on_done(k, n) of a kernel that takes the batch ``part`` further from where told[0]
    stands now: on_progress(start + part k / n), told[0] following it (at most 1)."""
    if on_progress is None:
        return None
    start = told[0]

    def on_done(k, n):
        told[0] = min(max(told[0], start + part * k / n), 1.0)
        on_progress(told[0])

    return on_done


def _sharing_vehicles(scenarios: list) -> list:
    """The scenarios with equal vehicles (vehicles.vehicle_key) sharing one object: what
    solve() works out per vehicle (start operator, channel layout, the metrics' groups) is
    keyed by the object, and a caller that builds each scenario's vehicle anew (traffic
    combines its vehicles per scenario) had every one worked out apart. Equal vehicles
    give the same numbers; the key is made once per distinct object."""
    canon, by_id, out = {}, {}, []
    for sc in scenarios:
        veh = sc.vehicle
        if id(veh) not in by_id:
            key = vehicle_key(veh)
            by_id[id(veh)] = veh if key is None else canon.setdefault(key, veh)
        shared = by_id[id(veh)]
        out.append(sc if shared is veh else sc.with_vehicle(shared))
    return out


def _channel_stats(stats: np.ndarray, layout: list) -> list:
    """Per scenario s, its channels' rows stats[s, idx_s] (max, min, t_max, t_min), as rows
    of one array gathered per channel layout (one fancy index for the layout's scenarios,
    not one a scenario, which costs several times more). layout[s] = (names, idx), one
    object per layout (solve's memo)."""
    members = {}
    for s, lay in enumerate(layout):
        members.setdefault(id(lay), (lay[1], []))[1].append(s)
    out = [None] * len(layout)
    for idx, rows in members.values():
        block = stats[np.asarray(rows)[:, None], np.asarray(idx, dtype=np.int64)[None, :]]
        for k, s in enumerate(rows):
            out[s] = block[k]
    return out


def _announce(kernel, what: str, lasts=(None,)) -> None:
    if compile_notice is not None and any(_uncompiled(kernel, last) for last in lasts):
        compile_notice(what)


@dataclass
class ScenarioResult:
    status: int
    message: str
    channels: list
    stats: np.ndarray  # (n_channels, 4): max, min, t_max, t_min
    steps: int
    history: dict | None = None  # name -> array; includes 't' and 'x'
    signals: dict | None = None  # full-rate histories the metrics asked for (then dropped)
    peaks: dict = field(default_factory=dict)
    airborne: np.ndarray | None = None  # (nc,) s each tyre was off the road on the deck

    @property
    def ok(self) -> bool:
        return self.status == nm.STATUS_OK

    def stat(self, name):
        """(max, min, t_max, t_min) of a channel."""
        return self.stats[self._index[name]]

    @functools.cached_property
    def _index(self) -> dict:
        return {c: i for i, c in enumerate(self.channels)}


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


def _start_operator(veh: Vehicle):
    """(u_b, U, P, A) with which _initial_state with every tyre on the road is linear in the
    road under the contacts: u0 = u_b − U r̄, u̇0 = −P (v r̄′), ü0 = A u̇0; None for a vehicle
    without DOFs or a non-spring contact (those go through _initial_state)."""
    nv, nc = veh.n_dof, veh.n_contacts
    if nv == 0 or any(c.kind != SPRING for c in veh.contacts):
        return None
    K = veh.stiffness.copy()
    E = np.zeros((nv, nc))  # k_i e_j(i): the contact springs' share of the load
    P = np.zeros((nv, nc))
    for i, c in enumerate(veh.contacts):
        K[c.dof, c.dof] += c.stiffness
        E[c.dof, i] = c.stiffness
        P[c.dof] = 0.0
        P[c.dof, i] = 1.0
        if veh.pavement == "spring_damper":
            above = np.flatnonzero(veh.stiffness[c.dof] != 0.0)
            for a in above[above != c.dof]:
                P[a] = 0.0
                P[a, i] = 1.0
    Kinv = np.linalg.inv(K)
    live = np.diag(veh.mass) > 0
    A = np.zeros((nv, nv))
    if live.any():
        A[np.ix_(live, np.arange(nv))] = np.linalg.solve(veh.mass[np.ix_(live, live)],
                                                         -veh.damping[live])
    return Kinv @ veh.gravity_load, Kinv @ E, P, A


def _start_states(scenarios, RB0, DRB0, NV: int, NC: int):
    """(u0, u̇0, ü0, on the road) of every scenario, padded to (S, NV) and (S, NC), from the
    road under the contacts at t = 0, RB0 and DRB0 (S, NC): through one linear operator per
    vehicle (_start_operator) where every tyre starts on the road, else _initial_state.
    The scenarios of one vehicle are done together (a stacked product per scenario, the
    same arithmetic as one scenario's own: a batch's numbers do not depend on the batch)."""
    S = len(scenarios)
    u0, v0, a0 = np.zeros((S, NV)), np.zeros((S, NV)), np.zeros((S, NV))
    act0 = np.ones((S, NC), dtype=np.bool_)
    by_vehicle = {}
    for s, sc in enumerate(scenarios):
        by_vehicle.setdefault(id(sc.vehicle), []).append(s)
    for members in by_vehicle.values():
        veh = scenarios[members[0]].vehicle
        nv, nc = veh.n_dof, veh.n_contacts
        idx = np.array(members, dtype=np.int64)
        rb, drb = RB0[idx, :nc], DRB0[idx, :nc]
        op, tyres = _start_operator(veh), tyre_elements(veh)
        general = np.ones(idx.size, dtype=np.bool_)
        if op is not None:
            ub, U, P, A = op
            u = ub - np.matmul(U, rb[:, :, None])[:, :, 0]
            uni = np.array([scenarios[s].unilateral for s in members], dtype=np.bool_)
            general = uni & _tensile_rows(veh, tyres, u, rb)
            fast = ~general
            v = -np.matmul(P, drb[fast][:, :, None])[:, :, 0]
            rows = idx[fast]
            u0[rows, :nv], v0[rows, :nv] = u[fast], v
            a0[rows, :nv] = np.matmul(A, v[:, :, None])[:, :, 0]
        for k in np.flatnonzero(general):
            s = int(idx[k])
            u0[s, :nv], v0[s, :nv], a0[s, :nv], act0[s, :nc] = _initial_state(
                veh, rb[k], drb[k], scenarios[s].unilateral)
    return u0, v0, a0, act0


def _tensile_rows(veh: Vehicle, tyres, u, rb) -> np.ndarray:
    """(k,) per row of the static states u (k, nv) on roads rb (k, nc): some but not all
    tyres in tension (then the active set of _initial_state decides which start off the
    road)."""
    f = np.empty(rb.shape)
    for i, (c, (ja, k_, _)) in enumerate(zip(veh.contacts, tyres)):
        f[:, i] = (k_ * (u[:, ja] - u[:, c.dof]) if ja >= 0 else
                   c.stiffness * (u[:, c.dof] + rb[:, i]) if ja == -1 else 1.0)
    n = (f < 0.0).sum(axis=1)
    return (0 < n) & (n < rb.shape[1])


SOFT_CONTACT = 0.05  # m: a pavement spring compressed more than this by its static load


def failure_message(status: int, sc: Scenario) -> str:
    """The kernel's status in words, with the likely cause taken from the scenario when the
    response broke down: a pavement spring too soft to carry its static load (K_p or the
    contact area in another unit), else the scheme — dt only where the scheme is
    conditionally stable (unconditionally: Newmark 2β ≥ γ ≥ 1/2; generalized-α also
    α_m ≤ α_f ≤ 1/2 and β ≥ 1/4 + (α_f − α_m)/2)."""
    if status not in (nm.STATUS_BLOWUP, nm.STATUS_NONFINITE):
        return nm.STATUS_MESSAGES[status]
    what = ("response blew up (displacements > 1 km)" if status == nm.STATUS_BLOWUP
            else "non-finite response (NaN/inf)")
    for i, c in enumerate(sc.vehicle.contacts):
        if c.kind == SPRING and c.stiffness > 0 and c.static_tire_load / c.stiffness > SOFT_CONTACT:
            return (f"{what}: the pavement spring under contact {i + 1} would compress "
                    f"{c.static_tire_load / c.stiffness:.3g} m under its static load of "
                    f"{c.static_tire_load / 1e3:.3g} kN (k_p = K_p A = {c.stiffness:.3g} N/m); "
                    f"check pavement.stiffness (K_p, N/m^3 per unit contact area) and the "
                    f"contact patch")
    g, b, am, af = sc.gamma, sc.beta, sc.alpha_m, sc.alpha_f
    stable = 2 * b >= g >= 0.5 and am <= af <= 0.5 and b >= 0.25 + 0.5 * (af - am) - 1e-12
    scheme = "generalized-α" if (am, af) != (0.0, 0.0) else f"Newmark γ = {g:g}, β = {b:g}"
    if stable:
        return (f"{what} with the {scheme} scheme, which is stable for any dt: check the "
                f"masses, stiffnesses and dampers of the case for a value in another unit")
    return (f"{what}: the integration is unstable (the {scheme} scheme is stable only for "
            f"short steps); reduce solver.dt = {sc.dt:g} s or use solver.newmark_gamma = "
            f"0.5, newmark_beta = 0.25")


def _filled_groups(groups: np.ndarray, family: np.ndarray) -> np.ndarray:
    """The lane groups with at least LANE_MIN_FILL scenarios (core/scenario.py: why); the
    scenarios of the others leave the lane family (``family`` updated in place) for the
    general kernel."""
    sparse = (groups >= 0).sum(axis=1) < LANE_MIN_FILL
    if sparse.any():
        left = groups[sparse]
        family[left[left >= 0]] = False
    return groups[~sparse]


def solve(scenarios, metrics=None, on_progress=None):
    """Solve a batch of scenarios; returns one ScenarioResult per scenario (same order), its
    ``peaks`` filled by the metrics pipeline (core/metrics: the registered metrics, or the
    given list). Channels a metric needs as a history are kept in memory at every step for
    it (``result.signals``) and dropped once the metrics are computed; ``history`` holds
    every channel, every ``decimate``-th step, where the scenario asks for it.
    ``on_progress(fraction)``: told how far the kernels have got (never less than before),
    on this thread."""
    from .metrics import compute_batch, history_needs

    scenarios = _sharing_vehicles(list(scenarios))
    S = len(scenarios)
    if S == 0:
        return []
    NO = max(max(sc.points()[0].size for sc in scenarios), 1)
    NL = max(max(len(sc.vehicle.outputs) for sc in scenarios), 1)
    NC = max(max(sc.vehicle.n_contacts for sc in scenarios), 1)
    n_ch = 4 * NO + NL + 2 * NC
    # the channels and the histories the metrics need depend on the vehicle's structure
    # (its outputs, contacts and groups, not its values), the output points' labels and
    # the metrics asked for: once per distinct combination, and one layout object for the
    # scenarios that share it, whose metrics are then computed together (compute_batch)
    memo, structure = {}, {}
    for sc in scenarios:
        if id(sc.vehicle) not in structure:
            structure[id(sc.vehicle)] = layout_key(sc.vehicle)
    keys = [(structure[id(sc.vehicle)], sc.points()[1], sc.metrics) for sc in scenarios]
    for sc, key in zip(scenarios, keys):
        if key not in memo:
            names, idx = channel_layout(sc, NO, NL, NC)
            memo[key] = (names, idx), history_needs(sc, names, metrics)
    chosen = [memo[key] for key in keys]
    layout = [c[0] for c in chosen]
    needs = [c[1] for c in chosen]
    record = [sc.record_history or bool(n) for sc, n in zip(scenarios, needs)]
    decim = [1 if n else sc.decimate for sc, n in zip(scenarios, needs)]
    kept = set()
    for sc, (names, idx), n in zip(scenarios, layout, needs):
        kept |= set(idx) if sc.record_history else {idx[names.index(c)] for c in n}
    hcol = np.full(n_ch, -1, dtype=np.int64)
    hcol[sorted(kept)] = np.arange(len(kept))
    batch = pack(scenarios, record, decim, hcol)
    hist_off = batch.hist_off
    out = Outputs(airborne=np.zeros((S, NC)), stats=np.full((S, n_ch, 4), np.nan),
                  hist=np.zeros((max(int(hist_off[-1]), 1), max(len(kept), 1))),
                  status=np.zeros(S, dtype=np.int64))
    # the lane family (core/lanes.py) first; the rest, and lanes it hands back, in general
    told = [0.0]  # how far on_progress was told (both kernels move it on, never back)
    family = lanes.eligible(batch)
    # S_vv⁻¹ (every tyre on the road) of every scenario: the lane kernel's steps and the
    # general kernel's while its tyres stay on the road
    inverse, invertible = vehicle_inverse(batch, np.ones(S, dtype=np.bool_))
    if family.any():
        family &= invertible
        groups = _filled_groups(lanes.lane_groups(batch, family), family)
    if family.any():
        _announce(lanes.integrate_group, "lane kernel (about 15 s)",
                  lanes.compiled_for(batch, groups))
        lanes.lane_kernel(batch, groups, inverse, out.stats, out.hist, out.status,
                          _share(on_progress, told, family.sum() / S))
    todo = np.flatnonzero(~family | (out.status == lanes.STATUS_FALLBACK))
    if todo.size:  # (a run of the lane family alone never compiles the general kernel)
        _announce(nm.integrate_scenarios, "general kernel (about half a minute)")
        # (the rest of the range: lanes it takes back were counted in the lanes' share)
        nm.newmark_kernel(batch, todo, inverse, invertible, *out,
                          on_done=_share(on_progress, told, 1.0 - told[0]))
    del batch
    results, shared = [], {}
    index = {}  # channel name -> row of res.stats, once per layout (ScenarioResult._index)
    stats = _channel_stats(out.stats, layout)
    for s, sc in enumerate(scenarios):
        names, idx = layout[s]
        st = int(out.status[s])
        res = ScenarioResult(st, failure_message(st, sc), names, stats[s], sc.n_steps,
                             airborne=out.airborne[s, :sc.vehicle.n_contacts].copy())
        if id(names) not in index:
            index[id(names)] = {c: i for i, c in enumerate(names)}
        res.__dict__["_index"] = index[id(names)]  # (the layouts' lists live in ``memo``)
        if st != nm.STATUS_OK:
            res.stats[:] = np.nan
        elif record[s]:
            rows = out.hist[hist_off[s]:hist_off[s + 1]]
            t = np.arange(rows.shape[0]) * decim[s] * sc.dt
            if needs[s]:
                res.signals = {"t": t, **{c: rows[:, hcol[idx[names.index(c)]]]
                                          for c in needs[s]}}
            if sc.record_history:
                every = sc.decimate // decim[s]
                tt = t[::every]
                res.history = {"t": tt, "x": sc.contact_positions(tt)[:, 0],
                               **{c: rows[::every, hcol[j]].copy()
                                  for c, j in zip(names, idx)}}
        results.append(res)
    # the metrics of the batch (core/metrics.compute_batch: a layout's scenarios together)
    compute_batch(scenarios, results, metrics, shared)
    for res in results:
        res.signals = None
    return results
