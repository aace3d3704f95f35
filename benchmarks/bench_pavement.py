"""Benchmark of issue 6: RPAP characterisations per second.

The plate on a two-layer column (a 15-term Prony layer over a Kelvin-Voigt one, 8 elements
per layer), struck and decaying for 12 periods, solved by the Newmark / exact-recursion
column of core/pavement.py; in the same run the same column by the plain reference,
scipy's Radau on the first-order ODE (core/reference.py) at rtol 1e-8. Prints simulations
per second of each and their ratio, then full characterisations (DMA fit + Prony + decay +
K_p, C_p) per second.

    python benchmarks/bench_pavement.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _common import peak_rss_mib  # noqa: E402

import numpy as np  # noqa: E402

from vpbi_cli.core.pavement import (Layer, Prony, fit_master_curve, fit_prony, rpap,  # noqa: E402
                                    simulate_plate)
from vpbi_cli.core.reference import plate_column_ivp  # noqa: E402

TAUS = 10.0 ** np.arange(-6, 2.0)
KNOWN = Prony(5e7, tuple(2e9 * np.exp(-0.5 * ((np.log10(TAUS) + 2.5) / 1.5) ** 2)),
              tuple(TAUS))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    f = np.logspace(-1, 4, 30)
    fit = fit_prony(f, KNOWN.storage(f), fit_master_curve(f, KNOWN.storage(f)),
                    loss=KNOWN.loss(f))
    layers = [Layer(0.04, 0.35, 2400.0, prony=fit.prony), Layer(0.06, 0.2, 2300.0, 1.2e9, 2e3)]
    A, m, F = 0.04, 6.28, 2.8e4
    res = rpap(layers, 0.2, 0.2, m)
    T = 1.0 / res.frequency
    tp, t_end, dt = 0.25 * T, 12.25 * T, T / 200

    def ours():
        return simulate_plate(layers, A, m, F, tp, t_end, dt)

    r = ours()
    t_ours = min(_timed(ours) for _ in range(args.repeat))
    t0 = time.perf_counter()
    ref = plate_column_ivp(layers, A, m, F, tp, r.t, rtol=1e-8)
    t_ref = time.perf_counter() - t0
    err = np.max(np.abs(r.y - ref)) / np.max(np.abs(ref))
    t_full = min(_timed(lambda: rpap(layers, 0.2, 0.2, m)) for _ in range(args.repeat))
    t_dma = min(_timed(lambda: fit_prony(f, KNOWN.storage(f),
                                         fit_master_curve(f, KNOWN.storage(f)),
                                         loss=KNOWN.loss(f))) for _ in range(args.repeat))
    print(f"column: {r.t.size - 1} steps, {len(layers)} layers x 8 elements, "
          f"{len(fit.prony.taus)} Prony terms; f_n = {res.frequency:.0f} Hz")
    print(f"plate simulation : {1 / t_ours:8.1f} per s  ({t_ours * 1e3:.1f} ms, best of "
          f"{args.repeat})")
    print(f"Radau reference  : {1 / t_ref:8.2f} per s  ({t_ref:.2f} s; max difference "
          f"{err:.1e} of the peak)")
    print(f"speed-up         : {t_ref / t_ours:8.1f} x")
    print(f"full RPAP (decay fit, K_p, C_p): {1 / t_full:.1f} per s; DMA master curve + "
          f"Prony fit: {1 / t_dma:.1f} per s")
    print(f"peak memory: {peak_rss_mib():.0f} MiB")


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
