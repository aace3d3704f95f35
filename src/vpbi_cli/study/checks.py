"""Physics and size checks no schema can express: errors (exit 2) and warnings per grid
point, and the work limits a run may take on without --force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.roughness import road_period
from ..core.scenario import Scenario
from ..core.vehicles import vehicle_key
from ..fmt import count
from .build import (
    _unconditionally_stable,
    _vehicle_rates,
    bridge_cached,
    several_vehicles,
    vehicle_cached,
    vehicle_from,
    vehicle_sections,
)
from .material import dma_warnings
from .readers import PLAUSIBLE_PROFILE_ELEVATION, _cached_profile
from .schema import Case, CaseError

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


def _check_limit(name: str, value: float, force: bool, where: str, detail: str) -> None:
    limit, what, keys = LIMITS[name]
    if value > limit and not force:
        raise CaseError(f"{where}: {_fmt_amount(name, value)} {what} ({detail}); allowed "
                        f"without --force: {_fmt_amount(name, limit)} (check {keys}, or "
                        f"pass --force if you mean it)")


def _fmt_amount(name: str, value: float) -> str:
    if name.endswith("bytes"):
        return f"{value / 2**30:.3g} GiB of"
    return count(value)


# A scenario's step count and its times k·dt are 64-bit numbers: beyond 2**53 steps two
# consecutive times are one double, and the count no longer fits the kernels' arrays. No
# --force makes such a scenario runnable (dt = 1e-300 s ended in an OverflowError).
MAX_COUNTABLE_STEPS = 2**53


def check_countable_steps(sc: Scenario, where: str) -> None:
    """CaseError where a scenario needs more than MAX_COUNTABLE_STEPS time steps, before
    anything counts them (sc.n_steps would raise OverflowError on an infinite ratio)."""
    with np.errstate(over="ignore", divide="ignore"):
        steps = float(sc.exit_time) / sc.dt + float(sc.free_vibration) / sc.dt
    if not steps <= MAX_COUNTABLE_STEPS:  # (NaN too)
        raise CaseError(
            f"{where}: solver.dt = {sc.dt:g} s: {count(steps)} time steps in one scenario "
            f"({float(sc.exit_time) + sc.free_vibration:.4g} s simulated); allowed, with or "
            f"without --force: at most 2^53 = {count(MAX_COUNTABLE_STEPS)} (beyond it two "
            f"consecutive times k·dt are one double): a larger solver.dt, a higher speed "
            f"or a shorter solver.free_vibration")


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


def physics_checks(case: Case, where: str, cache: dict | None = None,
                   base_dir: Path = Path("."), dt_auto: bool = False):
    """Errors and (key, warning) pairs that no schema can express. ``dt_auto``: the step
    was resolved by "auto", so its accuracy warnings (the user's to act on) do not apply."""
    errors, warns = [], []
    b, s = case.bridge, case.solver
    N = b.modes
    try:
        with np.errstate(all="ignore"):
            bridge = bridge_cached(case, {} if cache is None else cache, base_dir)
            omega_max = float(bridge.omega.max())
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return [f"{where}: bridge: {exc}"], warns
    if not (math.isfinite(omega_max) and omega_max > 0):
        return [f"{where}: bridge: the modal model is degenerate (highest frequency "
                f"{omega_max:g} rad/s); check spans, support_stiffness, EI and mass"], warns
    T = 2 * math.pi / omega_max
    stable = _unconditionally_stable(s)
    if not dt_auto:
        errors += _crossing_errors(case, bridge, s.dt, T, where)
    if s.dt > T / 2 and not stable:
        errors.append(
            f"{where}: solver.dt: {s.dt:g} s cannot sample bridge mode {N} (period {T:.3g} s) "
            f"with a conditionally stable Newmark scheme; allowed: dt <= "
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
    Ltot = bridge.length
    for i, x in enumerate(case.output.points or []):
        if not 0 < x < Ltot:
            errors.append(f"{where}: output.points[{i}]: {x:g} m is not on the deck; allowed: "
                          f"0 < x < {Ltot:g} m (the bridge length)")
    vehs = []
    sections = vehicle_sections(case)
    for sec, v in sections:
        try:
            # one vehicle object for the grid points it is the same on (a speed or span
            # sweep: built once, not per point); build_scenario takes it from the cache too
            vehs.append(vehicle_cached(case, base_dir, cache)
                        if cache is not None and not several_vehicles(case)
                        else vehicle_from(case, v, base_dir))
        except ValueError as exc:
            errors.append(f"{where}: {sec}: {exc}")
    if errors:
        return errors, warns
    for veh in vehs:
        if not dt_auto:
            _vehicle_frequency_check(veh, s, where, warns, cache)
    for sec, v in sections:
        kmh = v.speed_ms() * 3.6 if (v.speed or v.speed_kmh) else 0.0
        if kmh > PLAUSIBLE_SPEED_KMH:
            key = "speed_kmh" if v.speed_kmh is not None else "speed"
            warns.append(("speed", f"{where}: {sec}.{key}: {kmh:.4g} km/h is above "
                          f"{PLAUSIBLE_SPEED_KMH:g} km/h, faster than road traffic (is the "
                          f"unit right? speed is m/s, speed_kmh km/h)"))
    for sec, section in [("pavement", case.pavement), ("bridge", case.bridge)] + sections:
        msgs = implausible_values(sec, section)
        if msgs:  # one warning per section (WARNING_KEYS), naming each value
            key = "plausible_" + ("vehicle" if sec.startswith(("traffic", "stream"))
                                  else sec)
            warns.append((key, f"{where}: " + "; ".join(msgs)))
    for msg in dma_warnings(case.pavement, base_dir):
        warns.append(("dma", f"{where}: {msg}"))
    prof = _cached_profile(case, base_dir)
    if prof is not None and np.abs(prof.r).max() > PLAUSIBLE_PROFILE_ELEVATION:
        warns.append(("profile", f"{where}: roughness.profile_file: elevations up to "
                      f"{np.abs(prof.r).max():.3g} m; road profiles are millimetres to "
                      f"centimetres (is the file in mm? the column is metres)"))
    return errors, warns


PLAUSIBLE_SPEED_KMH = 200.0

# Values beyond these are most likely in another unit or off by powers of ten: a warning
# (a study may go there on purpose), as for the speed. key -> (low, high, unit, what it
# usually is). K_p and C_p: the VPBI study's 1.27e10 N/m^3 and 5e7 N s/m^3, layer-derived
# K_p 1e9 to 1e11; the masses and springs of road vehicles, cars to trucks (Cebon 1999);
# decks from footbridges to box girders.
PLAUSIBLE = {
    "stiffness": (1e8, 1e12, "N/m^3", "K_p of asphalt on a deck is about 1e9 to 1e11 N/m^3, "
                  "per unit contact area"),
    "damping": (0.0, 1e10, "N s/m^3", "C_p of asphalt is about 1e6 to 1e8 N s/m^3, per unit "
                "contact area"),
    "body_mass": (50.0, 1e5, "kg", "a vehicle body is about 200 kg to 40 t"),
    "axle_mass": (10.0, 1e4, "kg", "an axle (unsprung mass) is about 30 kg to 2 t"),
    "mass": (10.0, 1e5, "kg", "a body or axle is about 30 kg to 40 t"),
    "suspension_stiffness": (1e3, 1e8, "N/m", "a suspension is about 1e4 to 1e7 N/m"),
    "tire_stiffness": (1e4, 1e9, "N/m", "a tyre is about 1e5 to 1e7 N/m"),
    "acceleration": (-10.0, 5.0, "m/s^2", "tyre grip limits braking to about 8 m/s^2 "
                     "(0.8 g) on dry asphalt, and a laden truck speeds up at under 2 m/s^2"),
    "mass_per_length": (100.0, 1e6, "kg/m", "a deck is about 1 to 100 t/m"),
    "flexural_rigidity": (1e7, 1e14, "N m^2", "a deck's EI is about 1e8 to 1e13 N m^2"),
}
PLAUSIBLE_SECTIONS = {"pavement": ("stiffness", "damping"),
                      "bridge": ("mass_per_length", "flexural_rigidity")}


def implausible_values(sec: str, section) -> list[str]:
    """'key.path: value unit is below/above bound; what it usually is' for each value of a
    [pavement], [bridge], [vehicle] or [[traffic]] section (with its bodies and axles)
    outside PLAUSIBLE (the keys plausible_keys names)."""
    return _outside(sec, section, plausible_keys(sec, section)) + _parts_outside(sec, section)


def _parts_outside(sec: str, section) -> list[str]:
    """implausible_values of a vehicle's bodies and axles ([] for another section)."""
    found = []
    if sec.split("[")[0] not in PLAUSIBLE_SECTIONS:
        for part in ("bodies", "axles"):
            for i, item in enumerate(getattr(section, part, None) or []):
                found += _outside(f"{sec}.{part}[{i}]", item,
                                  ("mass", "suspension_stiffness", "tire_stiffness"))
    return found


def plausible_keys(sec: str, section) -> tuple:
    """The keys of a section's own table that implausible_values checks: none on a
    pavement with layers (dma_warnings checks its data) or a rigid one (no K_p, C_p)."""
    names = PLAUSIBLE_SECTIONS.get(sec.split("[")[0], None)
    if sec == "pavement" and (getattr(section, "model", "") == "rigid"
                              or getattr(section, "material", None) is not None):
        return ()
    return names if names is not None else VEHICLE_PLAUSIBLE


VEHICLE_PLAUSIBLE = ("body_mass", "axle_mass", "suspension_stiffness", "tire_stiffness",
                     "acceleration")


def implausible_mask(study, sec: str, var: np.ndarray) -> np.ndarray:
    """Whether implausible_values finds a value of section ``sec`` at each of its variants
    ``var``. Where the axes on it set numbers of its own table only, every variant shares
    the rest of the first one's, and the swept numbers are compared with their bounds as
    columns; else one section at a time."""
    keys = study.numeric_leaves(sec)
    if keys is None:
        return _by(var, {u: bool(implausible_values(sec, study.section(sec, u)))
                         for u in np.unique(var).tolist()}, bool)
    first = study.section(sec, 0)
    checked = plausible_keys(sec, first)
    rest = [k for k in checked if k not in keys]
    bad = np.full(var.shape, bool(_outside(sec, first, rest) or _parts_outside(sec, first)))
    for key in (k for k in keys if k in checked):
        lo, hi = PLAUSIBLE[key][:2]
        x = study.leaf_values(sec, key, var)
        bad |= ~((lo <= x) & (x <= hi))
    return bad


def _outside(where: str, table, names) -> list[str]:
    out = []
    for name in names:
        value = getattr(table, name, None)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        lo, hi, unit, usual = PLAUSIBLE[name]
        if lo <= value <= hi:
            continue
        side, bound = ("below", lo) if value < lo else ("above", hi)
        out.append(f"{where}.{name}: {value:.4g} {unit} is {side} {bound:.3g} {unit}; {usual} "
                   f"(is the unit right?)")
    return out

# The slowest part of the response to a load crossing a span is the half sine of its
# first mode's shape, half a period per crossing. The checks on the bridge's modes allow
# T/2 and advise T/10 of a mode; for the crossing the bound is set at 10 steps (20 a
# period of that half sine; sampled so, its peak is within 1 - cos(pi/20) = 1.2 %). A
# step longer than that is no dynamic analysis at all: dt = 1e308 s ran one step, status
# "ok" and a DAF of 0, the deck seen at the two ends of the crossing.
MIN_CROSSING_STEPS = 10


def shortest_span(bridge) -> float:
    """[m] of the bridge's shortest span: an FE beam's spans, a modes file's supports, else
    the whole length (a simple span)."""
    spans = getattr(bridge, "spans", None)
    if spans:
        return float(min(spans))
    supports = getattr(bridge, "supports", None)
    if isinstance(supports, np.ndarray) and supports.size >= 2:
        gaps = np.diff(np.sort(supports))
        gaps = gaps[gaps > 0]
        if gaps.size:
            return float(gaps.min())
    return float(bridge.length)


def _crossing_errors(case: Case, bridge, dt: float, T: float, where: str) -> list:
    """An error where a given dt leaves fewer than MIN_CROSSING_STEPS steps for the fastest
    vehicle to cross the shortest span (see MIN_CROSSING_STEPS: why 10)."""
    sections = vehicle_sections(case)
    speeds = [(v.speed_ms(), sec) for sec, v in sections if (v.speed or v.speed_kmh)]
    if not speeds:
        return []
    v, sec = max(speeds, key=lambda item: item[0])
    span = shortest_span(bridge)
    crossing = span / v
    if not v > 0 or dt * MIN_CROSSING_STEPS <= crossing:
        return []
    longest = crossing / MIN_CROSSING_STEPS
    return [f"{where}: solver.dt: {dt:g} s is longer than 1/{MIN_CROSSING_STEPS} of the "
            f"{crossing:.3g} s in which {sec} crosses the {span:g} m span at {v:.4g} m/s "
            f"({crossing / dt:.3g} steps a crossing): the deck would feel the load at a few "
            f"positions or none; allowed: dt <= {longest:.3g} s (at least "
            f"{MIN_CROSSING_STEPS} steps per crossing; T/10 of the highest bridge mode, "
            f"{T / 10:.3g} s, is advised), or solver.dt = \"auto\""]


def _vehicle_frequency_check(veh, s, where, warns, cache: dict | None = None):
    """A warning when a given dt does not follow the vehicle's own roots. Under a
    dissipative scheme (generalized_alpha, rho_inf < 1) a root above the Nyquist frequency
    1/(2 dt), the stiff contact plate's, is damped away by design; only a partly resolved
    one, between 1/(10 dt) and 1/(2 dt), carries a visible period error. ``cache``: the
    last vehicle's rates are kept, for the next grid point's equal vehicle (a sweep of
    speeds or spans has one; a vehicle sweep gains nothing, and keeps one entry)."""
    key = vehicle_key(veh) if cache is not None else None
    last = cache.get("vehicle-rates") if key is not None else None
    if last is not None and last[0] == key:
        rates = last[1]
    else:
        rates = _vehicle_rates(veh)
        if key is not None:
            cache["vehicle-rates"] = (key, rates)
    if s.scheme == "generalized_alpha" and s.rho_inf < 1.0:
        rates = rates[rates < 1 / (2 * s.dt)]
    f_max = float(rates.max(initial=0.0))
    if f_max > 0 and s.dt > 1 / (10 * f_max):
        warns.append(("dt_vehicle", f"{where}: solver.dt = {s.dt:g} s does not resolve "
                      f"the vehicle/pavement frequency {f_max:.4g} Hz (dt <= "
                      f"{1 / (10 * f_max):.3g} s would, or solver.dt = \"auto\"); it is "
                      f"integrated with a visible period error"))


# ------------------------------------------------------------ a grid's points, checked

def scalar_point(study, g: int):
    """(resolved case, errors, (key, warning) pairs) of grid point g by the scalar path:
    its case validated whole, its "auto" keys resolved (study/build.resolve_auto), its
    physics checked; raises CaseError where the case or its resolution fails."""
    from .build import point_case, resolve_auto
    from .readers import check_bridge_inputs

    cols, sets = study.grid.point(g)
    where = study.where(g)
    pc = point_case(study.raw, sets, where)
    check_bridge_inputs(pc, study.base_dir, where)
    try:
        pc = resolve_auto(pc, study.base_dir, study.cache)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise CaseError(f"{where}: cannot resolve solver.dt / bridge.modes = \"auto\": "
                        f"{exc}") from None
    dt_auto = study.case.solver.dt == "auto" and "solver.dt" not in sets
    errs, warns = physics_checks(pc, where, study.cache, study.base_dir, dt_auto=dt_auto)
    return pc, errs, warns


def scalar_check(study, g: int, force: bool) -> None:
    """Raise the CaseError grid point g earns by the scalar path, if any: its schema, its
    resolution, its physics, its step count."""
    from .build import build_scenario

    pc, errs, _ = scalar_point(study, g)
    if errs:
        raise CaseError("\n".join(errs))
    where = study.where(g)
    sc = build_scenario(pc, 0, study.base_dir, study.cache, with_profile=False)
    check_countable_steps(sc, where)
    _check_limit("steps_per_scenario", sc.n_steps, force, where,
                 f"{sc.exit_time + pc.solver.free_vibration:.4g} s simulated at "
                 f"dt = {pc.solver.dt:g} s")


def point_warning(study, g: int, key: str) -> str:
    """The message of warning ``key`` at grid point g, by the scalar path."""
    from .build import build_scenario

    pc, _, warns = scalar_point(study, g)
    where = study.where(g)
    if key == "real":
        return (f"{where}: roughness.realizations = {pc.roughness.realizations} on a smooth "
                f"road gives identical results")
    if key == "road":
        sc = build_scenario(pc, 0, study.base_dir, study.cache, with_profile=False)
        return _road_warning(pc, sc, where)
    return next(msg for k, msg in warns if k == key)


WARNING_KEYS = ("real", "dt_bridge", "dt_vehicle", "speed", "plausible_pavement",
                "plausible_bridge", "plausible_vehicle", "dma", "profile", "road")


def screen(study, rec, step_limit: float | None):
    """(points with an error, [(warning key, points with it, weight or None)]) of a set of
    records, in columns: the conditions of physics_checks, check_countable_steps and the
    steps_per_scenario limit (None: --force), and the plan's warnings (WARNING_KEYS
    order). The messages are the scalar path's (scalar_check, point_warning)."""
    from .points import _per_unique, bridge_facts

    n = len(rec)
    g = rec.g
    var = rec.var
    rough = {v: study.section("roughness", v) for v in np.unique(var["roughness"]).tolist()}
    # (a stream draws its vehicles anew for each realisation, on any road)
    real = _by(var["roughness"], {v: r.realizations > 1 and r.class_ == "smooth" and
                                  r.profile_file is None and study.case.stream is None
                                  for v, r in rough.items()}, bool)
    if rec.warnings is not None:  # [[traffic]]: checked point by point already
        masks = {k: np.array([any(key == k for key, _ in w) for w in rec.warnings],
                             dtype=bool) for k in WARNING_KEYS}
        masks["real"] = real
        masks["road"] = _road_mask(rec, rough, var["roughness"])
        bad = ~(rec.steps_float <= MAX_COUNTABLE_STEPS)
        if step_limit is not None:
            bad |= rec.n_steps > step_limit
        return bad, [(k, masks[k], None) for k in WARNING_KEYS]
    bv, sv, ov, pv = var["bridge"], var["solver"], var["output"], var["pavement"]
    sol = {v: study.section("solver", v) for v in np.unique(sv).tolist()}

    facts, inv = _per_unique(np.stack([bv, rec.modes], 1),
                             lambda b, m: bridge_facts(study, b, m), g,
                             study.memo("bridge-facts"))
    omega_max, short, length = (np.array([f[k] for f in facts])[inv] for k in range(3))
    with np.errstate(all="ignore"):
        bad = ~(np.isfinite(omega_max) & (omega_max > 0))
        T = 2 * math.pi / omega_max
        stable = _by(sv, {v: _unconditionally_stable(s) for v, s in sol.items()}, bool)
        dt_auto = rec.auto["solver.dt"]
        dt, v = rec.dt, rec.speed
        crossing = short / v
        bad |= ~dt_auto & (v > 0) & ~(dt * MIN_CROSSING_STEPS <= crossing)
        over = dt > T / 2
        bad |= over & ~stable
        points = {o: study.section("output", o).points or [] for o in np.unique(ov).tolist()}
        for o, xs in points.items():
            at = ov == o
            for x in xs:
                bad[at] |= ~((0 < x) & (x < length[at]))
        bad |= ~(rec.steps_float <= MAX_COUNTABLE_STEPS)
        if step_limit is not None:
            bad |= rec.n_steps > step_limit
        dt_bridge = ~dt_auto & (dt > T / 10)
        dt_vehicle = np.zeros(n, dtype=bool)
        if (~dt_auto).any():
            at = np.flatnonzero(~dt_auto)
            hits, inv = _per_unique(np.stack([rec.vehicle[at].astype(float),
                                              sv[at].astype(float), dt[at]], 1),
                                    lambda u, s, d: _vehicle_unresolved(
                                        study.facts(int(u)).rates, sol[int(s)], d), g[at],
                                    study.memo("dt-vehicle"))
            dt_vehicle[at] = np.asarray(hits, dtype=bool)[inv]
        speed = v * 3.6 > PLAUSIBLE_SPEED_KMH
    plausible = {sec: implausible_mask(study, sec, var[sec])
                 for sec in ("pavement", "bridge", "vehicle")}
    memo = study.memo("dma")
    dma = _by(pv, {p: memo[p] if p in memo else memo.setdefault(p, len(dma_warnings(
        study.section("pavement", p), study.base_dir))) for p in np.unique(pv).tolist()},
        np.int64)
    profile = _by(var["roughness"], {r: _implausible_profile(study, r) for r in rough}, bool)
    warns = [("real", real, None), ("dt_bridge", dt_bridge, None),
             ("dt_vehicle", dt_vehicle, None), ("speed", speed, None),
             *[(f"plausible_{sec}", m, None) for sec, m in plausible.items()],
             ("dma", dma > 0, dma), ("profile", profile, None),
             ("road", _road_mask(rec, rough, var["roughness"]), None)]
    return bad, warns


def _by(keys: np.ndarray, table: dict, dtype) -> np.ndarray:
    """table[k] for each variant number k of keys."""
    out = np.zeros(max(table, default=-1) + 1, dtype=dtype)
    out[list(table)] = list(table.values())
    return out[keys]


def _vehicle_unresolved(rates: np.ndarray, s, dt: float) -> bool:
    """_vehicle_frequency_check's condition: a root the given dt does not follow."""
    if s.scheme == "generalized_alpha" and s.rho_inf < 1.0:
        rates = rates[rates < 1 / (2 * dt)]
    f_max = float(rates.max(initial=0.0))
    return bool(f_max > 0 and dt > 1 / (10 * f_max))


def _implausible_profile(study, rv: int) -> bool:
    prof = _cached_profile(study.case_at({"roughness": rv}), study.base_dir)
    return prof is not None and bool(np.abs(prof.r).max() > PLAUSIBLE_PROFILE_ELEVATION)


def _road_mask(rec, rough: dict, rv: np.ndarray) -> np.ndarray:
    """_road_warning's condition: a generated road shorter than the scenario drives."""
    period = {v: (road_period(r.n_min) if r.class_ != "smooth" and r.profile_file is None
                  else math.inf) for v, r in rough.items()}
    return rec.x_hi - rec.x_lo + 2.0 > _by(rv, period, float)
