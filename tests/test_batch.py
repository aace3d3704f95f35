"""Batching: a mixed batch equals one-scenario runs; structured kernel equals dense solves."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import EI, MBAR, MT, MV, qcar
from vpbi_cli.core.modes import SimplySupportedBeam
from vpbi_cli.core.reference import integrate_dense
from vpbi_cli.core.roughness import iso8608_profile
from vpbi_cli.core.solver import Scenario, solve
from vpbi_cli.core.vehicles import moving_force, moving_mass, quarter_car, sprung_mass


def mixed_batch():
    prof = iso8608_profile("C", 11, -10.0, 60.0)
    b20 = SimplySupportedBeam(20.0, EI, MBAR, n_modes=4)
    b40 = SimplySupportedBeam(40.0, EI * 1.5, MBAR, n_modes=12, damping_ratio=0.03)
    return [
        Scenario(b20, qcar(), 25.0, prof, dt=1e-3),
        Scenario(b40, qcar(contact_length=0.0, contact_mass=0.0), 8.0, prof, dt=2e-3,
                 approach_length=5.0, free_vibration=0.5, decimate=3),
        Scenario(b20, moving_force(MV + MT), 30.0, None, dt=5e-4),
        Scenario(b40, moving_mass(MV + MT), 15.0, prof, dt=1e-3, record_history=False),
        Scenario(b20, sprung_mass(MV, 5.7e5, 2.1e4), 20.0, prof, dt=1e-3),
        Scenario(b40, quarter_car(MV, MT, 5.7e5, 2.1e4, 3e6, 100.0, pavement="rigid",
                                  contact_length=0.2, contact_width=0.2), 33.0, prof, dt=1e-3),
        Scenario(b20, sprung_mass(MV, 5.7e5, 2.1e4, pavement="spring_damper",
                                  pavement_stiffness=1e10, pavement_damping=1e7,
                                  contact_length=0.15, contact_width=0.15, contact_mass=5.0),
                 12.0, prof, dt=1e-3),
    ]


def test_batched_equals_single_for_every_member():
    batch = mixed_batch()
    together = solve(batch)
    assert len({sc.n_steps for sc in batch}) == len(batch)  # different durations
    for sc, rb in zip(batch, together):
        rs = solve([sc])[0]
        assert rb.ok and rs.ok
        assert rb.steps == sc.n_steps  # nobody cut short
        for k, v in rs.peaks.items():
            if np.isnan(v):
                assert np.isnan(rb.peaks[k])
            else:
                assert abs(rb.peaks[k] - v) <= 1e-10 * max(abs(v), 1e-300), k
        if sc.record_history:
            assert rb.history["t"].size == sc.n_steps // sc.decimate + 1
            for k, v in rs.history.items():
                np.testing.assert_allclose(rb.history[k], v, rtol=1e-10, atol=1e-300)


def test_structured_kernel_equals_dense_newmark():
    """The Schur-complement step solves the same equations as np.linalg.solve on the full
    docs/theory.md matrices (rounding-level agreement)."""
    for sc in mixed_batch():
        # the dense reference is the plain modal sum: compare without the static correction
        sc = replace(sc, static_correction=False)
        res = solve([sc])[0]
        dense = integrate_dense(sc)
        nv = dense["nv"]
        w = dense["u"][:, nv:] @ sc.bridge.shape([0.5 * sc.bridge.length])[0]
        assert abs(res.peaks["max_midspan_displacement"] - w.max()) < 1e-9 * w.max()
        if sc.record_history:
            np.testing.assert_allclose(res.history["midspan_displacement"],
                                       w[:: sc.decimate], rtol=0, atol=1e-9 * w.max())


def test_failing_scenario_is_flagged_and_others_finish():
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=10)
    good = Scenario(br, qcar(), 25.0)
    # explicit central difference (β = 0) with a step far beyond its stability limit
    bad = Scenario(br, qcar(), 25.0, dt=5e-3, beta=0.0)
    r = solve([good, bad, good])
    assert r[0].ok and r[2].ok
    assert not r[1].ok and r[1].status in (1, 3)
    assert "unstable" in r[1].message or "non-finite" in r[1].message
    assert np.isnan(r[1].peaks["max_midspan_displacement"])
    assert r[0].peaks == r[2].peaks


class TabledBeam:
    """A modal model that is not the built-in closed form, so the solver takes the per-step
    table route. It implements exactly what ``solve`` (and ``responses.add_peaks``) use on a
    bridge, and nothing else: no forwarding to ``SimplySupportedBeam``, so a new need of the
    solver fails here with an AttributeError. The values are a simply supported beam's,
    written out independently in numpy (not the kernel's numba closed forms):
    φ_n = sin(k_n x), k_n = nπ/L, ω_n = k_n² √(EI/m̄), M_n = m̄L/2, M = EI k_n² φ_n q_n, and
    the static influence lines w = a (L − b)(2Lb − b² − a²)/(6 EI L), M = a (L − b)/L
    (a ≤ b the two positions)."""

    def __init__(self, beam: SimplySupportedBeam):
        self._L = float(beam.span)
        self._EI = float(beam.flexural_rigidity)
        self._k = np.arange(1, beam.n_modes + 1) * np.pi / self._L
        # the modal contract, as plain arrays
        self.length = self._L
        self.omega = self._k ** 2 * np.sqrt(self._EI / beam.mass_per_length)
        self.modal_mass = np.full(beam.n_modes, 0.5 * beam.mass_per_length * self._L)
        self.damping_ratios = np.full(beam.n_modes, float(beam.damping_ratio))

    closed_form = False  # the table route

    def default_output_points(self):
        return np.array([0.5 * self._L])

    def output_labels(self):
        return ("midspan",)

    def shape(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float))
        return np.sin(np.outer(x, self._k)) * ((x >= 0) & (x <= self._L))[:, None]

    def moment_shape(self, x):
        return self._EI * self._k[None, :] ** 2 * self.shape(x)

    def patch_average_into(self, xc, a, phi, dphi, d2phi, scale1=1.0, scale2=1.0):
        """Mode shapes averaged over [xc − a/2, xc + a/2] ∩ [0, L] (divided by a: the part
        off the deck carries nothing), and scale1 d/dxc, scale2 d²/dxc² of the average."""
        L, k = self._L, self._k[None, :]
        xc = np.asarray(xc, dtype=float)[:, None]
        if a <= 0.0:
            on = (xc >= 0) & (xc <= L)
            phi[:] = np.where(on, np.sin(k * xc), 0.0)
            dphi[:] = np.where(on, scale1 * k * np.cos(k * xc), 0.0)
            d2phi[:] = np.where(on, -scale2 * k**2 * np.sin(k * xc), 0.0)
            return
        lo, hi = np.clip(xc - 0.5 * a, 0, L), np.clip(xc + 0.5 * a, 0, L)
        on = lo < hi
        free_lo, free_hi = xc - 0.5 * a > 0, xc + 0.5 * a < L  # ends that move with xc
        phi[:] = np.where(on, (np.cos(k * lo) - np.cos(k * hi)) / (a * k), 0.0)
        dphi[:] = np.where(on, scale1 * (free_hi * np.sin(k * hi) - free_lo * np.sin(k * lo))
                           / a, 0.0)
        d2phi[:] = np.where(on, scale2 * k * (free_hi * np.cos(k * hi) - free_lo * np.cos(k * lo))
                            / a, 0.0)

    def _influence(self, x_obs, x_load):
        """(w [m/N], M [N m/N]) at x_obs per unit point load at x_load (broadcasting)."""
        L = self._L
        a_, b_ = np.minimum(x_obs, x_load), np.maximum(x_obs, x_load)
        on = (x_load >= 0) & (x_load <= L) & (x_obs >= 0) & (x_obs <= L)
        w = a_ * (L - b_) * (2 * L * b_ - b_**2 - a_**2) / (6 * self._EI * L)
        return np.where(on, w, 0.0), np.where(on, a_ * (L - b_) / L, 0.0)

    def static_deflection(self, x_obs, x_load):
        return self._influence(np.asarray(x_obs, dtype=float),
                               np.asarray(x_load, dtype=float))[0]

    def static_patch_into(self, xc, a, x_obs, w, m):
        """Static deflection and moment at x_obs per unit load spread over the patch (same
        averaging as patch_average_into): 3-point Gauss-Legendre on each side of x_obs,
        exact for the cubic and linear pieces of the influence lines."""
        xc = np.asarray(xc, dtype=float)[:, None]
        xo = np.asarray(x_obs, dtype=float)[None, :]
        if a <= 0.0:
            w[:], m[:] = self._influence(xo, xc)
            return
        L = self._L
        lo, hi = np.clip(xc - 0.5 * a, 0, L), np.clip(xc + 0.5 * a, 0, L)
        g, gw = np.polynomial.legendre.leggauss(3)
        w[:], m[:] = 0.0, 0.0
        for p, q in ((lo, np.clip(xo, lo, hi)), (np.clip(xo, lo, hi), hi)):
            for gi, wi in zip(g, gw):
                xi = 0.5 * (p + q) + 0.5 * (q - p) * gi
                wi_, mi_ = self._influence(xo, xi)
                w[:] += 0.5 * (q - p) * wi * wi_ / a
                m[:] += 0.5 * (q - p) * wi * mi_ / a


def test_generic_modal_model_route_equals_closed_form():
    batch = mixed_batch()
    tabled = [Scenario(TabledBeam(sc.bridge), sc.vehicle, sc.speed, sc.profile, sc.dt,
                       approach_length=sc.approach_length, free_vibration=sc.free_vibration,
                       decimate=sc.decimate, record_history=sc.record_history) for sc in batch]
    for r1, r2 in zip(solve(batch), solve(tabled + batch[:1])):
        for k, v in r1.peaks.items():
            assert (np.isnan(v) and np.isnan(r2.peaks[k])) or abs(r2.peaks[k] - v) <= 1e-9 * abs(v)


def two_axle(v1, v2, spacing):
    """Two independent vehicles in one Vehicle: block-diagonal matrices, two contacts."""
    from vpbi_cli.core.vehicles import Contact, Vehicle

    n1, n2 = v1.n_dof, v2.n_dof
    n = n1 + n2
    blk = lambda a, b: np.block([[a, np.zeros((a.shape[0], b.shape[1]))],
                                 [np.zeros((b.shape[0], a.shape[1])), b]])
    c1 = v1.contacts[0]
    c2 = v2.contacts[0]
    c2 = Contact(**{**c2.__dict__, "dof": (c2.dof + n1) if c2.dof >= 0 else -1,
                    "offset": spacing})
    return Vehicle("two", blk(v1.mass, v2.mass), blk(v1.damping, v2.damping),
                   blk(v1.stiffness, v2.stiffness),
                   np.concatenate([v1.gravity_load, v2.gravity_load]), (c1, c2),
                   {"body_displacement": np.eye(1, 3 * n + 6, 0)[0],
                    "body_acceleration": np.eye(1, 3 * n + 6, 2 * n)[0],
                    "tire_force_0": np.eye(1, 3 * n + 6, 3 * n)[0],
                    "tire_force_1": np.eye(1, 3 * n + 6, 3 * n + 1)[0]}, "mixed")


def test_two_moving_forces_superpose():
    br = SimplySupportedBeam(30.0, EI, MBAR, n_modes=8)
    f1, f2 = moving_force(3000.0), moving_force(8000.0)
    both = two_axle(f1, f2, 4.0)
    r_both, r1, r2 = solve([Scenario(br, both, 20.0, dt=1e-3),
                            Scenario(br, f1, 20.0, dt=1e-3),
                            Scenario(br, f2, 20.0, dt=1e-3, approach_length=4.0)])
    n = min(r.history["t"].size for r in (r_both, r1, r2))  # until the first load leaves
    w = r1.history["midspan_displacement"][:n] + r2.history["midspan_displacement"][:n]
    np.testing.assert_allclose(r_both.history["midspan_displacement"][:n], w, rtol=0,
                               atol=1e-12 * np.max(w))
    # static reference of two loads 4 m apart: brute-force maximum of the superposed exact
    # influence lines P1 δ(L/2, x) + P2 δ(L/2, x - 4) over a 0.1 mm grid of positions x
    x = np.arange(0.0, 34.0, 1e-4)
    P1, P2 = 3000 * 9.81, 8000 * 9.81
    ref = np.max(P1 * br.static_deflection(15.0, x) + P2 * br.static_deflection(15.0, x - 4))
    assert abs(r_both.peaks["static_midspan_displacement"] - ref) < 1e-9 * ref


def test_two_coupled_axles_equal_dense_newmark():
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    prof = iso8608_profile("C", 5, -10.0, 40.0)
    veh = two_axle(qcar(), moving_mass(2000.0), 3.5)
    sc = Scenario(br, veh, 18.0, prof, dt=1e-3, static_correction=False)  # modal sum, as dense
    res = solve([sc])[0]
    dense = integrate_dense(sc)
    nv = dense["nv"]
    w = dense["u"][:, nv:] @ br.shape([12.5])[0]
    np.testing.assert_allclose(res.history["midspan_displacement"], w, rtol=0,
                               atol=1e-9 * w.max())
    np.testing.assert_allclose(res.history["body_displacement"], dense["u"][:, 0], rtol=1e-10)


def test_bridge_models_implement_the_modal_contract():
    """The solver's bridge protocol (core/contracts.ModalModel) is what TabledBeam implements
    and nothing more; both built-in models also give what "auto" modes needs."""
    from vpbi_cli.core.contracts import AutoModes, ModalModel
    from vpbi_cli.core.fe_beam import ContinuousBeam

    ss = SimplySupportedBeam(20.0, 4.87e10, 1.0e4, 5)
    fe = ContinuousBeam([20.0, 20.0], 4.87e10, 1.0e4, 5)
    for model in (ss, fe, TabledBeam(ss)):
        assert isinstance(model, ModalModel)
    for model in (ss, fe):
        assert isinstance(model, AutoModes)
    assert not isinstance(TabledBeam(ss), AutoModes)


def test_a_bridge_model_registered_in_a_test_file_runs_end_to_end(tmp_path):
    """Adding a bridge model is its own file and a register_bridge call: TabledBeam, built
    under a new name from the simple span's settings, runs through the case file and the
    CLI and gives the closed-form beam's numbers (the solver's table route against the
    kernel's closed form)."""
    from typing import Literal

    import pandas as pd

    from conftest import MINIMAL_CASE, invoke, write
    from vpbi_cli.study.models import BRIDGE_MODELS, register_bridge
    from vpbi_cli.study.models.bridges.simply_supported import SimplySupportedSettings

    class TabledSettings(SimplySupportedSettings):
        model: Literal["test_tabled"] = "test_tabled"

    @register_bridge("test_tabled", TabledSettings)
    def _tabled(b, base_dir):
        return TabledBeam(SimplySupportedBeam(b.span, b.ei(), b.mass_per_length, b.modes,
                                              b.damping_ratio))

    try:
        out = {}
        for name in ("simply_supported", "test_tabled"):
            text = MINIMAL_CASE.replace("span = 20.0", f"span = 20.0\nmodel = \"{name}\"")
            r = invoke("run", write(tmp_path, text, f"{name}.toml"), "--out",
                       tmp_path / name, "-q")
            assert r.exit_code == 0, r.stdout + r.stderr
            out[name] = pd.read_parquet(tmp_path / name / "summary.parquet")
    finally:
        BRIDGE_MODELS.unregister("test_tabled")
    for col in ("max_midspan_displacement", "max_midspan_moment", "max_tire_force", "daf"):
        assert out["test_tabled"][col].iloc[0] == pytest.approx(
            out["simply_supported"][col].iloc[0], rel=1e-9), col


def test_batch_metrics_equal_each_scenario_alone(monkeypatch):
    """core/metrics.compute_batch (what solve() uses: the scenarios of one layout together,
    each metric's compute_many over all of them) gives every scenario the summary values
    compute_metrics gives it alone (one scenario at a time, each metric's compute, which is
    compute_many of that one: the batching, grouping and stacking are what is checked; the
    values themselves against the recorded reference set in test_reference.py and the closed
    forms elsewhere): the same
    columns in the same order, bitwise, NaN where NaN; a failed scenario among them stays
    all NaN. Layouts of several scenarios: a quarter car, a five-axle truck (DLC over
    axles), a moving force and two trucks meeting (suffixed columns), each over speeds and
    roads; a bridge without moments."""
    from vpbi_cli.core import metrics
    from vpbi_cli.core.planar import PRESETS, planar_vehicle
    from vpbi_cli.core.traffic import TrafficVehicle, traffic_scenario

    many = {}
    for cls in (metrics.peaks.DeckPeaks, metrics.peaks.VehiclePeaks,
                metrics.indices.StaticAndDaf, metrics.indices.DynamicLoad):
        def counted(self, ctxs, _orig=cls.compute_many, _name=cls.name):
            many[_name] = many.get(_name, 0) + len(ctxs)
            return _orig(self, ctxs)
        monkeypatch.setattr(cls, "compute_many", counted)
    roads = [iso8608_profile("C", 3, -30.0, 80.0, realization=r) for r in range(2)]
    b25 = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    b40 = SimplySupportedBeam(40.0, EI * 1.5, MBAR, n_modes=8)
    q, truck, force = qcar(), planar_vehicle(*PRESETS["five_axle"]()), moving_force(MV + MT)
    scen = [Scenario(b25, q, v, p, dt=1e-3, record_history=False, unilateral=True)
            for v in (15.0, 25.0) for p in roads]
    scen += [Scenario(b40, truck, v, p, dt=1e-3, record_history=False)
             for v in (12.0, 28.0) for p in roads]
    scen += [Scenario(b25, force, v, None, dt=1e-3, record_history=False) for v in (10.0, 30.0)]
    meet = traffic_scenario(b40, [TrafficVehicle(q, 20.0, 1), TrafficVehicle(q, 25.0, -1)],
                            dt=1e-3, record_history=False)
    scen += [replace(meet, profile=p) for p in roads]
    scen.insert(1, Scenario(b25, q, 25.0, roads[0], dt=5e-3, beta=0.0, record_history=False))

    class NoMoments:  # the closed form, but its moment columns NaN (peaks.gives_moments)
        def __init__(self, beam):
            self._beam, self.gives_moments = beam, False

        def __getattr__(self, name):
            return getattr(self._beam, name)

    results = solve(scen)
    assert not results[1].ok and all(r.ok for k, r in enumerate(results) if k != 1)
    assert many == {"deck_peaks": 12, "vehicle_peaks": 12, "daf": 12, "dlc": 12}  # 4+4+2+2
    for sc, r in zip(scen, results):
        batch = list(r.peaks.items())
        metrics.compute_metrics(sc, r)
        alone = list(r.peaks.items())
        assert [k for k, _ in batch] == [k for k, _ in alone]
        assert all(type(v) is float for _, v in batch)
        assert np.array_equal(np.array([v for _, v in batch]),
                              np.array([v for _, v in alone]), equal_nan=True)
    assert "max_body_displacement_v2" in results[-1].peaks
    # a bridge without moments among bridges with them, in one layout
    nm_beam = NoMoments(b25)
    two = [Scenario(nm_beam, q, v, roads[0], dt=1e-3, record_history=False) for v in (15, 25)]
    for sc, r in zip(two, solve(two)):
        assert np.isnan(r.peaks["max_midspan_moment"])
        batch = dict(r.peaks)
        metrics.compute_metrics(sc, r)
        assert np.array_equal(np.array(list(batch.values())), np.array(list(r.peaks.values())),
                              equal_nan=True)


def test_fixed_set_solve_equals_the_full_elimination():
    """newmark._solve_fixed_set (the small system by the vehicle block's constant inverse,
    numpy's here as pack.vehicle_inverse's, on the steps with every tyre on the road)
    against _assemble + _solve_small (the whole (nv + nc) system by Gaussian elimination)
    on random systems of a truck's shape:
    9 vehicle DOFs, three spring contacts on three of them and one rigid contact (no vehicle
    DOF), 9 modes; internal tyres (tyre_a >= 0) and a contact that cannot leave the road.
    Then two such trucks side by side (block-diagonal Svv, as traffic packs them) with the
    second truck's patches off the deck (φ̄ = 0, V = 0): the block-wise sums (pack.dof_blocks,
    contact_blocks, G only between patches on the deck) against the full elimination."""
    from numba import njit

    from vpbi_cli.core import newmark as nm
    from vpbi_cli.core.pack import contact_blocks, dof_blocks

    @njit
    def both(Svv, Sinv, rv, hk, V, Dinv, PH, Ft, alpha, ckind, cdof, tyre_a, ft_pred, at_,
             vblk, cblk, on_i):
        nv, nc, nb = Svv.shape[1], V.shape[0], V.shape[1]
        n = nv + nc
        A = np.zeros((n, n))
        x = np.zeros(n)
        act = np.ones(nc, dtype=np.bool_)
        nm._assemble(0, nv, nb, nc, A, x, Svv, rv, hk, V, Dinv, PH, Ft, alpha, ckind, cdof,
                     act, tyre_a, ft_pred, at_)
        ok1 = nm._solve_small(A, x, n)
        W = np.zeros((nc, nc))
        nm._contact_block(0, nc, Sinv, ckind, cdof, W)
        x2 = np.zeros(n)
        ok2 = nm._solve_fixed_set(0, nv, nb, nc, x2, rv, hk, V, Dinv, PH, Ft, alpha, ckind,
                                  cdof, Sinv, W, np.zeros((nc, nc)), np.zeros((nc, nc)),
                                  np.zeros(n), vblk, cblk, on_i)
        return ok1 and ok2 and nm._all_on(0, nc, act, tyre_a), x, x2

    rng = np.random.default_rng(5)
    nv, nc, nb = 9, 4, 9
    ckind = np.array([[0, 0, 0, 1]])
    cdof = np.array([[6, 7, 8, 0]])
    tyre_a = np.array([[3, 4, 5, -2]])
    for _ in range(20):
        R = rng.normal(size=(nv, nv))
        Svv = (R @ R.T + nv * np.eye(nv))[None] * rng.uniform(1, 1e4)
        alpha = np.array([3e3, 2e3, 4e3, 0.0]) * rng.uniform(0.5, 2)
        for i in range(3):  # the contact springs' α sit on their DOFs (as core/pack puts it)
            Svv[0, cdof[0, i], cdof[0, i]] += alpha[i]
        V = rng.normal(size=(nc, nb)) * 1e3
        PH = rng.normal(size=(nc, nb)) * 1e-2
        Dinv = rng.uniform(1e-4, 1e-2, nb)
        one = np.array([[[0, nv]] * nv]), np.array([[[0, nc]] * nc])
        args = (Svv, np.linalg.inv(Svv[0]), rng.normal(size=nv) * 1e4, rng.normal(size=nc), V, Dinv, PH,
                rng.normal(size=nc) * 1e4, alpha, ckind, cdof, tyre_a, np.zeros(nc),
                np.zeros(nc), *one, np.ones(nc, dtype=np.bool_))
        ok, full, fixed = both(*args)
        assert ok
        np.testing.assert_allclose(fixed, full, rtol=1e-11, atol=1e-11 * np.abs(full).max())
        # two trucks: the second on the approach
        Svv2 = np.zeros((1, 2 * nv, 2 * nv))
        Svv2[0, :nv, :nv] = Svv[0]
        Svv2[0, nv:, nv:] = Svv[0][::-1, ::-1]
        kind2, dof2 = np.hstack([ckind, ckind]), np.hstack([cdof, cdof + nv])
        dof2[0, -1] = 0
        tyre2 = np.hstack([tyre_a, np.where(tyre_a >= 0, tyre_a + nv, tyre_a)])
        on = np.array([True] * nc + [False] * nc)
        V2, PH2 = np.vstack([V, 0 * V]), np.vstack([PH, 0 * PH])
        from vpbi_cli.core.vehicles import Contact

        contacts = tuple(Contact(int(k), dof=int(d) if k == 0 else -1)
                         for k, d in zip(kind2[0], dof2[0]))
        vblk = dof_blocks(Svv2[0])
        assert vblk[0].tolist() == [0, nv] and vblk[-1].tolist() == [nv, 2 * nv]
        cblk = contact_blocks(type("V", (), {"contacts": contacts})(), vblk)
        args2 = (Svv2, np.linalg.inv(Svv2[0]), rng.normal(size=2 * nv) * 1e4,
                 rng.normal(size=2 * nc), V2, Dinv, PH2, rng.normal(size=2 * nc) * 1e4,
                 np.hstack([alpha, alpha]), kind2, dof2, tyre2, np.zeros(2 * nc),
                 np.zeros(2 * nc), vblk[None], cblk[None], on)
        ok, full, fixed = both(*args2)
        assert ok
        np.testing.assert_allclose(fixed, full, rtol=1e-11, atol=1e-11 * np.abs(full).max())


def test_a_batch_shares_static_references_only_along_the_same_path():
    """The static reference is worked out once per batch for scenarios whose loads travel
    the same path (one vehicle at several speeds, or on several roads): each scenario's
    static_midspan_displacement equals static_reference of that scenario alone, to the
    last bit (it samples the path by its fraction, not by time, so the speed does not
    enter); a vehicle that starts further back or a heavier one gets its own."""
    from vpbi_cli.core.metrics.indices import static_reference

    br = SimplySupportedBeam(24.0, EI, MBAR, n_modes=4)
    q = qcar()
    heavy = qcar(body_mass=2 * MV)
    prof = iso8608_profile("B", 3, -20.0, 40.0)
    scen = ([Scenario(br, q, v, dt=2e-3, profile=prof) for v in (8.0, 17.0, 30.0)]
            + [Scenario(br, q, 17.0, dt=2e-3, approach_length=6.0),
               Scenario(br, heavy, 17.0, dt=2e-3)])
    res = solve(scen)
    for sc, r in zip(scen, res):
        alone = static_reference(sc, 12.0)
        assert r.peaks["static_midspan_displacement"] == alone
    stat = [r.peaks["static_midspan_displacement"] for r in res]
    assert stat[4] > 1.5 * stat[0]  # the heavy one has its own
