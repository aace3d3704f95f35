"""Case -> core objects: one grid point's case becomes a core Scenario (bridge, vehicle,
road, solver settings); "auto" keys are resolved here (docs/theory.md "Resolution by
default"); the resolved case is serialised for the results folder."""

from __future__ import annotations

import copy
import functools
import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..core.resolution import (
    MAX_MODES,
    MIN_MODES,
    auto_dt,
    auto_runup,
    mode_cap,
    road_frequency,
    vehicle_roots,
)
from ..core.kinematics import top_speed
from ..core.roughness import iso8608_profile
from ..core.scenario import Scenario, acceleration_cutoff
from ..core.traffic import TrafficVehicle, traffic_scenario
from ..core.vehicles import RIGID, SPRING
from .grid import FILE_AXES, build_grid, set_path
from .models import BRIDGE_MODELS, PAVEMENT_MODELS, VEHICLE_MODELS
from .models.settings import MOTION_KEYS
from .readers import _absolute, _cached_profile, load_profile_file
from .schema import Case, LoadedCase, validate_dict


class BoundedCache:
    """The mapping build_scenario and its helpers keep what they build in, for a whole
    grid (run/plan.py checks every point in one pass): a dict that holds, per kind of
    entry (a key's first item: "bridge", "vehicle", "rates", "file"), only the LIMITS[kind]
    (else DEFAULT_LIMIT) most recently used entries. Entries are keyed by what they are
    built from, so an axis an entry does not depend on adds none (a speed sweep has one
    vehicle), and one it depends on at most the bound: a sweep of 10⁶ K_p values kept 10⁶
    vehicles to the end of planning (3.18 GB). A grid whose points cycle through more
    values than the bound builds them again, as if there were no cache; FE bridges (an
    eigen-solve each, up to some MB) have the smaller bound."""

    LIMITS = {"bridge": 64}
    DEFAULT_LIMIT = 1024

    def __init__(self):
        self._kinds: dict = {}

    @staticmethod
    def _kind(key):
        return key[0] if isinstance(key, tuple) and key else key

    def _entries(self, key) -> OrderedDict:
        return self._kinds.setdefault(self._kind(key), OrderedDict())

    def limit(self, kind) -> int:
        return self.LIMITS.get(kind, self.DEFAULT_LIMIT)

    def __contains__(self, key) -> bool:
        return key in self._kinds.get(self._kind(key), ())

    def __getitem__(self, key):
        entries = self._kinds.get(self._kind(key))
        if entries is None:
            raise KeyError(key)
        value = entries[key]
        entries.move_to_end(key)
        return value

    def __setitem__(self, key, value) -> None:
        entries = self._entries(key)
        entries[key] = value
        entries.move_to_end(key)
        while len(entries) > self.limit(self._kind(key)):
            entries.popitem(last=False)

    def get(self, key, default=None):
        return self[key] if key in self else default

    def setdefault(self, key, default):
        if key not in self:
            self[key] = default
        return self[key]

    def __len__(self) -> int:
        return sum(len(e) for e in self._kinds.values())

    def sizes(self) -> dict:
        """{kind: entries held}."""
        return {kind: len(e) for kind, e in self._kinds.items()}


def point_case(base_raw: dict, sets: dict, file: str) -> Case:
    raw = copy_tree(base_raw)
    for path, val in sets.items():
        set_path(raw, path, val)
    return validate_dict(raw, file)


_ATOMS = (str, int, float, bool, type(None))


def copy_tree(raw):
    """copy.deepcopy of a case's raw tables (dicts, lists and TOML's scalars), about five
    times faster (one per grid point of a batch and of the plan); anything else inside
    goes through copy.deepcopy."""
    if type(raw) is dict:
        return {k: copy_tree(v) for k, v in raw.items()}
    if type(raw) is list:
        return [copy_tree(v) for v in raw]
    if type(raw) in _ATOMS:
        return raw
    return copy.deepcopy(raw)


def resolved_base(loaded: LoadedCase) -> dict:
    raw = copy.deepcopy(loaded.raw)
    raw.pop("sweep", None)
    return raw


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
        probe = _probe_bridge(case, cache, base_dir)
        f_acc = acceleration_cutoff(probe.omega)
        forcing = _forcing_frequency(case, f_acc, base_dir, cache)
    if b.modes == "auto":
        n = _modes_below(probe, 2 * math.pi * mode_cap(f_acc, forcing))
        case = case.model_copy(update={"bridge": b.model_copy(update={"modes": n})})
    if s.dt == "auto":
        f_max = forcing
        top = float(bridge_cached(case, cache, base_dir).omega.max()) / (2 * math.pi)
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


def _probe_bridge(case: Case, cache: dict, base_dir: Path):
    """The bridge with MIN_MODES modes (its f₁..f₃ fix the acceleration cut-off)."""
    b = case.bridge.model_copy(update={"modes": MIN_MODES})
    return bridge_cached(case.model_copy(update={"bridge": b}), cache, base_dir)


def _modes_below(probe, omega_cap: float) -> int:
    """Modes at or below omega_cap [rad/s], within [MIN_MODES, MAX_MODES] and what the FE
    model has."""
    n = probe.count_modes_below(omega_cap)
    top = min(MAX_MODES, probe.max_modes)
    return int(min(max(n, MIN_MODES), top))


def _vehicles_info(case: Case, base_dir: Path, cache: dict) -> list:
    """Per vehicle section: (its highest speed [m/s] over the run (top_speed), its roots'
    rates [Hz] (vehicle_rates), has a rigid contact, shortest patch [m], its roots λ
    [1/s])."""
    out = []
    for v, scale in _resolution_vehicles(case):
        # keyed like vehicle_cached: what the vehicle is built from, its speed left out
        # (appended below), so a speed sweep computes the roots once
        key = ("rates", *_vehicle_key(case, v, base_dir), scale)
        if key not in cache:
            veh = (vehicle_from(case, v, base_dir) if several_vehicles(case)
                   else vehicle_cached(case, base_dir, cache))
            if scale != 1.0:
                from .stream import scaled

                veh = scaled(veh, scale, plate_mass(case))
            roots = _vehicle_roots(veh)
            # a moving force (no DOF, no mass) neither feels the road nor the deck's motion
            feels = veh.n_dof > 0 or any(c.mass > 0 for c in veh.contacts)
            cache[key] = (np.abs(roots) / (2 * math.pi),
                          any(c.kind == RIGID and c.mass > 0 for c in veh.contacts),
                          min((c.length for c in veh.contacts), default=0.0) if feels
                          else None, roots)
        out.append((_top_speed(case, v, base_dir, cache), *cache[key]))
    return out


def _top_speed(case: Case, v, base_dir: Path, cache: dict) -> float:
    """The highest speed [m/s] of vehicle section v over its crossing: its speed, or where
    it speeds up, the speed it has when its last patch leaves the deck (the step, the
    run-up and the road's resolution follow it: docs/theory.md "Variable speed")."""
    if v.acceleration <= 0.0:
        return v.speed_ms()
    veh = (vehicle_from(case, v, base_dir) if several_vehicles(case)
           else vehicle_cached(case, base_dir, cache))
    span = _probe_bridge(case, cache, base_dir).length
    travel = max(span - v.brake_at, 0.0) + veh.length + veh.contacts[0].length
    return top_speed(v.speed_ms(), v.acceleration, travel)


def several_vehicles(case: Case) -> bool:
    """Whether a scenario of the case holds several vehicles ([[traffic]] or [stream]):
    resolved point by point (study/points.resolve_each), not in columns."""
    return case.traffic is not None or case.stream is not None


def vehicle_sections(case: Case) -> list:
    """(key path, vehicle settings with a speed) of each vehicle the case's resolution and
    checks consider: [vehicle], each [[traffic]] entry, or each [[stream.mix]] entry at the
    highest speed it can draw (the step, the modes and the run-up of every realisation
    follow from them: study/stream.py)."""
    if case.traffic:
        return [(f"traffic[{i}]", v) for i, v in enumerate(case.traffic)]
    if case.stream is not None:
        from .stream import case_spec

        return [(f"stream.mix[{j}]", m.vehicle.model_copy(
                    update={"speed": None, "speed_kmh": m.top_speed_kmh()}))
                for j, m in enumerate(case_spec(case.stream).mix)]
    return [("vehicle", case.vehicle)]


def _resolution_vehicles(case: Case) -> list:
    """(vehicle settings with a speed, weight scale) of the vehicles the step, the modes
    and the run-up follow: vehicle_sections, a stream's mix entries at both ends of their
    weight scales (a lighter vehicle's roots are faster, a heavier one's decay slower)."""
    if case.stream is None:
        return [(v, 1.0) for _, v in vehicle_sections(case)]
    from .stream import case_spec

    ends = [m.weight_ends() for m in case_spec(case.stream).mix]
    return [(v, w) for (_, v), scales in zip(vehicle_sections(case), ends) for w in scales]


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
    """Highest wavenumber [cycle/m] of the road: n_max of a generated road, 1/(2 l) of a
    profile file with l the median length of its straight pieces (Profile.feature_length:
    what the polyline is, not how densely it was written), 0 on a smooth road."""
    rough = case.roughness
    if rough.profile_file is not None:
        prof = _cached_profile(case, base_dir)
        if prof is None:
            return 0.0
        return 0.5 / prof.feature_length()
    return 0.0 if rough.class_ == "smooth" else rough.n_max


def bridge_from(case: Case, base_dir: Path):
    """The bridge of [bridge], built by its model's builder (study/models/bridges; data
    files relative to base_dir)."""
    b = case.bridge
    return BRIDGE_MODELS[b.model].build(b, base_dir)


def vehicle_from(case: Case, v=None, base_dir: Path = Path(".")):
    """The vehicle of [vehicle] (or the given [[traffic]] entry) on the case's pavement,
    each built by its model's builder (study/models; base_dir locates the pavement's DMA
    files)."""
    v, p = v or case.vehicle, case.pavement
    return VEHICLE_MODELS[v.model].build(v, PAVEMENT_MODELS[p.model].build(p, base_dir))


def vehicle_cached(case: Case, base_dir: Path, cache: dict):
    """vehicle_from(case) shared between the grid points of a batch that differ only in what
    the vehicle does not depend on (its speed, the bridge, the road): one object, built once
    (about 0.1 ms a point), whose solve()-side work (core/solver._sharing_vehicles) is then
    done once too. The key is what the vehicle is built from: the [vehicle] and [pavement]
    keys as given (exclude_unset: a preset's part keeps its own value unless a key is set,
    so the keys set are part of what a vehicle is), and the folder its DMA files are in.
    The speed is left out: a vehicle model (study/models/vehicles) is built from
    everything of [vehicle] but its speed, which the Scenario carries."""
    key = ("vehicle", *_vehicle_key(case, case.vehicle, base_dir))
    if key not in cache:
        cache[key] = vehicle_from(case, None, base_dir)
    return cache[key]


def _vehicle_key(case: Case, v, base_dir: Path) -> tuple:
    """What vehicle_from(case, v) is built from (vehicle_cached: why exclude_unset, why
    not the speed)."""
    return (str(base_dir),
            v.model_dump_json(exclude_unset=True, exclude=MOTION_KEYS),
            case.pavement.model_dump_json(exclude_unset=True))


def build_scenario(case: Case, realization: int, base_dir: Path, cache: dict,
                   with_profile: bool = True) -> Scenario:
    case = resolve_auto(case, base_dir, cache)  # a no-op on a resolved case
    s, o = case.solver, case.output
    bridge = bridge_cached(case, cache, base_dir)
    pts, labels = output_points(case, bridge)
    fatigue = case.fatigue.curve() if case.fatigue is not None else None
    if several_vehicles(case):
        items = (traffic_items(case, base_dir) if case.traffic else
                 stream_items(case, realization, base_dir, cache))
        sc = traffic_scenario(bridge, items, dt=s.dt,
                              unilateral=s.contact == "unilateral",
                              **s.integrator(), approach_length=s.approach_length,
                              free_vibration=s.free_vibration, record_history=o.histories,
                              metrics=tuple(o.metrics), decimate=o.decimate,
                              fatigue=fatigue, output_points=pts, output_labels=labels)
    else:
        v = case.vehicle
        sc = Scenario(bridge, vehicle_cached(case, base_dir, cache), v.speed_ms(),
                      None, s.dt, approach_length=s.approach_length,
                      acceleration=v.acceleration, brake_at=v.brake_at,
                      unilateral=s.contact == "unilateral",
                      free_vibration=s.free_vibration, output_points=pts,
                      output_labels=labels, record_history=o.histories,
                      metrics=tuple(o.metrics), decimate=o.decimate, fatigue=fatigue,
                      **s.integrator())
    if not with_profile:
        return sc
    return with_road(case, sc, realization, base_dir, cache)


def with_road(case: Case, sc: Scenario, realization: int, base_dir: Path,
              cache: dict) -> Scenario:
    """The scenario on its road: realisation ``realization`` of the case's roughness (a
    profile file, a smooth road, or an ISO 8608 road over the scenario's own window)."""
    rough = case.roughness
    if rough.profile_file is not None:
        p = Path(rough.profile_file)
        p = p if p.is_absolute() else base_dir / p
        key = ("file", str(p))
        if key not in cache:
            cache[key] = load_profile_file(p)
        return sc.on_road(cache[key])
    iso = iso_road(case, realization)
    if iso is None:  # smooth
        return sc
    lo, hi = sc.x_range()
    # the window is the scenario's own, rounded out to whole ROAD_BLOCKs (never widened for
    # another scenario of the batch), so its road samples and their running integral do not
    # depend on batch composition; scenarios with the same rounded window share one Profile
    lo = math.floor((lo - 1.0) / ROAD_BLOCK) * ROAD_BLOCK
    hi = math.ceil((hi + 1.0) / ROAD_BLOCK) * ROAD_BLOCK
    return sc.on_road(_road(*iso, lo, hi))


def iso_road(case: Case, realization: int):
    """(class, seed, realization, n_min, n_max) of the case's generated ISO 8608 road, or
    None where it reads a profile file or is smooth: the roads with_road cuts windows from,
    and the periods run/solve has made beforehand (roughness.prefetch_periods)."""
    rough = case.roughness
    if rough.profile_file is not None or rough.class_ == "smooth":
        return None
    return (rough.class_, rough.seed, realization, rough.n_min, rough.n_max)


@functools.lru_cache(maxsize=32)
def _road(road_class: str, seed: int, realization: int, n_min: float, n_max: float,
          lo: float, hi: float):
    """One realisation's road over a window, kept across the batches of a process (the
    next batch's grid points mostly ask for the same windows; a Profile is read-only)."""
    return iso8608_profile(road_class, seed, lo, hi, n_min, n_max, realization=realization)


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
                                        v.entry_offset + j * (veh.length + v.gap),
                                        v.acceleration, v.brake_at))
    return items


def stream_items(case: Case, realization: int, base_dir: Path, cache: dict) -> list:
    """Realisation ``realization`` of the case's [stream] as TrafficVehicle (study/stream:
    the draw, each vehicle its mix entry's scaled by its weight)."""
    from .stream import case_spec, draw, items_of, stream_rng

    spec = case_spec(case.stream)
    return items_of(draw(spec, stream_rng(spec.seed, realization)),
                    mix_vehicles(case, base_dir, cache), plate_mass(case),
                    [(m.vehicle.acceleration, m.vehicle.brake_at) for m in case.stream.mix])


def mix_vehicles(case: Case, base_dir: Path, cache: dict) -> list:
    """The vehicle of each [[stream.mix]] entry on the case's pavement (unscaled), kept
    in ``cache`` by what it is built from."""
    out = []
    for m in case.stream.mix:
        key = ("vehicle", *_vehicle_key(case, m.vehicle, base_dir))
        if key not in cache:
            cache[key] = vehicle_from(case, m.vehicle, base_dir)
        out.append(cache[key])
    return out


def plate_mass(case: Case) -> float:
    """The mass [kg] of the pavement's contact plate under each tyre, as the pavement
    passes it to the vehicle builders (a rigid pavement has none: study/stream.scaled
    then leaves no mass out). Read from the settings, not built: building a pavement from
    its layers runs the RPAP characterisation."""
    return float(case.pavement.resolved_contact_mass())


def point_label(x: float) -> str:
    """Column-safe label of an output point: 12.5 m -> 'x12p5' (12 significant digits, so
    two points a user gives apart have two labels)."""
    return "x" + f"{x:.12g}".replace(".", "p").replace("-", "m")


def output_points(case: Case, bridge):
    """(points, labels): the bridge's default points (mid-span first) then output.points;
    (None, None) when no extra points are asked for."""
    extra = case.output.points
    if not extra:
        return None, None
    pts = [float(p) for p in bridge.default_output_points()]
    labels = list(bridge.output_labels())
    for x in extra:
        if not any(abs(x - p) < 1e-9 * bridge.length for p in pts):
            pts.append(float(x))
            labels.append(point_label(x))
    return tuple(pts), tuple(labels)


def bridge_cached(case: Case, cache: dict, base_dir: Path):
    """FE models (a damaged simple span is one) cost an eigen-solve and a modes file a read
    and its splines: reuse them between scenarios of a batch (a closed form is cheaper to
    build than to keep: BridgeSettings.cheap_to_build)."""
    b = case.bridge
    if b.cheap_to_build():
        return bridge_from(case, base_dir)
    key = ("bridge", str(base_dir), b.model_dump_json())
    if key not in cache:
        cache[key] = bridge_from(case, base_dir)
    return cache[key]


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
    # the resolved case lives in the results folder: keep its files findable
    for section, key in [("roughness", "profile_file")] + [tuple(name.split("."))
                                                          for name in FILE_AXES]:
        if key in data[section]:
            data[section][key] = _absolute(data[section][key], loaded.base_dir)
    # keys that do not apply are refused beside the ones that do: leave them out
    if several_vehicles(case):
        data.pop("vehicle", None)
    # a model the case chose by its keys or by default is named where it was before
    # models had settings of their own (a vehicle unless a preset chose it, a pavement;
    # a bridge where the case names it): a re-run and a --resume read the same case
    sections = [(BRIDGE_MODELS, case.bridge, data["bridge"]),
                (PAVEMENT_MODELS, case.pavement, data["pavement"])]
    sections += [(VEHICLE_MODELS, cfg, out) for cfg, out in
                 [(case.vehicle, data.get("vehicle"))]
                 + list(zip(case.traffic or [], data.get("traffic", []))) if out is not None]
    for registry, cfg, out in sections:
        if "model" not in cfg.model_fields_set and (
                not registry.names_default or registry.implied(out)):
            out.pop("model", None)
    # only the keys of the chosen integrator (the others are refused beside it)
    unused = (("newmark_gamma", "newmark_beta") if case.solver.scheme == "generalized_alpha"
              else ("rho_inf",))
    for k in unused:
        data["solver"].pop(k, None)
    data["sweep"] = resolved_sweep(loaded)
    if not data["sweep"]:
        data.pop("sweep")
    return data


def resolved_sweep(loaded: LoadedCase) -> dict:
    """The sweep with every axis as its list of values, in the case's order: a range table
    written as a table would come after the plain keys (TOML puts sub-tables last) and
    re-order the axes, and so the case_ids, of a re-run of case.toml."""
    sweep = dict(loaded.case.sweep)
    out = {"combine": sweep.pop("combine")} if "combine" in sweep else {}
    grid = build_grid(loaded.case, str(loaded.path))
    for name in sweep:
        axis = grid.axis(name)
        out[name] = [list(v) if len(v) > 1 else v[0] for v in axis.values]
        if name in FILE_AXES:  # the resolved case lives in the results folder
            out[name] = [_absolute(v, loaded.base_dir) for v in out[name]]
    return out
