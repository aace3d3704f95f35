"""Grid points -> core scenarios -> batches -> rows. No printing: progress goes out through
a callback; failures are recorded per scenario with their reason."""

from __future__ import annotations

import copy
import functools
import hashlib
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .case import (AXLE_SCALARS, PLANAR_PRESETS, Case, CaseError, LoadedCase, read_user_file,
                   validate_dict)
from .core.fe_beam import ContinuousBeam
from .core.modes import SimplySupportedBeam
from .core.planar import PRESETS, custom_parts, planar_vehicle
from .core.resolution import (MAX_MODES, MIN_MODES, auto_dt, auto_runup, mode_cap,
                              road_frequency, vehicle_roots)
from .core.responses import PEAK_UNITS
from .core.roughness import Profile, iso8608_profile, road_period
from .core.solver import Scenario, acceleration_cutoff, solve
from .core.traffic import TrafficVehicle, traffic_scenario
from .core.vehicles import RIGID, SPRING, moving_force, moving_mass, quarter_car, sprung_mass
from .grid import Grid, build_grid, set_path
from .material import dma_warnings, pavement_coefficients

HISTORY_COLUMNS = {
    "case_id": "-",
    "t": "s",
    "x": "m",
    "midspan_displacement": "m",
    "midspan_acceleration": "m/s^2",
    "midspan_moment": "N m",
    "body_displacement": "m",
    "body_acceleration": "m/s^2",
    "tire_force": "N",
    "pavement_force": "N",
    "pavement_deformation": "m",
}
SUMMARY_FIXED_UNITS = {"case_id": "-", "realization": "-", "speed": "m/s", "span": "m",
                       "pavement_stiffness": "N/m^3", "pavement_damping": "N s/m^3",
                       "dt": "s", "modes": "-", "status": "-"}
AXIS_UNITS = {"span": "m", "speed": "m/s", "speed_kmh": "km/h", "contact_length": "m",
              "contact_width": "m", "Kp": "N/m^3", "Cp": "N s/m^3"}
STEPS_PER_SECOND = 2.0e6  # rough throughput of this machine for the work estimate
PLAN_PROGRESS_EVERY = 20_000  # grid points between progress calls of make_plan


# ------------------------------------------------------------------------- planning

@dataclass
class Plan:
    loaded: LoadedCase
    grid: Grid
    realizations: int
    base_raw: dict
    warnings: list = field(default_factory=list)
    total_steps: int = 0
    max_steps: int = 0  # of one scenario
    history_rows: int = 0  # of histories.parquet, all scenarios
    max_history_rows: int = 0  # of one scenario
    data_files: dict = field(default_factory=dict)  # path -> SHA-256 of files the case reads
    resolved: dict = field(default_factory=dict)  # "auto" dt / modes: their range over the grid
    max_table_bytes: int = 0  # per-step shape tables of one scenario (FE bridges)

    def note_resolved(self, case: Case, sets: dict) -> None:
        """Record the range of what "auto" resolved to (the manifest's ``auto_resolved``);
        a key this grid point sets by its sweep is not "auto" there."""
        given, got = self.loaded.case, case
        auto = {"solver.dt": (given.solver.dt, got.solver.dt),
                "bridge.modes": (given.bridge.modes, got.bridge.modes),
                "solver.approach_length": (given.solver.approach_length,
                                           got.solver.approach_length)}
        for key, (given, value) in auto.items():
            if given == "auto" and key not in sets:
                lo, hi = self.resolved.get(key, (value, value))
                self.resolved[key] = (min(lo, value), max(hi, value))

    @property
    def history_bytes(self) -> int:
        """Uncompressed size of histories.parquet [B] (the file is usually smaller)."""
        return self.history_rows * HISTORY_ROW_BYTES

    @property
    def n_scenarios(self) -> int:
        return self.grid.size * self.realizations

    def items(self):
        """(case_id, realization, axis columns, settings) for every scenario, in order."""
        return items_range(self.grid, self.realizations, 0, self.n_scenarios)


def items_range(grid: Grid, realizations: int, start: int, stop: int):
    """Scenarios start..stop-1 as (case_id, realization, cols, sets), computed from the
    grid by index: a batch needs no list of the whole grid."""
    for cid in range(start, stop):
        g, r = divmod(cid, realizations)
        cols, sets = grid.point(g)
        yield cid, r, cols, sets


def point_case(base_raw: dict, sets: dict, file: str) -> Case:
    raw = copy.deepcopy(base_raw)
    for path, val in sets.items():
        set_path(raw, path, val)
    return validate_dict(raw, file)


def resolved_base(loaded: LoadedCase) -> dict:
    raw = copy.deepcopy(loaded.raw)
    raw.pop("sweep", None)
    return raw


def make_plan(loaded: LoadedCase, force: bool = False, progress=None) -> Plan:
    """Expand and check the grid (every point's schema and physics) and estimate the work.
    Work beyond LIMITS is refused before anything runs unless ``force``. ``progress(done,
    total)`` is called every PLAN_PROGRESS_EVERY grid points (large grids take minutes)."""
    file = str(loaded.path)
    case = loaded.case
    grid = build_grid(case, file)
    base = resolved_base(loaded)
    plan = Plan(loaded, grid, case.roughness.realizations, base)
    _check_limit("scenarios", plan.n_scenarios, force, file,
                 f"{grid.size:,} grid points x {plan.realizations} realisations")
    warns = {f"note{i}": n for i, n in enumerate(loaded.notes)}
    label = {k: 1 for k in warns}
    bridges: dict = {}
    for g, (cols, sets) in enumerate(grid.points()):
        if progress is not None and g and g % PLAN_PROGRESS_EVERY == 0:
            progress(g, grid.size)
        where = f"{file}: sweep point {g} ({format_axes(cols)})" if cols else file
        try:
            pc = point_case(base, sets, where)
        except CaseError as exc:
            raise CaseError(str(exc)) from None
        try:
            pc = resolve_auto(pc, loaded.base_dir, bridges)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise CaseError(f"{where}: cannot resolve solver.dt / bridge.modes = \"auto\": "
                            f"{exc}") from None
        plan.note_resolved(pc, sets)
        errs, w = physics_checks(pc, where, bridges, loaded.base_dir,
                                 dt_auto=case.solver.dt == "auto" and "solver.dt" not in sets)
        if errs:
            raise CaseError("\n".join(errs))
        for key, msg in w:
            warns.setdefault(key, msg)
            label[key] = label.get(key, 0) + 1
        sc = build_scenario(pc, 0, loaded.base_dir, bridges, with_profile=False)
        _check_limit("steps_per_scenario", sc.n_steps, force, where,
                     f"{sc.exit_time + pc.solver.free_vibration:.4g} s simulated at "
                     f"dt = {pc.solver.dt:g} s")
        plan.total_steps += sc.n_steps * plan.realizations
        plan.max_table_bytes = max(plan.max_table_bytes, table_bytes(sc))
        plan.max_steps = max(plan.max_steps, sc.n_steps)
        if pc.output.histories:
            rows = -(-sc.n_steps // pc.output.decimate) + 1
            plan.history_rows += rows * plan.realizations
            plan.max_history_rows = max(plan.max_history_rows, rows)
        road = _road_warning(pc, sc, where)
        if road:
            warns.setdefault("road", road)
            label["road"] = label.get("road", 0) + 1
    _check_limit("total_steps", plan.total_steps, force, file,
                 f"about {plan.total_steps / STEPS_PER_SECOND / 3600:.3g} h of solving")
    _check_limit("history_bytes", plan.history_bytes, force, file,
                 f"{plan.history_rows:,} history rows; set output.histories = false or "
                 f"raise output.decimate")
    _check_profile_file(case, loaded.base_dir, file)
    plan.data_files = data_file_hashes(case, loaded.base_dir)
    if plan.realizations > 1 and case.roughness.class_ == "smooth" and \
            case.roughness.profile_file is None:
        warns["real"] = (f"{file}: roughness.realizations = {plan.realizations} on a smooth "
                         f"road gives identical results")
        label["real"] = 1
    plan.warnings = [msg + (f" [{label[k]} grid points]" if label[k] > 1 else "")
                     for k, msg in warns.items()]
    return plan


# Work a run may take on without --force: each is far beyond any study the seeds describe,
# and below what exhausts this kind of machine (disk, memory, hours).
LIMITS = {
    "scenarios": (1_000_000, "scenarios", "grid points x realisations"),
    "steps_per_scenario": (20_000_000, "time steps in one scenario", "solver.dt, "
                           "solver.free_vibration, solver.approach_length"),
    "total_steps": (5e10, "time steps in all", "the grid and solver.dt"),
    "history_bytes": (20 * 2**30, "bytes of histories on disk", "output.histories"),
    "batch_memory_bytes": (4 * 2**30, "bytes held per batch (histories, FE shape tables)",
                           "--batch-size or output.decimate"),
}
HISTORY_ROW_BYTES = 8 * len(HISTORY_COLUMNS)  # uncompressed, one row of histories.parquet
HISTORY_ROW_MEMORY = 4 * HISTORY_ROW_BYTES  # kernel buffer + frames while a batch is written


def _check_limit(name: str, value: float, force: bool, where: str, detail: str) -> None:
    limit, what, keys = LIMITS[name]
    if value > limit and not force:
        raise CaseError(f"{where}: {_fmt_amount(name, value)} {what} ({detail}); allowed "
                        f"without --force: {_fmt_amount(name, limit)} (check {keys}, or "
                        f"pass --force if you mean it)")


def _fmt_amount(name: str, value: float) -> str:
    if name.endswith("bytes"):
        return f"{value / 2**30:.3g} GiB of"
    return f"{value:,.0f}"


def check_batch_memory(plan: "Plan", batch_size: int, force: bool) -> None:
    """Histories of one batch are held in memory until its part is written, and an FE
    bridge's per-step shape tables while the batch is solved."""
    n = min(batch_size, plan.n_scenarios)
    tables = -(-n // plan.realizations) + 1  # realisations of a grid point share theirs
    mem = n * plan.max_history_rows * HISTORY_ROW_MEMORY + tables * plan.max_table_bytes
    _check_limit("batch_memory_bytes", mem, force, str(plan.loaded.path),
                 f"{n} scenarios x up to {plan.max_history_rows:,} history rows"
                 + (f" and {plan.max_table_bytes / 2**20:,.0f} MiB of FE shape tables"
                    if plan.max_table_bytes else ""))


def table_bytes(sc: Scenario) -> int:
    """Bytes of the per-step tables solve() builds for a scenario whose bridge is not the
    closed-form beam: mode shapes and their slopes (and curvatures under a moving mass) and
    the static influence at the output points, per contact and step."""
    if isinstance(sc.bridge, SimplySupportedBeam):
        return 0
    nb = sc.bridge.omega.size
    rigid = any(c.kind == RIGID for c in sc.vehicle.contacts)
    n_out = len(sc.points()[0])
    return 8 * (sc.n_steps + 1) * sc.vehicle.n_contacts * ((3 if rigid else 2) * nb + 2 * n_out)


def _road_warning(case: Case, sc: Scenario, where: str) -> str | None:
    rough = case.roughness
    if rough.class_ == "smooth" or rough.profile_file is not None:
        return None
    lo, hi = sc.x_range()
    period = road_period(rough.n_min)
    if hi - lo + 2.0 > period:
        return (f"{where}: roughness.n_min = {rough.n_min:g} cycle/m: the generated road "
                f"repeats every {period:g} m and this scenario drives {hi - lo:.4g} m (lower "
                f"n_min for a longer period)")
    return None


def format_axes(cols: dict) -> str:
    """'span=20, speed_kmh=90': a grid point's axis values for messages."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                     for k, v in cols.items())


def resolve_auto(case: Case, base_dir: Path, cache: dict) -> Case:
    """The case with ``bridge.modes`` and ``solver.dt`` = "auto" replaced by the values the
    physics asks for (core/resolution.py, docs/theory.md "Resolution by default"): the
    fastest forcing f (deck-acceleration cut-off, road under each vehicle, the vehicles'
    own roots below QUASI_STATIC_FACTOR f); modes up to max(2 x cut-off, f); a step of
    1/(N f), N = points_per_period(tolerance), also following the top mode under a moving
    mass."""
    b, s = case.bridge, case.solver
    if s.approach_length == "auto":
        run_up = max((auto_runup(roots, v) for v, _, _, _, roots in
                      _vehicles_info(case, base_dir, cache)), default=0.0)
        s = s.model_copy(update={"approach_length": run_up})
        case = case.model_copy(update={"solver": s})
    if b.modes == "auto" or s.dt == "auto":
        probe = _probe_bridge(case, cache)
        f_acc = acceleration_cutoff(probe.omega)
        forcing = _forcing_frequency(case, f_acc, base_dir, cache)
    if b.modes == "auto":
        n = _modes_below(probe, 2 * math.pi * mode_cap(f_acc, forcing))
        case = case.model_copy(update={"bridge": b.model_copy(update={"modes": n})})
    if s.dt == "auto":
        f_max = forcing
        top = float(bridge_cached(case, cache).omega.max()) / (2 * math.pi)
        if any(info[2] for info in _vehicles_info(case, base_dir, cache)):
            f_max = max(f_max, top)  # a moving mass's force carries the deck's acceleration
        if not _unconditionally_stable(s):
            f_max = max(f_max, 5.0 * top)  # within T/10 of the top mode: stable, resolved
        dt = auto_dt(f_max, s.tolerance)
        case = case.model_copy(update={"solver": s.model_copy(update={"dt": dt})})
    return case


def _unconditionally_stable(s) -> bool:
    return s.scheme == "generalized_alpha" or (
        s.newmark_gamma >= 0.5 and s.newmark_beta >= 0.25 * (s.newmark_gamma + 0.5) ** 2)


def _probe_bridge(case: Case, cache: dict):
    """The bridge with MIN_MODES modes (its f₁..f₃ fix the acceleration cut-off)."""
    b = case.bridge.model_copy(update={"modes": MIN_MODES})
    return bridge_cached(case.model_copy(update={"bridge": b}), cache)


def _modes_below(probe, omega_cap: float) -> int:
    """Modes at or below omega_cap [rad/s], within [MIN_MODES, MAX_MODES] and what the FE
    model has."""
    if isinstance(probe, SimplySupportedBeam):  # ω_n = n² ω_1
        n = int(math.floor(math.sqrt(omega_cap / probe.omega[0]) * (1 + 1e-12)))
        top = MAX_MODES
    else:
        n = probe.count_modes_below(omega_cap)
        top = min(MAX_MODES, probe.free.size)
    return int(min(max(n, MIN_MODES), top))


def _vehicles_info(case: Case, base_dir: Path, cache: dict) -> list:
    """Per vehicle section: (speed [m/s], its roots' rates [Hz] (vehicle_rates), has a rigid
    contact, shortest patch [m], its roots λ [1/s])."""
    out = []
    for v in (case.traffic if case.traffic else [case.vehicle]):
        key = ("rates", repr(v), repr(case.pavement))
        if key not in cache:
            veh = vehicle_from(case, v, base_dir)
            roots = _vehicle_roots(veh)
            # a moving force (no DOF, no mass) neither feels the road nor the deck's motion
            feels = veh.n_dof > 0 or any(c.mass > 0 for c in veh.contacts)
            cache[key] = (np.abs(roots) / (2 * math.pi),
                          any(c.kind == RIGID and c.mass > 0 for c in veh.contacts),
                          min((c.length for c in veh.contacts), default=0.0) if feels
                          else None, roots)
        out.append((v.speed_ms(), *cache[key]))
    return out


def _forcing_frequency(case: Case, f_acc: float, base_dir: Path, cache: dict) -> float:
    """Highest frequency [Hz] that drives the response: the deck-acceleration cut-off, the
    road under each vehicle at its speed, and each vehicle's roots on a rigid road up to
    QUASI_STATIC_FACTOR times those (a root far above everything that drives it, an elastic
    plate's k/c or the plate on its damper, answers quasi-statically: the dissipative step
    settles it without resolving it)."""
    n_road = _road_wavenumber(case, base_dir)
    info = _vehicles_info(case, base_dir, cache)
    drive = max([f_acc] + [road_frequency(v, n_road, a) for v, _, _, a, _ in info
                           if a is not None])
    roots = [r for _, rates, _, _, _ in info for r in rates if r <= QUASI_STATIC_FACTOR * drive]
    return max([drive] + roots)


QUASI_STATIC_FACTOR = 10.0


def _vehicle_rates(veh) -> np.ndarray:
    """Rates [Hz] of the vehicle's roots on a rigid road (core/resolution.vehicle_rates)."""
    return np.abs(_vehicle_roots(veh)) / (2 * math.pi)


def _vehicle_roots(veh) -> np.ndarray:
    """Roots λ [1/s] of the vehicle standing on a rigid road."""
    if veh.n_dof == 0:
        return np.zeros(0, dtype=complex)
    K, C = veh.stiffness.copy(), veh.damping.copy()
    for c in veh.contacts:
        if c.kind == SPRING:
            K[c.dof, c.dof] += c.stiffness
            C[c.dof, c.dof] += c.damping
    return vehicle_roots(veh.mass, C, K)


def _road_wavenumber(case: Case, base_dir: Path) -> float:
    """Highest wavenumber [cycle/m] of the road: n_max of a generated road, half the
    sampling rate of a profile file, 0 on a smooth road."""
    rough = case.roughness
    if rough.profile_file is not None:
        prof = _cached_profile(case, base_dir)
        if prof is None or prof.x.size < 2:
            return 0.0
        return 0.5 / float(np.median(np.diff(prof.x)))
    return 0.0 if rough.class_ == "smooth" else rough.n_max


def bridge_from(case: Case):
    b = case.bridge
    if b.spans is not None:
        return ContinuousBeam(b.spans, b.ei(), b.mass_per_length, b.modes, b.damping_ratio,
                              b.elements_per_span, b.support_stiffness)
    return SimplySupportedBeam(b.span, b.ei(), b.mass_per_length, b.modes, b.damping_ratio)


def physics_checks(case: Case, where: str, cache: dict | None = None,
                   base_dir: Path = Path("."), dt_auto: bool = False):
    """Errors and (key, warning) pairs that no schema can express. ``dt_auto``: the step
    was resolved by "auto", so its accuracy warnings (the user's to act on) do not apply."""
    errors, warns = [], []
    b, s = case.bridge, case.solver
    N, L = b.modes, (b.span if b.spans is None else min(b.spans))
    try:
        with np.errstate(all="ignore"):
            omega_max = float(bridge_cached(case, {} if cache is None else cache).omega.max())
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return [f"{where}: bridge: {exc}"], warns
    if not (math.isfinite(omega_max) and omega_max > 0):
        return [f"{where}: bridge: the modal model is degenerate (highest frequency "
                f"{omega_max:g} rad/s); check spans, support_stiffness, EI and mass"], warns
    T = 2 * math.pi / omega_max
    stable = _unconditionally_stable(s)
    if s.dt > T / 2 and not stable:
        errors.append(
            f"{where}: solver.dt: {s.dt:g} s cannot sample bridge mode {N} (period {T:.3g} s "
            f"at span {L:g} m) with a conditionally stable Newmark scheme; allowed: dt <= "
            f"{T / 2:.3g} s (T/2; T/10 = {T / 10:.3g} s is recommended), fewer bridge.modes, "
            f"or an unconditionally stable scheme (generalized_alpha, or newmark_beta >= "
            f"(newmark_gamma + 1/2)^2 / 4)")
    elif dt_auto:
        pass
    elif s.dt > T / 2:
        # unconditionally stable: an accuracy matter (the mode responds quasi-statically and
        # generalized-alpha damps its ringing), not an error
        warns.append(("dt_bridge", f"{where}: solver.dt = {s.dt:g} s is longer than half the "
                      f"period of bridge mode {N} ({T:.3g} s): that mode is not resolved and "
                      f"responds quasi-statically; for its dynamics use dt <= {T / 10:.3g} s "
                      f"or fewer bridge.modes"))
    elif s.dt > T / 10:
        warns.append(("dt_bridge", f"{where}: solver.dt = {s.dt:g} s is longer than a tenth "
                      f"of the period of bridge mode {N} ({T:.3g} s); that mode is integrated "
                      f"with visible period error"))
    Ltot = b.span if b.spans is None else sum(b.spans)
    for i, x in enumerate(case.output.points or []):
        if not 0 < x < Ltot:
            errors.append(f"{where}: output.points[{i}]: {x:g} m is not on the deck; allowed: "
                          f"0 < x < {Ltot:g} m (the bridge length)")
    vehs = []
    sections = ([(f"traffic[{i}]", v) for i, v in enumerate(case.traffic)] if case.traffic
                else [("vehicle", case.vehicle)])
    for sec, v in sections:
        try:
            vehs.append(vehicle_from(case, v, base_dir))
        except ValueError as exc:
            errors.append(f"{where}: {sec}: {exc}")
    if errors:
        return errors, warns
    for veh in vehs:
        if not dt_auto:
            _vehicle_frequency_check(veh, s, where, warns)
    for sec, v in sections:
        kmh = v.speed_ms() * 3.6 if (v.speed or v.speed_kmh) else 0.0
        if kmh > PLAUSIBLE_SPEED_KMH:
            key = "speed_kmh" if v.speed_kmh is not None else "speed"
            warns.append(("speed", f"{where}: {sec}.{key}: {kmh:.4g} km/h is above "
                          f"{PLAUSIBLE_SPEED_KMH:g} km/h, faster than road traffic (is the "
                          f"unit right? speed is m/s, speed_kmh km/h)"))
    for msg in dma_warnings(case.pavement, base_dir):
        warns.append(("dma", f"{where}: {msg}"))
    prof = _cached_profile(case, base_dir)
    if prof is not None and np.abs(prof.r).max() > PLAUSIBLE_PROFILE_ELEVATION:
        warns.append(("profile", f"{where}: roughness.profile_file: elevations up to "
                      f"{np.abs(prof.r).max():.3g} m; road profiles are millimetres to "
                      f"centimetres (is the file in mm? the column is metres)"))
    return errors, warns


PLAUSIBLE_SPEED_KMH = 200.0


def _vehicle_frequency_check(veh, s, where, warns):
    """A warning when a given dt does not follow the vehicle's own roots. Under a
    dissipative scheme (generalized_alpha, rho_inf < 1) a root above the Nyquist frequency
    1/(2 dt), the stiff contact plate's, is damped away by design; only a partly resolved
    one, between 1/(10 dt) and 1/(2 dt), carries a visible period error."""
    rates = _vehicle_rates(veh)
    if s.scheme == "generalized_alpha" and s.rho_inf < 1.0:
        rates = rates[rates < 1 / (2 * s.dt)]
    f_max = float(rates.max(initial=0.0))
    if f_max > 0 and s.dt > 1 / (10 * f_max):
        warns.append(("dt_vehicle", f"{where}: solver.dt = {s.dt:g} s does not resolve "
                      f"the vehicle/pavement frequency {f_max:.4g} Hz (dt <= "
                      f"{1 / (10 * f_max):.3g} s would, or solver.dt = \"auto\"); it is "
                      f"integrated with a visible period error"))


def _cached_profile(case: Case, base_dir: Path) -> Profile | None:
    pf = case.roughness.profile_file
    if pf is None:
        return None
    p = (base_dir / pf) if not Path(pf).is_absolute() else Path(pf)
    try:
        return _profile_by_path(str(p), p.stat().st_mtime_ns)
    except (CaseError, OSError):
        return None  # reported by _check_profile_file


@functools.lru_cache(maxsize=8)
def _profile_by_path(path: str, mtime_ns: int) -> Profile:
    return load_profile_file(Path(path))


def _check_profile_file(case: Case, base_dir: Path, file: str):
    pf = case.roughness.profile_file
    if pf is None:
        return
    p = (base_dir / pf) if not Path(pf).is_absolute() else Path(pf)
    load_profile_file(p, file)  # not found, not a regular file, unreadable: CaseError


MAX_PROFILE_BYTES = 512 * 2**20
MAX_PROFILE_ELEVATION = 10.0  # m: a road profile, not a terrain
PLAUSIBLE_PROFILE_ELEVATION = 0.1  # m: above it, most likely millimetres read as metres


def load_profile_file(p: Path, file: str = "") -> Profile:
    text = read_user_file(p, "profile file", MAX_PROFILE_BYTES,
                          f"{file}: roughness.profile_file" if file else "")
    try:
        lines = text.decode("utf-8").splitlines()
    except UnicodeDecodeError:
        raise CaseError(f"{file}: roughness.profile_file: {p}: not a UTF-8 text file") from None
    try:
        data = np.loadtxt(lines, delimiter=",", comments="#", ndmin=2)
    except ValueError:
        try:
            data = np.loadtxt(lines, delimiter=",", comments="#", ndmin=2, skiprows=1)
        except ValueError as exc:
            raise CaseError(f"{file}: roughness.profile_file: {p}: expected two numeric CSV "
                            f"columns x [m], elevation [m] ({exc})") from None
    if data.shape[1] != 2 or data.shape[0] < 2:
        raise CaseError(f"{file}: roughness.profile_file: {p}: expected two CSV columns "
                        f"x [m], elevation [m] and at least two rows")
    if np.abs(data[:, 1]).max(initial=0.0) > MAX_PROFILE_ELEVATION:
        raise CaseError(f"{file}: roughness.profile_file: {p}: elevations up to "
                        f"{np.abs(data[:, 1]).max():.3g} m; allowed: at most "
                        f"{MAX_PROFILE_ELEVATION:g} m (the column is metres, up +)")
    try:
        return Profile(data[:, 0], data[:, 1])
    except ValueError as exc:
        raise CaseError(f"{file}: roughness.profile_file: {p}: {exc}") from None


def data_file_hashes(case: Case, base_dir: Path) -> dict:
    """{absolute path: SHA-256} of the data files a case reads (profile, DMA): recorded in
    the manifest so that a resume with changed file content is refused."""
    paths = []
    if case.roughness.profile_file is not None:
        paths.append(case.roughness.profile_file)
    if case.pavement.material is not None:
        paths += [L.dma_file for L in case.pavement.material.layers if L.dma_file]
    return {str(full): file_sha256(full) for full in
            (Path(_absolute(p, base_dir)) for p in paths)}


def file_sha256(path: Path) -> str:
    """SHA-256 of a data file's bytes; hashed again only when its size or mtime changed
    (every batch checks its data files, so a large profile is not re-read for each)."""
    try:
        st = os.stat(path)
    except OSError:
        st = None
    if st is None:
        return _sha256_of(str(path), -1, -1)  # read_user_file reports why
    return _sha256_of(str(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=32)
def _sha256_of(path: str, size: int, mtime_ns: int) -> str:
    return hashlib.sha256(read_user_file(Path(path), "data file",
                                         MAX_PROFILE_BYTES)).hexdigest()


# ------------------------------------------------------------------------- scenarios

def vehicle_from(case: Case, v=None, base_dir: Path = Path(".")):
    """The vehicle of [vehicle] (or the given [[traffic]] entry) on the case's pavement
    (K_p, C_p from [pavement.material] when given: base_dir locates its DMA files)."""
    v, p = v or case.vehicle, case.pavement
    body = v.resolved_body_mass()
    Kp, Cp = pavement_coefficients(p, base_dir) if p.model != "rigid" else (0.0, 0.0)
    pav = dict(pavement=p.model, pavement_stiffness=Kp, pavement_damping=Cp,
               contact_length=p.contact_length, contact_width=p.contact_width,
               contact_mass=p.resolved_contact_mass(), contact_area=p.area())
    if v.preset in PRESETS or v.model == "planar":
        base = PRESETS[v.preset]() if v.preset in PRESETS else None

        def dump(items):
            return [it.model_dump() for it in items] if items is not None else None

        try:
            parts = custom_parts(base, dump(v.bodies), dump(v.axles), dump(v.hinges),
                                 v.axle_overrides())
            return planar_vehicle(*parts, name=v.preset or "planar", **pav)
        except (KeyError, IndexError) as exc:
            raise ValueError(f"a part refers to a body that does not exist (index {exc}); "
                             f"bodies are numbered from 0 in [[vehicle.bodies]] order") from None
    if v.model == "quarter_car":
        return quarter_car(body, v.axle_mass, v.suspension_stiffness, v.suspension_damping,
                           v.tire_stiffness, v.tire_damping, **pav)
    if v.model == "sprung_mass":
        return sprung_mass(body, v.suspension_stiffness, v.suspension_damping, **pav)
    if v.model == "moving_mass":
        return moving_mass(body, **pav)
    return moving_force(body, contact_length=p.contact_length, contact_width=p.contact_width)


def build_scenario(case: Case, realization: int, base_dir: Path, cache: dict,
                   with_profile: bool = True) -> Scenario:
    case = resolve_auto(case, base_dir, cache)  # a no-op on a resolved case
    s, o = case.solver, case.output
    bridge = bridge_cached(case, cache)
    pts, labels = output_points(case, bridge)
    if case.traffic:
        sc = traffic_scenario(bridge, traffic_items(case, base_dir), dt=s.dt,
                              unilateral=s.contact == "unilateral",
                              **s.integrator(), approach_length=s.approach_length,
                              free_vibration=s.free_vibration, record_history=o.histories,
                              decimate=o.decimate, output_points=pts, output_labels=labels)
    else:
        sc = Scenario(bridge, vehicle_from(case, None, base_dir), case.vehicle.speed_ms(),
                      None, s.dt, approach_length=s.approach_length,
                      unilateral=s.contact == "unilateral",
                      free_vibration=s.free_vibration, output_points=pts,
                      output_labels=labels, record_history=o.histories, decimate=o.decimate,
                      **s.integrator())
    if not with_profile:
        return sc
    rough = case.roughness
    if rough.profile_file is not None:
        p = Path(rough.profile_file)
        p = p if p.is_absolute() else base_dir / p
        key = ("file", str(p))
        if key not in cache:
            cache[key] = load_profile_file(p)
        return replace(sc, profile=cache[key])
    if rough.class_ == "smooth":
        return sc
    lo, hi = sc.x_range()
    # the window is the scenario's own, rounded out to whole ROAD_BLOCKs (never widened for
    # another scenario of the batch), so its road samples and their running integral do not
    # depend on batch composition; scenarios with the same rounded window share one Profile
    lo = math.floor((lo - 1.0) / ROAD_BLOCK) * ROAD_BLOCK
    hi = math.ceil((hi + 1.0) / ROAD_BLOCK) * ROAD_BLOCK
    key = (rough.class_, rough.seed + realization, rough.n_min, rough.n_max, lo, hi)
    if key not in cache:
        cache[key] = iso8608_profile(rough.class_, rough.seed + realization, lo, hi,
                                     rough.n_min, rough.n_max)
    return replace(sc, profile=cache[key])


ROAD_BLOCK = 64.0  # m


def traffic_items(case: Case, base_dir: Path = Path(".")) -> list:
    """[[traffic]] entries as TrafficVehicle, rows (count > 1) expanded one behind another:
    vehicle j of a row starts j * (its axle spread + gap) further back."""
    items = []
    for v in case.traffic:
        veh = vehicle_from(case, v, base_dir)
        for j in range(v.count):
            items.append(TrafficVehicle(veh, v.speed_ms(), 1 if v.direction == "+x" else -1,
                                        v.entry_time,
                                        v.entry_offset + j * (veh.length + v.gap)))
    return items


def point_label(x: float) -> str:
    """Column-safe label of an output point: 12.5 m -> 'x12p5'."""
    return "x" + f"{x:g}".replace(".", "p").replace("-", "m")


def output_points(case: Case, bridge):
    """(points, labels): the bridge's default points (mid-span first) then output.points;
    (None, None) when no extra points are asked for."""
    extra = case.output.points
    if not extra:
        return None, None
    pts = [float(p) for p in bridge.default_output_points()]
    labels = list(bridge.output_labels()) if hasattr(bridge, "output_labels") else [
        "midspan" if abs(p - 0.5 * bridge.length) < 1e-9 * bridge.length else point_label(p)
        for p in pts]
    for x in extra:
        if not any(abs(x - p) < 1e-9 * bridge.length for p in pts):
            pts.append(float(x))
            labels.append(point_label(x))
    return tuple(pts), tuple(labels)


def bridge_cached(case: Case, cache: dict):
    """FE models cost an eigen-solve: reuse them between scenarios of a batch."""
    b = case.bridge
    if b.spans is None:
        return bridge_from(case)
    key = ("bridge", tuple(b.spans), b.ei(), b.mass_per_length, b.modes, b.damping_ratio,
           b.elements_per_span, tuple(b.support_stiffness or ()))
    if key not in cache:
        cache[key] = bridge_from(case)
    return cache[key]


def _history_frame(case_id: int, res) -> pd.DataFrame:
    h = res.history
    n = h["t"].size
    nan = np.full(n, np.nan)
    return pd.DataFrame({
        "case_id": np.full(n, case_id, dtype=np.int64),
        "t": h["t"],
        "x": h["x"],
        "midspan_displacement": h["midspan_displacement"],
        "midspan_acceleration": h["midspan_acceleration"],
        "midspan_moment": h["midspan_moment"],
        "body_displacement": h["body_displacement"],
        "body_acceleration": h["body_acceleration"],
        "tire_force": h["tire_force_0"],
        "pavement_force": h["contact_force_0"],
        "pavement_deformation": h.get("pavement_deformation_0", nan),
    })


def solve_items(items, base_raw: dict, base_dir: str, file: str):
    """Solve one batch. items: (case_id, realization, cols, sets). Returns (rows, hist df).
    A scenario that cannot be built or solved is a failed row with its reason; numpy's
    overflow warnings are silenced because such rows are marked failed instead."""
    with np.errstate(all="ignore"):
        return _solve_items(items, base_raw, base_dir, file)


def _solve_items(items, base_raw: dict, base_dir: str, file: str):
    cache: dict = {}
    scen, meta, rows = [], [], []
    for cid, r, cols, sets in items:
        row = {"case_id": cid, "realization": r,
               **{k: (v if isinstance(v, str) else float(v)) for k, v in cols.items()}}
        try:
            pc = resolve_auto(point_case(base_raw, sets, file), Path(base_dir), cache)
            sc = build_scenario(pc, r, Path(base_dir), cache)
            rigid = pc.pavement.model == "rigid"
            kp, cp = (np.nan, np.nan) if rigid else pavement_coefficients(pc.pavement,
                                                                         Path(base_dir))
        except SCENARIO_ERRORS as exc:  # one bad grid point must not stop the rest
            _fail(row, exc)
            rows.append(row)
            continue
        row.update({"speed": sc.speed, "span": sc.bridge.length, "dt": sc.dt,
                    "modes": float(sc.bridge.omega.size), "pavement_stiffness": kp,
                    "pavement_damping": cp})
        scen.append(sc)
        meta.append(row)
        rows.append(row)
    hist = []
    for row, res in zip(meta, _solve_each_on_error(scen)):
        if isinstance(res, BaseException):
            _fail(row, res)
            continue
        row["status"] = "ok" if res.ok else f"failed: {res.message}"
        row.update(res.peaks)
        bad = [k for k, v in res.peaks.items() if np.isinf(v)] if res.ok else []
        if bad or (res.ok and not _history_finite(res)):
            _fail(row, ArithmeticError(f"non-finite response ({', '.join(bad) or 'history'}); "
                                       f"the model is degenerate (check stiffness and "
                                       f"mass values)"))
            continue
        if res.ok and res.history is not None:
            hist.append(_history_frame(row["case_id"], res))
    rows.sort(key=lambda r: r["case_id"])
    return rows, (pd.concat(hist, ignore_index=True) if hist else None)


def _solve_each_on_error(scen: list) -> list:
    """solve() over the batch; if the batch raises, each scenario alone, so the exception
    is recorded against the scenario that caused it (the others' results are unchanged:
    the kernel solves scenarios independently)."""
    if not scen:
        return []
    try:
        return solve(scen)
    except SCENARIO_ERRORS:
        out = []
        for sc in scen:
            try:
                out.append(solve([sc])[0])
            except SCENARIO_ERRORS as exc:
                out.append(exc)
        return out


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
    row.update({k: np.nan for k in PEAK_UNITS})


def summary_units(grid: Grid) -> dict:
    units = dict(SUMMARY_FIXED_UNITS)
    for c in grid.columns:
        units[c] = AXIS_UNITS.get(c, "-")
    units.update(PEAK_UNITS)
    return units


def _absolute(path: str, base_dir: Path) -> str:
    p = Path(path)
    return str(p if p.is_absolute() else (base_dir / p).resolve())


def resolved_case_dict(loaded: LoadedCase) -> dict:
    """The case with every default filled in (no None values: TOML has no null)."""
    case = loaded.case
    data = case.model_dump(by_alias=True, exclude_none=True)
    if case.pavement.material is not None:
        for k in ("stiffness", "damping", "thickness", "density"):
            data["pavement"].pop(k, None)
        for layer in data["pavement"]["material"]["layers"]:
            if "dma_file" in layer:
                layer["dma_file"] = _absolute(layer["dma_file"], loaded.base_dir)
    if "profile_file" in data["roughness"]:
        # the resolved case lives in the results folder: keep its files findable
        data["roughness"]["profile_file"] = _absolute(data["roughness"]["profile_file"],
                                                      loaded.base_dir)
    # a planar vehicle takes the axle keys only where given (they override every axle)
    for cfg, out in [(case.vehicle, data["vehicle"])] + list(
            zip(case.traffic or [], data.get("traffic", []))):
        if cfg.model == "planar" or cfg.preset in PLANAR_PRESETS:
            for k in AXLE_SCALARS:
                if k not in cfg.model_fields_set:
                    out.pop(k, None)
    # keys that do not apply are refused beside the ones that do: leave them out
    if case.traffic is not None:
        data.pop("vehicle", None)
    if case.bridge.spans is not None:
        data["bridge"].pop("span", None)
    for cfg, out in [(case.vehicle, data.get("vehicle"))] + list(
            zip(case.traffic or [], data.get("traffic", []))):
        if out is None:
            continue
        if cfg.preset is not None and "model" not in cfg.model_fields_set:
            out.pop("model", None)
    # only the keys of the chosen integrator (the others are refused beside it)
    unused = (("newmark_gamma", "newmark_beta") if case.solver.scheme == "generalized_alpha"
              else ("rho_inf",))
    for k in unused:
        data["solver"].pop(k, None)
    data["sweep"] = {k: v for k, v in loaded.case.sweep.items()}
    if not data["sweep"]:
        data.pop("sweep")
    return data

