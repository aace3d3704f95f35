"""One batch: its scenarios built and solved, one summary row per scenario (a failure is a
row with its reason, never an exception that stops the others) and the history frames."""

from __future__ import annotations

import math

import numpy as np

from ..core.metrics import default_names
from ..core.metrics.peaks import gives_moments
from ..core.roughness import prefetch_periods
from ..core.solver import solve
from ..study.build import copy_tree, iso_road, with_road
from ..study.grid import set_path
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
    """Solve scenarios given by their settings, on the grid or off it (run/convergence's
    refined points). items: (case_id, realization, axis columns, settings). Each distinct
    setting is a study of one point (study/points). Returns solve_points's (rows, table)."""
    from ..study.grid import Grid
    from ..study.points import study_for

    groups: dict = {}
    for cid, r, cols, sets in items:
        groups.setdefault(repr(sorted(sets.items())), (sets, []))[1].append((cid, r, cols))
    rows, hists = [], []
    for sets, members in groups.values():
        raw = copy_tree(base_raw)
        for path, val in sets.items():
            set_path(raw, path, val)
        try:
            study = study_for(raw, Grid((), "product"), file, base_dir)
            rec = resolve_points(study, np.zeros(1, dtype=np.int64))
        except DataFileChanged:
            raise
        except SCENARIO_ERRORS as exc:
            for cid, r, cols in members:
                row = _row(cid, r, cols)
                _fail(row, exc)
                rows.append(row)
            continue
        got, hist = solve_points(study, rec, [(cid, r, 0, cols) for cid, r, cols in members],
                                 on_solved)
        rows += got
        if hist is not None:
            hists.append(hist)
    rows.sort(key=lambda r: r["case_id"])
    import pyarrow as pa

    return rows, (pa.concat_tables(hists) if hists else None)


def resolve_points(study, g):
    """study/points.resolve, or resolve_each for a [[traffic]] or [stream] case; a point a
    model cannot be built for is that model's error."""
    from ..study.build import several_vehicles
    from ..study.points import PointError, resolve, resolve_each

    try:
        return resolve(study, g) if not study.pointwise else resolve_each(study, g)
    except PointError as exc:
        raise exc.exc from None


def _row(cid: int, r: int, cols: dict) -> dict:
    return {"case_id": cid, "realization": r,
            **{k: (v if isinstance(v, str) else float(v)) for k, v in cols.items()}}


def solve_points(study, rec, items, on_solved=None, record_history: bool | None = None,
                 steps: int | None = None, vehicles: list | None = None):
    """Solve one batch of resolved grid points (study/points). items: (case_id,
    realization, record index, axis columns). Returns (rows, the histories as an Arrow
    table or None: run/tables.py). A scenario that cannot be built or solved is a failed
    row with its reason; numpy's overflow warnings are silenced because such rows are
    marked failed instead. ``on_solved(fraction)``: told how far the batch's kernels have
    got (core/solver.solve's on_progress). ``steps``: each scenario cut to its first
    that many steps (calibration: run/executor.calibrate). ``vehicles``: a [stream]
    case's drawn vehicles are appended to it, one dict per vehicle (vehicles.parquet)."""
    with np.errstate(all="ignore"):
        return _solve_points(study, rec, list(items), on_solved, record_history, steps,
                             vehicles)


def _base_key(study, i: int, r: int):
    """What a scenario without its road is made for: its record, and for a [stream] its
    realisation too (each draws its own vehicles)."""
    return (i, r) if study.case.stream is not None else i


def _bases(study, rec, items, record_history, cache: dict) -> dict:
    """{_base_key: its scenario without the road, or the error building it raised},
    and the road periods its ISO 8608 roads are cut from made beforehand on numba's
    threads (roughness.prefetch_periods), numba set up for the kernels meanwhile."""
    from ..study.points import scenario

    bases, roads = {}, {}
    for _, r, i, _ in items:
        key = _base_key(study, i, r)
        if key not in bases:
            try:
                sc = scenario(study, rec, i, record_history, cache, realization=r)
                sc.points()  # worked out once: the realisations' copies (on_road) carry it
                bases[key] = sc
            except DataFileChanged:
                raise
            except SCENARIO_ERRORS as exc:
                bases[key] = exc
        if not isinstance(bases[key], BaseException):
            iso = iso_road(_roughness_case(study, rec, i), r)
            if iso is not None:
                roads[iso] = None
    import numba

    from ..core.jit import set_up_numba

    # numba's set-up for the batch's kernels while the road FFTs run (they release the GIL)
    prefetch_periods(roads, numba.get_num_threads(), meanwhile=set_up_numba)
    return bases


def _roughness_case(study, rec, i):
    """The case with record i's [roughness] (what with_road and iso_road read), made once
    per roughness variant."""
    rv = int(rec.var["roughness"][i])
    memo = study.memo("roughness-case")
    got = memo.get(rv)
    if got is None:
        got = memo[rv] = study.case_at({"roughness": rv})
    return got


def _solve_points(study, rec, items, on_solved, record_history, steps=None, vehicles=None):
    study.trim()  # a worker's study serves many batches: what it keeps stays bounded
    cache: dict = {}
    bases = _bases(study, rec, items, record_history, cache)
    scen, meta, rows = [], [], []
    for cid, r, i, cols in items:
        row = _row(cid, r, cols)
        if study.case.stream is not None:
            drawn = _stream_draw(study, rec, i, r)
            if vehicles is not None:
                vehicles += _vehicle_rows(cid, r, drawn)
        try:
            base = bases[_base_key(study, i, r)]
            if isinstance(base, BaseException):
                raise base
            sc = with_road(_roughness_case(study, rec, i), base, r, study.base_dir, cache)
            if steps is not None:
                sc = truncated(sc, steps)
        except DataFileChanged:
            raise
        except SCENARIO_ERRORS as exc:  # one bad grid point must not stop the rest
            _fail(row, exc)
            rows.append(row)
            continue
        values = dict(zip(columns.SUMMARY_FIXED_NAMES, (
            sc.speed, sc.bridge.length, sc.dt, float(sc.bridge.omega.size),
            float(rec.pavement_stiffness[i]), float(rec.pavement_damping[i]))))
        for k in columns.fixed_names(cols):
            row[k] = values[k]
        if study.case.stream is not None:
            row.update(_stream_columns(study, rec, i, drawn, sc))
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
        row.update(res.peaks if study.case.stream is None else worst_of_vehicles(res.peaks))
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


def _stream_draw(study, rec, i: int, r: int):
    """Realisation r's vehicles of record i's [stream] (study/stream.draw)."""
    from ..study.stream import case_spec, draw, stream_rng

    spec = case_spec(study.section("stream", int(rec.var["stream"][i])))
    return draw(spec, stream_rng(spec.seed, r))


def _vehicle_rows(cid: int, r: int, drawn) -> list:
    """vehicles.parquet's rows of one scenario (run/columns.VEHICLES)."""
    return [{"case_id": cid, "realization": r, "entry_time": t, "direction": d, "type": k,
             "weight_scale": w, "speed_kmh": v}
            for t, d, k, w, v in zip(drawn.entry_time.tolist(), drawn.direction.tolist(),
                                     drawn.type.tolist(), drawn.weight_scale.tolist(),
                                     drawn.speed_kmh.tolist())]


def _stream_columns(study, rec, i: int, drawn, sc) -> dict:
    """n_vehicles, max_vehicles_on_deck and stream_span of a stream scenario."""
    from ..study.build import mix_vehicles
    from ..study.points import point_case
    from ..study.stream import deck_times, extent, most_on_deck

    pc = point_case(study, rec, i)
    ext = np.array([extent(v) for v in mix_vehicles(pc, study.base_dir, study.cache)])
    on, off = deck_times(drawn, ext, sc.approach_length, sc.bridge.length)
    return dict(zip(columns.STREAM_NAMES, (len(drawn), most_on_deck(on, off),
                                           drawn.span)))


def worst_of_vehicles(peaks: dict) -> dict:
    """A stream's peaks with each per-vehicle column (run/columns: per = "vehicle") the
    worst over its vehicles under the plain name: the smallest for a min_ column, else
    the largest (NaN where no vehicle has a value); the _v2, _v3 ... columns go (a
    realisation's vehicles are its rows in vehicles.parquet, not columns)."""
    per_vehicle = {c.name for c in columns.summary_columns() if c.per == "vehicle"}
    out = {}
    for name, value in peaks.items():
        base, _, k = name.rpartition("_v")
        key = base if k.isdigit() and base in per_vehicle else name
        out[key] = _worse(key, out[key], value) if key in out else value
    return out


def _worse(name: str, a: float, b: float) -> float:
    pick = np.fmin if name.startswith("min_") else np.fmax
    return float(pick(a, b))


def truncated(sc, steps: int):
    """The scenario cut to its first ``steps`` steps, for timing only (the responses are
    not the scenario's); steps < 0: its first -steps steps with the vehicle on the deck
    from the start (no run-up; a [[traffic]] scenario's vehicles all moved on by the time
    the first one takes to reach the deck). Scenario.n_steps is a cached property: set in
    its place."""
    import copy
    import dataclasses

    if steps >= 0:
        cut = copy.copy(sc)
    elif sc.contact_x0 is None:
        cut = dataclasses.replace(sc, approach_length=0.0)
    else:
        ahead = sc.approach_length / sc.speed  # s the leading patch takes to the deck
        moved = {} if not sc.accelerating else {"contact_accel_time": tuple(
            np.maximum(sc.accel_times - ahead, 0.0))}
        cut = dataclasses.replace(sc, contact_x0=tuple(sc.x0s + sc.speeds * ahead), **moved)
    cut.__dict__["n_steps"] = min(abs(int(steps)), sc.n_steps)
    return cut


def _solve_each_on_error(scen: list, on_solved=None) -> list:
    """solve() over the batch (in one call: a batch solved in parts for a progress bar
    left threads idle at every part's end); if the batch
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
    for k in columns.fixed_names(row):
        row.setdefault(k, np.nan)
    row["status"] = f"failed: {reason}"
    row.update({k: np.nan for k in default_names()})
