"""Vehicles that brake or speed up on the deck (docs/theory.md "Variable speed"): the kernels
against the modal equations integrated by solve_ivp at tight tolerance, written out here
from the kinematics x(t) = x0 + v0 t + a (t - t_a)²/2 (from t_a until the speed is zero)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import EI, MBAR
from vpbi_cli.core import kinematics
from vpbi_cli.core.fe_beam import ContinuousBeam
from vpbi_cli.core.modes import SimplySupportedBeam
from vpbi_cli.core.solver import Scenario, solve
from vpbi_cli.core.vehicles import G, moving_force, moving_mass, sprung_mass

L = 25.0
MASS = 5150.0
P = MASS * G  # 50 521.5 N


def _x(sc, t):
    """The scenario's contact 0 position at t from the kinematics written out here."""
    x0, v0 = float(sc.x0s[0]), float(sc.speeds[0])
    a, t_a = float(sc.accels[0]), float(sc.accel_times[0])
    t_s = t_a + abs(v0 / a) if a * v0 < 0 else np.inf
    te = min(t, t_s)
    tau = max(te - t_a, 0.0)
    v = 0.0 if t >= t_s else v0 + a * max(t - t_a, 0.0)
    acc = a if t_a <= t < t_s else 0.0
    return x0 + v0 * te + 0.5 * a * tau * tau, v, acc


def _sine(x, n):
    """φ, φ', φ'' of sin(kπx/L), k = 1..n, at a point x (0 off the deck)."""
    k = np.arange(1, n + 1) * np.pi / L
    if not 0.0 <= x <= L:
        return np.zeros(n), np.zeros(n), np.zeros(n)
    return np.sin(k * x), k * np.cos(k * x), -k * k * np.sin(k * x)


def _modal(br):
    om, mn = br.omega, br.modal_mass
    return mn, 2 * 0.02 * om * mn, om**2 * mn


def _midspan(q, n):
    return np.sin(np.arange(1, n + 1) * np.pi / 2) @ q


@pytest.mark.parametrize("acc, brake_at", [(-3.0, 5.0), (2.5, 0.0), (-8.0, 2.0)])
def test_moving_force_with_constant_acceleration_matches_solve_ivp(acc, brake_at):
    """M_n q̈_n + C_n q̇_n + K_n q_n = P φ_n(x(t)) (point force, no static correction: the
    modal sum alone), LSODA at rtol 1e-10 against Newmark at dt = 1e-4 (its error ~ (ωΔt)²
    of the top mode, < 1e-5 here). At −8 m/s² from 20 m/s the force stops 25 m after
    brake_at + 0: on the deck of 25 m, 2 m from the far support."""
    n = 5
    br = SimplySupportedBeam(L, EI, MBAR, n_modes=n, damping_ratio=0.02)
    sc = Scenario(br, moving_force(MASS), speed=20.0, dt=1e-4, acceleration=acc,
                  brake_at=brake_at, static_correction=False)
    res = solve([sc])[0]
    m, c, k = _modal(br)

    def rhs(t, y):
        x, _, _ = _x(sc, t)
        q, qd = y[:n], y[n:]
        return np.concatenate([qd, (P * _sine(x, n)[0] - c * qd - k * q) / m])

    t = res.history["t"]
    sol = solve_ivp(rhs, (0.0, t[-1]), np.zeros(2 * n), t_eval=t, rtol=1e-10, atol=1e-15,
                    max_step=2e-3)
    w = _midspan(sol.y[:n], n)
    err = np.abs(res.history["midspan_displacement"] - w).max() / np.abs(w).max()
    assert err < 2e-5, err
    # the kinematics the run followed: positions as written out here
    x_ref = np.array([_x(sc, ti)[0] for ti in t])
    np.testing.assert_allclose(res.history["x"], x_ref, rtol=0, atol=1e-9)


def test_moving_mass_with_constant_acceleration_matches_solve_ivp():
    """A mass m that follows the deck (smooth road): its force on the deck is
    m g − m d²w(x(t), t)/dt², with d²w/dt² = φ·q̈ + 2 v φ'·q̇ + (v² φ'' + ẍ φ')·q: the term
    ẍ φ' is what a changing speed adds. So (M + m φφᵀ) q̈ = φ (m g − m (2 v φ'·q̇ + (v² φ'' +
    ẍ φ')·q)) − C q̇ − K q. Braking at −6 m/s² from 25 m/s over the deck, and speeding up
    at +6: the ẍ φ' term alone moves the peak deflection by more than the tolerance."""
    n, mass = 4, 40e3
    br = SimplySupportedBeam(L, EI, MBAR, n_modes=n, damping_ratio=0.02)
    m_n, c_n, k_n = _modal(br)
    for acc in (-6.0, 6.0):
        sc = Scenario(br, moving_mass(mass), speed=25.0, dt=5e-5, acceleration=acc,
                      static_correction=False)
        res = solve([sc])[0]
        t = res.history["t"]
        refs = []
        for with_term in (True, False):
            def rhs(tt, y):
                x, v, a = _x(sc, tt)
                a = a if with_term else 0.0
                q, qd = y[:n], y[n:]
                phi, d1, d2 = _sine(x, n)
                A = np.diag(m_n) + mass * np.outer(phi, phi)
                f = phi * (mass * G - mass * (2 * v * d1 @ qd + (v * v * d2 + a * d1) @ q))
                return np.concatenate([qd, np.linalg.solve(A, f - c_n * qd - k_n * q)])

            sol = solve_ivp(rhs, (0.0, t[-1]), np.zeros(2 * n), t_eval=t, rtol=1e-10,
                            atol=1e-15, max_step=1e-3)
            refs.append(_midspan(sol.y[:n], n))
        w, w_without = refs
        got = res.history["midspan_displacement"]
        err = np.abs(got - w).max() / np.abs(w).max()
        assert err < 1e-4, (acc, err)
        # the test can tell: leaving ẍ φ' out is off by more than the tolerance
        assert np.abs(got - w_without).max() / np.abs(w).max() > 10 * err


def test_sprung_mass_braking_on_a_wavy_road_matches_solve_ivp():
    """One mass on a spring-damper braking on a wavy road (rigid pavement, point contact):
    m ÿ = m g − F, F = k (y − w + r) + c (ẏ − ẇ + ṙ), ẇ = φ·q̇ + v φ'·q, ṙ = v r'(x),
    M q̈ + C q̇ + K q = F φ(x), with v = v(t) (at first order a changing speed enters
    through v alone). It starts as the solver starts a vehicle: statically compressed,
    riding the road's height and slope under the contact."""
    n = 5
    ms, ks, cs = 15e3, 1.2e6, 2.0e4
    br = SimplySupportedBeam(L, EI, MBAR, n_modes=n, damping_ratio=0.02)
    from vpbi_cli.core.roughness import Profile

    xr = np.arange(-30.0, 60.0, 0.02)
    amp, lam = 3e-3, 6.0
    prof = Profile(xr, amp * np.sin(2 * np.pi * xr / lam))
    sc = Scenario(br, sprung_mass(ms, ks, cs), speed=22.0, profile=prof, dt=1e-4,
                  approach_length=10.0, acceleration=-4.0, brake_at=3.0,
                  static_correction=False)
    res = solve([sc])[0]
    m_n, c_n, k_n = _modal(br)
    kr = 2 * np.pi / lam

    def force(tt, y):
        x, v, _ = _x(sc, tt)
        yv, q, dyv, qd = y[0], y[1:n + 1], y[n + 1], y[n + 2:]
        phi, d1, _ = _sine(x, n)
        r, dr = amp * np.sin(kr * x), amp * kr * np.cos(kr * x)
        return ks * (yv - phi @ q + r) + cs * (dyv - phi @ qd - v * d1 @ q + v * dr), phi

    def rhs(tt, y):
        F, phi = force(tt, y)
        qd = y[n + 2:]
        q = y[1:n + 1]
        return np.concatenate([y[n + 1:], [G - F / ms], (F * phi - c_n * qd - k_n * q) / m_n])

    t = res.history["t"]
    y0 = np.zeros(2 * (n + 1))
    x0, v0, _ = _x(sc, 0.0)
    # the solver's start: static compression, the mass riding the road (ẏ = −ṙ)
    y0[0] = ms * G / ks - amp * np.sin(kr * x0)
    y0[n + 1] = -v0 * amp * kr * np.cos(kr * x0)
    sol = solve_ivp(rhs, (0.0, t[-1]), y0, t_eval=t, method="LSODA", rtol=1e-10,
                    atol=1e-13, max_step=1e-3)
    assert sol.success
    w = _midspan(sol.y[1:n + 1], n)
    assert np.abs(res.history["midspan_displacement"] - w).max() / np.abs(w).max() < 1e-3
    F = np.array([force(tt, y)[0] for tt, y in zip(sol.t, sol.y.T)])
    got = res.history["tire_force_0"]
    assert np.abs(got - F).max() / np.abs(F - ms * G).max() < 1e-2


def test_variable_speed_on_a_tabled_bridge_matches_solve_ivp():
    """The tables route (a bridge whose shapes core/pack.py tabulates per step): a force
    braking over a two-span continuous beam, M q̈ + C q̇ + K q = P φ(x(t)) with the FE
    model's own shapes (br.shape), against the kernel at dt = 1e-4."""
    br = ContinuousBeam([20.0, 20.0], EI, MBAR, n_modes=4, damping_ratio=0.02)
    sc = Scenario(br, moving_force(MASS), speed=20.0, dt=1e-4, acceleration=-5.0,
                  brake_at=10.0, static_correction=False)
    res = solve([sc])[0]
    om, mn = br.omega, br.modal_mass
    c, k = 2 * 0.02 * om * mn, om**2 * mn
    n = om.size

    def rhs(t, y):
        x, _, _ = _x(sc, t)
        phi = br.shape(np.array([x]))[0] if 0.0 <= x <= br.length else np.zeros(n)
        return np.concatenate([y[n:], (P * phi - c * y[n:] - k * y[:n]) / mn])

    t = res.history["t"]
    sol = solve_ivp(rhs, (0.0, t[-1]), np.zeros(2 * n), t_eval=t, rtol=1e-10, atol=1e-15,
                    max_step=2e-3)
    xp, labels = sc.points()
    w = br.shape(xp[:1])[0] @ sol.y[:n]
    got = res.history[f"{labels[0]}_displacement"]
    assert np.abs(got - w).max() / np.abs(w).max() < 1e-4


def test_zero_acceleration_is_todays_run():
    """a = 0 takes the constant-speed path, the same arithmetic as before accelerations
    existed (bit for bit: the recorded references of test_reference.py hold). An
    acceleration that starts beyond the deck (brake_at = 10 km) takes the variable-speed
    path and must give the same numbers: every peak to 1e-12, the histories to 1e-12 of
    their range but the deck acceleration's to 5e-12 (that path evaluates the shapes' sines
    directly at every step where the other rotates them between anchors, a rounding of
    ~1e-16 a step that the top mode's ω² amplifies in the acceleration)."""
    br = SimplySupportedBeam(L, EI, MBAR, n_modes=8, damping_ratio=0.02)
    from vpbi_cli.core.roughness import iso8608_profile

    prof = iso8608_profile("B", 3, -80.0, 120.0)
    veh = sprung_mass(15e3, 1.2e6, 2.0e4, pavement="spring_damper", pavement_stiffness=1e9,
                      pavement_damping=5e6, contact_length=0.2, contact_width=0.2,
                      contact_mass=50.0)
    base = dict(speed=20.0, profile=prof, dt=5e-4, approach_length=20.0)
    steady = solve([Scenario(br, veh, **base)])[0]
    later = solve([Scenario(br, veh, **base, acceleration=-3.0, brake_at=1e4)])[0]
    zero = solve([Scenario(br, veh, **base, acceleration=0.0, brake_at=5.0)])[0]
    for name, val in steady.peaks.items():
        assert zero.peaks[name] == val or (np.isnan(val) and np.isnan(zero.peaks[name]))
    assert set(steady.peaks) == set(later.peaks)
    for name, val in steady.peaks.items():
        assert later.peaks[name] == pytest.approx(val, rel=1e-12, abs=1e-300), name
    for name, h in steady.history.items():
        span = max(np.abs(h).max(), 1e-300)
        tol = 5e-12 if name.endswith("_acceleration") else 1e-12
        assert np.abs(later.history[name] - h).max() <= tol * span, name


def test_a_braking_vehicle_stops_on_the_deck_and_stays():
    """A point force at 20 m/s braking at 8 m/s² from the entry stops after v²/(2a) = 25 m,
    at x = 25 m of a 40 m span, in 2.5 s; it stays there, and the run ends STOPPED_RECORD
    after the stop. With 10 % damping the deck settles: the mid-span deflection at the end
    is the static one of P at 15 m from the far support, w(L/2) = P b (3L² − 4b²)/(48 EI)
    = 50 521.5 · 15 · 3900 / (48 · 4.87e10) = 1.2643 mm."""
    span = 40.0
    br = SimplySupportedBeam(span, EI, MBAR, n_modes=10, damping_ratio=0.10)
    sc = Scenario(br, moving_force(MASS), speed=20.0, dt=1e-3, acceleration=-8.0)
    t_stop = 20.0 / 8.0
    assert sc.stop_times[0] == pytest.approx(t_stop)
    assert sc.exit_time == pytest.approx(t_stop + kinematics.STOPPED_RECORD)
    res = solve([sc])[0]
    x = res.history["x"]
    assert np.all(np.diff(x) >= -1e-12)  # it never reverses
    after = res.history["t"] >= t_stop
    np.testing.assert_allclose(x[after], 25.0, atol=1e-9)
    b = span - 25.0
    w_static = P * b * (3 * span**2 - 4 * b**2) / (48 * EI)
    assert res.history["midspan_displacement"][-1] == pytest.approx(w_static, rel=2e-3)


def test_kinematics_helpers_agree():
    """positions / velocities / time_to_travel are one law: the time to travel d gives back
    d through positions, and the speed there is √(v0² + 2 a (d − v0 t_a))."""
    x0, v0, a, t_a = np.array([-3.0]), np.array([15.0]), np.array([-2.0]), np.array([0.4])
    t_s = kinematics.stop_time(v0, a, t_a)
    assert t_s[0] == pytest.approx(0.4 + 7.5)
    for d in (1.0, 6.0, 30.0):
        t = kinematics.time_to_travel(15.0, -2.0, 0.4, d)
        x = kinematics.positions(x0, v0, a, t_a, t_s, [t])[0, 0]
        assert x == pytest.approx(-3.0 + d, abs=1e-9)
        v = kinematics.velocities(v0, a, t_a, t_s, [t])[0, 0]
        assert v == pytest.approx(np.sqrt(225.0 - 4.0 * (d - 6.0)) if d > 6.0 else 15.0)
    # it stops after 6 + 225/4 = 62.25 m: beyond that, never
    assert kinematics.time_to_travel(15.0, -2.0, 0.4, 62.3) == np.inf
    assert kinematics.positions(x0, v0, a, t_a, t_s, [100.0])[0, 0] == pytest.approx(59.25)


# ------------------------------------------------------------------ through the case file

from typer.testing import CliRunner  # noqa: E402

import pandas as pd  # noqa: E402

from vpbi_cli.cli import app  # noqa: E402

CASE = """
[study]
name = "brake"
[bridge]
span = 30.0
modes = 6
[roughness]
class = "B"
seed = 4
[solver]
dt = 0.002
approach_length = 20.0
[output]
histories = false
"""
QCAR = 'model = "quarter_car"\nspeed_kmh = 72.0\n'


def _run(tmp_path, text, name, *extra):
    p = tmp_path / f"{name}.toml"
    p.write_text(CASE + text)
    out = tmp_path / f"{name}_out"
    r = CliRunner().invoke(app, ["run", str(p), "--out", str(out), "-q", *extra])
    assert r.exit_code == 0, r.stdout + r.stderr
    return pd.read_parquet(out / "summary.parquet")


def _peaks(df):
    return df[[c for c in df.columns if c.startswith(("max_", "min_")) or c in ("daf",)]]


def test_a_swept_deceleration_runs_point_by_point_as_the_scenario_alone(tmp_path):
    """vehicle.acceleration and vehicle.brake_at swept in a case: each row equals the
    core Scenario with the same acceleration solved alone (the point-by-point plan builds
    exactly that), and a = 0 equals the same case without the keys."""
    from vpbi_cli.study.build import build_scenario
    from vpbi_cli.study.schema import load_case

    swept = _run(tmp_path, "[vehicle]\n" + QCAR + """
[sweep]
"vehicle.acceleration" = [0.0, -4.0]
"vehicle.brake_at" = [0.0, 10.0]
""", "swept")
    assert list(swept["vehicle.acceleration"]) == [0.0, 0.0, -4.0, -4.0]
    # the dry run calibrates such a study too (its cost classes: model, preset, braking)
    r = CliRunner().invoke(app, ["run", str(tmp_path / "swept.toml"), "--dry-run",
                                 "--out", str(tmp_path / "dry")])
    assert r.exit_code == 0 and "estimated solve time" in r.stdout, r.stdout + r.stderr
    plain = _run(tmp_path, "[vehicle]\n" + QCAR, "plain")
    cols = _peaks(plain).columns
    pd.testing.assert_frame_equal(swept.loc[[0], cols].reset_index(drop=True),
                                  plain[cols], rtol=1e-12)
    p = tmp_path / "one.toml"
    p.write_text(CASE + "[vehicle]\n" + QCAR + "acceleration = -4.0\nbrake_at = 10.0\n")
    sc = build_scenario(load_case(p).case, 0, tmp_path, {})
    assert sc.accelerating and sc.brake_at == 10.0
    res = solve([sc])[0]
    for c in cols:
        assert swept[c][3] == pytest.approx(res.peaks[c], rel=1e-12, nan_ok=True), c
    # braking at 4 m/s² from 20 m/s over 30 m + the truck: slower on the deck, so more
    # steps than the constant-speed crossing
    assert sc.n_steps > build_scenario(load_case(p).case.model_copy(update={
        "vehicle": load_case(p).case.vehicle.model_copy(update={"acceleration": 0.0})}),
        0, tmp_path, {}).n_steps


def test_a_braking_vehicle_in_traffic_equals_it_alone(tmp_path):
    """One [[traffic]] entry braking equals the same [vehicle] braking (a traffic scenario
    of one vehicle is the vehicle: combine's start, speed, acceleration and its start)."""
    one = _run(tmp_path, "[vehicle]\n" + QCAR + "acceleration = -3.0\nbrake_at = 5.0\n",
               "alone")
    traffic = _run(tmp_path, "[[traffic]]\n" + QCAR + "acceleration = -3.0\nbrake_at = 5.0\n",
                   "traffic")
    cols = _peaks(one).columns
    pd.testing.assert_frame_equal(one[cols], traffic[cols], rtol=1e-9)


def test_bad_and_implausible_accelerations(tmp_path):
    """Beyond ±50 m/s² or a negative brake_at: exit 2 naming the key and the bound; a
    deceleration beyond tyre grip (−12 m/s²): valid, with a warning that says why."""
    runner = CliRunner()
    for text, key in (("acceleration = -80.0\n", "vehicle.acceleration"),
                      ("brake_at = -1.0\n", "vehicle.brake_at")):
        p = tmp_path / "bad.toml"
        p.write_text(CASE + "[vehicle]\n" + QCAR + text)
        r = runner.invoke(app, ["validate", str(p)])
        assert r.exit_code == 2, r.stdout + r.stderr
        assert key in r.stderr + r.stdout
        assert "Traceback" not in r.stderr + r.stdout
    p = tmp_path / "grip.toml"
    p.write_text(CASE + "[vehicle]\n" + QCAR + "acceleration = -12.0\n")
    r = runner.invoke(app, ["validate", str(p)])
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "vehicle.acceleration: -12 m/s^2 is below -10 m/s^2; tyre grip" in r.stderr


def test_a_stream_mix_entry_brakes_as_its_keys_say(tmp_path):
    """A [[stream.mix]] entry's acceleration and brake_at reach every vehicle drawn from
    it (each along its own direction), and the scenario follows them: a mix entry braking
    at 3 m/s² gives a longer run than the same stream at constant speed."""
    from vpbi_cli.study.build import build_scenario, stream_items
    from vpbi_cli.study.schema import load_case

    text = CASE + """
[stream]
vehicles = 2
flow_per_hour = 600
direction = "both"
headway = "constant"
seed = 3
[[stream.mix]]
preset = "quarter_truck"
share = 1.0
speed_kmh = 72.0
acceleration = -3.0
brake_at = 4.0
"""
    p = tmp_path / "s.toml"
    p.write_text(text)
    case = load_case(p).case
    items = stream_items(case, 0, tmp_path, {})
    assert [(it.acceleration, it.brake_at) for it in items] == [(-3.0, 4.0)] * 2
    braking = build_scenario(case, 0, tmp_path, {})
    assert braking.accelerating
    p.write_text(text.replace("acceleration = -3.0\n", ""))
    steady = build_scenario(load_case(p).case, 0, tmp_path, {})
    assert not steady.accelerating and braking.n_steps > steady.n_steps
