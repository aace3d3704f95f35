"""One batch: its scenarios built and solved, one summary row per scenario (a failure is a
row with its reason, never an exception that stops the others) and the history frames."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..core.metrics import default_names
from ..core.metrics.peaks import gives_moments
from ..core.roughness import prefetch_periods
from ..core.solver import solve
from ..study.build import (
    build_scenario,
    iso_road,
    point_case,
    resolve_auto,
    with_road,
)
from ..study.material import pavement_coefficients
from ..study.readers import DataFileChanged
from ..study.schema import CaseError
from . import columns
from .tables import history_table


def _history_frame(case_id: int, sc, res) -> dict:
    """Every channel of the scenario under its histories.parquet name (run/columns.py:
    output points by label, vehicles k >= 2 with _v{k}, axles j >= 2 with _a{j})."""
    h = res.history
    n = h["t"].size
    groups = sc.vehicle.groups or ((1, tuple(range(sc.vehicle.n_contacts))),)
    frame = {"case_id": np.full(n, case_id, dtype=np.int64), "t": h["t"], "x": h["x"]}
    moments = gives_moments(sc.bridge)
    for channel, values in h.items():
        name = columns.history_name(channel, groups) if channel not in ("t", "x") else None
        if name is not None:
            frame[name] = (values if moments or not name.endswith("_moment")
                           else np.full(n, np.nan))
    # a rigid pavement has no deformation and a vehicle without axles no axle acceleration:
    # NaN, so every scenario has the same columns
    for k, idx in groups:
        for j in range(len(idx)):
            sfx = (f"_v{k}" if k > 1 else "") + (f"_a{j + 1}" if j else "")
            for base in ("pavement_deformation", "axle_acceleration"):
                frame.setdefault(base + sfx, np.full(n, np.nan))
    return frame


def solve_items(items, base_raw: dict, base_dir: str, file: str, on_solved=None):
    """Solve one batch. items: (case_id, realization, cols, sets). Returns (rows, the
    histories as an Arrow table or None: run/tables.py).
    A scenario that cannot be built or solved is a failed row with its reason; numpy's
    overflow warnings are silenced because such rows are marked failed instead.
    ``on_solved(fraction)``: told how far the batch's kernels have got (core/solver.solve's
    on_progress)."""
    with np.errstate(all="ignore"):
        return _solve_items(items, base_raw, base_dir, file, on_solved)


def _grid_point(sets: dict, base_raw: dict, base_dir: Path, file: str, cache: dict):
    """(case, scenario without its road, K_p, C_p) of a grid point, built once per batch:
    its realisations differ only in the road."""
    pc = resolve_auto(point_case(base_raw, sets, file), base_dir, cache)
    sc = build_scenario(pc, 0, base_dir, cache, with_profile=False)
    # equal [bridge] settings give equal bridges (study/build.bridge_cached keeps FE models
    # under this key already; a closed-form beam is shared here, within the batch); equal
    # vehicles are made to share one object by solve() itself (core/solver._sharing_vehicles)
    br = cache.setdefault(("bridge", str(base_dir), pc.bridge.model_dump_json()), sc.bridge)
    if br is not sc.bridge:
        sc = dataclasses.replace(sc, bridge=br)
    sc.points()  # worked out once here: the realisations' copies (on_road) carry it
    rigid = pc.pavement.model == "rigid"
    kp, cp = (np.nan, np.nan) if rigid else pavement_coefficients(pc.pavement, base_dir)
    return pc, sc, kp, cp


def _grid_points(items, base_raw: dict, base_dir: Path, file: str, cache: dict) -> dict:
    """{sets key: _grid_point(...) or the error it raised} for the batch's items, and the
    road periods their ISO 8608 roads are cut from made beforehand on numba's threads
    (roughness.prefetch_periods), numba set up for the kernels meanwhile."""
    points, roads = {}, {}  # (roads: each once, in order)
    for _, r, _, sets in items:
        key = repr(sorted(sets.items()))
        if key not in points:
            try:
                points[key] = _grid_point(sets, base_raw, base_dir, file, cache)
            except DataFileChanged:
                raise  # the run stops: not this grid point's failure
            except SCENARIO_ERRORS as exc:
                points[key] = exc
        if not isinstance(points[key], BaseException):
            iso = iso_road(points[key][0], r)
            if iso is not None:
                roads[iso] = None
    import numba

    from ..core.jit import set_up_numba

    # numba's set-up for the batch's kernels (a run's first batch: 0.19 s of Python) while
    # the road FFTs run, which release the GIL
    prefetch_periods(roads, numba.get_num_threads(), meanwhile=set_up_numba)
    return points


def _solve_items(items, base_raw: dict, base_dir: str, file: str, on_solved=None):
    cache: dict = {}
    base_dir = Path(base_dir)
    items = list(items)
    points = _grid_points(items, base_raw, base_dir, file, cache)
    scen, meta, rows = [], [], []
    for cid, r, cols, sets in items:
        row = {"case_id": cid, "realization": r,
               **{k: (v if isinstance(v, str) else float(v)) for k, v in cols.items()}}
        # (by repr, not ==: 20 and 20.0, or 0.0 and -0.0, are two grid points)
        key = repr(sorted(sets.items()))
        try:
            if isinstance(points[key], BaseException):
                raise points[key]
            pc, base, kp, cp = points[key]
            sc = with_road(pc, base, r, base_dir, cache)
        except DataFileChanged:
            raise
        except SCENARIO_ERRORS as exc:  # one bad grid point must not stop the rest
            _fail(row, exc)
            rows.append(row)
            continue
        for k, v in (("speed", sc.speed), ("span", sc.bridge.length), ("dt", sc.dt),
                     ("modes", float(sc.bridge.omega.size)), ("pavement_stiffness", kp),
                     ("pavement_damping", cp)):
            row.setdefault(k, v)  # an axis of the same name keeps its value (the same)
        scen.append(sc)
        meta.append(row)
        rows.append(row)
    hist = []
    sc_of = {row["case_id"]: sc for row, sc in zip(meta, scen)}
    for row, res in zip(meta, _solve_each_on_error(scen, on_solved)):
        if isinstance(res, BaseException):
            _fail(row, res)
            continue
        row["status"] = "ok" if res.ok else f"failed: {res.message}"
        row.update(res.peaks)
        # (the names only where some peak is infinite: map is a third of a list's time)
        bad = ([k for k, v in res.peaks.items() if math.isinf(v)]
               if res.ok and any(map(math.isinf, res.peaks.values())) else [])
        if bad or (res.ok and not _history_finite(res)):
            _fail(row, ArithmeticError(f"non-finite response ({', '.join(bad) or 'history'}); "
                                       f"the model is degenerate (check stiffness and "
                                       f"mass values)"))
            continue
        if res.ok and res.history is not None:
            hist.append(_history_frame(row["case_id"], sc_of[row["case_id"]], res))
    rows.sort(key=lambda r: r["case_id"])
    return rows, history_table(hist)


def _solve_each_on_error(scen: list, on_solved=None) -> list:
    """solve() over the batch (in one call: a batch solved in parts for a progress bar
    left threads idle at every part's end, 0.66 -> 0.90 s on issue 14's grid); if the batch
    raises, each scenario alone, so the exception is recorded against the scenario that
    caused it (the others' results are unchanged: the kernel solves scenarios
    independently). on_solved(fraction) hears either; what it raises is raised (it is no
    scenario's fault)."""
    if not scen:
        return []
    report = _reporting(on_solved)
    try:
        return solve(scen, on_progress=report)
    except _ProgressFailed as exc:
        raise exc.__cause__ from None
    except SCENARIO_ERRORS:
        out = []
        for i, sc in enumerate(scen):
            try:
                out.append(solve([sc])[0])
            except SCENARIO_ERRORS as exc:
                out.append(exc)
            if on_solved is not None:
                on_solved((i + 1) / len(scen))
        return out


class _ProgressFailed(Exception):
    """What the progress callback raised, carried past the scenario errors."""


def _reporting(on_solved):
    """on_solved with its exceptions wrapped in _ProgressFailed (None stays None)."""
    if on_solved is None:
        return None

    def report(fraction):
        try:
            on_solved(fraction)
        except Exception as exc:  # noqa: BLE001 (re-raised as it was by the caller)
            raise _ProgressFailed() from exc

    return report


# what a degenerate scenario raises (a singular system, an overflow, an allocation it
# cannot get); anything else is a fault of vpbi and goes to the exit-3 guard
SCENARIO_ERRORS = (CaseError, ValueError, ArithmeticError, np.linalg.LinAlgError,
                   MemoryError)


def _history_finite(res) -> bool:
    h = res.history
    return h is None or all(np.isfinite(v).all() for v in h.values())


def _fail(row: dict, exc: BaseException) -> None:
    """Mark a summary row failed with the reason (NaN peaks)."""
    reason = str(exc).splitlines()[0] if str(exc) else ""
    if type(exc) not in (CaseError, ValueError, ArithmeticError) or not reason:
        reason = f"{type(exc).__name__}: {reason}" if reason else type(exc).__name__
    for k in ("speed", "span", "dt", "modes", "pavement_stiffness", "pavement_damping"):
        row.setdefault(k, np.nan)
    row["status"] = f"failed: {reason}"
    row.update({k: np.nan for k in default_names()})
