"""Planning benchmark of [sample] (issue 35): the Python per point of a sampled design
from case file to resolved record, against an ordinary [sweep] of as many distinct values
of the same keys (issue 32's target: a sampled point costs what a swept one does).

The quarter car of bench_plan.py (span 25 m, 8 modes, dt 1 ms, class B road, summary
only), three designs of n points each:
  speed      speed_kmh uniform on [40, 130] km/h
  span       bridge.span uniform on [15, 53] m
  kp_cp      Kp uniform on [1e9, 2e10] N/m³ and Cp uniform on [1e6, 1e8] N s/m³
each as ``[sample] method = "random"`` (n points, the road's seed one more input) and as
``[sweep] combine = "zip"`` of the same number of distinct values per key (a list:
linspace, the Cp list reversed so that no two points share a pair), on a fixed road.
``make_plan`` (the grid built, every point resolved and checked, the work estimated) is
timed min and median over --repeat, in µs per point.

    python benchmarks/bench_sample.py [--points 10000,100000] [--designs speed,span,kp_cp]
                                      [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))
import _common  # noqa: E402,F401  (BLAS threads pinned)

from bench_plan import BASE as PLAN_BASE  # noqa: E402  (the same quarter-car study)

# bench_plan's study, its [vehicle] speed left to the design where the design samples it
BASE = PLAN_BASE.split("[sweep]")[0].replace("speed_kmh = 72.0", "{speed}")

# key -> (case key, low, high) of each design's inputs
DESIGNS = {
    "speed": [("speed_kmh", 40.0, 130.0)],
    "span": [("span", 15.0, 53.0)],
    "kp_cp": [("Kp", 1.0e9, 2.0e10), ("Cp", 1.0e6, 1.0e8)],
}


def _base(name: str, design: str) -> str:
    speed = "" if design == "speed" else "speed_kmh = 72.0"
    return BASE.format(name=name, speed=speed)


def sampled_case(design: str, n: int) -> str:
    """A [sample] of n random points over the design's keys (uniform between the ends)."""
    text = _base(f"sample_{design}_{n}", design)
    text += f"[sample]\nn = {n}\nmethod = \"random\"\nseed = 3\n[sample.vars]\n"
    for key, lo, hi in DESIGNS[design]:
        text += f"{key} = {{dist = \"uniform\", loc = {lo!r}, scale = {hi - lo!r}}}\n"
    return text


def swept_case(design: str, n: int) -> str:
    """A [sweep] zip of n distinct values of each of the design's keys."""
    import numpy as np

    text = _base(f"sweep_{design}_{n}", design) + "[sweep]\ncombine = \"zip\"\n"
    for j, (key, lo, hi) in enumerate(DESIGNS[design]):
        values = np.linspace(lo, hi, n)
        values = values[::-1] if j % 2 else values
        text += f"{key} = [{', '.join(repr(float(v)) for v in values)}]\n"
    return text


def time_plan(path: Path, repeat: int) -> tuple[float, float]:
    """(min, median) seconds of make_plan on the case at ``path`` over ``repeat`` runs,
    after an untimed one (the imports and first calls)."""
    from vpbi_cli.run.plan import make_plan
    from vpbi_cli.study.schema import load_case

    make_plan(load_case(path))
    times = []
    for _ in range(repeat):
        loaded = load_case(path)
        t = time.perf_counter()
        make_plan(loaded)
        times.append(time.perf_counter() - t)
    return min(times), statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", default="10000,100000")
    ap.add_argument("--designs", default=",".join(DESIGNS))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.points.split(",")):
            for design in args.designs.split(","):
                for kind, text in (("sample", sampled_case(design, n)),
                                   ("sweep", swept_case(design, n))):
                    path = Path(tmp) / f"{kind}_{design}_{n}.toml"
                    path.write_text(text)
                    best, med = time_plan(path, args.repeat)
                    print(f"{n:>8,} points  {design:<6} {kind:<6}  make_plan min "
                          f"{best:7.2f} s  median {med:7.2f} s  = {1e6 * best / n:7.1f} / "
                          f"{1e6 * med / n:7.1f} µs a point  ({n / best:8.0f} points/s)",
                          flush=True)


if __name__ == "__main__":
    main()
