"""Several vehicles in one scenario: superposition, direction symmetry, opposite entries."""

import numpy as np

from conftest import EI, MBAR, MV, qcar
from vpbi_cli.core.modes import SimplySupportedBeam
from vpbi_cli.core.reference import integrate_dense
from vpbi_cli.core.roughness import smooth_profile
from vpbi_cli.core.solver import Scenario, solve
from vpbi_cli.core.traffic import TrafficVehicle, traffic_scenario
from vpbi_cli.core.vehicles import moving_force


def test_two_moving_forces_equal_sum_of_single_runs():
    br = SimplySupportedBeam(40.0, EI, MBAR, n_modes=10)
    a, b = moving_force(20000.0), moving_force(12000.0)
    items = [TrafficVehicle(a, 22.0, 1), TrafficVehicle(b, 15.0, -1, entry_time=0.4)]
    both = traffic_scenario(br, items, dt=1e-3)
    one = traffic_scenario(br, items[:1], dt=1e-3)
    two = traffic_scenario(br, items[1:], dt=1e-3)
    rb, r1, r2 = solve([both, one, two])
    n = min(r.history["t"].size for r in (rb, r1, r2))
    w = r1.history["midspan_displacement"][:n] + r2.history["midspan_displacement"][:n]
    np.testing.assert_allclose(rb.history["midspan_displacement"][:n], w, rtol=0,
                               atol=1e-12 * np.abs(w).max())
    assert rb.steps == max(r1.steps, r2.steps)  # runs until the last vehicle has left
    assert "max_tire_force_v2" in rb.peaks


def test_minus_x_over_symmetric_bridge_gives_same_midspan_history():
    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=10)
    veh = qcar()
    fwd = solve([traffic_scenario(br, [TrafficVehicle(veh, 25.0, 1)], dt=1e-3)])[0]
    back = solve([traffic_scenario(br, [TrafficVehicle(veh, 25.0, -1)], dt=1e-3)])[0]
    np.testing.assert_allclose(back.history["midspan_displacement"],
                               fwd.history["midspan_displacement"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(back.history["tire_force_0"], fwd.history["tire_force_0"],
                               rtol=1e-9)
    # and the plain single-vehicle scenario is the +x traffic case
    plain = solve([Scenario(br, veh, 25.0, dt=1e-3)])[0]
    np.testing.assert_allclose(plain.history["midspan_displacement"],
                               fwd.history["midspan_displacement"], rtol=1e-12, atol=0)


def test_identical_vehicles_from_opposite_ends_have_identical_tyre_forces():
    br = SimplySupportedBeam(30.0, EI, MBAR, n_modes=10)
    veh = qcar()
    sc = traffic_scenario(br, [TrafficVehicle(veh, 20.0, 1), TrafficVehicle(veh, 20.0, -1)],
                          dt=1e-3, profile=smooth_profile(-5, 40),
                          static_correction=False)  # the dense reference: the modal sum
    r = solve([sc])[0]
    np.testing.assert_allclose(r.history["tire_force_0"], r.history["tire_force_1"],
                               rtol=1e-9)
    assert abs(r.peaks["max_tire_force"] - r.peaks["max_tire_force_v2"]) < 1e-6
    # the structured solve of the two-vehicle system equals dense Newmark
    dense = integrate_dense(sc)
    w = dense["u"][:, dense["nv"]:] @ br.shape([15.0])[0]
    np.testing.assert_allclose(r.history["midspan_displacement"], w, rtol=0,
                               atol=1e-9 * w.max())


def test_static_reference_of_two_vehicles_meeting():
    br = SimplySupportedBeam(30.0, EI, MBAR, n_modes=6)
    P = 10000.0 * 9.81
    items = [TrafficVehicle(moving_force(10000.0), 10.0, 1),
             TrafficVehicle(moving_force(10000.0), 10.0, -1)]
    r = solve([traffic_scenario(br, items, dt=1e-3)])[0]
    # both reach mid-span together: static = 2 P L³/(48 EI)
    ref = 2 * P * 30.0**3 / (48 * EI)
    assert abs(r.peaks["static_midspan_displacement"] / ref - 1) < 1e-9


def test_equal_vehicles_built_apart_are_worked_out_once(monkeypatch):
    """Traffic scenarios combine their vehicles anew, so equal vehicles arrive as distinct
    objects; solve() makes them share one (core/solver._sharing_vehicles), so what it
    works out per vehicle is worked out once, and the results are those of each scenario
    solved alone."""
    from vpbi_cli.core import solver as solver_mod

    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    # equal quarter cars built apart (as a case file's grid points build theirs)
    scen = [traffic_scenario(br, [TrafficVehicle(qcar(), v, 1), TrafficVehicle(qcar(), v, -1)],
                             dt=1e-3, record_history=False) for v in (12.0, 18.0, 24.0)]
    assert len({id(sc.vehicle) for sc in scen}) == 3
    calls = []
    real = solver_mod._start_operator
    monkeypatch.setattr(solver_mod, "_start_operator",
                        lambda veh: (calls.append(id(veh)), real(veh))[1])
    together = solve(scen)
    assert len(set(calls)) == 1
    for sc, res in zip(scen, together):
        alone = solve([sc])[0]
        assert res.ok and res.peaks.keys() == alone.peaks.keys()
        for k, v in alone.peaks.items():
            assert res.peaks[k] == v or (np.isnan(v) and np.isnan(res.peaks[k])), k


def test_the_same_vehicles_are_combined_once():
    """A sweep over speeds builds each traffic scenario from the same vehicle objects: they
    are combined once (core/traffic._combined), and what comes back is what combining
    them afresh gives; other vehicles, or the same in another order, are combined anew."""
    from vpbi_cli.core import traffic

    br = SimplySupportedBeam(25.0, EI, MBAR, n_modes=6)
    q, r = qcar(), qcar(body_mass=2.0 * MV)
    scen = [traffic_scenario(br, [TrafficVehicle(q, v, 1), TrafficVehicle(r, 0.5 * v, -1)],
                             dt=1e-3, record_history=False) for v in (12.0, 18.0, 24.0)]
    assert len({id(sc.vehicle) for sc in scen}) == 1
    fresh = traffic._combine_vehicles((q, r))
    got = scen[0].vehicle
    for name in ("mass", "damping", "stiffness", "gravity_load"):
        assert np.array_equal(getattr(got, name), getattr(fresh, name)), name
    assert got.contacts == fresh.contacts and got.groups == fresh.groups
    assert got.outputs.keys() == fresh.outputs.keys()
    assert all(np.array_equal(got.outputs[k], fresh.outputs[k]) for k in fresh.outputs)
    # the kinematics are each scenario's own: the second vehicle enters at x = L, in -x
    assert [sc.contact_speed for sc in scen] == [(v, -0.5 * v) for v in (12.0, 18.0, 24.0)]
    swapped = traffic_scenario(br, [TrafficVehicle(r, 6.0, 1), TrafficVehicle(q, 12.0, -1)],
                               dt=1e-3, record_history=False)
    assert swapped.vehicle is not got
    assert np.array_equal(swapped.vehicle.mass, traffic._combine_vehicles((r, q)).mass)
