"""The plan of a run: the grid expanded and checked point by point, the work and output
estimated; scenarios are addressed by index (case_id), so a batch is an index range."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.scenario import LANE_MIN_FILL, road_table_bytes
from ..core.scenario import Scenario
from ..core.vehicles import RIGID
from ..fmt import count
from ..study.build import mix_vehicles, resolved_base, several_vehicles
from ..study.checks import LIMITS, _check_limit, scalar_check, point_warning, screen
from ..study.grid import Grid, build_grid
from ..study.points import (PointError, Points, Study, _distinct_rows, point_case, resolve,
                            resolve_each, scenario)
from ..study.stream import (case_spec, check_count, deck_times, draw, extent, spec_of,
                            stream_rng)
from ..study.readers import (_check_profile_file, bridge_inputs_check, check_bridge_inputs,
                             data_file_hashes, new_snapshot)
from ..study.schema import CaseError, LoadedCase

# The estimate of `vpbi validate` (no kernel is loaded to time one): CPU ns per
# scenario-step of each kernel as c0 + c1 N (contacts + output points) + c2 (vehicle DOFs
# + contacts)^2 (the modal loads and outputs, the coupled solve of each step), with
# N the bridge modes, a lane group costing as its 32 lanes however many it holds, and
# SCENARIO_OVERHEAD_S per scenario. Fitted (non-negative least squares, weighted by 1/time)
# to the solving times of the 14 shipped cases and examples on a 2-core machine
# (benchmarks/README.md, "Estimates against the run"): every one within 0.57-1.20 of its
# run there. Their lane cases hold 6-18 modes, too few to tell the lane kernel's mode
# term; it is set to 5 ns (bench_jit.py: 131 ns a step at 8 modes, whatever else it
# does), so that 200 modes cost what they do, not nothing.
STEP_NS = {"lane": (0.0, 5.0, 17.1), "general": (0.0, 17.9, 28.2)}
LANES = 32
SCENARIO_OVERHEAD_S = 3.3e-3  # set-up, road, metrics and rows of one scenario
KERNEL_LOAD_S = 0.4  # a kernel loaded from numba's cache in a fresh process
STEPS_PER_SECOND = 2.0e6  # the order of magnitude the work limits are phrased in


def step_ns(sc: Scenario) -> tuple[str, float, float]:
    """(kernel, CPU ns per step, CPU ns per step in the general kernel) of a scenario by
    STEP_NS: the lane kernel takes spring contacts on the closed-form simple span at
    constant speed (core/lanes.eligible), the general one the rest (and the lane family's
    scenarios where too few fill a group: core/solver.LANE_MIN_FILL)."""
    from ..core.simple_beam import SimplySupportedBeam
    from ..core.vehicles import SPRING

    lane = (isinstance(sc.bridge, SimplySupportedBeam) and sc.vehicle.n_contacts > 0
            and all(c.kind == SPRING for c in sc.vehicle.contacts) and not sc.accelerating)
    N, nc, no = sc.bridge.omega.size, sc.vehicle.n_contacts, len(sc.points()[0])
    # the general kernel sums each vehicle's block alone (core/pack.dof_blocks): K equal
    # vehicles cost (DOFs + contacts)^2 / K; the lane kernel's elimination is dense
    K = max(1, len(sc.vehicle.groups))

    def ns(kernel: str) -> float:
        c0, c1, c2 = STEP_NS[kernel]
        dense = (sc.vehicle.n_dof + nc) ** 2
        return c0 + c1 * N * (nc + no) + c2 * (dense / K if kernel == "general" else dense)

    general = ns("general")
    return ("lane", ns("lane"), general) if lane else ("general", general, general)


def estimated_solve_s(plan) -> float:
    """Seconds of solving `vpbi run` with the default settings will take (validate's
    estimate): the scenario-steps of each kernel at STEP_NS over the threads they can
    use (a lane group or a general scenario per thread), the scenarios' set-up, and the
    kernels' loading."""
    import os

    threads = os.cpu_count() or 1
    total = 0.0
    for kernel, (steps, scen) in plan.work.items():
        if kernel == "lane" and scen < LANE_MIN_FILL:  # run by the general kernel
            total += plan.lane_as_general * 1e-9 / min(threads, max(1, scen))
        elif kernel == "lane":
            groups = max(1, -(-scen // LANES))
            cpu = steps * LANES / scen if 0 < scen < LANES else steps  # the padded lanes
            total += cpu * 1e-9 / min(threads, groups)
        else:
            total += steps * 1e-9 / min(threads, max(1, scen))
    n = plan.n_scenarios
    return total + n * SCENARIO_OVERHEAD_S + KERNEL_LOAD_S * len(plan.work)


@dataclass
class Plan:
    loaded: LoadedCase
    grid: Grid
    realizations: int
    base_raw: dict
    warnings: list = field(default_factory=list)
    total_steps: int = 0
    work: dict = field(default_factory=dict)  # kernel -> (CPU ns of its steps, scenarios)
    lane_as_general: float = 0.0  # CPU ns of the lane family's steps in the general kernel
    max_steps: int = 0  # of one scenario
    history_rows: int = 0  # of histories.parquet, all scenarios
    max_history_rows: int = 0  # of one scenario
    history_bytes: int = 0  # uncompressed size of histories.parquet [B] (the file is smaller)
    max_scenario_memory: int = 0  # [B] one scenario's histories and metric signals in memory
    data_files: dict = field(default_factory=dict)  # path -> SHA-256 of files the case reads
    resolved: dict = field(default_factory=dict)  # "auto" dt / modes: their range over the grid
    max_table_bytes: int = 0  # per-step shape tables of one scenario (FE bridges)
    max_road_contacts: int = 0  # contacts of a scenario on a rough road (core/lane_roads)
    offsets: np.ndarray | None = None  # first case_id per grid point (realisations swept)
    min_realizations: int = 1
    study: Study | None = None  # the case factorised by section (study/points)
    points: Points | None = None  # one resolved record per grid point

    @property
    def n_scenarios(self) -> int:
        return number_of_scenarios(self.grid, self.numbering)

    @property
    def realizations_label(self) -> str:
        """'3', or '1–3' where roughness.realizations is swept."""
        lo, hi = self.min_realizations, self.realizations
        return str(hi) if lo == hi else f"{lo}–{hi}"

    @property
    def numbering(self):
        """How case_ids map to (grid point, realisation): the realisation count R when every
        grid point runs R, else the (points + 1,) offsets of each point's first case_id
        (roughness.realizations swept)."""
        return self.realizations if self.offsets is None else self.offsets


def number_of_scenarios(grid: Grid, numbering) -> int:
    return grid.size * numbering if isinstance(numbering, int) else int(numbering[-1])


def locate(numbering, cid: int) -> tuple:
    """(grid point, realisation) of a case_id: grid point g holds case_ids g·R .. g·R + R-1
    (R realisations everywhere), or offsets[g] .. offsets[g+1]-1."""
    if isinstance(numbering, int):
        return divmod(cid, numbering)
    g = int(np.searchsorted(numbering, cid, side="right")) - 1
    return g, cid - int(numbering[g])


def batch_records(plan: Plan, start: int, stop: int) -> Points:
    """The records of the grid points that scenarios start..stop-1 belong to."""
    g0 = locate(plan.numbering, start)[0]
    g1 = locate(plan.numbering, stop - 1)[0]
    return plan.points.take(slice(g0, g1 + 1))


def batch_items(study: Study, rec: Points, numbering, start: int, stop: int) -> list:
    """Scenarios start..stop-1 as (case_id, realization, index into rec, axis columns);
    rec holds consecutive grid points (batch_records)."""
    cid = np.arange(start, stop, dtype=np.int64)
    if isinstance(numbering, int):
        g, r = np.divmod(cid, numbering)
    else:
        g = np.searchsorted(numbering, cid, side="right") - 1
        r = cid - np.asarray(numbering)[g]
    if study.road is not None:  # a sampled design draws each point's road (study/sample)
        r = study.road[study.indices(g)[-1]] + r
    first = int(rec.g[0]) if len(rec) else 0
    cols = study.axis_columns(g)
    return [(c, rr, gg - first, col) for c, rr, gg, col in
            zip(cid.tolist(), r.tolist(), g.tolist(), cols)]


def make_plan(loaded: LoadedCase, force: bool = False, progress=None) -> Plan:
    """Expand and check the grid (every point's schema and physics) and estimate the work.
    Work beyond LIMITS is refused before anything runs unless ``force``. ``progress(done,
    total)`` is called as the points are resolved (study/points: in columns, PLAN_CHUNK at
    a time; a [[traffic]] case point by point)."""
    file = str(loaded.path)
    case = loaded.case
    new_snapshot()  # a new plan reads its data files afresh (and pins what it reads)
    grid = build_grid(case, file)
    base = resolved_base(loaded)
    swept = REALIZATIONS in case.sweep
    most = max(grid.axis(REALIZATIONS).values)[0] if swept else case.roughness.realizations
    plan = Plan(loaded, grid, most, base, min_realizations=most)
    _check_limit("scenarios", grid.size * most, force, file,
                 f"{count(grid.size)} grid points x {most} realisations")
    study = Study(case, base, grid, file, loaded.base_dir)
    plan.study = study
    study.validate_all()
    for bv in range(study.count("bridge")):
        if bridge_inputs_check(study.section("bridge", bv)) is not None:
            check_bridge_inputs(study.case_at({"bridge": bv}), loaded.base_dir,
                                study.where(study.first_point("bridge", bv)))
    tally = _Tally(loaded.notes + _stream_notes(study))
    parts = []
    for lo in range(0, grid.size, PLAN_CHUNK):
        if progress is not None and lo:
            progress(lo, grid.size)
        g = np.arange(lo, min(lo + PLAN_CHUNK, grid.size), dtype=np.int64)
        rec = _resolved(study, g, force)
        if case.stream is not None:
            _stream_steps(study, rec, force)
        _check_points(study, rec, force, tally)
        _account(plan, study, rec)
        parts.append(rec)
    plan.points = Points.concat(parts)
    if swept:
        n_real = _realizations(study, plan.points)
        plan.offsets = np.concatenate([[0], np.cumsum(n_real)])
        plan.min_realizations = int(n_real.min())
    _check_limit("total_steps", plan.total_steps, force, file,
                 f"about {plan.total_steps / STEPS_PER_SECOND / 3600:.3g} h of solving")
    _check_limit("history_bytes", plan.history_bytes, force, file,
                 f"{count(plan.history_rows)} history rows; set output.histories = false or "
                 f"raise output.decimate")
    _check_profile_file(case, loaded.base_dir, file)
    plan.data_files = data_file_hashes(case, loaded.base_dir)
    plan.warnings = tally.messages()
    return plan


PLAN_CHUNK = 50_000  # grid points resolved in one set of columns (bounds the plan's memory)


def _resolved(study: Study, g: np.ndarray, force: bool) -> Points:
    """The records of grid points g: in columns (study/points.resolve), or point by point
    for a [[traffic]] or [stream] case; a point a model fails on is reported by the scalar path."""
    try:
        return resolve(study, g) if not study.pointwise else \
            resolve_each(study, g)
    except PointError as exc:
        scalar_check(study, exc.g, force)  # raises the point's own message
        raise CaseError(f"{study.where(exc.g)}: cannot resolve solver.dt / bridge.modes = "
                        f"\"auto\": {exc.exc}") from None


def _stream_notes(study: Study) -> list:
    """Every [stream] variant's settings read (study/stream.spec_of: CaseError naming the
    first grid point that has it), and what was made of them (shares normalised, speeds
    truncated)."""
    if study.case.stream is None:
        return []
    notes, said = [], set()
    for v in range(study.count("stream")):
        where = study.where(study.first_point("stream", v))
        for note in spec_of(study.section("stream", v), where).notes:
            if note[len(where):] not in said:  # once, at the first point that has it
                said.add(note[len(where):])
                notes.append(note)
    return notes


def _stream_steps(study: Study, rec: Points, force: bool) -> None:
    """A stream's records hold the steps of their longest realisation (each draws its own
    vehicles; resolve_each built the first). CaseError where a realisation holds more
    vehicles than one scenario may (schema.STREAM_VEHICLES_LIMIT), or more steps
    (LIMITS["steps_per_scenario"], unless ``force``), naming it."""
    for i, g in enumerate(rec.g.tolist()):
        pc = point_case(study, rec, i)
        spec = case_spec(pc.stream)
        ext = np.array([extent(v) for v in mix_vehicles(pc, study.base_dir, study.cache)])
        dt, free = float(rec.dt[i]), pc.solver.free_vibration
        where = study.where(g)
        for r in _point_realizations(study, rec, i):
            drawn = draw(spec, stream_rng(spec.seed, r))
            check_count(drawn, f"{where}: realisation {r}")
            last = float(deck_times(drawn, ext, float(rec.approach[i]),
                                    float(rec.span[i]))[1].max())
            rec.steps_float[i] = max(rec.steps_float[i], last / dt + free / dt)
            if not rec.steps_float[i] <= 2.0**53:
                continue  # (screen refuses it: not countable)
            steps = math.ceil(last / dt - 1e-9) + math.ceil(free / dt - 1e-9)
            _check_limit("steps_per_scenario", steps, force, f"{where}: realisation {r}",
                         f"{last + free:.4g} s simulated at dt = {dt:g} s: {len(drawn)} "
                         f"vehicles over {drawn.span:.4g} s of stream")
            rec.n_steps[i] = max(int(rec.n_steps[i]), steps)


def _point_realizations(study: Study, rec: Points, i: int) -> list:
    """The realisation numbers of record i's scenarios (a sampling design's road number,
    else 0 .. roughness.realizations - 1)."""
    if study.road is not None:
        return [int(study.road[study.indices(rec.g[i:i + 1])[-1][0]])]
    return list(range(study.section("roughness", int(rec.var["roughness"][i])).realizations))


class _Tally:
    """Warnings by kind: the first point's message and how many points have it."""

    def __init__(self, notes):
        self.first: dict = {}  # key -> (grid point, order, message)
        self.counts: dict = {}
        for i, note in enumerate(notes):
            self.first[f"note{i}"] = (-1, i, note)
            self.counts[f"note{i}"] = 1

    def add(self, key: str, g: int, order: int, message_of, n: int) -> None:
        """n more points with warning ``key``; g the first of them (message_of(g): its
        message), order its place among one point's warnings."""
        if n <= 0:
            return
        self.counts[key] = self.counts.get(key, 0) + n
        if key not in self.first or g < self.first[key][0]:
            self.first[key] = (g, order, message_of(g))

    def messages(self) -> list:
        keys = sorted(self.first, key=lambda k: self.first[k][:2])
        return [self.first[k][2] + (f" [{self.counts[k]} grid points]"
                                    if self.counts[k] > 1 else "") for k in keys]


def _check_points(study: Study, rec: Points, force: bool, tally: _Tally) -> None:
    """The errors (CaseError, at the first point in grid order that has one) and the
    warnings of a set of records: the conditions in columns (study/points.screen), the
    messages from the scalar path at the first point of each."""
    bad, warns = screen(study, rec, LIMITS["steps_per_scenario"][0] if not force else None)
    if bad.any():
        g = int(rec.g[np.flatnonzero(bad)[0]])
        scalar_check(study, g, force)
        raise CaseError(f"{study.where(g)}: the point fails a check the scalar path does not "
                        f"reproduce (please report this)")
    for order, (key, mask, weight) in enumerate(warns):
        hit = np.flatnonzero(mask)
        if hit.size:
            tally.add(key, int(rec.g[hit[0]]), order,
                      lambda g, key=key: point_warning(study, g, key),
                      int(weight[hit].sum()) if weight is not None else int(hit.size))


def _account(plan: Plan, study: Study, rec: Points) -> None:
    """The plan's totals and maxima over a set of records: steps, histories, the memory
    one scenario holds, FE shape tables, rough-road contacts, what "auto" resolved to."""
    n_real = _realizations(study, rec)
    shapes = shape_facts(study, rec)
    n = rec.n_steps
    plan.total_steps += int((n * n_real).sum())
    for kernel in ("lane", "general"):
        at = shapes.kernel == kernel
        if at.any():
            steps, scen = plan.work.get(kernel, (0.0, 0))
            plan.work[kernel] = (steps + float((n * n_real * shapes.step_ns)[at].sum()),
                                 scen + int(n_real[at].sum()))
            if kernel == "lane":
                plan.lane_as_general += float((n * n_real * shapes.general_ns)[at].sum())
    plan.max_steps = max(plan.max_steps, int(n.max(initial=0)))
    plan.max_table_bytes = max(plan.max_table_bytes,
                               int((8 * (n + 1) * shapes.table_per_step).max(initial=0)))
    rough = shapes.rough
    if rough.any():
        plan.max_road_contacts = max(plan.max_road_contacts,
                                     int(shapes.contacts[rough].max()))
    signals = np.where(shapes.signals > 0, 8 * (n + 1) * (shapes.signals + 1), 0)
    mem = signals.copy()
    hist = shapes.histories
    if hist.any():
        rows = -(-n // shapes.decimate) + 1
        size = 8 * rows * shapes.width
        plan.history_rows += int((rows * n_real)[hist].sum())
        plan.history_bytes += int((size * n_real)[hist].sum())
        plan.max_history_rows = max(plan.max_history_rows, int(rows[hist].max()))
        # with a metric asking for histories the kernel keeps every step, all channels
        kernel = np.where(signals > 0, 8 * (n + 1) * shapes.width, size)
        mem = np.where(hist, mem + kernel + (HISTORY_COPIES - 1) * size, mem)
    plan.max_scenario_memory = max(plan.max_scenario_memory, int(mem.max(initial=0)))
    for key, mask in rec.auto.items():
        if mask.any():
            values = {"solver.dt": rec.dt, "bridge.modes": rec.modes,
                      "solver.approach_length": rec.approach}[key][mask]
            lo, hi = values.min().item(), values.max().item()
            old = plan.resolved.get(key, (lo, hi))
            plan.resolved[key] = (min(old[0], lo), max(old[1], hi))


def _realizations(study: Study, rec: Points) -> np.ndarray:
    """Realisations of each record's grid point (roughness.realizations may be swept)."""
    rv = rec.var["roughness"]
    out = np.empty(len(rec), dtype=np.int64)
    for v in np.unique(rv).tolist():
        out[rv == v] = study.section("roughness", v).realizations
    return out


REALIZATIONS = "roughness.realizations"
HISTORY_COPIES = 4  # kernel buffer, the result's arrays, the frame and its Arrow table


def history_width(sc: Scenario) -> int:
    """Columns of histories.parquet for a scenario (run/columns.py HISTORY): case_id, t, x;
    four per output point; two per vehicle; four per axle."""
    n_veh = len(sc.vehicle.groups) or 1
    return 3 + 4 * len(sc.points()[0]) + 2 * n_veh + 4 * sc.vehicle.n_contacts


def signal_bytes(sc: Scenario) -> int:
    """Bytes of the full-rate channels the metrics hold in memory for a scenario."""
    from ..core.metrics import history_needs
    from ..core.scenario import channel_layout

    names, _ = channel_layout(sc, 1, 1, 1)
    needs = history_needs(sc, names)
    return 8 * (sc.n_steps + 1) * (len(needs) + 1) if needs else 0  # + 1: the time axis


def batch_memory(plan: "Plan", n: int) -> float:
    """Bytes a batch of n scenarios may hold [B]: its histories, kept until its part is
    written, an FE bridge's per-step shape tables while it is solved, and the lane
    kernel's road tables (none shared, every lane as long as the longest scenario)."""
    tables = -(-n // plan.min_realizations) + 1  # realisations of a point share theirs
    roads = n * road_table_bytes(plan.max_steps, plan.max_road_contacts)
    return n * plan.max_scenario_memory + tables * plan.max_table_bytes + roads


def fitting_batch_size(plan: "Plan", default: int) -> int:
    """``default``, or fewer scenarios where a batch of them would hold more than the
    memory limit (LIMITS["batch_memory_bytes"]); at least 1 (a single scenario over the
    limit is then reported by check_batch_memory)."""
    limit = LIMITS["batch_memory_bytes"][0]
    n = max(1, min(default, plan.n_scenarios))
    while n > 1 and batch_memory(plan, n) > limit:
        n = max(1, min(n - 1, int(n * limit / batch_memory(plan, n))))
    return n


def check_batch_memory(plan: "Plan", batch_size: int, force: bool) -> None:
    """A batch holds no more than the memory limit (batch_memory), or --force."""
    n = min(batch_size, plan.n_scenarios)
    mem = batch_memory(plan, n)
    _check_limit("batch_memory_bytes", mem, force, str(plan.loaded.path),
                 f"{n} scenarios x up to {plan.max_scenario_memory / 2**20:,.1f} MiB of "
                 f"histories"
                 + (f" and {plan.max_table_bytes / 2**20:,.0f} MiB of FE shape tables"
                    if plan.max_table_bytes else ""))


def table_bytes(sc: Scenario) -> int:
    """Bytes of the per-step tables solve() builds for a scenario whose bridge is not the
    closed-form beam: mode shapes and their slopes (and curvatures under a moving mass) and
    the static influence at the output points, per contact and step."""
    if sc.bridge.closed_form:
        return 0
    nb = sc.bridge.omega.size
    rigid = any(c.kind == RIGID for c in sc.vehicle.contacts)
    n_out = len(sc.points()[0])
    return 8 * (sc.n_steps + 1) * sc.vehicle.n_contacts * ((3 if rigid else 2) * nb + 2 * n_out)


@dataclass
class ShapeFacts:
    """Per record, what the plan's size estimates need of its scenario besides the step
    count: FE shape-table bytes per step, histories.parquet columns, the full-rate
    channels its metrics hold, the history decimation, whether histories are written and
    the road is rough, and the vehicle's contacts."""

    table_per_step: np.ndarray
    width: np.ndarray
    signals: np.ndarray
    decimate: np.ndarray
    histories: np.ndarray
    rough: np.ndarray
    contacts: np.ndarray
    kernel: np.ndarray  # "lane" or "general" (step_ns)
    step_ns: np.ndarray  # CPU ns per step (step_ns)
    general_ns: np.ndarray  # ... in the general kernel


def shape_facts(study: Study, rec: Points) -> ShapeFacts:
    """ShapeFacts of each record, from one scenario per distinct bridge, mode count,
    vehicle structure, output and roughness section (a [[traffic]] case: per point)."""
    var = rec.var
    if not study.pointwise:
        keys = np.stack([var["bridge"], rec.modes, study.structures()[rec.vehicle],
                         var["output"], var["roughness"]], 1)
    else:
        keys = np.arange(len(rec))[:, None]
    first, inv = _distinct_rows(keys)
    rows = []
    for i in first.tolist():
        sc = scenario(study, rec, i)
        steps = 8 * (sc.n_steps + 1)
        rough = study.section("roughness", int(var["roughness"][i]))
        o = study.section("output", int(var["output"][i]))
        rows.append((table_bytes(sc) / steps, history_width(sc), signal_bytes(sc) / steps,
                     o.decimate, o.histories,
                     rough.class_ != "smooth" or rough.profile_file is not None,
                     sc.vehicle.n_contacts, *step_ns(sc)))
    cols = list(zip(*rows))
    inv = inv.reshape(-1)
    signals = np.asarray(cols[2])[inv]
    return ShapeFacts(np.asarray(cols[0])[inv], np.asarray(cols[1], dtype=np.int64)[inv],
                      np.where(signals > 0, np.rint(signals) - 1, 0).astype(np.int64),
                      np.asarray(cols[3], dtype=np.int64)[inv],
                      np.asarray(cols[4], dtype=bool)[inv], np.asarray(cols[5], dtype=bool)[inv],
                      np.asarray(cols[6], dtype=np.int64)[inv], np.asarray(cols[7])[inv],
                      np.asarray(cols[8], dtype=float)[inv],
                      np.asarray(cols[9], dtype=float)[inv])
