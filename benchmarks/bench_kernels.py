"""The solver kernels alone on issue 14's 2000-scenario grid (bench_run.py --e2e): the lane
kernel (core/lanes.py) against the general kernel (core/newmark.py) on the same packed
batches, scenarios per second and nanoseconds of CPU per scenario-step, on one and two
threads, and the dense reference's rate on a sample of the grid (bench_run.dense_rate).

The project machine's speed swings by up to 2x over seconds (other tenants), which hides a
10-20 % change in whole-run timings. Here each batch is timed alternately with each kernel
(the order flipped every round) and a kernel's figure is the sum over the batches of its
best time per batch: what it costs when the machine is quick, in the same run for both.

    python benchmarks/bench_kernels.py [--rounds 6]

A change that must keep every result: ``--save old.npz`` on the commit before (a worktree
with its own NUMBA_CACHE_DIR), then ``--compare old.npz`` on the change.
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
from vpbi_cli.core.pack import vehicle_inverse  # noqa: E402
from vpbi_cli.run.executor import run_plan  # noqa: E402
from vpbi_cli.run.plan import make_plan  # noqa: E402
from vpbi_cli.study.schema import load_case  # noqa: E402


def packed_batches(plan, out: Path) -> list:
    """The packed batches and output arrays the lane kernel gets in a run of the plan."""
    seen = []
    real = lanes.lane_kernel

    def keep(B, groups, inverse, stats, hist, status, on_done=None):
        seen.append((B, groups, inverse, stats.copy(), hist.copy(), status.copy()))
        return real(B, groups, inverse, stats, hist, status, on_done)

    solver.lanes.lane_kernel = keep
    try:
        run_plan(plan, out, batch_size=256)
    finally:
        solver.lanes.lane_kernel = real
    # two batches are in flight at once (run/executor._overlapped), so they reach the kernel
    # in either order: put them back in the grid's order for --save / --compare
    seen.sort(key=lambda b: (b[0].span.tobytes(), b[0].cvel.tobytes(), b[0].prof_start.tobytes()))
    return seen


def lane_call(B, groups, inverse, stats, hist, status) -> list:
    out = [stats.copy(), hist.copy(), status.copy()]
    lanes.lane_kernel(B, groups, inverse, *out)
    return out


def general_call(B, groups, inverse, stats, hist, status) -> list:
    out = [np.zeros((B.nv.size, B.ckind.shape[1])), stats.copy(), hist.copy(), status.copy()]
    newmark.newmark_kernel(B, np.arange(B.nv.size), *vehicle_inverse(B, B.nv >= 0), *out)
    return out


def outputs(batches, kernels) -> dict:
    """Every output array of each kernel on each batch, by name (kernel, batch, position)."""
    return {f"{k}-{i}-{j}": a for k, call in kernels.items()
            for i, b in enumerate(batches) for j, a in enumerate(call(*b))}


def compare(saved: dict, now: dict) -> int:
    """Print and count the arrays of ``now`` not the same bit for bit as in ``saved``."""
    differ = [key for key in now if key not in saved or saved[key].shape != now[key].shape
              or saved[key].tobytes() != now[key].tobytes()]
    print(f"{len(now)} output arrays ({sum(a.size for a in now.values()):,} numbers): "
          f"{len(differ)} not the same bits as the saved ones {differ[:8]}")
    return len(differ)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=6, help="timed rounds per kernel and thread count")
    ap.add_argument("--save", type=Path, help="write both kernels' outputs to this .npz and stop")
    ap.add_argument("--compare", type=Path, help="check both kernels' outputs bit for bit "
                    "against a --save file (of another commit) and stop; exit 1 if any differ")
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
    kernels = {"lane": lane_call, "general": general_call}
    if args.save:
        np.savez(args.save, **outputs(batches, kernels))
        print(f"saved to {args.save}")
        return 0
    if args.compare:
        with np.load(args.compare) as saved:
            return 1 if compare(dict(saved), outputs(batches, kernels)) else 0
    ref = dense_rate(plan)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
