"""Benchmark of issue 5's systems: planar multi-axle trucks, traffic, continuous FE beams.

Two sets, peaks only, each timed batched and, in the same run, with the plain dense
reference (full M, C, K, np.linalg.solve every step) on a sample:
- hs20: HS20-44 planar truck (6 DOFs + 3 contact plates) over a 3 x 30 m continuous FE
  beam (9 modes, tabled shapes), dt = 1 ms, 20 speeds 40-120 km/h x 5 class-B roads;
- traffic: two quarter trucks meeting on a 25 m span (10 modes), dt = 1 ms, 50 speeds x 2.

    python benchmarks/bench_multi.py [--repeat 3] [--sample 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _common import peak_rss_mib  # noqa: E402

import numpy as np  # noqa: E402

from vpbi_cli.core.fe_beam import ContinuousBeam  # noqa: E402
from vpbi_cli.core.modes import SimplySupportedBeam  # noqa: E402
from vpbi_cli.core.planar import PRESETS, planar_vehicle  # noqa: E402
from vpbi_cli.core.reference import integrate_dense  # noqa: E402
from vpbi_cli.core.roughness import iso8608_profile  # noqa: E402
from vpbi_cli.core.solver import Scenario, solve  # noqa: E402
from vpbi_cli.core.traffic import TrafficVehicle, traffic_scenario  # noqa: E402
from vpbi_cli.core.vehicles import quarter_car  # noqa: E402

PAV = dict(pavement="spring_damper", pavement_stiffness=1.27e10, pavement_damping=5e7,
           contact_length=0.2, contact_width=0.2, contact_mass=9.6)


def hs20_set():
    br = ContinuousBeam([30.0, 30.0, 30.0], 4.87e10, 18358.0, 9, 0.02, 16)
    veh = planar_vehicle(*PRESETS["hs20"](), **PAV)
    roads = [iso8608_profile("B", s, -15.0, 95.0) for s in range(5)]
    return [Scenario(br, veh, v / 3.6, p, dt=1e-3, approach_length=5.0,
                     record_history=False)
            for p in roads for v in np.linspace(40, 120, 20)]


def traffic_set():
    br = SimplySupportedBeam(25.0, 4.87e10, 18358.0, 10, 0.02)
    q = quarter_car(4500.0, 650.0, 5.7e5, 2.1e4, 3e6, 0.0, **PAV)
    roads = [iso8608_profile("B", s, -8.0, 34.0) for s in range(2)]
    return [traffic_scenario(br, [TrafficVehicle(q, v / 3.6, 1), TrafficVehicle(q, v / 3.6, -1)],
                             profile=p, dt=1e-3, approach_length=5.0, record_history=False)
            for p in roads for v in np.linspace(40, 120, 50)]


def bench(name, build, repeat, sample):
    solve(build()[:1])  # compiled code loaded, tables warmed
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        scen = build()
        res = solve(scen)
        assert all(r.ok for r in res)
        times.append(time.perf_counter() - t0)
    t = min(times)
    steps = sum(s.n_steps for s in scen)
    rng = np.random.default_rng(0)
    pick = [scen[i] for i in rng.choice(len(scen), sample, replace=False)]
    t0 = time.perf_counter()
    for sc in pick:
        integrate_dense(sc)
    t_ref = time.perf_counter() - t0
    ref_steps = sum(s.n_steps for s in pick)
    rate, rate_ref = len(scen) / t, len(scen) / (t_ref * steps / ref_steps)
    print(f"{name:8s}: {len(scen)} scenarios, {steps} steps; batched {rate:8.1f} scenarios/s "
          f"(best of {repeat}, {t:.2f} s); dense reference {rate_ref:.3f} scenarios/s "
          f"(sample of {sample}); speed-up {rate / rate_ref:.0f} x")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sample", type=int, default=2)
    args = ap.parse_args()
    bench("hs20", hs20_set, args.repeat, args.sample)
    bench("traffic", traffic_set, args.repeat, args.sample)
    print(f"peak memory: {peak_rss_mib():.0f} MiB, cores: {os.cpu_count()}")


if __name__ == "__main__":
    main()
