"""The solver kernels alone on issue 14's 2000-scenario grid (bench_run.py --e2e): the lane
kernel (core/lanes.py) against the general kernel (core/newmark.py) on the same packed
batches, scenarios per second and nanoseconds of CPU per scenario-step, on one and two
threads, and the dense reference's rate on a sample of the grid (bench_run.dense_rate).

The project machine's speed swings by up to 2x over seconds (other tenants), which hides a
10-20 % change in whole-run timings. Here each batch is timed alternately with each kernel
(the order flipped every round) and a kernel's figure is the sum over the batches of its
best time per batch: what it costs when the machine is quick, in the same run for both.

    python benchmarks/bench_kernels.py [--rounds 6]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))
import numba  # noqa: E402
import numpy as np  # noqa: E402

from bench_run import E2E, dense_rate  # noqa: E402
from vpbi_cli.core import lanes, newmark, solver  # noqa: E402
from vpbi_cli.run.executor import run_plan  # noqa: E402
from vpbi_cli.run.plan import make_plan  # noqa: E402
from vpbi_cli.study.schema import load_case  # noqa: E402


def packed_batches(plan, out: Path) -> list:
    """The packed batches and output arrays the lane kernel gets in a run of the plan."""
    seen = []
    real = lanes.lane_kernel

    def keep(B, groups, inverse, stats, hist, status):
        seen.append((B, groups, inverse, stats.copy(), hist.copy(), status.copy()))
        return real(B, groups, inverse, stats, hist, status)

    solver.lanes.lane_kernel = keep
    try:
        run_plan(plan, out, batch_size=256)
    finally:
        solver.lanes.lane_kernel = real
    return seen


def lane_call(B, groups, inverse, stats, hist, status):
    lanes.lane_kernel(B, groups, inverse, stats.copy(), hist.copy(), status.copy())


def general_call(B, groups, inverse, stats, hist, status):
    todo = np.arange(B.nv.size)
    newmark.newmark_kernel(B, todo, np.zeros((B.nv.size, B.ckind.shape[1])), stats.copy(),
                           hist.copy(), status.copy())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=6, help="timed rounds per kernel and thread count")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vpbi-bench-"))
    case = tmp / "case.toml"
    case.write_text(E2E)
    plan = make_plan(load_case(case))
    batches = packed_batches(plan, tmp / "out")
    n = sum(B.nv.size for B, *_ in batches)
    steps = sum(int(B.step_off[-1] - B.step_off[0]) for B, *_ in batches)
    print(f"{len(batches)} batches, {n} scenarios, {steps:,} scenario-steps; "
          f"rounds {args.rounds}")
    ref = dense_rate(plan)
    kernels = {"lane": lane_call, "general": general_call}
    for call in kernels.values():  # load (or compile) both before timing
        call(*batches[0])
    for threads in (1, 2):
        numba.set_num_threads(threads)
        best = {k: np.full(len(batches), np.inf) for k in kernels}
        for r in range(args.rounds):
            for i, b in enumerate(batches):
                order = list(kernels) if (r + i) % 2 == 0 else list(kernels)[::-1]
                for k in order:
                    t0 = time.perf_counter()
                    kernels[k](*b)
                    best[k][i] = min(best[k][i], time.perf_counter() - t0)
        for k in kernels:
            t = best[k].sum()
            print(f"{threads} thread(s), {k:7s} kernel: {n / t:8.0f} scenarios/s "
                  f"({t:.3f} s, {t * threads / steps * 1e9:.0f} ns of CPU per scenario-step), "
                  f"{n / t / ref:.0f} x the dense reference")
        print(f"{threads} thread(s): lane / general = "
              f"{best['general'].sum() / best['lane'].sum():.2f}")
    print(f"dense reference: {ref:.3f} scenarios/s (sample of 3, scaled by steps)")


if __name__ == "__main__":
    main()
