"""The grid resolved once: one record per grid point, shared by the plan, the batches and
the summary rows.

A sweep axis sets keys of one case section ([vehicle], [pavement], [bridge], ...). A
section's *variant* is one combination of the values of the axes that set it: a speed ×
span × K_p × C_p grid of 20 000 points has 10 vehicle variants, 20 bridge variants and
100 pavement variants. Each variant is validated once, by the same schema rules as the
case file; each derived quantity is worked out once per distinct combination of what it
depends on (a bridge per bridge variant and mode count, a vehicle per vehicle and pavement
variant, a mode count per bridge and cap), and the formulas that combine them per point
(the run-up, the fastest forcing, the step, the kinematics) run on numpy columns.

The scalar path (study/build.resolve_auto, study/checks.physics_checks on one point's
case) is the reference these columns are tested against, and the home of the messages:
where a point fails a check or earns a warning, that path is run on the first such point
to say so in its words.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ValidationError

from ..core.resolution import MAX_MODES, MAX_RUNUP, MIN_MODES, RUNUP_BAND, RUNUP_DECAY, auto_dt
from ..core.scenario import Scenario, acceleration_cutoff
from ..core.vehicles import RIGID
from .build import (
    QUASI_STATIC_FACTOR,
    BoundedCache,
    _road_wavenumber,
    _unconditionally_stable,
    _vehicle_key,
    _vehicle_roots,
    bridge_cached,
    copy_tree,
    output_points,
    several_vehicles,
    vehicle_from,
)
from .grid import Grid, _path_kind, column_value, set_leaf, set_path
from .material import pavement_coefficients
from .models import BRIDGE_MODELS, PAVEMENT_MODELS, VEHICLE_MODELS
from .models.settings import MOTION_KEYS
from .schema import Case, CaseError, validate_dict, validate_section

# the model sections, validated by their model's class (schema.validate_section)
SECTION_MODELS = {"vehicle": VEHICLE_MODELS, "pavement": PAVEMENT_MODELS,
                  "bridge": BRIDGE_MODELS}

# the sections an axis can set, in the order a point's messages name them
SECTIONS = ("vehicle", "traffic", "stream", "pavement", "bridge", "roughness", "solver",
            "output")


def _summary_value(v):
    """An axis value as the summary stores it: text, or a float."""
    return v if isinstance(v, str) else float(v)


def section_of(path: str) -> str:
    """'bridge' of 'bridge.span', 'traffic' of 'traffic[1].speed_kmh'."""
    return path.split(".", 1)[0].split("[", 1)[0]


def format_axes(cols: dict) -> str:
    """'span=20, speed_kmh=90': a grid point's axis values for messages."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                     for k, v in cols.items())


class Study:
    """A case and its grid, factorised by section: the variants of each section validated
    on first use and kept, and the bridges and vehicles built from them. Cheap to make; a
    batch's process makes its own from the same case (study_for).

    What it keeps is bounded (LIMITS), so that an axis of 10⁶ K_p values plans in the
    memory of a small grid: past a bound the kept variants, or the vehicles, are dropped
    and built again when asked for. ``trim`` drops them between chunks of points; the
    vehicle numbers of records resolved before are then stale (a record names its vehicle
    by its variants, which stay valid)."""

    LIMITS = {"variants": 65_536, "vehicles": 4096, "bridges": 256}

    def __init__(self, case: Case, base_raw: dict, grid: Grid, file: str, base_dir: Path):
        self.case, self.raw, self.grid = case, base_raw, grid
        self.file, self.base_dir = file, Path(base_dir)
        self.shape = tuple(len(a.values) for a in grid.axes)
        # the axes vary in blocks (grid.blocks: one per axis of a product, one of a zip,
        # one of a sampling design); a section's variant is a combination of its blocks
        self.bshape = grid.block_sizes
        self.block_of = {a: b for b, block in enumerate(grid.blocks) for a in block}
        axes: dict = {}
        for k, a in enumerate(grid.axes):
            for s in dict.fromkeys(section_of(p) for p in a.paths):
                axes.setdefault(s, []).append(k)
        self.axes_of = {s: tuple(v) for s, v in axes.items()}
        self.blocks_of = {s: tuple(sorted({self.block_of[k] for k in v}))
                          for s, v in self.axes_of.items()}
        self._variants: dict = {}
        self._bridges: dict = {}  # (bridge variant, modes) -> bridge
        self._vehicles: dict = {}  # (vehicle variant, pavement variant) -> vehicle index
        self.vehicles: list = []  # distinct vehicle objects (by what they are built from)
        self._vehicle_index: dict = {}
        self._vehicle_facts: list = []
        self.cache = BoundedCache()  # what study/build keeps (FE bridges, profiles)
        self._columns = None  # the summary's axis columns: (axis, name, value per index)
        from .sample import ROAD

        road = [a for a in grid.axes[len(grid.axes) - grid.sample:] if a.name == ROAD]
        # a sampling design's road number per point (study/sample.py), None without
        self.road = np.array([v[0] for v in road[0].values], dtype=np.int64) if road else None
        # resolved point by point through the scalar path (resolve_each): [[traffic]],
        # [stream], and a vehicle whose speed changes (the columns' kinematics are constant-speed ones)
        self.pointwise = several_vehicles(case) or case.vehicle.acceleration != 0.0 or any(
            p.endswith(".acceleration") for a in grid.axes for p in a.paths)
        self._memo: dict = {}  # name -> {key: value} of resolve's per-distinct results

    def memo(self, name: str) -> dict:
        """The kept results of one per-distinct computation (bounded: cleared when full)."""
        got = self._memo.setdefault(name, {})
        if len(got) > 100_000:
            got.clear()
        return got

    # -- where a point sits in the grid ------------------------------------------------
    def indices(self, g: np.ndarray) -> np.ndarray:
        """(axes, len(g)) the index of each axis's value at grid points g."""
        g = np.asarray(g, dtype=np.int64)
        if not self.shape:
            return np.zeros((0, g.size), dtype=np.int64)
        if len(self.bshape) == 1:
            return np.broadcast_to(g.reshape(-1), (len(self.shape), g.size))
        digits = np.array(np.unravel_index(g, self.bshape), dtype=np.int64).reshape(
            len(self.bshape), g.size)
        return digits[[self.block_of[k] for k in range(len(self.shape))]]

    def variants(self, section: str, idx: np.ndarray) -> np.ndarray:
        """The variant of ``section`` at each point whose axis indices are ``idx``."""
        axes = self.axes_of.get(section)
        if not axes:
            return np.zeros(idx.shape[1], dtype=np.int64)
        blocks = self.blocks_of[section]
        first = {}
        for k in axes:
            first.setdefault(self.block_of[k], k)
        if len(blocks) == 1:
            return np.asarray(idx[first[blocks[0]]], dtype=np.int64)
        return np.ravel_multi_index(tuple(idx[first[b]] for b in blocks),
                                    tuple(self.bshape[b] for b in blocks)).astype(np.int64)

    def first_point(self, section: str, var: int) -> int:
        """The first grid point (in grid order) at which ``section`` is variant ``var``."""
        axes = self.axes_of.get(section)
        if not axes:
            return 0
        blocks = self.blocks_of[section]
        digits = np.unravel_index(int(var), tuple(self.bshape[b] for b in blocks))
        full = [0] * len(self.bshape)
        for b, d in zip(blocks, digits):
            full[b] = int(d)
        return int(np.ravel_multi_index(full, self.bshape))

    def axis_columns(self, g: np.ndarray) -> list:
        """The summary's axis columns ({column: value}) of each grid point g."""
        if not self.shape:
            return [{} for _ in range(np.asarray(g).size)]
        if self._columns is None:
            self._columns = [(k, c, [_summary_value(column_value(v[j])) for v in a.values])
                             for k, a in enumerate(self.grid.axes)
                             for j, c in enumerate(a.columns)]
        idx = self.indices(g)
        per = [(c, [vals[i] for i in idx[k].tolist()]) for k, c, vals in self._columns]
        names = [c for c, _ in per]
        return [dict(zip(names, row)) for row in zip(*(v for _, v in per))]

    def where(self, g: int) -> str:
        cols = self.grid.point(int(g))[0] if self.shape else {}
        what = "point" if self.grid.sample else "sweep point"
        return f"{self.file}: {what} {int(g)} ({format_axes(cols)})" if cols else \
            self.file

    def count(self, section: str) -> int:
        """How many variants ``section`` has (1 where no axis sets it)."""
        axes = self.axes_of.get(section)
        if not axes:
            return 1
        return math.prod(self.bshape[b] for b in self.blocks_of[section])

    def validate_all(self) -> None:
        """Validate every variant of every swept section; a failure is reported at the
        first grid point (in grid order) that has it, as the point-by-point check would."""
        worst = None
        for name in self.axes_of:
            if name not in SECTIONS:
                continue
            for var in range(self.count(name)):
                try:
                    self.section(name, var)
                except CaseError as exc:
                    g = self.first_point(name, var)
                    if worst is None or g < worst[0]:
                        worst = (g, exc)
                    break  # later variants of this section come later in the grid
        if worst is not None:
            raise worst[1]

    # -- sections and the objects built from them --------------------------------------
    def section(self, name: str, var: int):
        """The validated section ``name`` at variant ``var`` (CaseError naming the first
        grid point that has it)."""
        if name not in self.axes_of:
            return getattr(self.case, name)
        key = (name, int(var))
        got = self._variants.get(key)
        if got is None:
            if len(self._variants) >= self.LIMITS["variants"]:
                self._variants.clear()
            got = self._variants[key] = self._validate(name, int(var))
        return got

    def trim(self) -> None:
        """Drop the vehicles past LIMITS["vehicles"] (between chunks of points)."""
        if len(self.vehicles) > self.LIMITS["vehicles"]:
            self.vehicles, self._vehicle_facts = [], []
            self._vehicles, self._vehicle_index = {}, {}
            for name in ("vehicle", "dt-vehicle"):
                self._memo.pop(name, None)

    def _validate(self, name: str, var: int):
        digit = self._digits(name, var)
        sets = [(path, value) for k in self.axes_of[name]
                for path, value in zip(self.grid.axes[k].paths,
                                       self.grid.axes[k].values[digit[self.block_of[k]]])
                if section_of(path) == name]
        leaves = self._leaf_keys(name)
        if leaves is not None:  # keys of the section's own table: its tables shared
            sec = dict(self._base_section(name))
            for path, value in sets:
                set_leaf(sec, leaves[path], value)
            wrap = {name: sec}
        else:
            wrap = {name: copy_tree(self.raw[name])} if name in self.raw else {}
            for path, value in sets:
                set_path(wrap, path, value)
        registry = SECTION_MODELS.get(name)
        if registry is not None and name in wrap and self._alone(name):
            try:  # a model section by its model's class, as the case's validator does
                return validate_section(registry, wrap[name])
            except ValidationError:
                pass  # validated as a whole case below, for the message's key paths
        model = Case.model_fields[name].annotation
        if isinstance(model, type) and issubclass(model, BaseModel) and name in wrap:
            try:  # the section's own model: the others' defaults are not copied again
                return model.model_validate(wrap[name])
            except ValidationError:
                pass  # validated as a whole case below, for the message's key paths
        case = validate_dict(wrap, self.where(self.first_point(name, var)))
        return getattr(case, name)

    def _digits(self, name: str, var: int) -> dict:
        """{block: index of its values} of variant ``var`` of section ``name`` (the
        variant read in mixed radix over the section's blocks, as ``variants`` numbers
        them; in Python integers: one variant at a time)."""
        blocks = self.blocks_of[name]
        digits = {}
        for b in reversed(blocks):
            var, digits[b] = divmod(var, self.bshape[b])
        return digits

    def _leaf_keys(self, name: str) -> dict | None:
        """{path: key} where every axis of section ``name`` sets a key of the section's
        own table ("bridge.span", not "vehicle.axles[0].mass"), else None (kept)."""
        memo = self.memo("leaf-keys")
        if name not in memo:
            paths = [p for k in self.axes_of[name] for p in self.grid.axes[k].paths
                     if section_of(p) == name]
            flat = all(p.count(".") == 1 and "[" not in p for p in paths)
            memo[name] = {p: p.split(".", 1)[1] for p in paths} if flat else None
        return memo[name]

    def _base_section(self, name: str) -> dict:
        """The case's own table of section ``name`` (copied once; {} where it has none):
        each variant copies its top level and sets its keys there, and pydantic reads the
        tables below without changing them."""
        memo = self.memo("base-section")
        if name not in memo:
            memo[name] = copy_tree(self.raw[name]) if name in self.raw else {}
        return memo[name]

    def leaf_values(self, name: str, key: str, var: np.ndarray) -> np.ndarray | None:
        """The values an axis gives ``key`` of section ``name``'s own table at its
        variants ``var``, as a numpy column (the key's unit); None where no axis sets it
        there. The same numbers the validated sections hold (a numeric key keeps the value
        it is given)."""
        leaves = self._leaf_keys(name) if name in self.axes_of else None
        if not leaves:
            return None
        blocks = self.blocks_of[name]
        digits = np.unravel_index(np.asarray(var, dtype=np.int64),
                                  tuple(self.bshape[b] for b in blocks))
        digit = dict(zip(blocks, digits))
        for k in self.axes_of[name]:
            for j, path in enumerate(self.grid.axes[k].paths):
                if leaves.get(path) == key:
                    return self._axis_column(k, j)[digit[self.block_of[k]]]
        return None

    def numeric_leaves(self, name: str) -> tuple | None:
        """The keys of section ``name``'s own table its axes set, where they set numbers
        only ("bridge.span", not "bridge.spans" or "pavement.model"); None otherwise (or
        where no axis sets the section)."""
        memo = self.memo("numeric-leaves")
        if name not in memo:
            leaves = self._leaf_keys(name) if name in self.axes_of else None
            numeric = leaves is not None and all(
                _path_kind(p, self.case) in ("number", "integer") for p in leaves)
            memo[name] = tuple(leaves.values()) if numeric else None
        return memo[name]

    def _axis_column(self, k: int, j: int) -> np.ndarray:
        """Entry j of every value of axis k, as one numpy array (made once)."""
        memo = self.memo("axis-columns")
        if (k, j) not in memo:
            memo[(k, j)] = np.asarray([v[j] for v in self.grid.axes[k].values])
        return memo[(k, j)]

    def speeds(self, vv: np.ndarray) -> np.ndarray:
        """The speed [m/s] of each vehicle variant of ``vv`` (VehicleSettings.speed_ms):
        from the axis's column where an axis sets it, else one section at a time."""
        ms = self.leaf_values("vehicle", "speed", vv)
        if ms is not None:
            return ms.astype(float)
        kmh = self.leaf_values("vehicle", "speed_kmh", vv)
        if kmh is not None:
            return kmh.astype(float) / 3.6
        vv = np.asarray(vv, dtype=np.int64)
        return _lookup(vv, {v: self.section("vehicle", v).speed_ms()
                            for v in np.unique(vv).tolist()})

    def vehicle_class(self, vv: np.ndarray) -> np.ndarray:
        """Per vehicle variant of ``vv``, the variant whose vehicle it builds: variant 0
        where the axes on [vehicle] set only how it moves (its speed, acceleration: what a
        vehicle is built without, MOTION_KEYS, study/build._vehicle_key), else itself."""
        vv = np.asarray(vv, dtype=np.int64)
        return np.zeros_like(vv) if self._speed_only() else vv

    def _speed_only(self) -> bool:
        leaves = self._leaf_keys("vehicle") if "vehicle" in self.axes_of else None
        return bool(leaves) and set(leaves.values()) <= MOTION_KEYS

    def _alone(self, name: str) -> bool:
        """Whether model section ``name`` is validated by its model's class alone (the
        case's own validator for it, study/schema._section): no axis sets its model, and
        no [[traffic]] (whose exclusion of [vehicle] only the whole case checks)."""
        memo = self.memo("alone")
        if name not in memo:
            memo[name] = self.case.traffic is None and not any(
                p == f"{name}.model" for k in self.axes_of.get(name, ())
                for p in self.grid.axes[k].paths)
        return memo[name]

    def case_at(self, var: dict) -> Case:
        """The case of a point given its sections' variants ({section: variant})."""
        fields = {s: self.section(s, v) for s, v in var.items() if s in self.axes_of}
        if not fields:
            return self.case
        return self.case.model_copy(update=fields)

    def bridge(self, bv: int, modes: int):
        """The bridge of bridge variant ``bv`` with ``modes`` modes (kept)."""
        key = (int(bv), int(modes))
        got = self._bridges.get(key)
        if got is None:
            b = self.section("bridge", bv)
            if b.modes != int(modes):  # (a copy costs more than building a simple span)
                b = b.model_copy(update={"modes": int(modes)})
            got = bridge_cached(self.case.model_copy(update={"bridge": b}), self.cache,
                                self.base_dir)
            if len(self._bridges) >= self.LIMITS["bridges"]:  # rebuilt if asked again
                self._bridges.clear()
            self._bridges[key] = got
        return got

    def vehicle_index(self, vv: int, pv: int) -> int:
        """Index into ``vehicles`` of the vehicle of vehicle variant vv on pavement variant
        pv: equal vehicles (study/build._vehicle_key: a vehicle is built from everything of
        [vehicle] but its speed, and [pavement]) are one object."""
        vv = 0 if self._speed_only() else vv  # (vehicle_class)
        got = self._vehicles.get((vv, pv))
        if got is None:
            key = (str(self.base_dir), self._key_part("vehicle", vv),
                   self._key_part("pavement", pv))
            got = self._vehicle_index.get(key)
            if got is None:
                case = self.case_at({"vehicle": vv, "pavement": pv})
                assert key == _vehicle_key(case, case.vehicle, self.base_dir)
                veh = vehicle_from(case, None, self.base_dir)
                got = self._vehicle_index[key] = len(self.vehicles)
                self.vehicles.append(veh)
                self._vehicle_facts.append(_VehicleFacts.of(veh))
            self._vehicles[(vv, pv)] = got
        return got

    def _key_part(self, name: str, var: int) -> str:
        """study/build._vehicle_key's part of one section variant (made once)."""
        memo = self.memo("key-" + name)
        got = memo.get(var)
        if got is None:
            sec = self.section(name, var)
            got = memo[var] = sec.model_dump_json(
                exclude_unset=True, **({"exclude": MOTION_KEYS}
                                       if name == "vehicle" else {}))
        return got

    def facts(self, u: int) -> "_VehicleFacts":
        return self._vehicle_facts[u]

    def structures(self) -> np.ndarray:
        """Per vehicle object, a number shared by the vehicles of one structure (model,
        contacts, outputs: what a scenario's channels and table sizes depend on)."""
        ids: dict = {}
        return np.array([ids.setdefault(f.structure, len(ids)) for f in self._vehicle_facts],
                        dtype=np.int64)


@dataclass(frozen=True)
class _VehicleFacts:
    """What the resolution needs of a vehicle: its roots' rates on a rigid road [Hz],
    sorted; whether a rigid contact carries mass (a moving mass); its shortest patch [m]
    (None: a moving force feels neither road nor deck); the slowest decay σ of its own
    motions below RUNUP_BAND [1/s] (None: none there); its contacts' lengths and offsets."""

    rates: np.ndarray
    moving_mass: bool
    shortest_patch: float | None
    sigma: float | None
    lengths: np.ndarray
    offsets: np.ndarray
    structure: tuple  # what the channels and table sizes depend on, not the values

    @classmethod
    def of(cls, veh) -> "_VehicleFacts":
        roots = _vehicle_roots(veh)
        feels = veh.n_dof > 0 or any(c.mass > 0 for c in veh.contacts)
        slow = roots[np.abs(roots) <= 2 * math.pi * RUNUP_BAND]
        return cls(np.sort(np.abs(roots) / (2 * math.pi)),
                   any(c.kind == RIGID and c.mass > 0 for c in veh.contacts),
                   min((c.length for c in veh.contacts), default=0.0) if feels else None,
                   float(np.abs(slow.real).min()) if slow.size else None,
                   np.array([c.length for c in veh.contacts], dtype=float),
                   np.array([c.offset for c in veh.contacts], dtype=float),
                   (veh.model, veh.pavement, veh.n_dof, tuple(c.kind for c in veh.contacts),
                    tuple(veh.outputs), tuple(getattr(veh, "groups", ()) or ())))


@dataclass
class Points:
    """The resolved record of grid points ``g`` (columns, one entry per point): each
    section's variant, the vehicle object, the speed [m/s], the run-up [m], the step [s],
    the mode count, the bridge length [m], the steps of a scenario, the pavement's K_p
    and C_p as the summary has them, and where "auto" gave the value."""

    g: np.ndarray
    var: dict
    vehicle: np.ndarray  # index into study.vehicles until the study is trimmed (Study.trim)
    speed: np.ndarray
    approach: np.ndarray
    dt: np.ndarray
    modes: np.ndarray
    span: np.ndarray
    n_steps: np.ndarray
    steps_float: np.ndarray  # exit/dt + free/dt as a float (countable-steps check)
    x_lo: np.ndarray
    x_hi: np.ndarray
    pavement_stiffness: np.ndarray  # K_p [N/m³], per unit contact area (NaN: rigid)
    pavement_damping: np.ndarray  # C_p [N s/m³]
    auto: dict  # "solver.dt" / "bridge.modes" / "solver.approach_length" -> bool column
    warnings: list | None = None  # [[traffic]]: each point's (key, message) list

    def __len__(self) -> int:
        return int(self.g.size)

    def take(self, sel) -> "Points":
        """The records at positions ``sel`` (a slice or an index array)."""
        pick = (lambda a: a[sel])
        return Points(pick(self.g), {s: pick(v) for s, v in self.var.items()},
                      *(pick(getattr(self, f)) for f in _COLUMNS),
                      {k: pick(v) for k, v in self.auto.items()})

    @classmethod
    def concat(cls, parts: list) -> "Points":
        """One record of several (in order)."""
        if len(parts) == 1:
            return parts[0]
        cat = (lambda name: np.concatenate([getattr(p, name) for p in parts]))
        return cls(cat("g"), {s: np.concatenate([p.var[s] for p in parts])
                              for s in parts[0].var},
                   *(cat(f) for f in _COLUMNS),
                   {k: np.concatenate([p.auto[k] for p in parts]) for k in parts[0].auto})


_COLUMNS = ("vehicle", "speed", "approach", "dt", "modes", "span", "n_steps", "steps_float",
            "x_lo", "x_hi", "pavement_stiffness", "pavement_damping")


class PointError(Exception):
    """A point the columns cannot resolve (a model raised while it was built): the scalar
    path, run on ``g``, says why."""

    def __init__(self, g: int, exc: BaseException):
        super().__init__(str(exc))
        self.g, self.exc = int(g), exc


def _per_unique(keys: np.ndarray, fn, g: np.ndarray, memo: dict | None = None):
    """fn(key) for each distinct row of ``keys`` (n, k), spread back over the n points;
    an exception of fn is a PointError at the first point with that key. ``memo`` keeps
    the values between calls (the plan resolves a large grid a chunk at a time)."""
    keys = np.asarray(keys)
    if keys.ndim == 1:
        keys = keys[:, None]
    first, inv = _distinct_rows(keys)
    out = []
    for f in first.tolist():
        key = tuple(keys[f].tolist())
        if memo is not None and key in memo:
            out.append(memo[key])
            continue
        try:
            value = fn(*key)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise PointError(g[f], exc) from exc
        if memo is not None:
            memo[key] = value
        out.append(value)
    return out, inv


def _distinct_rows(keys: np.ndarray):
    """(the first row of each distinct row, each row's distinct index) of an (n, k) array:
    each column's values numbered on their own, the numbers read as one mixed-radix code
    (np.unique on rows sorts them as records, several times slower)."""
    code = np.zeros(keys.shape[0], dtype=np.int64)
    for j in range(keys.shape[1]):
        values, inv = np.unique(keys[:, j], return_inverse=True)
        code = code * values.size + inv.reshape(-1)
        if j + 1 < keys.shape[1]:  # numbered again, so the code stays below n²
            code = np.unique(code, return_inverse=True)[1].reshape(-1)
    _, first, inv = np.unique(code, return_index=True, return_inverse=True)
    return first, inv.reshape(-1)


def resolve(study: Study, g: np.ndarray) -> Points:
    """The records of grid points ``g`` of a case with a [vehicle] (not [[traffic]]): what
    study/build.resolve_auto and build_scenario give each point, as columns (the same
    numbers: each formula is the scalar one, term for term). CaseError for a section that
    fails its schema; PointError where a model cannot be built."""
    g = np.asarray(g, dtype=np.int64)
    study.trim()
    idx = study.indices(g)
    var = {s: study.variants(s, idx) for s in SECTIONS if s not in ("traffic", "stream")}
    vv, pv, bv, rv, sv = (var[s] for s in ("vehicle", "pavement", "bridge", "roughness",
                                            "solver"))
    sec = study.section
    # per variant: the few facts each section contributes
    sol = {v: sec("solver", v) for v in np.unique(sv).tolist()}
    speed = study.speeds(vv)
    pair, inv = _per_unique(np.stack([study.vehicle_class(vv), pv], 1), study.vehicle_index,
                            g, study.memo("vehicle"))
    u = np.asarray(pair, dtype=np.int64)[inv]
    facts = [study.facts(k) for k in range(len(study.vehicles))]

    app_auto = _lookup(sv, {v: s.approach_length == "auto" for v, s in sol.items()}, bool)
    dt_auto = _lookup(sv, {v: s.dt == "auto" for v, s in sol.items()}, bool)
    bmodes = {v: sec("bridge", v).modes for v in np.unique(bv).tolist()}
    modes_auto = _lookup(bv, {v: m == "auto" for v, m in bmodes.items()}, bool)

    approach = _lookup(sv, {v: 0.0 if s.approach_length == "auto" else
                            float(s.approach_length) for v, s in sol.items()})
    if app_auto.any():
        approach = np.where(app_auto, _runup(u, speed, facts), approach)

    modes = _lookup(bv, {v: 0 if m == "auto" else int(m) for v, m in bmodes.items()},
                    np.int64)
    dt = _lookup(sv, {v: 0.0 if s.dt == "auto" else float(s.dt) for v, s in sol.items()})
    need = modes_auto | dt_auto
    if need.any():
        at = np.flatnonzero(need)
        forcing, f_acc = _forcing(study, g[at], bv[at], rv[at], u[at], speed[at], facts)
        if modes_auto.any():
            ma = modes_auto[at]
            cap = np.maximum(2.0 * f_acc[ma], forcing[ma])  # core/resolution.mode_cap
            omega_cap = (2 * math.pi) * cap
            counts, inv = _per_unique(np.stack([bv[at][ma].astype(float), omega_cap], 1),
                                      lambda b, w: _modes_below(study, int(b), w), g[at][ma],
                                      study.memo("modes"))
            modes[at[ma]] = np.asarray(counts, dtype=np.int64)[inv]
        if dt_auto.any():
            da = dt_auto[at]
            pts = at[da]
            tops, inv = _per_unique(np.stack([bv[pts], modes[pts]], 1),
                                    lambda b, m: float(study.bridge(b, m).omega.max())
                                    / (2 * math.pi), g[pts], study.memo("top"))
            top = np.asarray(tops)[inv]
            f_max = forcing[da]
            mass = np.array([facts[k].moving_mass for k in u[pts]], dtype=bool) \
                if pts.size else np.zeros(0, bool)
            f_max = np.where(mass, np.maximum(f_max, top), f_max)
            unstable = _lookup(sv[pts], {v: not _unconditionally_stable(s)
                                         for v, s in sol.items()}, bool)
            f_max = np.where(unstable, np.maximum(f_max, 5.0 * top), f_max)
            tol = _lookup(sv[pts], {v: s.tolerance for v, s in sol.items()})
            steps, inv = _per_unique(np.stack([f_max, tol], 1), auto_dt, g[pts],
                                     study.memo("dt"))
            dt[pts] = np.asarray(steps)[inv]

    facts_b, inv = _per_unique(np.stack([bv, modes], 1),
                               lambda b, m: bridge_facts(study, b, m), g,
                               study.memo("bridge-facts"))
    span = np.array([f[2] for f in facts_b])[inv]
    free = _lookup(sv, {v: s.free_vibration for v, s in sol.items()})
    kin = _kinematics(u, speed, approach, dt, free, span, facts)
    memo = study.memo("coefficients")
    coef = {v: memo[v] if v in memo else memo.setdefault(v, _coefficients(study, v))
            for v in np.unique(pv).tolist()}
    K_p = _lookup(pv, {v: c[0] for v, c in coef.items()})
    C_p = _lookup(pv, {v: c[1] for v, c in coef.items()})
    return Points(g, var, u, speed, approach, dt, modes, span, *kin, K_p, C_p,
                  {"solver.dt": dt_auto, "bridge.modes": modes_auto,
                   "solver.approach_length": app_auto})


def bridge_facts(study: Study, bv: int, modes: int) -> tuple:
    """(highest ω [rad/s], shortest span [m], length [m]) of bridge variant bv with
    ``modes`` modes: what the records and the checks read of a bridge, from one build
    (kept in study.memo("bridge-facts") by both)."""
    from .checks import shortest_span

    with np.errstate(all="ignore"):
        br = study.bridge(bv, modes)
        return float(br.omega.max()), shortest_span(br), float(br.length)


def _lookup(keys: np.ndarray, table: dict, dtype=float) -> np.ndarray:
    """table[k] for each k of keys (variant numbers; table holds every one that occurs)."""
    out = np.zeros(max(table, default=-1) + 1, dtype=dtype)
    out[list(table)] = list(table.values())
    return out[keys]


def _runup(u, speed, facts) -> np.ndarray:
    """core/resolution.auto_runup at each point: v ln(1/RUNUP_DECAY)/σ rounded up to a
    metre, at most MAX_RUNUP; 0 without slow roots, MAX_RUNUP undamped."""
    sigma = np.array([np.nan if f.sigma is None else f.sigma for f in facts])[u]
    none = np.array([f.sigma is None for f in facts], dtype=bool)[u]
    with np.errstate(divide="ignore", invalid="ignore"):
        length = np.minimum(np.ceil(np.abs(speed) * math.log(1.0 / RUNUP_DECAY) / sigma),
                            MAX_RUNUP)
    return np.where(none, 0.0, np.where(sigma <= 0.0, MAX_RUNUP, length))


def _forcing(study, g, bv, rv, u, speed, facts):
    """(fastest forcing [Hz], deck-acceleration cut-off [Hz]) at each point, as
    study/build._forcing_frequency: the cut-off of the probe bridge (MIN_MODES modes), the
    road under the vehicle at its speed, and the vehicle's roots up to QUASI_STATIC_FACTOR
    times those."""
    cut, inv = _per_unique(bv, lambda b: acceleration_cutoff(study.bridge(b, MIN_MODES).omega),
                           g, study.memo("cutoff"))
    f_acc = np.asarray(cut)[inv]
    memo = study.memo("wavenumber")
    n_road = _lookup(rv, {v: memo[v] if v in memo else memo.setdefault(
        v, _road_wavenumber(study.case_at({"roughness": v}), study.base_dir))
        for v in np.unique(rv).tolist()})
    patch = np.array([np.nan if f.shortest_patch is None else f.shortest_patch
                      for f in facts])[u]
    feels = ~np.isnan(patch)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_eff = np.where(patch > 0, np.minimum(n_road, 2.0 / patch), n_road)
    road = np.where(n_road <= 0, 0.0, np.abs(speed) * n_eff)  # core/resolution.road_frequency
    drive = np.where(feels, np.maximum(f_acc, road), f_acc)
    forcing = drive.copy()
    for k in np.unique(u).tolist():
        at = u == k
        rates = facts[k].rates
        if rates.size:
            below = np.searchsorted(rates, QUASI_STATIC_FACTOR * drive[at], side="right")
            top = np.where(below > 0, rates[np.maximum(below - 1, 0)], -np.inf)
            forcing[at] = np.maximum(drive[at], top)
    return forcing, f_acc


def _modes_below(study, bv: int, omega_cap: float) -> int:
    """study/build._modes_below on the probe bridge of bridge variant bv."""
    probe = study.bridge(bv, MIN_MODES)
    count = probe.count_modes_below(omega_cap)
    return int(min(max(count, MIN_MODES), min(MAX_MODES, probe.max_modes)))


def _kinematics(u, speed, approach, dt, free, span, facts):
    """(n_steps, exit/dt + free/dt, lowest x, highest x) of each point's scenario, as
    core/solver.Scenario works them out: the leading patch starts its run-up plus half its
    length before the deck, the others their offsets behind it; the scenario ends when
    the last patch has left the deck, plus the free vibration."""
    nc = max(f.lengths.size for f in facts)
    L = np.full((len(facts), nc), np.nan)
    off = np.full((len(facts), nc), np.nan)
    for k, f in enumerate(facts):
        L[k, :f.lengths.size], off[k, :f.offsets.size] = f.lengths, f.offsets
    lengths, offsets = L[u], off[u]  # (n, nc); NaN past a vehicle's contacts
    x0 = -approach - 0.5 * lengths[:, 0]
    x0s = x0[:, None] - offsets
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        t = (span[:, None] + 0.5 * lengths - x0s) / speed[:, None]
        exit_time = np.fmax(np.nanmax(np.where(np.isnan(t), -np.inf, t), axis=1), 0.0)
        steps_float = exit_time / dt + free / dt
        n_steps = np.where(steps_float <= 2.0**53, np.ceil(exit_time / dt - 1e-9)
                           + np.ceil(free / dt - 1e-9), 0.0).astype(np.int64)
        t_end = n_steps * dt
        x1 = x0s + t_end[:, None] * speed[:, None]
        half = 0.5 * lengths
        lo = np.nanmin(np.fmin(x0s - half, x1 - half), axis=1)
        hi = np.nanmax(np.fmax(x0s + half, x1 + half), axis=1)
    return n_steps, steps_float, lo, hi


def _coefficients(study, pv: int) -> tuple:
    """(K_p, C_p) of pavement variant pv as the summary shows them: NaN on a rigid one."""
    p = study.section("pavement", pv)
    if p.model == "rigid":
        return math.nan, math.nan
    return pavement_coefficients(p, study.base_dir)


def resolve_each(study: Study, g: np.ndarray) -> Points:
    """The records of a [[traffic]] or [stream] case's grid points, or of a vehicle that
    changes speed (Study.pointwise), point by point through the scalar path (each vehicle of
    a row has its own speed and place; such grids are small).
    Raises the first point's error, as the columns would; keeps each point's warnings."""
    from .checks import scalar_point

    g = np.asarray(g, dtype=np.int64)
    idx = study.indices(g)
    var = {s: study.variants(s, idx) for s in SECTIONS}
    cols = {f: [] for f in _COLUMNS}
    warns = []
    for i, gi in enumerate(g.tolist()):
        pc, errs, w = scalar_point(study, gi)
        if errs:
            raise CaseError("\n".join(errs))
        sc = _scalar_scenario(study, pc)
        K_p, C_p = _coefficients(study, int(var["pavement"][i]))
        with np.errstate(all="ignore"):
            steps = float(sc.exit_time) / sc.dt + float(sc.free_vibration) / sc.dt
        for f, v in zip(_COLUMNS, (-1, sc.speed, sc.approach_length, sc.dt, pc.bridge.modes,
                                   sc.bridge.length, sc.n_steps if steps <= 2.0**53 else 0,
                                   steps, *(sc.x_range() if steps <= 2.0**53 else (0, 0)),
                                   K_p, C_p)):
            cols[f].append(v)
        warns.append(w)
    given = study.case
    auto = {"solver.dt": given.solver.dt, "bridge.modes": given.bridge.modes,
            "solver.approach_length": given.solver.approach_length}
    masks = {}
    for key, value in auto.items():
        sec = key.split(".")[0]
        masks[key] = np.array([value == "auto" and getattr(
            study.section(sec, int(var[sec][i])), key.split(".")[1]) == "auto"
            for i in range(g.size)], dtype=bool)
    dtypes = {"vehicle": np.int64, "modes": np.int64, "n_steps": np.int64}
    return Points(g, var, *(np.array(cols[f], dtype=dtypes.get(f, float)) for f in _COLUMNS),
                  masks, warns)


def _scalar_scenario(study: Study, pc: Case, record_history: bool | None = None,
                     realization: int = 0) -> Scenario:
    """build_scenario of a resolved case (the [[traffic]] and [stream] path), without its
    road; a stream's vehicles are realisation ``realization``'s."""
    from .build import build_scenario

    if record_history is not None and record_history != pc.output.histories:
        pc = pc.model_copy(update={"output": pc.output.model_copy(
            update={"histories": record_history})})
    return build_scenario(pc, realization, study.base_dir, study.cache, with_profile=False)


def point_case(study: Study, rec: Points, i: int) -> Case:
    """The resolved case of record i: its sections' variants with the step, run-up and
    mode count it resolved to."""
    case = study.case_at({s: int(v[i]) for s, v in rec.var.items()})
    s = case.solver.model_copy(update={"dt": float(rec.dt[i]),
                                       "approach_length": float(rec.approach[i])})
    b = case.bridge.model_copy(update={"modes": int(rec.modes[i])})
    return case.model_copy(update={"solver": s, "bridge": b})


def scenario(study: Study, rec: Points, i: int, record_history: bool | None = None,
             cache: dict | None = None, realization: int = 0) -> Scenario:
    """The Scenario (without its road) of record i: the bridge, the vehicle object and the
    resolved speed, step and run-up (a stream's: realisation ``realization``'s vehicles).
    ``cache`` keeps the output points per bridge."""
    if study.pointwise:
        return _scalar_scenario(study, point_case(study, rec, i), record_history,
                                realization)
    bv, sv, ov = (int(rec.var[s][i]) for s in ("bridge", "solver", "output"))
    s, o = study.section("solver", sv), study.section("output", ov)
    bridge = study.bridge(bv, int(rec.modes[i]))
    key = ("points", id(bridge), ov)
    got = None if cache is None else cache.get(key)
    if got is None:
        got = output_points(study.case.model_copy(update={"output": o}), bridge)
        if cache is not None:
            cache[key] = got
    pts, labels = got
    # (by its variants: a batch's process numbers its vehicle objects on its own)
    u = study.vehicle_index(int(rec.var["vehicle"][i]), int(rec.var["pavement"][i]))
    sc = Scenario(bridge, study.vehicles[u], float(rec.speed[i]), None,
                  float(rec.dt[i]), approach_length=float(rec.approach[i]),
                  unilateral=s.contact == "unilateral", free_vibration=s.free_vibration,
                  output_points=pts, output_labels=labels,
                  record_history=o.histories if record_history is None else record_history,
                  metrics=tuple(o.metrics), decimate=o.decimate, fatigue=_fatigue(study),
                  **_integrator(study, sv, s))
    # the kinematics the record holds already (the same numbers: tests/test_points.py),
    # as the scenario's cached properties would work them out
    if rec.steps_float[i] <= 2.0**53:  # (else the scenario's own count raises, as it did)
        sc.__dict__["n_steps"] = int(rec.n_steps[i])
        sc.__dict__["_x_range"] = (float(rec.x_lo[i]), float(rec.x_hi[i]))
    return sc


def _fatigue(study: Study):
    """Scenario.fatigue of the case's [fatigue] section (one for the case: not swept)."""
    memo = study.memo("fatigue")
    if "curve" not in memo:
        f = study.case.fatigue
        memo["curve"] = None if f is None else f.curve()
    return memo["curve"]


def _integrator(study: Study, sv: int, s) -> dict:
    """The Scenario keywords of solver variant sv's scheme (worked out once)."""
    memo = study.memo("integrator")
    got = memo.get(sv)
    if got is None:
        got = memo[sv] = s.integrator()
    return got


_STUDIES: dict = {}


def study_for(base_raw: dict, grid: Grid, file: str, base_dir) -> Study:
    """The Study of a case in this process, made once (a worker solves many batches of
    one run): keyed by the case's tables, the grid and the folder."""
    key = (json.dumps(base_raw, sort_keys=True, default=str), grid.key(), file, str(base_dir))
    got = _STUDIES.get(key)
    if got is None:
        if len(_STUDIES) >= 4:
            _STUDIES.clear()
        case = validate_dict(copy_tree(base_raw), file)
        got = _STUDIES[key] = Study(case, base_raw, grid, file, Path(base_dir))
    return got
