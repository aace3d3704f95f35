"""FE continuous beam against closed forms and the closed-form simply supported model."""

import numpy as np

from conftest import EI, MBAR
from vpbi_cli.core.fe_beam import ContinuousBeam
from vpbi_cli.core.modes import SimplySupportedBeam
from vpbi_cli.core.solver import Scenario, solve
from vpbi_cli.core.vehicles import moving_force


def test_single_span_reproduces_closed_form_modes():
    fe = ContinuousBeam([25.0], EI, MBAR, n_modes=6, elements_per_span=30)
    ss = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    # ω_n = (nπ/L)² √(EI/m̄): 25.72, 102.88, 231.48 ... rad/s
    np.testing.assert_allclose(fe.omega, ss.omega, rtol=2e-4)  # FE error ~ (n h/L)^4
    # mass-normalised shapes: φ_FE = sin(nπx/L) / √(m̄ L / 2)
    x = np.linspace(0, 25, 11)
    np.testing.assert_allclose(fe.shape(x) * np.sqrt(MBAR * 25 / 2), ss.shape(x), atol=3e-4)
    # exact patch averages in all three phases vs the closed form
    xc = np.array([-0.05, 0.1, 7.3, 24.95])
    p_fe = fe.patch_average(xc, 0.3)[0] * np.sqrt(MBAR * 25 / 2)
    p_ss = ss.patch_average(xc, 0.3)[0]
    np.testing.assert_allclose(p_fe, p_ss, atol=1e-4)


def test_shape_tables_of_one_span_follow_the_closed_form_in_every_phase():
    """The per-step tables the kernel reads for an FE beam (patch_average_into: φ̄, v dφ̄/dx,
    v² d²φ̄/dx; static_patch_into: static deflection and moment per unit patch load) on one
    span of 24 elements, patches entering, on and leaving the deck and off it, both
    directions of travel, against the closed-form simple span (modes.py). Mode n of the
    Hermite cubics is off by ~(n h / L)^k: 1e-4 on φ̄ and 1e-3 on its rate for mode 4; the
    curvature under a point (linear in an element) 2 %. The static tables are exact for
    Euler-Bernoulli elements at nodal output points (L/2, L/4): w = lo (L − hi)(2 L hi −
    hi² − lo²) / (6 EI L) and m = lo (L − hi) / L for a point load, averaged over the patch."""
    L = 25.0
    fe = ContinuousBeam([L], EI, MBAR, n_modes=4, elements_per_span=24)
    ss = SimplySupportedBeam(L, EI, MBAR, n_modes=4)
    xc = np.concatenate([np.linspace(-0.3, L + 0.3, 2001), [0.0, 0.15, L - 0.15, L]])
    norm = np.sqrt(MBAR * L / 2)  # φ_FE = sin(nπx/L) / √(m̄ L / 2)
    for a, tol in ((0.0, (2e-4, 2e-3, 3e-2)), (0.3, (2e-4, 2e-3, 4e-3))):
        for v in (22.0, -13.0):
            got = [np.empty((xc.size, 4)) for _ in range(3)]
            want = [np.empty((xc.size, 4)) for _ in range(3)]
            fe.patch_average_into(xc, a, *got, v, v * v)
            ss.patch_average_into(xc, a, *want, v, v * v)
            for g, w, t in zip(got, want, tol):
                assert (np.abs(g * norm - w).max(0) <= t * np.abs(w).max(0)).all()
        xo = np.array([L / 2, L / 4])  # nodes of the mesh
        got = [np.empty((xc.size, 2)) for _ in range(2)]
        want = [np.empty((xc.size, 2)) for _ in range(2)]
        fe.static_patch_into(xc, a, xo, *got)
        ss.static_patch_into(xc, a, xo, *want)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-11 * np.abs(w).max())


def test_two_equal_spans_frequencies():
    L = 30.0
    fe = ContinuousBeam([L, L], EI, MBAR, n_modes=2, elements_per_span=30)
    w_ss = (np.pi / L) ** 2 * np.sqrt(EI / MBAR)
    # first mode: antisymmetric, each span a simply supported sine: ω1 = ω_SS
    assert abs(fe.omega[0] / w_ss - 1) < 1e-5
    # second: symmetric, clamped-pinned span, λL = 3.9266: ω2 = (3.9266/π)² ω_SS = 1.5622 ω_SS
    assert abs(fe.omega[1] / w_ss - (3.9266 / np.pi) ** 2) < 1e-4


def test_static_point_load_on_two_span_beam_force_method():
    L, P, a = 20.0, 1.0e5, 8.0
    fe = ContinuousBeam([L, L], EI, MBAR, n_modes=4, elements_per_span=20)

    def ss(x, load_at, span):  # simply supported beam of `span`, unit load at load_at
        lo, hi = np.minimum(x, load_at), np.maximum(x, load_at)
        return lo * (span - hi) * (2 * span * hi - hi**2 - lo**2) / (6 * EI * span)

    # force method: release the middle support of the 2L beam, R from w(L) = 0
    R = P * ss(L, a, 2 * L) / ss(L, L, 2 * L)
    for x in (4.0, 8.0, 13.0, 27.0, 35.0):
        ref = P * ss(x, a, 2 * L) - R * ss(x, L, 2 * L)
        assert abs(P * fe.static_deflection(x, a) - ref) < 1e-6 * abs(P * ss(a, a, 2 * L))


def test_fe_modes_drive_the_integrator_like_closed_form():
    fe = ContinuousBeam([25.0], EI, MBAR, n_modes=8, elements_per_span=30)
    ss = SimplySupportedBeam(25.0, EI, MBAR, n_modes=8)
    r_fe, r_ss = solve([Scenario(fe, moving_force(5150.0), 25.0, dt=1e-3),
                        Scenario(ss, moving_force(5150.0), 25.0, dt=1e-3)])
    w_fe, w_ss = r_fe.history["midspan_displacement"], r_ss.history["midspan_displacement"]
    assert np.max(np.abs(w_fe - w_ss)) < 1e-3 * np.max(w_ss)
    assert abs(r_fe.peaks["static_midspan_displacement"] /
               r_ss.peaks["static_midspan_displacement"] - 1) < 1e-6


def test_three_span_mode_count_convergence_and_outputs():
    peaks = []
    for n in (3, 6, 12, 24):
        br = ContinuousBeam([30.0, 30.0, 30.0], EI, MBAR, n_modes=n)
        res = solve([Scenario(br, moving_force(30000.0), 20.0, dt=1e-3)])[0]
        peaks.append(res.peaks["max_midspan_displacement"])
        assert {"span2_mid_displacement", "span3_mid_displacement"} <= set(res.channels)
    d = np.abs(np.array(peaks[:-1]) - peaks[-1]) / peaks[-1]
    assert d[-1] < 5e-3 and d[-1] < d[0]  # 12 vs 24 modes within 0.5 %


def test_realisations_sharing_shape_tables_solve_as_alone():
    # scenarios with the same bridge and kinematics share their per-step shape tables in a
    # batch; each must give exactly what it gives solved on its own
    from conftest import qcar
    from vpbi_cli.core.roughness import iso8608_profile

    br = ContinuousBeam([20.0, 20.0], EI, MBAR, 6, 0.02, 8)
    veh = qcar()
    scen = [Scenario(br, veh, 20.0, iso8608_profile("B", seed, -2.0, 45.0), dt=1e-3)
            for seed in (1, 2)] + [Scenario(br, veh, 25.0, None, dt=1e-3)]
    together = solve(scen)
    for sc, res in zip(scen, together):
        alone = solve([sc])[0]
        np.testing.assert_array_equal(res.stats, alone.stats)
        np.testing.assert_array_equal(res.history["midspan_displacement"],
                                      alone.history["midspan_displacement"])
    # and the two roads do differ (the tables are shared, not the responses)
    assert together[0].peaks["max_tire_force"] != together[1].peaks["max_tire_force"]


def test_static_deflection_by_reciprocity_equals_direct_solve():
    # δ(x_obs, x_load) = N(x_obs)ᵀ K⁻¹ N(x_load), computed from the unit load at x_obs;
    # the direct route solves with the load at x_load
    br = ContinuousBeam([15.0, 25.0], EI, MBAR, 4, 0.02, 10)
    xl = np.linspace(-1.0, 41.0, 37)
    got = br.static_deflection(7.3, xl)
    Kf = br.K_full[np.ix_(br.free, br.free)]
    from vpbi_cli.core.fe_beam import _hermite

    def nodal(x):
        F = np.zeros(br.K_full.shape[0])
        if 0 <= x <= br.length:
            e, xi, h = br._element(np.array([x]))
            N = _hermite(xi, h)[0]
            for j in range(4):
                F[2 * e[0] + j] = N[j][0]
        return F

    fo = nodal(7.3)[br.free]
    direct = [fo @ np.linalg.solve(Kf, nodal(x)[br.free]) for x in xl]
    np.testing.assert_allclose(got, direct, rtol=1e-10, atol=1e-20)
    # symmetric in its arguments
    a, b = br.static_deflection(30.0, 7.3), br.static_deflection(7.3, 30.0)
    assert abs(a - b) < 1e-12 * abs(b)


def test_static_correction_on_a_two_span_beam_crawl_and_dynamics():
    """Two equal spans L, a force crawling over them, three modes only. With the static
    correction the first-span mid-point moment peaks at the closed form for a load there,
    M = 13 P L / 64 (force method: middle reaction R = 11 P / 16, so M = P L/4 − R L/4 =
    13 P L / 64 = 2.0517e5 N m for P = 5150 g, L = 20 m); the modal sum of three modes alone
    is several per cent off. At 25 m/s the 3-mode and 30-mode peaks agree within 0.3 %; the
    element-curvature kink error near the load (0.6 % at 24 elements per span) is recovered
    too (fe_beam._local_moment)."""
    L, mass = 20.0, 5150.0
    P = mass * 9.80665
    few = ContinuousBeam([L, L], EI, MBAR, n_modes=3)
    crawl = solve([Scenario(few, moving_force(mass), 0.1, dt=0.05),
                   Scenario(few, moving_force(mass), 0.1, dt=0.05, static_correction=False)])
    exact = 13 * P * L / 64
    assert abs(exact - 2.0517e5) < 50
    assert abs(crawl[0].peaks["max_midspan_moment"] / exact - 1) < 5e-4
    assert abs(crawl[1].peaks["max_midspan_moment"] / exact - 1) > 2e-2
    many = ContinuousBeam([L, L], EI, MBAR, n_modes=30)
    fast = solve([Scenario(few, moving_force(mass), 25.0, dt=5e-4),
                  Scenario(many, moving_force(mass), 25.0, dt=5e-4)])
    for name in ("max_midspan_moment", "max_midspan_displacement",
                 "max_span2_mid_displacement"):
        a, b = fast[0].peaks[name], fast[1].peaks[name]
        assert abs(a / b - 1) < 3e-3, (name, a, b)
