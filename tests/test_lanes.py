"""The lane kernel (core/lanes.py) gives what the general kernel gives, scenario by scenario;
a lane that the family cannot finish (a tyre leaving the road) is handed back; the batched
start states equal the active-set solution of each vehicle alone."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import EI, MBAR, MT, MV, qcar
from vpbi_cli.core import lanes
from vpbi_cli.core import solver as solver_mod
from vpbi_cli.core.modes import SimplySupportedBeam
from vpbi_cli.core.newmark import generalized_alpha
from vpbi_cli.core.pack import pack, vehicle_inverse
from vpbi_cli.core.planar import PRESETS, planar_vehicle
from vpbi_cli.core.roughness import iso8608_profile
from vpbi_cli.core.solver import Scenario, _initial_state, _start_states, solve
from vpbi_cli.core.vehicles import moving_mass, quarter_car, sprung_mass

AM, AF, GA, BE = generalized_alpha(0.8)


def family_batch():
    """Every member of the lane family: quarter cars on a pavement and on a rigid deck,
    a sprung mass, a moving mass on the pavement spring; patches and point contact;
    Newmark and generalized-α; rough and smooth roads; unequal spans, modes and lengths.
    Seven scenarios: the last group of four has a padded lane."""
    prof = iso8608_profile("C", 11, -10.0, 80.0)
    b20 = SimplySupportedBeam(20.0, EI, MBAR, n_modes=4)
    b40 = SimplySupportedBeam(40.0, EI * 1.5, MBAR, n_modes=12, damping_ratio=0.03)
    ga = dict(alpha_m=AM, alpha_f=AF, gamma=GA, beta=BE)
    rigid = quarter_car(MV, MT, 5.7e5, 2.1e4, 3e6, 100.0, pavement="rigid",
                        contact_length=0.2, contact_width=0.2)
    plate = sprung_mass(MV, 5.7e5, 2.1e4, pavement="spring_damper", pavement_stiffness=1e10,
                        pavement_damping=1e7, contact_length=0.15, contact_width=0.15,
                        contact_mass=5.0)
    mass = moving_mass(MV + MT, pavement="spring_damper", pavement_stiffness=1.27e10,
                       pavement_damping=5e7, contact_length=0.2, contact_width=0.2)
    one = dict(record_history=False)
    return [
        Scenario(b20, qcar(), 25.0, prof, dt=1e-3, **one),
        Scenario(b40, qcar(contact_length=0.0, contact_mass=0.0), 8.0, prof, dt=2e-3,
                 approach_length=5.0, free_vibration=0.5, **one),
        Scenario(b40, qcar(), 30.0, prof, dt=1e-3, unilateral=True, **ga, **one),
        Scenario(b20, rigid, 33.0, prof, dt=1e-3, unilateral=True, **one),
        Scenario(b40, plate, 12.0, prof, dt=1e-3, **ga, **one),
        Scenario(b20, mass, 20.0, None, dt=5e-4, unilateral=True, **one),
        Scenario(b40, qcar(), 22.0, prof, dt=1e-3, static_correction=False, **one),
    ]


def general_only(monkeypatch):
    monkeypatch.setattr(lanes, "eligible", lambda B: np.zeros(B.nv.size, dtype=bool))


def lanes_alone(batch, n_ch=12, record=False):
    """(B, stats, status): the lane kernel alone on the packed batch, every scenario's status
    (99 where it wrote none)."""
    S = len(batch)
    B = pack(batch, [record] * S, [1] * S, np.full(n_ch, -1))
    family = lanes.eligible(B)
    stats = np.full((S, n_ch, 4), np.nan)
    status = np.full(S, 99, dtype=np.int64)
    lanes.lane_kernel(B, lanes.lane_groups(B, family), vehicle_inverse(B, family)[0], stats,
                      np.zeros((max(int(B.hist_off[-1]), 1), n_ch)), status)
    return B, stats, status


def assert_same(a, b, rtol=1e-10):
    assert a.status == b.status and a.channels == b.channels
    assert np.array_equal(np.isfinite(a.stats), np.isfinite(b.stats))
    scale = np.abs(b.stats[:, :2]).max(axis=1, keepdims=True) + 1e-30
    assert np.nanmax(np.abs(a.stats[:, :2] - b.stats[:, :2]) / scale) < rtol
    np.testing.assert_allclose(a.airborne, b.airborne, rtol=1e-9, atol=1e-12)
    for k, v in b.peaks.items():
        assert a.peaks[k] == pytest.approx(v, rel=rtol, abs=1e-300, nan_ok=True), k


def test_every_member_of_the_lane_family_is_in_it():
    batch = family_batch()
    B = pack(batch, [False] * len(batch), [1] * len(batch), np.full(12, -1))
    assert lanes.eligible(B).all()
    groups = lanes.lane_groups(B, lanes.eligible(B))
    assert sorted(int(s) for s in groups.ravel() if s >= 0) == list(range(len(batch)))
    # and the lane kernel finishes every one itself (none handed back: no tyre leaves these
    # roads; the moving mass on the pavement has no tyre to check)
    _, _, status = lanes_alone(batch)
    assert (status == 0).all(), status


def test_lane_kernel_equals_the_general_kernel(monkeypatch):
    batch = family_batch()
    fast = solve(batch)
    general_only(monkeypatch)
    slow = solve(batch)
    for a, b in zip(fast, slow):
        assert a.ok
        assert_same(a, b)


def test_a_lane_whose_tyre_leaves_the_road_is_handed_back(monkeypatch):
    # class E at 120 km/h: the tyre leaves the road (contact_loss_time > 0), which only the
    # general kernel's active set follows; the lane kernel hands the scenario back
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    prof = iso8608_profile("E", 3, -10.0, 60.0)
    sc = Scenario(br, qcar(), 33.3, prof, dt=5e-4, unilateral=True, record_history=False)
    _, _, status = lanes_alone([sc])
    assert status[0] == lanes.STATUS_FALLBACK
    fast = solve([sc])[0]
    assert fast.ok and fast.peaks["contact_loss_time"] > 0
    general_only(monkeypatch)
    assert_same(fast, solve([sc])[0])


def test_a_lane_family_batch_equals_its_scenarios_alone():
    # exactly: a lane's arithmetic does not depend on the other lanes or on the batch's
    # padding (S_vv is inverted at each scenario's own size)
    batch = family_batch()
    together = solve(batch)
    for sc, res in zip(batch, together):
        alone = solve([sc])[0]
        assert np.array_equal(res.stats, alone.stats, equal_nan=True)
        assert_same(res, alone, rtol=1e-15)


def test_batched_start_states_equal_the_active_set_solution():
    # one linear operator per vehicle (solver._start_operator) against _initial_state of
    # each scenario alone; five-axle trucks on uneven roads include tyres that the static
    # state holds in tension (then the active set decides: test_unilateral)
    prof = iso8608_profile("C", 2, -30.0, 60.0)
    br = SimplySupportedBeam(30.0, EI, MBAR, n_modes=4)
    truck = planar_vehicle(*PRESETS["five_axle"]())
    scs = [replace(s, profile=prof) for s in family_batch()]
    scs += [Scenario(br, truck, 20.0, prof, unilateral=u) for u in (False,) + (True,) * 30]
    rng = np.random.default_rng(4)
    S = len(scs)
    NV = max(sc.vehicle.n_dof for sc in scs)
    NC = max(sc.vehicle.n_contacts for sc in scs)
    RB0 = rng.normal(0.0, 0.1, (S, NC))  # 0.1 m: about half the trucks start off
    DRB0 = rng.normal(0.0, 0.2, (S, NC))
    u0, v0, a0, act0 = _start_states(scs, RB0, DRB0, NV, NC)
    for s, sc in enumerate(scs):
        nv, nc = sc.vehicle.n_dof, sc.vehicle.n_contacts
        u, v, a, act = _initial_state(sc.vehicle, RB0[s, :nc], DRB0[s, :nc], sc.unilateral)
        np.testing.assert_allclose(u0[s, :nv], u, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(v0[s, :nv], v, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a0[s, :nv], a, rtol=1e-10, atol=1e-12)
        assert np.array_equal(act0[s, :nc], act)
    assert not act0.all()  # some trucks start with a tyre off the road


def test_lane_histories_equal_the_general_kernel(monkeypatch):
    # every channel's history, decimated and at full rate, and the metrics that read them
    # (comfort: the body acceleration history at every step)
    batch = [replace(sc, record_history=True, decimate=d, metrics=("all",) if d == 1 else ())
             for sc, d in zip(family_batch(), (1, 3, 1, 2, 1, 5, 1))]
    # three output points on one of them: the others' histories lack those channels
    batch[1] = replace(batch[1], output_points=(20.0, 10.0, 30.0))
    fast = solve(batch)
    general_only(monkeypatch)
    slow = solve(batch)
    for a, b in zip(fast, slow):
        assert a.ok and a.history.keys() == b.history.keys()
        for k, v in b.history.items():
            np.testing.assert_allclose(a.history[k], v, rtol=1e-10,
                                       atol=1e-10 * (np.abs(v).max() + 1e-30), err_msg=k)
        assert_same(a, b)
        # and bit for bit (== : a zero may take either sign, module docstring): the lane
        # kernel does each lane's arithmetic in the general kernel's order, and its road
        # tables hold the general kernel's own road look-up (core/lane_roads.py)
        assert np.array_equal(a.stats, b.stats, equal_nan=True)
        for k, v in b.history.items():
            assert np.array_equal(a.history[k], v, equal_nan=True), k


def test_solver_uses_the_lanes(monkeypatch):
    calls = []
    real = lanes.lane_kernel
    monkeypatch.setattr(solver_mod.lanes, "lane_kernel",
                        lambda *a, **k: (calls.append(a[1].shape[0]), real(*a, **k))[1])
    # LANES + LANE_MIN_FILL scenarios of one layout: two groups (the second just full
    # enough to stay in the lanes)
    batch = [replace(family_batch()[0], speed=v)
             for v in np.linspace(10.0, 30.0, lanes.LANES + solver_mod.LANE_MIN_FILL)]
    solve(batch)
    assert calls == [2]
    calls.clear()
    solve([replace(sc, record_history=True) for sc in batch])
    assert calls == [2]  # with histories too
    calls.clear()
    solve([replace(sc, unilateral=True, profile=iso8608_profile("H", 1, -10.0, 60.0),
                   speed=33.0, dt=5e-4) for sc in batch[:solver_mod.LANE_MIN_FILL]])
    assert calls == [1]  # lanes tried; their tyres leave the road: the general kernel


def test_progress_rises_to_one_across_both_kernels():
    """solve(on_progress) hears the kernels' finished parts: within [0, 1], never back,
    ending at 1, also where lanes are handed back to the general kernel (class E at 120
    km/h beside smooth roads that stay in the lanes) and where only the general kernel
    runs (a planar truck)."""
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    rough = iso8608_profile("E", 3, -10.0, 60.0)
    back = [Scenario(br, qcar(), v, rough, dt=5e-4, unilateral=True, record_history=False)
            for v in np.linspace(32.0, 34.0, lanes.LANES // 2 + 4)]
    stay = [replace(sc, profile=None) for sc in back]
    truck = planar_vehicle(*PRESETS["hs20"](), pavement="spring_damper",
                           pavement_stiffness=1.27e10, pavement_damping=5e7,
                           contact_length=0.2, contact_width=0.2, contact_mass=9.6)
    general = [Scenario(br, truck, v, None, dt=1e-3, record_history=False)
               for v in (15.0, 20.0, 25.0)]
    for batch in (back, back + stay, general):
        seen = []
        res = solve(batch, on_progress=seen.append)
        assert all(r.ok for r in res)
        assert seen and seen == sorted(seen) and seen[-1] == 1.0
        assert all(0.0 < f <= 1.0 for f in seen)


def several_contacts_batch():
    """Lane-family scenarios with several contacts: two quarter trucks meeting (one in -x,
    entering at x = L), an HS20 planar truck (three axles on pavement plates, internal
    tyres) with and without one-way contact, a three-axle truck on a rigid deck (the tyre is
    the contact spring); histories on, at two decimations."""
    from vpbi_cli.core.traffic import TrafficVehicle, traffic_scenario

    prof = iso8608_profile("B", 5, -30.0, 70.0)
    b25 = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    b32 = SimplySupportedBeam(32.0, EI * 1.2, MBAR, n_modes=5, damping_ratio=0.03)
    pav = dict(pavement="spring_damper", pavement_stiffness=1.27e10, pavement_damping=5e7,
               contact_length=0.2, contact_width=0.2, contact_mass=9.6)
    hs20 = planar_vehicle(*PRESETS["hs20"](), **pav)
    rigid = planar_vehicle(*PRESETS["hs20"](), pavement="rigid")
    q = quarter_car(4500.0, 650.0, 5.7e5, 2.1e4, 3e6, 0.0, **pav)
    meet = [traffic_scenario(b25, [TrafficVehicle(q, v, 1), TrafficVehicle(q, 0.8 * v, -1,
                                                                           entry_time=0.2)],
                             profile=prof, dt=1e-3, approach_length=5.0, decimate=2)
            for v in (12.0, 25.0)]
    return meet + [
        Scenario(b32, hs20, 20.0, prof, dt=1e-3, approach_length=5.0),
        Scenario(b32, hs20, 27.0, prof, dt=1e-3, approach_length=5.0, unilateral=True,
                 decimate=3),
        Scenario(b25, rigid, 15.0, prof, dt=1e-3, approach_length=5.0, unilateral=True),
    ]


def test_several_contacts_in_lanes_equal_the_general_kernel_bit_for_bit(monkeypatch):
    batch = several_contacts_batch()
    # the lane kernel finishes them itself (no tyre leaves these roads), one compiled
    # contact count per group
    B, _, status = lanes_alone(batch, n_ch=40, record=True)
    family = lanes.eligible(B)
    assert family.all() and sorted(set(B.nc.tolist())) == [2, 3]
    groups = lanes.lane_groups(B, family)
    assert {len(lanes._contacts(B, g)) for g in groups} == {2, 3}
    assert (status == 0).all(), status
    fast = solve(batch)
    general_only(monkeypatch)
    slow = solve(batch)
    for a, b in zip(fast, slow):
        assert a.ok and a.channels == b.channels and a.history.keys() == b.history.keys()
        # every peak and its time, every history row: the same arithmetic in the same order
        # (newmark._solve_fixed_set's elimination lane by lane)
        assert np.array_equal(a.stats, b.stats, equal_nan=True)
        for k, v in b.history.items():
            assert np.array_equal(a.history[k], v, equal_nan=True), k
        assert_same(a, b, rtol=1e-15)


def test_a_truck_lane_whose_tyre_leaves_the_road_is_handed_back(monkeypatch):
    # an HS20 on a class E road at 30 m/s with one-way contact: a tyre leaves the road, which
    # only the general kernel's active set follows
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=5)
    prof = iso8608_profile("E", 2, -30.0, 60.0)
    veh = planar_vehicle(*PRESETS["hs20"](), pavement="rigid")
    sc = Scenario(br, veh, 30.0, prof, dt=5e-4, approach_length=5.0, unilateral=True,
                  record_history=False)
    B, _, status = lanes_alone([sc], n_ch=40)
    assert lanes.eligible(B).all()
    assert status[0] == lanes.STATUS_FALLBACK
    fast = solve([sc])[0]
    assert fast.ok and max(v for k, v in fast.peaks.items()
                           if k.startswith("contact_loss_time")) > 0
    general_only(monkeypatch)
    assert_same(fast, solve([sc])[0])


def _plain_lane_groups(B, which):
    """lanes.lane_groups as a plain loop: a dict of layouts in first-seen order, each
    layout's scenarios sorted by steps and cut into rows of LANES, rows longest first."""
    steps = B.step_off[1:] - B.step_off[:-1]
    by_layout = {}
    for s in np.flatnonzero(which):
        nc = B.nc[s]
        layout = (B.nv[s], B.nb[s], B.no[s], B.nl[s], nc, tuple(B.cdof[s, :nc]),
                  tuple(B.tyre_a[s, :nc]), B.uni[s], B.scorr[s], tuple(B.clen[s, :nc] > 0.0))
        by_layout.setdefault(layout, []).append(int(s))
    rows = []
    for members in by_layout.values():
        members.sort(key=lambda s: steps[s])
        for start in range(0, len(members), lanes.LANES):
            row = members[start:start + lanes.LANES]
            rows.append(row + [-1] * (lanes.LANES - len(row)))
    rows.sort(key=lambda g: -max(steps[s] for s in g if s >= 0))
    return np.array(rows, dtype=np.int64).reshape(-1, lanes.LANES)


def test_lane_groups_equal_a_plain_loop_over_the_scenarios():
    """The numpy grouping gives the plain loop's rows, in its order, on random batches of
    mixed layouts (padded contacts, tyres, one-way contact, patches) and of one layout."""
    from types import SimpleNamespace
    rng = np.random.default_rng(7)
    for trial in range(200):
        S, NC = int(rng.integers(1, 150)), int(rng.integers(1, 4))
        mixed = trial % 4 != 0  # every fourth batch: one layout throughout
        pick = (lambda *a: rng.integers(*a)) if mixed else (lambda lo, hi, n: np.full(n, lo))
        B = SimpleNamespace(
            step_off=np.r_[0, np.cumsum(rng.integers(5, 12, S))], ckind=np.zeros((S, NC)),
            nc=pick(1, NC + 1, S), nv=pick(1, 3, S), nb=pick(3, 5, S), no=np.ones(S, int),
            nl=np.full(S, 5), cdof=rng.integers(0, 2, (S, NC)) if mixed else np.zeros((S, NC), int),
            tyre_a=rng.integers(-2, 1, (S, NC)) if mixed else np.full((S, NC), -1),
            uni=rng.random(S) < 0.5 if mixed else np.ones(S, bool),
            scorr=rng.random(S) < 0.8 if mixed else np.ones(S, bool),
            clen=rng.choice([0.0, 0.2], (S, NC)) if mixed else np.full((S, NC), 0.2))
        which = rng.random(S) < 0.9
        assert np.array_equal(lanes.lane_groups(B, which), _plain_lane_groups(B, which)), trial


def test_a_sparse_lane_group_runs_in_the_general_kernel(monkeypatch):
    """A lane group computes all its lanes: fewer than solver.LANE_MIN_FILL scenarios of a
    layout leave the lane family for the general kernel (the same bits); a fuller group
    stays. Counted by the scenarios each kernel is handed."""
    from vpbi_cli.core import newmark, solver as solver_mod

    handed = {"lane": 0, "general": 0}
    real_lane, real_gen = lanes.lane_kernel, newmark.newmark_kernel

    def lane(B, groups, *a, **k):
        handed["lane"] += int((groups >= 0).sum())
        return real_lane(B, groups, *a, **k)

    def general(B, todo, *a, **k):
        handed["general"] += len(todo)
        return real_gen(B, todo, *a, **k)

    monkeypatch.setattr(solver_mod.lanes, "lane_kernel", lane)
    monkeypatch.setattr(solver_mod.nm, "newmark_kernel", general)
    br = SimplySupportedBeam(20.0, EI, MBAR, n_modes=4)
    few = [Scenario(br, qcar(), v, dt=2e-3) for v in (10.0, 15.0, 20.0)]
    alone = [solve([sc])[0] for sc in few]
    assert handed == {"lane": 0, "general": 3}
    n = solver_mod.LANE_MIN_FILL
    many = [Scenario(br, qcar(), 10.0 + v, dt=2e-3) for v in range(n)]
    handed.update(lane=0, general=0)
    together = solve(few + many)
    assert handed == {"lane": n + 3, "general": 0}
    for a, b in zip(alone, together):
        assert a.peaks == b.peaks or all(
            a.peaks[k] == b.peaks[k] or (np.isnan(a.peaks[k]) and np.isnan(b.peaks[k]))
            for k in a.peaks)
