"""Grid points -> core scenarios -> batches -> rows. No printing: progress goes out through
a callback; failures are recorded per scenario with their reason."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .case import AXLE_SCALARS, PLANAR_PRESETS, Case, CaseError, LoadedCase, validate_dict
from .core.fe_beam import ContinuousBeam
from .core.modes import SimplySupportedBeam
from .core.planar import PRESETS, custom_parts, planar_vehicle
from .core.responses import PEAK_UNITS
from .core.roughness import Profile, iso8608_profile
from .core.solver import Scenario, solve
from .core.traffic import TrafficVehicle, traffic_scenario
from .core.vehicles import moving_force, moving_mass, quarter_car, sprung_mass
from .grid import Grid, build_grid, set_path
from .material import pavement_coefficients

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
                       "status": "-"}
AXIS_UNITS = {"span": "m", "speed": "m/s", "speed_kmh": "km/h", "contact_length": "m",
              "contact_width": "m", "Kp": "N/m^3", "Cp": "N s/m^3"}
STEPS_PER_SECOND = 2.0e6  # rough throughput of this machine for the work estimate


# ------------------------------------------------------------------------- planning

@dataclass
class Plan:
    loaded: LoadedCase
    grid: Grid
    realizations: int
    base_raw: dict
    warnings: list = field(default_factory=list)
    total_steps: int = 0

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


def make_plan(loaded: LoadedCase) -> Plan:
    file = str(loaded.path)
    case = loaded.case
    grid = build_grid(case, file)
    base = resolved_base(loaded)
    plan = Plan(loaded, grid, case.roughness.realizations, base)
    warns = {}
    label = {}
    bridges: dict = {}
    for g, (cols, sets) in enumerate(grid.points()):
        where = f"{file}: sweep point {g} ({_fmt_cols(cols)})" if cols else file
        try:
            pc = point_case(base, sets, where)
        except CaseError as exc:
            raise CaseError(str(exc)) from None
        errs, w = physics_checks(pc, where, bridges, loaded.base_dir)
        if errs:
            raise CaseError("\n".join(errs))
        for key, msg in w:
            warns.setdefault(key, msg)
            label[key] = label.get(key, 0) + 1
        sc = build_scenario(pc, 0, loaded.base_dir, bridges, with_profile=False)
        plan.total_steps += sc.n_steps * plan.realizations
    _check_profile_file(case, loaded.base_dir, file)
    if plan.realizations > 1 and case.roughness.class_ == "smooth" and \
            case.roughness.profile_file is None:
        warns["real"] = (f"{file}: roughness.realizations = {plan.realizations} on a smooth "
                         f"road gives identical results")
        label["real"] = 1
    plan.warnings = [msg + (f" [{label[k]} grid points]" if label[k] > 1 else "")
                     for k, msg in warns.items()]
    return plan


def _fmt_cols(cols: dict) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                     for k, v in cols.items())


def bridge_from(case: Case):
    b = case.bridge
    if b.spans is not None:
        return ContinuousBeam(b.spans, b.ei(), b.mass_per_length, b.modes, b.damping_ratio,
                              b.elements_per_span, b.support_stiffness)
    return SimplySupportedBeam(b.span, b.ei(), b.mass_per_length, b.modes, b.damping_ratio)


def physics_checks(case: Case, where: str, cache: dict | None = None,
                   base_dir: Path = Path(".")):
    """Errors and (key, warning) pairs that no schema can express."""
    errors, warns = [], []
    b, s = case.bridge, case.solver
    N, L = b.modes, (b.span if b.spans is None else min(b.spans))
    try:
        omega_max = float(bridge_cached(case, {} if cache is None else cache).omega.max())
    except ValueError as exc:
        return [f"{where}: bridge: {exc}"], warns
    T = 2 * math.pi / omega_max
    if s.dt > T / 2:
        errors.append(
            f"{where}: solver.dt: {s.dt:g} s cannot sample bridge mode {N} (period {T:.3g} s "
            f"at span {L:g} m); allowed: dt <= {T / 2:.3g} s (T/2; T/10 = {T / 10:.3g} s is "
            f"recommended), or fewer bridge.modes")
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
        _vehicle_frequency_check(veh, s, where, warns)
    return errors, warns


def _vehicle_frequency_check(veh, s, where, warns):
    if veh.n_dof:
        K = veh.stiffness.copy()
        for c in veh.contacts:
            if c.kind == 0:
                K[c.dof, c.dof] += c.stiffness
        live = np.diag(veh.mass) > 0
        if live.any():
            # massless DOFs condensed out statically
            Kaa, Kab = K[np.ix_(live, live)], K[np.ix_(live, ~live)]
            Kbb = K[np.ix_(~live, ~live)]
            Kc = Kaa - Kab @ np.linalg.solve(Kbb, Kab.T) if (~live).any() else Kaa
            w2 = np.linalg.eigvals(np.linalg.solve(veh.mass[np.ix_(live, live)], Kc)).real
            f_max = math.sqrt(max(w2.max(), 0.0)) / (2 * math.pi)
            if f_max > 0 and s.dt > 1 / (10 * f_max):
                warns.append(("dt_vehicle", f"{where}: solver.dt = {s.dt:g} s does not resolve "
                              f"the highest vehicle/pavement frequency {f_max:.4g} Hz "
                              f"(dt <= {1 / (10 * f_max):.3g} s would); average-acceleration "
                              f"Newmark stays stable and treats it quasi-statically"))


def _check_profile_file(case: Case, base_dir: Path, file: str):
    pf = case.roughness.profile_file
    if pf is None:
        return
    p = (base_dir / pf) if not Path(pf).is_absolute() else Path(pf)
    if not p.exists():
        raise CaseError(f"{file}: roughness.profile_file: file not found: {p}")
    load_profile_file(p, file)


def load_profile_file(p: Path, file: str = "") -> Profile:
    try:
        data = np.loadtxt(p, delimiter=",", comments="#", ndmin=2)
    except ValueError:
        try:
            data = np.loadtxt(p, delimiter=",", comments="#", ndmin=2, skiprows=1)
        except ValueError as exc:
            raise CaseError(f"{file}: roughness.profile_file: {p}: expected two numeric CSV "
                            f"columns x [m], elevation [m] ({exc})") from None
    if data.shape[1] != 2 or data.shape[0] < 2:
        raise CaseError(f"{file}: roughness.profile_file: {p}: expected two CSV columns "
                        f"x [m], elevation [m] and at least two rows")
    try:
        return Profile(data[:, 0], data[:, 1])
    except ValueError as exc:
        raise CaseError(f"{file}: roughness.profile_file: {p}: {exc}") from None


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

        parts = custom_parts(base, dump(v.bodies), dump(v.axles), dump(v.hinges),
                             v.axle_overrides())
        return planar_vehicle(*parts, name=v.preset or "planar", **pav)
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
    s, o = case.solver, case.output
    bridge = bridge_cached(case, cache)
    pts, labels = output_points(case, bridge)
    if case.traffic:
        sc = traffic_scenario(bridge, traffic_items(case, base_dir), dt=s.dt, gamma=s.newmark_gamma,
                              beta=s.newmark_beta, approach_length=s.approach_length,
                              free_vibration=s.free_vibration, record_history=o.histories,
                              decimate=o.decimate, output_points=pts, output_labels=labels)
    else:
        sc = Scenario(bridge, vehicle_from(case, None, base_dir), case.vehicle.speed_ms(),
                      None, s.dt,
                      s.newmark_gamma, s.newmark_beta, s.approach_length, s.free_vibration,
                      output_points=pts, output_labels=labels,
                      record_history=o.histories, decimate=o.decimate)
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
    key = (rough.class_, rough.seed + realization, rough.n_min, rough.n_max)
    have = cache.get(key)
    if have is None or have.x[0] > lo or have.x[-1] < hi:
        # profiles are anchored at x = 0: a wider regeneration gives the same road
        lo2 = min(lo, have.x[0]) if have is not None else lo - 1.0
        hi2 = max(hi, have.x[-1]) if have is not None else hi + 1.0
        cache[key] = iso8608_profile(rough.class_, rough.seed + realization, lo2, hi2,
                                     rough.n_min, rough.n_max)
    return replace(sc, profile=cache[key])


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
    """Solve one batch. items: (case_id, realization, cols, sets). Returns (rows, hist df)."""
    cache: dict = {}
    scen, meta, rows = [], [], []
    for cid, r, cols, sets in items:
        row = {"case_id": cid, "realization": r,
               **{k: (v if isinstance(v, str) else float(v)) for k, v in cols.items()}}
        try:
            pc = point_case(base_raw, sets, file)
            sc = build_scenario(pc, r, Path(base_dir), cache)
        except (CaseError, ValueError) as exc:
            row.update({"speed": np.nan, "span": np.nan, "pavement_stiffness": np.nan,
                        "pavement_damping": np.nan, "status": f"failed: {exc}"})
            row.update({k: np.nan for k in PEAK_UNITS})
            rows.append(row)
            continue
        rigid = pc.pavement.model == "rigid"
        kp, cp = (np.nan, np.nan) if rigid else pavement_coefficients(pc.pavement, Path(base_dir))
        row.update({"speed": sc.speed, "span": sc.bridge.length, "pavement_stiffness": kp,
                    "pavement_damping": cp})
        scen.append(sc)
        meta.append(row)
        rows.append(row)
    hist = []
    if scen:
        results = solve(scen)
        for row, res in zip(meta, results):
            row["status"] = "ok" if res.ok else f"failed: {res.message}"
            row.update(res.peaks)
            if res.ok and res.history is not None:
                hist.append(_history_frame(row["case_id"], res))
    rows.sort(key=lambda r: r["case_id"])
    return rows, (pd.concat(hist, ignore_index=True) if hist else None)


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
    data["sweep"] = {k: v for k, v in loaded.case.sweep.items()}
    if not data["sweep"]:
        data.pop("sweep")
    return data

